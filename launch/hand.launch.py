"""
Launch the HBS 2.0 hand as separate processes: the same graph as the ``hand`` executable.

One process per node, in the hand namespace ``<ns>`` given by the ``namespace`` argument
(default ``hand``, relative, so an including launch file's ``PushRosNamespace`` goes in
front of it): ``<ns>/dac_driver``, ``<ns>/muscle_sim`` (backend sim only),
``<ns>/load_cell_driver`` and ``<ns>/<finger>/force_controller`` for the five fingers, all
given the same parameter file, whose sections match any namespace. See ``doc/bringup.md``.

    ros2 launch tcp_muscle_control hand.launch.py
    ros2 launch tcp_muscle_control hand.launch.py backend:=spidev params_file:=/path/x.yaml
    ros2 launch tcp_muscle_control hand.launch.py namespace:=left_hand frame_prefix:=left_

Two hands: include this file twice, with ``namespace:=left_hand`` and
``namespace:=right_hand``; each gets its own topics, parameters and (sim) bus.
    ros2 launch tcp_muscle_control hand.launch.py muscle_driver:=pwm
    ros2 launch tcp_muscle_control hand.launch.py on_driver_exit:=shutdown respawn_delay:=1.0
    ros2 launch tcp_muscle_control hand.launch.py strict_parameters:=true
    ros2 launch tcp_muscle_control hand.launch.py autostart:=false
    ros2 launch tcp_muscle_control hand.launch.py description:=true frame_prefix:=left_

``muscle_driver`` chooses the muscle driver: ``dac`` (``dac_driver``, default) or ``pwm``
(``pwm_driver``, a PCA9685; its backend is ``i2c`` when ``backend`` is ``spidev``).

Whenever the muscle driver's process exits, for any reason (SIGKILL, a crash),
``zero_outputs --driver dac|pwm`` writes 0 to every output; then the driver is respawned
(``on_driver_exit:=respawn``, the default) or the whole hand is shut down (``shutdown``).
While launch itself shuts down it starts no new process, so the zeroing then runs
synchronously in the handler. The controllers and the load-cell driver are respawned
``respawn_delay`` s after they die.

``strict_parameters:=true`` sets ``strict_parameters`` on every node: a parameter the params
file names that no node of the package declares then refuses that node's start (exit status
2) instead of a WARN (doc/configuration.md). A section of the params file that names none of
the hand's nodes (``/hand/load_cel_driver:``) is a WARN at launch, and with
``strict_parameters:=true`` starts nothing (exit status 2).

``<ns>/hand_state`` publishes ``<ns>/joint_states`` (doc/description.md).
``description:=true`` also starts robot_state_publisher in ``<ns>`` with the expanded
description (``urdf/hbs2_hand.urdf.xacro`` with ``prefix:=<frame_prefix>``, so its frames are
the load cells' frame ids), reading ``<ns>/joint_states`` and publishing ``/tf``,
``/tf_static`` and ``<ns>/robot_description``; the default, ``false``, leaves the
description to the robot's bring-up.

``autostart:=false`` starts the drivers and controllers unconfigured (managed nodes: nothing
opened, no output driven) for a lifecycle manager or ``ros2 lifecycle set`` to configure and
activate; a respawned one comes back unconfigured too. The default, ``true``, starts them
active, as before (doc/bringup.md, "Managed nodes").
"""

import os
import subprocess
import sys

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, ExecuteProcess, LogInfo, OpaqueFunction,
                            RegisterEventHandler, Shutdown, TimerAction)
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.substitutions import (Command, EqualsSubstitution, FindExecutable,
                                  LaunchConfiguration, PythonExpression, TextSubstitution)
from launch.utilities import normalize_to_list_of_substitutions, perform_substitutions
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import ExecutableInPackage

PACKAGE = 'tcp_muscle_control'
FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')
CONFIG_FILE = os.path.join('config', 'hbs2_hand.yaml')
DESCRIPTION_FILE = os.path.join('urdf', 'hbs2_hand.urdf.xacro')
# Bound of the synchronous zeroing while launch shuts down, s.
ZERO_TIMEOUT_S = 20.0


def check_namespace(context):
    """Refuse an invalid ``namespace`` argument before any process starts: exit status 2."""
    from tcp_muscle_control.hand_names import check_namespace as check, NamespaceError
    value = LaunchConfiguration('namespace').perform(context)
    try:
        check(value)
    except NamespaceError as exc:
        print(f'hand.launch.py: argument namespace: {exc}', file=sys.stderr)
        # SystemExit passes through the launch service, which has started nothing yet.
        raise SystemExit(2) from None
    return []


def check_sections(context):
    """
    Name every section of the params file that matches none of the hand's nodes.

    One WARN per section, with the nearest node names; an INFO for a section of a node that
    this launch does not start. With ``strict_parameters:=true`` such a section refuses the
    start before any process runs: exit status 2.
    """
    from launch.logging import get_logger
    from tcp_muscle_control.hand_names import FINGERS as fingers, join
    from tcp_muscle_control.params.declared import section_reports
    from tcp_muscle_control.params.files import ParamFile
    value = LaunchConfiguration('namespace').perform(context)
    # The namespace of an including file's PushRosNamespace goes in front of a relative one.
    pushed = context.launch_configurations.get('ros_namespace', '') or '/'
    namespace = value if value.startswith('/') else join(pushed, value) if value else pushed
    driver = LaunchConfiguration('muscle_driver').perform(context)
    started = [join(namespace, f'{driver}_driver'), join(namespace, 'load_cell_driver'),
               join(namespace, 'gripper_actions'), join(namespace, 'hand_state')]
    if LaunchConfiguration('description').perform(context) == 'true':
        started.append(join(namespace, 'robot_state_publisher'))
    started += [join(namespace, finger, 'force_controller') for finger in fingers]
    if LaunchConfiguration('backend').perform(context) == 'sim':
        started.append(join(namespace, 'muscle_sim'))
    unmatched, idle = section_reports(
        ParamFile(LaunchConfiguration('params_file').perform(context)), namespace, started)
    logger = get_logger('hand.launch.py')
    for text in idle:
        logger.info(text)
    if unmatched and LaunchConfiguration('strict_parameters').perform(context) == 'true':
        for text in unmatched:
            print(f'hand.launch.py: {text} (strict_parameters is true)', file=sys.stderr)
        raise SystemExit(2)
    for text in unmatched:
        logger.warning(text)
    return []


def _frozen(context, value):
    """Return ``value`` performed in ``context``, as a substitution that needs no context."""
    return TextSubstitution(text=perform_substitutions(
        context, normalize_to_list_of_substitutions(value)))


def _muscle_driver_here(context, namespace, config, wiring, muscle_driver):
    """
    Return the muscle driver with every argument's value of this scope (see _muscle_driver).

    Its exit handler runs in launch's top-level scope, where the launch arguments of an
    including file's ``IncludeLaunchDescription`` are gone (``launch configuration 'sim_bus'
    does not exist``), so it is given their values, not the arguments.
    """
    after = {key: _frozen(context, LaunchConfiguration(key))
             for key in ('on_driver_exit', 'respawn_delay')}
    return _muscle_driver(namespace, _frozen(context, config),
                          {key: _frozen(context, value) for key, value in wiring.items()},
                          _frozen(context, muscle_driver), after)


def _muscle_driver(namespace, config, wiring, muscle_driver, after):
    """Return the muscle driver (the one ``muscle_driver`` names) and its exit handlers."""
    backend, sim_bus = wiring['backend'], wiring['sim_bus']
    drivers = [
        Node(package=PACKAGE, executable='dac_driver', name='dac_driver', namespace=namespace,
             parameters=[config, wiring], output='screen',
             condition=IfCondition(EqualsSubstitution(muscle_driver, 'dac'))),
        Node(package=PACKAGE, executable='pwm_driver', name='pwm_driver', namespace=namespace,
             parameters=[config, {'sim_bus': sim_bus, 'backend': PythonExpression(
                 ["'i2c' if '", backend, "' == 'spidev' else '", backend, "'"]),
                 'strict_parameters': wiring['strict_parameters'],
                 'autostart': wiring['autostart']}],
             output='screen', condition=IfCondition(EqualsSubstitution(muscle_driver, 'pwm'))),
    ]
    handlers = [RegisterEventHandler(OnProcessExit(
        target_action=driver, on_exit=lambda event, context, kind=kind: _on_driver_exit(
            event, context, kind, config, wiring, muscle_driver, after)))
        for driver, kind in zip(drivers, ('dac', 'pwm'))]
    return drivers + handlers


def _on_driver_exit(event, context, kind, config, wiring, muscle_driver, after):
    # The driver's own namespace, with any PushRosNamespace of an including file in front:
    # absolute, so the respawned driver gets it without the push (gone in this scope too).
    namespace = event.action.expanded_node_namespace
    zero = [ExecutableInPackage('zero_outputs', PACKAGE), '--driver', kind, '--namespace',
            namespace, '--params-file', config, '--backend', wiring['backend']]
    if perform_substitutions(context, normalize_to_list_of_substitutions(wiring['sim_bus'])):
        zero += ['--sim-bus', wiring['sim_bus']]
    if context.is_shutdown:
        # launch starts no process while it shuts down: zero here, and wait for it.
        subprocess.run([perform_substitutions(context, normalize_to_list_of_substitutions(part))
                        for part in zero], timeout=ZERO_TIMEOUT_S, check=False)
        return None
    step = ExecuteProcess(cmd=zero, name='zero_outputs', output='screen')
    if after['on_driver_exit'].perform(context) == 'shutdown':
        reason = (f'{event.action.name} exited ({event.returncode}), outputs zeroed: '
                  'shutting the hand down (on_driver_exit:=shutdown)')
        then = [LogInfo(msg=reason), Shutdown(reason=reason)]
    else:
        then = [TimerAction(period=after['respawn_delay'], actions=_muscle_driver(
            namespace, config, wiring, muscle_driver, after))]
    return [RegisterEventHandler(OnProcessExit(target_action=step, on_exit=then)), step]


def _respawned_nodes(context, namespace, config, wiring):
    """Return the load-cell driver and the controllers, respawned after ``respawn_delay``."""
    again = {'respawn': True,
             'respawn_delay': float(LaunchConfiguration('respawn_delay').perform(context))}
    nodes = [Node(package=PACKAGE, executable='load_cell_driver', name='load_cell_driver',
                  namespace=namespace,
                  parameters=[config, wiring,
                              {'frame_prefix': LaunchConfiguration('frame_prefix')}],
                  output='screen', **again)]
    for finger in FINGERS:
        nodes.append(Node(package=PACKAGE, executable='force_controller',
                          name='force_controller', namespace=[namespace, '/' + finger],
                          parameters=[config, {'finger': finger, 'strict_parameters':
                                               wiring['strict_parameters'],
                                               'autostart': wiring['autostart']}],
                          output='screen', **again))
    return nodes


def generate_launch_description():
    default_config = os.path.join(get_package_share_directory(PACKAGE), CONFIG_FILE)
    config = LaunchConfiguration('params_file')
    backend = LaunchConfiguration('backend')
    sim_bus = LaunchConfiguration('sim_bus')
    namespace = LaunchConfiguration('namespace')
    muscle_driver = LaunchConfiguration('muscle_driver')
    # A dict after the file is written under the node's full name, so it overrides the
    # file's own section for that node (a -p argument would not: it applies to /**).
    wiring = {'backend': backend, 'sim_bus': sim_bus,
              'strict_parameters': LaunchConfiguration('strict_parameters'),
              'autostart': LaunchConfiguration('autostart')}
    actions = [
        DeclareLaunchArgument('namespace', default_value='hand',
                              description='Namespace of the hand, relative so that an '
                                          'including PushRosNamespace goes in front of it; '
                                          'the drivers run in it, each controller in '
                                          '<namespace>/<finger>.'),
        DeclareLaunchArgument('backend', default_value='sim', choices=['sim', 'spidev'],
                              description='Hardware backend of the drivers; sim adds the '
                                          'muscle simulator.'),
        DeclareLaunchArgument('params_file', default_value=default_config,
                              description='rcl parameter file for every node.'),
        DeclareLaunchArgument('sim_bus', default_value='',
                              description='Name of the shared-memory sim bus (sim backend); '
                                          'empty: the one of the namespace.'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='Prefix of the frame ids of the load cells (e.g. '
                                          'left_), so that the frames of two hands differ.'),
        DeclareLaunchArgument('description', default_value='false', choices=['true', 'false'],
                              description='true: start robot_state_publisher with the '
                                          "hand's description (urdf/, its names prefixed by "
                                          'frame_prefix), reading <namespace>/joint_states; '
                                          "false: the robot's bring-up owns the description."),
        DeclareLaunchArgument('muscle_driver', default_value='dac', choices=['dac', 'pwm'],
                              description='Muscle driver: dac (TLV5628) or pwm (PCA9685).'),
        DeclareLaunchArgument('on_driver_exit', default_value='respawn',
                              choices=['respawn', 'shutdown'],
                              description='After the muscle driver exits and its outputs are '
                                          'zeroed: respawn it, or shut the hand down.'),
        DeclareLaunchArgument('respawn_delay', default_value='2.0',
                              description='Seconds before a dead node is respawned.'),
        DeclareLaunchArgument('strict_parameters', default_value='false',
                              choices=['true', 'false'],
                              description='true: a node given a parameter that no node of '
                                          'the package declares refuses to start (exit 2); '
                                          'false: a WARN.'),
        DeclareLaunchArgument('autostart', default_value='true', choices=['true', 'false'],
                              description='true: every driver and controller configures and '
                                          'activates itself as it starts; false: they wait '
                                          'unconfigured, no output driven, for a lifecycle '
                                          'manager or ros2 lifecycle set.'),
        OpaqueFunction(function=check_namespace),
        OpaqueFunction(function=check_sections),
        # The muscle driver first: it writes 0 to every output before anything else runs.
        OpaqueFunction(function=_muscle_driver_here,
                       args=[namespace, config, wiring, muscle_driver]),
        Node(package=PACKAGE, executable='muscle_sim', name='muscle_sim', namespace=namespace,
             parameters=[config, {'sim_bus': sim_bus, 'muscle_driver': muscle_driver,
                                  'strict_parameters': wiring['strict_parameters']}],
             output='screen', condition=IfCondition(EqualsSubstitution(backend, 'sim'))),
        OpaqueFunction(function=_respawned_nodes, args=[namespace, config, wiring]),
        # The control_msgs action servers, a client of the controllers (doc/planner_interface.md).
        Node(package=PACKAGE, executable='gripper_actions', name='gripper_actions',
             namespace=namespace, parameters=[config], output='screen'),
        # <namespace>/joint_states from the forces and targets (doc/description.md).
        Node(package=PACKAGE, executable='hand_state', name='hand_state', namespace=namespace,
             parameters=[config, {'frame_prefix': LaunchConfiguration('frame_prefix')}],
             output='screen'),
        # description:=true: the robot's TF from the expanded description and joint_states.
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', namespace=namespace, output='screen',
             parameters=[{'robot_description': ParameterValue(Command([
                 FindExecutable(name='xacro'), ' ',
                 os.path.join(get_package_share_directory(PACKAGE), DESCRIPTION_FILE),
                 ' prefix:=', LaunchConfiguration('frame_prefix')]), value_type=str)}],
             condition=IfCondition(LaunchConfiguration('description'))),
    ]
    return LaunchDescription(actions)
