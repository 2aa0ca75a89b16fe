"""
The hand in a robot's ROS graph: any namespace, two hands in one DDS domain, bad names.

Two composed hands run as separate processes on the sim backend with their default sim buses
(derived from the namespace): ``/left_hand`` from ``hand --namespace left_hand`` and
``/right_hand`` from the standard ``hand --ros-args -r __ns:=/right_hand``. A probe node of the
test, in its own namespace, reads the graph, the controllers' parameters over their
parameter services, drives both hands and e-stops one of them.
"""

import subprocess
import sys
import time

from geometry_msgs.msg import WrenchStamped
import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from conftest import call_service, CONFIG, REPO
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import LATCHED_QOS
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.sim.sim_bus import DIRECTORY_ENV


pytestmark = pytest.mark.system

HAND = 'tcp_muscle_control.nodes.hand'
CONTROLLER = 'tcp_muscle_control.nodes.force_controller'
HANDS = ('/left_hand', '/right_hand')
GLOBALS = {'/diagnostics', '/rosout', '/parameter_events'}
PROBE_NS = '/namespace_probe'
TARGET_N = {'/left_hand': 0.04, '/right_hand': 0.07}
BAND_N = 0.004


def start(processes, name, *args, env=None):
    log = open(processes.log_dir / f'{name}.log', 'w+b')
    proc = subprocess.Popen([sys.executable, '-m', HAND, '--backend', 'sim', *args],
                            env=env or processes.env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO))
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


class Probe(Node):
    """The test's own node: watches both hands' forces and applied commands."""

    def __init__(self, context):
        super().__init__('probe', namespace=PROBE_NS, context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self)
        self.forces = {(h, f): [] for h in HANDS for f in FINGERS}
        self.frames = {}
        self.applied = {h: [] for h in HANDS}
        for hand in HANDS:
            for finger in FINGERS:
                self.create_subscription(
                    WrenchStamped, f'{hand}/{finger}/force',
                    lambda msg, k=(hand, finger): self._on_force(k, msg),
                    qos_profile_sensor_data)
            self.create_subscription(
                Float64, f'{hand}/thumb/applied_voltage_squared',
                lambda msg, h=hand: self.applied[h].append((time.monotonic(), msg.data)), 10)
        self.setpoints = {h: self.create_publisher(Float64, f'{h}/thumb/force_setpoint',
                                                   LATCHED_QOS) for h in HANDS}

    def _on_force(self, key, msg):
        self.forces[key].append((time.monotonic(), msg.wrench.force.z))
        self.frames[key] = msg.header.frame_id

    def spin_until(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.exe.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def nodes(self):
        return {(ns.rstrip('/') + '/' + name) for name, ns in
                self.get_node_names_and_namespaces()}

    def parameters(self, node, names):
        result = call_service(self, self.spin_until, GetParameters, f'{node}/get_parameters',
                              GetParameters.Request(names=list(names)), 20.0)
        return {n: v.double_value for n, v in zip(names, result.values)}

    def call_estop(self, hand, engaged):
        return call_service(self, self.spin_until, SetBool, f'{hand}/estop',
                            SetBool.Request(data=engaged), 20.0)

    def mean_force(self, hand, finger, since_s):
        values = [v for t, v in self.forces[(hand, finger)] if t >= since_s]
        return sum(values) / len(values) if values else None


def expected_nodes(hand):
    return ({f'{hand}/dac_driver', f'{hand}/load_cell_driver', f'{hand}/muscle_sim'}
            | {f'{hand}/{f}/force_controller' for f in FINGERS})


@pytest.mark.timeout(150)
def test_two_hands_in_one_domain(processes, rclpy_context, tmp_path):
    # Both hands keep their default sim buses (from the namespace), in a directory of this
    # test's own so that no other run's hands can share them.
    env = dict(processes.env, **{DIRECTORY_ENV: str(tmp_path)})
    left = start(processes, 'left', '--namespace', 'left_hand', '--ros-args',
                 '-p', 'frame_prefix:=left_', env=env)
    right = start(processes, 'right', '--ros-args', '-r', '__ns:=/right_hand', env=env)
    probe = Probe(rclpy_context)
    try:
        wanted = expected_nodes('/left_hand') | expected_nodes('/right_hand')
        assert probe.spin_until(lambda: wanted <= probe.nodes(), 60.0), \
            sorted(wanted - probe.nodes())
        assert probe.spin_until(lambda: all(probe.forces.values()), 30.0)
        assert left.poll() is None and right.poll() is None
        assert sorted((tmp_path).glob('tcp_muscle_bus.*')) == [
            tmp_path / 'tcp_muscle_bus.tcp_muscle_sim_left_hand',
            tmp_path / 'tcp_muscle_bus.tcp_muscle_sim_right_hand']

        # The graph: every name under one of the two hands, or a true global. Discovery
        # fills the graph entity by entity: read it once every expected name has arrived.
        want_topics = {f'{hand}/{name}' for hand in HANDS for name in (
            'force_setpoints', 'estop', 'thumb/force', 'thumb/force_setpoint',
            'thumb/voltage_squared', 'thumb/applied_voltage_squared')}
        want_services = {f'{hand}/{name}' for hand in HANDS
                         for name in ('estop', 'thumb/tare', 'thumb/force_controller/enable')}
        graph = {}

        def complete():
            graph['topics'] = {name for name, _ in probe.get_topic_names_and_types()}
            graph['services'] = {name for name, _ in probe.get_service_names_and_types()}
            return want_topics <= graph['topics'] and want_services <= graph['services']
        probe.spin_until(complete, 20.0)
        probe.spin_until(lambda: False, 1.0)  # and a second more for any stray name
        complete()
        topics, services = graph['topics'], graph['services']
        assert want_topics <= topics, sorted(want_topics - topics)
        assert want_services <= services, sorted(want_services - services)
        outside = {n for n in topics | services
                   if not n.startswith(('/left_hand/', '/right_hand/', PROBE_NS + '/'))
                   and n not in GLOBALS}
        assert not outside, sorted(outside)
        assert probe.frames[('/left_hand', 'thumb')] == 'left_thumb_load_cell'
        assert probe.frames[('/right_hand', 'thumb')] == 'thumb_load_cell'

        # Each thumb controller carries Table 6 Cont. 1, read back over its parameter service.
        keys = [f'tsk.{k}' for k in ('v_max_v', 'm_nb_n', 'sigma_nb_n', 'sigma_s_n', 'm_pb_n',
                                     'sigma_pb_n', 'kp', 'ki')]
        for hand in HANDS:
            got = probe.parameters(f'{hand}/thumb/force_controller', keys)
            expected = load_finger_config(CONFIG, 'thumb', hand).values
            assert got == {k: expected[k] for k in keys}, hand
            assert (got['tsk.v_max_v'], got['tsk.kp'], got['tsk.ki']) == (4.5, 350.0, 60.0)

        # Different setpoints: each thumb settles on its own.
        for hand in HANDS:
            probe.setpoints[hand].publish(Float64(data=TARGET_N[hand]))

        def settled():
            since = time.monotonic() - 1.0
            means = {h: probe.mean_force(h, 'thumb', since) for h in HANDS}
            return all(m is not None and abs(m - TARGET_N[h]) < BAND_N
                       for h, m in means.items())
        assert probe.spin_until(settled, 40.0), {
            h: probe.mean_force(h, 'thumb', time.monotonic() - 1.0) for h in HANDS}

        # One hand's e-stop leaves the other driving.
        assert probe.call_estop('/left_hand', True).success
        engaged = time.monotonic()
        probe.spin_until(lambda: False, 3.0)
        # The left DAC wrote its 0 and nothing else since; its muscle cools.
        left_applied = probe.applied['/left_hand']
        assert left_applied[-1][1] == 0.0
        assert all(v == 0.0 for t, v in left_applied if t > engaged)
        assert probe.forces[('/left_hand', 'thumb')][-1][1] < TARGET_N['/left_hand'] - BAND_N
        # The right hand still drives its muscle and holds its force.
        still = [v for t, v in probe.applied['/right_hand'] if t > engaged]
        assert still and all(v > 0.0 for v in still)
        assert abs(probe.mean_force('/right_hand', 'thumb', engaged + 2.0)
                   - TARGET_N['/right_hand']) < BAND_N
    finally:
        probe.exe.shutdown()
        probe.destroy_node()
    for proc in (left, right):
        assert processes.stop(proc) == 0, processes.output(proc)[-2000:]


@pytest.mark.parametrize('args, named', [
    (['--namespace', 'a b'], "'a b'"),
    (['--namespace', ''], "''"),
    (['--namespace', '/left//hand'], '/left//hand'),
    (['--ros-args', '-r', '__ns:=/a b'], "'/a b'"),
    (['--namespace', 'left_hand', '--ros-args', '-r', '__ns:=/right_hand'], 'disagree'),
])
def test_invalid_namespace_exits_2_before_anything_is_driven(ros_env, tmp_path, args, named):
    env = dict(ros_env, **{DIRECTORY_ENV: str(tmp_path)})
    done = subprocess.run([sys.executable, '-m', HAND, '--backend', 'sim', *args], env=env,
                          capture_output=True, text=True, timeout=60, cwd=str(REPO))
    assert done.returncode == 2, done.stderr
    assert named in done.stderr
    assert not list(tmp_path.iterdir())  # no sim bus was even opened


def test_controller_refuses_a_namespace_without_a_finger(ros_env):
    done = subprocess.run(
        [sys.executable, '-m', CONTROLLER, '--ros-args', '-r', '__ns:=/left_hand/wrist',
         '--params-file', str(CONFIG)],
        env=ros_env, capture_output=True, text=True, timeout=60, cwd=str(REPO))
    assert done.returncode == 2, done.stdout + done.stderr
    message = done.stdout + done.stderr
    assert "'/left_hand/wrist'" in message and 'finger' in message


@pytest.mark.parametrize('args, named', [
    (['--ros-args', '-r', '__ns:=/left_hand/thumb', '-p', 'finger:=index'],
     ("'index'", "'/left_hand/thumb'")),
    (['--finger', 'index', '--ros-args', '-r', '__ns:=/left_hand'],
     ("'index'", "'/left_hand'")),
])
def test_controller_refuses_a_finger_its_namespace_does_not_end_in(ros_env, args, named):
    done = subprocess.run([sys.executable, '-m', CONTROLLER, *args], env=ros_env,
                          capture_output=True, text=True, timeout=60, cwd=str(REPO))
    assert done.returncode == 2, done.stdout + done.stderr
    assert all(n in done.stderr for n in named), done.stderr
