"""
launch/hand.launch.py evaluated by the real launch and launch_ros, as a robot bring-up uses it.

A robot's launch file includes the hand twice inside ``PushRosNamespace('robot')``, with
``namespace:=left_hand`` and ``namespace:=right_hand``. Every action is evaluated by launch
itself (arguments, conditions, group scoping, the namespace push, the namespace check); only
the step that would start each process is left out, so the test reads what each node would
be started with: its namespace, its name and the parameter files (the hand config, then the
files launch_ros writes for the dicts), resolved here as rcl resolves them.

launch and launch_ros are not on PyPI: these tests run where they can be imported (a ROS
install) and are skipped elsewhere.
"""

import logging
import shutil
import signal
import subprocess

import pytest

launch = pytest.importorskip('launch')
launch_ros = pytest.importorskip('launch_ros')

from launch import LaunchContext, LaunchDescription  # noqa: E402, I100, I202
from launch.actions import (ExecuteProcess, GroupAction,  # noqa: E402
                            IncludeLaunchDescription, RegisterEventHandler, TimerAction)
from launch.events.process import ProcessExited  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
from launch.utilities import perform_substitutions  # noqa: E402
from launch.utilities import visit_all_entities_and_collect_futures  # noqa: E402
from launch_ros.actions import Node, PushRosNamespace  # noqa: E402
from test_undeclared_parameters import MISNAMED  # noqa: E402
import yaml  # noqa: E402

from conftest import CONFIG, REPO  # noqa: E402, I100
from tcp_muscle_control.control.laws import TABLE6  # noqa: E402
from tcp_muscle_control.hand_names import FINGERS  # noqa: E402
from tcp_muscle_control.params.controller import load_finger_config  # noqa: E402
from tcp_muscle_control.params.files import ParamFile  # noqa: E402


pytestmark = pytest.mark.system

LAUNCH = REPO / 'launch' / 'hand.launch.py'


@pytest.fixture
def share_prefix(tmp_path, monkeypatch):
    """An ament prefix holding the package's share/ files, as ``colcon build`` installs it."""
    share = tmp_path / 'share'
    (share / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (share / 'ament_index' / 'resource_index' / 'packages' / 'tcp_muscle_control').touch()
    shutil.copytree(REPO / 'config', share / 'tcp_muscle_control' / 'config')
    shutil.copytree(REPO / 'urdf', share / 'tcp_muscle_control' / 'urdf')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    return tmp_path


@pytest.fixture
def started(monkeypatch):
    """Record each Node the launch would start instead of starting its process."""
    nodes = []
    # The first class above Node that defines execute() is the one that starts the process.
    base = next(c for c in Node.__mro__[1:] if 'execute' in c.__dict__)

    def execute(self, context):
        nodes.append(self)
        return None
    monkeypatch.setattr(base, 'execute', execute)
    return nodes


def include(**arguments):
    return IncludeLaunchDescription(PythonLaunchDescriptionSource(str(LAUNCH)),
                                    launch_arguments=list(arguments.items()))


def evaluate(description):
    context = LaunchContext()
    for entity in description.entities:
        visit_all_entities_and_collect_futures(entity, context)
    return context


def param_files(node):
    # launch_ros keeps the evaluated --params-file / -p arguments privately only.
    return [arg for arg, is_file in node._Node__expanded_parameter_arguments if is_file]


def test_two_hands_under_a_pushed_namespace(share_prefix, started):
    evaluate(LaunchDescription([
        GroupAction([PushRosNamespace('robot'), include(namespace='left_hand',
                                                        frame_prefix='left_')]),
        GroupAction([PushRosNamespace('robot'), include(namespace='right_hand')]),
    ]))
    by_name = {node.node_name: node for node in started}
    for hand in ('/robot/left_hand', '/robot/right_hand'):
        expected = {f'{hand}/dac_driver', f'{hand}/muscle_sim', f'{hand}/load_cell_driver'}
        expected |= {f'{hand}/{f}/force_controller' for f in FINGERS}
        expected |= {f'{hand}/gripper_actions', f'{hand}/hand_state'}
        assert expected <= set(by_name), sorted(by_name)
        for finger in FINGERS:
            node = by_name[f'{hand}/{finger}/force_controller']
            assert node.expanded_node_namespace == f'{hand}/{finger}'
            params = ParamFile(param_files(node)).node_params(node.node_name)
            assert params['finger'] == finger
            # Table 6 reaches every finger of both hands.
            assert load_finger_config(ParamFile(param_files(node)), finger,
                                      hand).tsk == TABLE6[FINGERS.index(finger)]
        driver = by_name[f'{hand}/load_cell_driver']
        values = ParamFile(param_files(driver)).node_params(driver.node_name)
        assert values['backend'] == 'sim' and values['sim_bus'] == ''
        assert values['rate_sps'] == 10  # the hand config's section, in this namespace too
    assert len(started) == 20
    left = by_name['/robot/left_hand/load_cell_driver']
    right = by_name['/robot/right_hand/load_cell_driver']
    assert ParamFile(param_files(left)).node_params(left.node_name)['frame_prefix'] == 'left_'
    assert ParamFile(param_files(right)).node_params(right.node_name)['frame_prefix'] == ''


def test_default_namespace_is_hand(share_prefix, started):
    evaluate(LaunchDescription([include()]))
    assert {n.node_name for n in started} == (
        {'/hand/dac_driver', '/hand/muscle_sim', '/hand/load_cell_driver',
         '/hand/gripper_actions', '/hand/hand_state'}
        | {f'/hand/{f}/force_controller' for f in FINGERS})


def test_spidev_backend_drops_the_simulator(share_prefix, started):
    evaluate(LaunchDescription([include(backend='spidev')]))
    names = {n.node_name for n in started}
    assert '/hand/muscle_sim' not in names and '/hand/dac_driver' in names


def test_an_invalid_namespace_starts_nothing(share_prefix, started, capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate(LaunchDescription([include(namespace='left hand')]))
    assert exc.value.code == 2
    assert "'left hand'" in capsys.readouterr().err
    assert started == []


def test_the_hand_config_is_the_default_params_file(share_prefix, started):
    evaluate(LaunchDescription([include()]))
    for node in started:
        files = param_files(node)
        assert files[0] == str(share_prefix / 'share' / 'tcp_muscle_control' / 'config'
                               / CONFIG.name)


def test_muscle_driver_pwm_starts_the_pwm_driver_instead(share_prefix, started):
    evaluate(LaunchDescription([include(muscle_driver='pwm', namespace='left_hand')]))
    by_name = {n.node_name: n for n in started}
    assert '/left_hand/pwm_driver' in by_name and '/left_hand/dac_driver' not in by_name
    driver = by_name['/left_hand/pwm_driver']
    values = ParamFile(param_files(driver)).node_params(driver.node_name)
    sim = by_name['/left_hand/muscle_sim']
    assert ParamFile(param_files(sim)).node_params(sim.node_name)['muscle_driver'] == 'pwm'
    assert values['backend'] == 'sim'


def test_backend_spidev_means_i2c_for_the_pwm_driver(share_prefix, started):
    evaluate(LaunchDescription([include(muscle_driver='pwm', backend='spidev')]))
    driver = {n.node_name: n for n in started}['/hand/pwm_driver']
    assert ParamFile(param_files(driver)).node_params(driver.node_name)['backend'] == 'i2c'


def test_description_true_starts_robot_state_publisher_in_the_namespace(share_prefix, started):
    evaluate(LaunchDescription([GroupAction([PushRosNamespace('robot'), include(
        namespace='left_hand', frame_prefix='left_', description='true')])]))
    by_name = {n.node_name: n for n in started}
    rsp = by_name['/robot/left_hand/robot_state_publisher']
    assert rsp.expanded_node_namespace == '/robot/left_hand'
    state = by_name['/robot/left_hand/hand_state']
    assert ParamFile(param_files(state)).node_params(state.node_name)['frame_prefix'] == 'left_'


def _exited(context, action, returncode=-9):
    """Run the handlers launch would run when ``action``'s process exits; their actions."""
    event = ProcessExited(action=action, name=action.name, cmd=[], cwd=None, env=None, pid=1,
                          returncode=returncode)
    out = []
    for handler in [h for h in context._event_handlers if h.matches(event)]:
        out += handler.handle(event, context) or []
    return out


def test_an_included_hands_driver_exit_is_zeroed_and_respawned_in_its_namespace(
        share_prefix, started):
    # launch runs the exit handler in its top-level scope, where the include's arguments
    # (sim_bus, params_file, ...) and the pushed namespace are gone.
    zero = share_prefix / 'lib' / 'tcp_muscle_control' / 'zero_outputs'
    zero.parent.mkdir(parents=True)
    zero.touch(mode=0o755)
    context = evaluate(LaunchDescription([GroupAction([PushRosNamespace('robot1'), include(
        namespace='left_hand', sim_bus='bus_l', respawn_delay='0.5')])]))
    assert 'sim_bus' not in context.launch_configurations
    driver = next(n for n in started if n.node_name == '/robot1/left_hand/dac_driver')
    actions = _exited(context, driver)
    step = next(a for a in actions if isinstance(a, ExecuteProcess))
    for action in actions:
        if isinstance(action, RegisterEventHandler):
            visit_all_entities_and_collect_futures(action, context)
    config = share_prefix / 'share' / 'tcp_muscle_control' / 'config' / CONFIG.name
    assert [perform_substitutions(context, part) for part in step.cmd] == [
        str(zero), '--driver', 'dac', '--namespace', '/robot1/left_hand',
        '--params-file', str(config), '--backend', 'sim', '--sim-bus', 'bus_l']
    timer = next(a for a in _exited(context, step, 0) if isinstance(a, TimerAction))
    assert float(perform_substitutions(context, timer.period)) == 0.5
    started.clear()
    for action in timer.actions:
        visit_all_entities_and_collect_futures(action, context)
    again = next(n for n in started if n.node_name.endswith('dac_driver'))
    assert again.expanded_node_namespace == '/robot1/left_hand'
    values = ParamFile(param_files(again)).node_params(again.node_name)
    assert values['sim_bus'] == 'bus_l' and values['autostart'] is True


def test_description_false_leaves_the_description_to_the_robot(share_prefix, started):
    evaluate(LaunchDescription([include()]))
    assert not any(n.node_name.endswith('robot_state_publisher') for n in started)


def _installed(package):
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        get_package_prefix(package)
    except PackageNotFoundError:
        return False
    return True


@pytest.mark.timeout(120)
def test_description_true_publishes_the_hands_frames_under_launch(processes, rclpy_context):
    """``ros2 launch ... description:=true``: robot_state_publisher's TF has the cells."""
    for package in ('robot_state_publisher', 'xacro', 'tcp_muscle_control'):
        if not _installed(package) or shutil.which('ros2') is None:
            pytest.skip(f'{package} is not installed in a sourced ROS prefix (the pip path '
                        'has no robot_state_publisher: hand --description stands in for it, '
                        'test_joint_states)')
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node as RclpyNode
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from tf2_msgs.msg import TFMessage
    from conftest import spin_until
    launched = subprocess.Popen(['ros2', 'launch', 'tcp_muscle_control', 'hand.launch.py',
                                 'description:=true', 'frame_prefix:=left_'],
                                env=processes.env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    node = RclpyNode('tf_static_probe', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    frames = set()
    node.create_subscription(
        TFMessage, '/tf_static', lambda m: frames.update(t.child_frame_id for t in m.transforms),
        QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    want = {f'left_{f}_load_cell' for f in FINGERS}
    try:
        assert spin_until(executor, lambda: want <= frames, 90.0), sorted(frames)
    finally:
        node.destroy_node()
        launched.send_signal(signal.SIGINT)
        try:
            launched.wait(timeout=30)
        except subprocess.TimeoutExpired:
            launched.kill()


def _with_misnamed_sections(tmp_path):
    """The hand config and two sections that name no node, in one file."""
    path = tmp_path / 'sections.yaml'
    path.write_text(CONFIG.read_text(encoding='utf-8') + yaml.safe_dump(MISNAMED),
                    encoding='utf-8')
    return str(path)


def test_each_section_of_no_node_is_one_warn_at_launch(
        share_prefix, started, tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger='hand.launch.py'):
        evaluate(LaunchDescription([include(params_file=_with_misnamed_sections(tmp_path),
                                            backend='spidev')]))
    records = [r for r in caplog.records if r.name == 'hand.launch.py']
    warned = [r.getMessage() for r in records if r.levelno == logging.WARNING]
    assert len(warned) == 2, warned
    assert any("'/**/indx/force_controller'" in w
               and 'nearest node names: /hand/index/force_controller' in w for w in warned)
    assert any("'/hand/load_cel_driver'" in w
               and 'nearest node names: /hand/load_cell_driver' in w for w in warned)
    # The simulator and the PWM driver exist but are not started: INFO, not an error.
    told = [r.getMessage() for r in records if r.levelno == logging.INFO]
    assert any("'/**/muscle_sim'" in t and 'does not start' in t for t in told), told
    assert '/hand/index/force_controller' in {n.node_name for n in started}


def test_strict_parameters_refuses_a_section_of_no_node_at_launch(
        share_prefix, started, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate(LaunchDescription([include(params_file=_with_misnamed_sections(tmp_path),
                                            strict_parameters='true')]))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'/hand/load_cel_driver'" in err and "'/**/indx/force_controller'" in err
    assert started == []
