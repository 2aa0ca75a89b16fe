"""
Every publisher reaches the hand's command inputs: the default, sensor-data and latched QoS.

What ``ros2 topic pub``, rqt and most planners send is a publisher with the default QoS
(``QoSProfile(depth=10)``); sensor pipelines send best effort; HandClient and latched tools
send transient-local. Each command input (e-stop, a finger's setpoint, the whole hand's
setpoints, a force profile, a V**2 command) must take effect from each of them, once, on the
composed hand and on the hand as separate processes (one hand of each kind for the module,
reused by every case). A best-effort publisher gets no delivery guarantee, so its cases send
again until the command shows; the reliable ones send once.
"""

import math
import os
import signal
import subprocess
import sys
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, LivelinessPolicy, qos_profile_sensor_data,
                       QoSProfile)
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

from conftest import _reserve_domain_id, CONFIG, ProcessGroup, REPO, spin_until
from tcp_muscle_control import contract
from tcp_muscle_control.client import FingerStatus
from tcp_muscle_control.contract_ros import profile, qos_of
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.sim.sim_bus import SimBus

pytestmark = pytest.mark.system

NODES = 'tcp_muscle_control.nodes'
NS = '/hand'
# The fingers with a controller (thumb has none: its V**2 input is free for the test).
CONTROLLED = ('index',)
PROFILES = {
    'default': QoSProfile(depth=10),
    'sensor_data': qos_profile_sensor_data,
    'transient_local': QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
}
# Distinct targets per profile, so a case never passes on its predecessor's value.
TARGET_N = {'default': 0.04, 'sensor_data': 0.05, 'transient_local': 0.06}
SEND_AGAIN_S = 0.5


def _overlay(directory, bus):
    path = directory / 'bus.yaml'
    doc = {f'{NS}/{m}': {'ros__parameters': {'sim_bus': bus}}
           for m in ('dac_driver', 'muscle_sim', 'load_cell_driver')}
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return str(path)


class Hand:
    """A simulated hand in child processes, and a test node that watches it."""

    def __init__(self, mode, directory):
        self.mode = mode
        self.domain, self._lock = _reserve_domain_id()
        env = dict(os.environ)
        env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1',
                    'ROS_DOMAIN_ID': str(self.domain), 'PYTHONUNBUFFERED': '1',
                    'RCUTILS_LOGGING_BUFFERED_STREAM': '0'})
        self.env = env
        self.bus = f'test_qos_{uuid.uuid4().hex[:8]}'
        self.group = ProcessGroup(env, directory)
        self.overlay = _overlay(directory, self.bus)
        self.files = ('--params-file', str(CONFIG), '--params-file', self.overlay)
        if mode == 'composed':
            log = open(directory / 'hand.log', 'w+b')
            proc = subprocess.Popen(
                [sys.executable, '-m', f'{NODES}.hand', '--sim-bus', self.bus, '--fingers',
                 *CONTROLLED, '--params-file', str(CONFIG)], env=env, stdout=log,
                stderr=subprocess.STDOUT, cwd=str(REPO))
            proc.log, proc.name = log, 'hand'
            self.group.procs.append(proc)
        else:
            for module in ('dac_driver', 'muscle_sim', 'load_cell_driver', 'hand_state'):
                self.group.start(f'{NODES}.{module}', *self.files, name=module)
            for finger in CONTROLLED:
                self.start_controller(finger)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.node = Node(f'qos_test_{uuid.uuid4().hex[:6]}', context=self.context)
        self.exe = SingleThreadedExecutor(context=self.context)
        self.exe.add_node(self.node)
        self.status = {}
        self.diagnostics = {}
        self.applied = {f: [] for f in FINGERS}
        self.node.create_subscription(DiagnosticArray, f'{NS}/force_status', self._on_status,
                                      profile(contract.STATUS_READER))
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      profile(contract.COMMAND))
        for finger in FINGERS:
            self.node.create_subscription(
                Float64, f'{NS}/{finger}/applied_voltage_squared',
                lambda m, f=finger: self.applied[f].append(m.data), profile(contract.COMMAND))

    def start_controller(self, finger):
        return self.group.start(f'{NODES}.force_controller', '-r', f'__ns:={NS}/{finger}',
                                *self.files, name=f'force_controller_{finger}')

    def _on_status(self, msg):
        for st in msg.status:
            self.status[st.name] = FingerStatus.from_msg(st)

    def _on_diagnostics(self, msg):
        for st in msg.status:
            self.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}

    def spin_until(self, predicate, timeout_s=15.0):
        return spin_until(self.exe, predicate, timeout_s, 0.02)

    def diag(self, name, key):
        return self.diagnostics.get(name, {}).get(key)

    def controller_diag(self, finger, key):
        return self.diag(f'{NS}/{finger}/force_controller', key)

    def driver_diag(self, key):
        return self.diag(f'{NS}/dac_driver', key)

    def logs(self):
        return '\n'.join(f'--- {p.name} ---\n{self.group.output(p)[-4000:]}'
                         for p in self.group.procs)

    def send(self, name, pub, msg, shown, timeout_s=15.0):
        """
        Publish ``msg`` until ``shown()`` (once for a reliable publisher); return the count.

        The publisher first waits for every reader of the hand's nodes that it can match, as
        ``ros2 topic pub -w N`` does: a volatile message sent before a match reaches nobody.
        """
        best_effort = pub.qos_profile.reliability != PROFILES['default'].reliability
        want = self.matching_readers(pub)
        assert self.spin_until(lambda: pub.get_subscription_count() >= want, timeout_s), \
            f'{pub.get_subscription_count()} of {want} readers matched a {name} publisher ' \
            f'on {pub.topic_name}\n{self.logs()}'
        sent = 0
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pub.publish(msg)
            sent += 1
            if self.spin_until(shown, SEND_AGAIN_S if best_effort else timeout_s):
                return sent
            if not best_effort:
                break
        pytest.fail(f'{name}: {pub.topic_name} never took effect\n{self.logs()}')

    def matching_readers(self, pub):
        """How many of the hand's subscriptions on ``pub``'s topic match its QoS."""
        topic = pub.topic_name
        ep = next(e for e in contract.commands()
                  if topic in (e.full_name(NS, f) for f in FINGERS))
        per_node = sum(contract.hears(r, qos_of(pub.qos_profile)) for r in ep.readers)
        if ep.name == 'voltage_squared':
            nodes = 1
        else:
            fingers = [f for f in CONTROLLED if ep.level == 'hand'
                       or topic == ep.full_name(NS, f)]
            nodes = len(fingers) + (ep.name == 'estop')
        return per_node * nodes

    def close(self):
        self.exe.remove_node(self.node)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.group.stop_all()
        self._lock.close()
        SimBus.unlink(self.bus)


@pytest.fixture(scope='module', params=('composed', 'separate'))
def hand(request, tmp_path_factory):
    h = Hand(request.param, tmp_path_factory.mktemp(request.param))
    try:
        ready = h.spin_until(lambda: all(f in h.status for f in CONTROLLED)
                             and h.driver_diag('estop') is not None, 60.0)
        assert ready, f'the hand did not come up\n{h.logs()}'
        yield h
    finally:
        h.close()


def publisher(hand, msg_type, topic, name):
    return hand.node.create_publisher(msg_type, topic, PROFILES[name])


@pytest.fixture(params=list(PROFILES))
def qos_name(request):
    return request.param


def targets(hand, finger, target_n):
    st = hand.status.get(finger)
    return st is not None and st.target_n is not None and abs(st.target_n - target_n) < 1e-9


def settled_at(hand, finger, target_n):
    return targets(hand, finger, target_n) and hand.status[finger].settled


def send_and_settle(hand, qos_name, pub, msg, finger, target_n):
    """Send until ``finger`` takes ``target_n`` (a resent setpoint restarts the dwell)."""
    sent = hand.send(qos_name, pub, msg, lambda: targets(hand, finger, target_n))
    assert hand.spin_until(lambda: settled_at(hand, finger, target_n), 20.0), \
        hand.status[finger]
    return sent


def refused(hand, qos_name, pub, bad, target_n):
    """Send a malformed message: it is counted as refused and the target stays."""
    # The count comes with the controller's diagnostics (1 Hz): the first one may be due.
    assert hand.spin_until(lambda: hand.controller_diag('index', 'rejected_setpoints')
                           is not None), 'no diagnostics from the index controller'
    rejected = int(hand.controller_diag('index', 'rejected_setpoints'))
    hand.send(qos_name, pub, bad,
              lambda: int(hand.controller_diag('index', 'rejected_setpoints')) > rejected)
    assert hand.status['index'].target_n == pytest.approx(target_n)


def test_estop_latches_and_releases(hand, qos_name):
    pub = publisher(hand, Bool, f'{NS}/estop', qos_name)
    try:
        hand.send(qos_name, pub, Bool(data=True),
                  lambda: hand.status['index'].mode == 'estop'
                  and hand.driver_diag('estop') == 'true')
        hand.send(qos_name, pub, Bool(data=False),
                  lambda: hand.status['index'].mode != 'estop'
                  and hand.driver_diag('estop') == 'false')
    finally:
        hand.node.destroy_publisher(pub)


def test_setpoint_settles_once_and_bad_values_stay_refused(hand, qos_name):
    target = TARGET_N[qos_name]
    pub = publisher(hand, Float64, f'{NS}/index/force_setpoint', qos_name)
    try:
        assert hand.spin_until(lambda: hand.controller_diag('index', 'setpoints') is not None)
        before = int(hand.controller_diag('index', 'setpoints'))
        sent = send_and_settle(hand, qos_name, pub, Float64(data=target), 'index', target)
        # Once per message, though a latched one reaches all three readers (best effort:
        # one sent again may have been lost).
        assert hand.spin_until(
            lambda: 1 <= int(hand.controller_diag('index', 'setpoints')) - before <= sent)
        hand.spin_until(lambda: False, 1.5)
        applied = int(hand.controller_diag('index', 'setpoints')) - before
        assert applied == sent or (sent > 1 and 1 <= applied <= sent), (applied, sent)
        refused(hand, qos_name, pub, Float64(data=math.nan), target)
    finally:
        hand.node.destroy_publisher(pub)


def test_whole_hand_setpoints_take_effect(hand, qos_name):
    target = TARGET_N[qos_name] + 0.005
    pub = publisher(hand, JointState, f'{NS}/force_setpoints', qos_name)
    try:
        hand.send(qos_name, pub, JointState(name=['index'], effort=[target]),
                  lambda: targets(hand, 'index', target))
        refused(hand, qos_name, pub, JointState(name=['index', 'pinky'], effort=[0.01, 0.01]),
                target)
    finally:
        hand.node.destroy_publisher(pub)


def test_trajectory_is_followed(hand, qos_name):
    # Upwards from the last test's target: a muscle heats faster than it cools.
    final = TARGET_N[qos_name] + 0.01
    msg = JointTrajectory(joint_names=['index'])
    for t, force in ((0.0, TARGET_N[qos_name] + 0.005), (1.0, final)):
        msg.points.append(JointTrajectoryPoint(
            effort=[force], time_from_start=Duration(seconds=t).to_msg()))
    modes = set()

    def followed():
        # This trajectory's, not the last one's: the status keeps `source: trajectory` after
        # a trajectory ends, and a lost best-effort copy must be sent again.
        st = hand.status['index']
        ours = st.values.get('final_target_n') not in (None, 'none') and math.isclose(
            float(st.values['final_target_n']), final, abs_tol=1e-9)
        if ours and (st.values.get('source') == 'trajectory' or st.mode == 'tracking'):
            modes.add(st.mode)
        return modes
    pub = publisher(hand, JointTrajectory, f'{NS}/force_trajectory', qos_name)
    try:
        hand.send(qos_name, pub, msg, followed)
        # Followed to its end: the last point is the target, and the finger settles on it.
        assert hand.spin_until(lambda: followed() and settled_at(hand, 'index', final), 20.0), \
            hand.status['index']
        assert 'tracking' in modes, modes
    finally:
        hand.node.destroy_publisher(pub)


def test_voltage_squared_command_is_applied_once(hand, qos_name):
    # Thumb has no controller here: the test is the only commander.
    pub = publisher(hand, Float64, f'{NS}/thumb/voltage_squared', qos_name)
    value = {'default': 4.0, 'sensor_data': 6.0, 'transient_local': 8.0}[qos_name]
    try:
        hand.applied['thumb'].clear()
        sent = hand.send(qos_name, pub, Float64(data=value),
                         lambda: any(v > 0.0 for v in hand.applied['thumb']))
        # The driver's command watchdog zeroes the channel afterwards.
        assert hand.spin_until(lambda: hand.applied['thumb'][-1] == 0.0)
        assert 1 <= sum(v > 0.0 for v in hand.applied['thumb']) <= sent
        if sent == 1:
            assert sum(v > 0.0 for v in hand.applied['thumb']) == 1
    finally:
        hand.node.destroy_publisher(pub)


WRONG_TYPE_PUBLISHER = '''
import sys, time
import rclpy
from std_msgs.msg import Float32
rclpy.init()
node = rclpy.create_node(sys.argv[1])
pub = node.create_publisher(Float32, sys.argv[2], 10)
while rclpy.ok():
    pub.publish(Float32(data=0.05))
    time.sleep(0.2)
'''


def test_unheard_publisher_is_logged_once_and_counted(hand):
    topic = f'{NS}/index/force_setpoint'
    # Deadline and manual liveliness: the best-effort reader still hears it.
    strict = QoSProfile(depth=10, deadline=Duration(seconds=0.5),
                        liveliness=LivelinessPolicy.MANUAL_BY_TOPIC,
                        liveliness_lease_duration=Duration(seconds=1.0))
    pub = hand.node.create_publisher(Float64, topic, strict)
    try:
        hand.send('strict', pub, Float64(data=0.045), lambda: targets(hand, 'index', 0.045))
    finally:
        hand.node.destroy_publisher(pub)
    assert hand.spin_until(lambda: hand.controller_diag('index', 'unheard_publishers') == '0')
    name = f'wrong_type_{uuid.uuid4().hex[:6]}'
    proc = subprocess.Popen([sys.executable, '-c', WRONG_TYPE_PUBLISHER, name, topic],
                            env=hand.env)
    try:
        assert hand.spin_until(
            lambda: hand.controller_diag('index', 'unheard_publishers') == '1', 30.0), \
            hand.logs()

        def logged():
            return [line for p in hand.group.procs
                    for line in hand.group.output(p).splitlines()
                    if topic in line and name in line]
        # The log line reaches the process's output file in its own time: waited for.
        assert hand.spin_until(lambda: logged(), 10.0), hand.logs()
        # Diagnostics again, a second later: still one line.
        seen = hand.diagnostics.pop(f'{NS}/index/force_controller')
        assert hand.spin_until(lambda: hand.controller_diag('index', 'unheard_publishers'))
        lines = logged()
        assert len(lines) == 1, lines
        assert 'std_msgs/msg/Float32' in lines[0] and 'force_controller' in lines[0], lines
        assert seen['unheard_publishers'] == '1'
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10.0)
    assert hand.spin_until(lambda: hand.controller_diag('index', 'unheard_publishers') == '0')


STANDARD_SERVICES = ('describe_parameters', 'get_parameter_types', 'get_parameters',
                     'list_parameters', 'set_parameters', 'set_parameters_atomically',
                     'get_type_description',
                     # a managed node's lifecycle services (rclpy.lifecycle)
                     'change_state', 'get_state', 'get_available_states',
                     'get_available_transitions', 'get_transition_graph')
#: Topics rclpy makes for a managed node and an action server: standard, as the services
#: above (doc/bringup.md names them; the README has the actions in their own table).
STANDARD_TOPICS = ('/transition_event', '/_action/feedback', '/_action/status')


def _standard(name, kind):
    """True for a standard name of a managed node or an action server."""
    if '/_action/' in name:
        return True
    return name.endswith(STANDARD_TOPICS) if kind == 'topic' else \
        name.rsplit('/', 1)[-1] in STANDARD_SERVICES


#: Options this test's hands run without (``hand --description``, the MuJoCo plant): their
#: endpoints are in the graph only where a node that always runs reads them.
OPTIONS_NOT_RUN = ('description', 'mujoco')


def expected_names(kind, mode='separate'):
    """
    The contract's names of this test's hand (controllers of CONTROLLED only).

    The composed hand's action servers (``<ns>/gripper_actions``) read the command topics
    only while a goal runs, so an idle hand has no other reader of them (``mode`` is kept
    for the callers).
    """
    out = {}
    for name, ep in contract.full_names(NS, kind).items():
        if ep.when in OPTIONS_NOT_RUN and not ep.readers:
            continue
        finger = name.split('/')[2] if ep.level == 'finger' else None
        if ep.nodes == ('force_controller',) and finger not in (None, *CONTROLLED):
            continue
        out[name] = ep.type
    return out


def test_contract_covers_the_running_graph_both_ways(hand):
    want_topics = expected_names('topic', hand.mode)
    want_services = expected_names('service', hand.mode)

    def graph():
        topics = {n: t for n, t in hand.node.get_topic_names_and_types()
                  if (n.startswith(NS + '/') or n in want_topics) and not _standard(n, 'topic')}
        services = {n: t for n, t in hand.node.get_service_names_and_types()
                    if n.startswith(NS + '/') and not _standard(n, 'service')}
        return topics, services

    assert hand.spin_until(lambda: set(want_topics) <= set(graph()[0])
                           and set(want_services) <= set(graph()[1]), 20.0), \
        (set(want_topics) - set(graph()[0]), set(want_services) - set(graph()[1]))
    topics, services = graph()
    assert {n: t for n, t in topics.items()} == {n: [t] for n, t in want_topics.items()}
    assert services == {n: [t] for n, t in want_services.items()}


def test_restarted_controller_gets_a_latched_setpoint_once(hand):
    if hand.mode != 'separate':
        pytest.skip('a controller process of its own')
    target = 0.055
    pub = publisher(hand, Float64, f'{NS}/middle/force_setpoint', 'transient_local')
    try:
        pub.publish(Float64(data=target))
        for _ in range(2):
            hand.diagnostics.pop(f'{NS}/middle/force_controller', None)
            hand.status.pop('middle', None)
            proc = hand.start_controller('middle')
            assert hand.spin_until(lambda: targets(hand, 'middle', target), 40.0), \
                hand.logs()
            # A diagnostics message sent before the latched setpoint arrived may still come
            # in after the status that shows it: the count only grows, so wait for it.
            assert hand.spin_until(
                lambda: hand.controller_diag('middle', 'setpoints') not in (None, '0'))
            assert hand.controller_diag('middle', 'setpoints') == '1'
            # And the next one still counts one: the latched sample was not taken twice.
            hand.diagnostics.pop(f'{NS}/middle/force_controller', None)
            assert hand.spin_until(
                lambda: hand.controller_diag('middle', 'setpoints') is not None)
            assert hand.controller_diag('middle', 'setpoints') == '1'
            assert hand.group.stop(proc) == 0
    finally:
        hand.node.destroy_publisher(pub)
