"""
The planner interface over real DDS: force_states, force_status, force_trajectory, HandClient.

One composed simulated hand (the ``hand`` executable, sim backend) runs as a child process
for the whole module; the tests are planners on it, each with its own fingers or its own
target, so their order does not matter. The settled rules that need a stale or faulted
measurement run against a lone ``force_controller`` process fed by the test, which also
exercises the separate-process path (limits learned from the other fingers' status).
"""

import math
import subprocess
import sys
import threading
import time
import uuid

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from module_hand import composed_hand, domain_context, hand_environment
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from conftest import call_service, CONFIG, REPO, spin_until
from tcp_muscle_control.client import FingerStatus, HandClient
from tcp_muscle_control.control.trajectory import parse_profile
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS, LATCHED_QOS, STATUS_QOS, STATUS_SUB_QOS
from tcp_muscle_control.params.controller import load_finger_config


pytestmark = pytest.mark.system

HAND = 'tcp_muscle_control.nodes.hand'
BAND_N = 0.002
DWELL_S = 0.6


def stamp_s(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.fixture(scope='module')
def hand_env():
    with hand_environment() as env:
        yield env


@pytest.fixture(scope='module')
def hand(hand_env, tmp_path_factory):
    """The composed simulated hand in a child process; stopped with SIGINT at the end."""
    with composed_hand(hand_env, tmp_path_factory.mktemp('hand'), 'test_planner') as proc:
        yield proc


@pytest.fixture(scope='module')
def context(hand_env):
    with domain_context(hand_env) as ctx:
        yield ctx


class Planner:
    """A planner node with a HandClient, and a record of every status it heard."""

    def __init__(self, context, name, executor=None):
        self.node = Node(name, context=context)
        self.exe = executor or SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.client = HandClient(self.node, namespace='/hand')
        self.statuses = []
        self.states = []
        self.node.create_subscription(DiagnosticArray, '/hand/force_status', self._on_status,
                                      STATUS_SUB_QOS)
        self.node.create_subscription(JointState, '/hand/force_states',
                                      lambda m: self.states.append(m), COMMAND_QOS)
        # Depth 10, so several bad messages sent in a row all reach the controllers.
        deep = QoSProfile(depth=10, reliability=LATCHED_QOS.reliability,
                          durability=LATCHED_QOS.durability)
        self.trajectory_pub = self.node.create_publisher(JointTrajectory,
                                                         '/hand/force_trajectory', deep)
        self.setpoints_pub = self.node.create_publisher(JointState, '/hand/force_setpoints',
                                                        deep)

    def _on_status(self, msg):
        for st in msg.status:
            self.statuses.append(FingerStatus.from_msg(st))

    def spin_until(self, predicate, timeout_s=10.0):
        return spin_until(self.exe, predicate, timeout_s, 0.02)

    def latest(self, finger):
        """
        The newest status of ``finger`` on this planner's own subscription.

        The same stream :meth:`wait_target` reads: the client's subscription to the topic may
        not have run its callback for a message this one already has.
        """
        mine = next((s for s in reversed(self.statuses) if s.finger == finger), None)
        return mine if mine is not None else self.client.status.get(finger)

    def history(self, finger, since_stamp=None):
        return [s for s in self.statuses if s.finger == finger
                and (since_stamp is None or (s.target_stamp_s is not None
                                             and abs(s.target_stamp_s - since_stamp) < 1e-6))]

    def wait_target(self, finger, stamp, timeout_s=10.0):
        """Wait until ``finger`` reports the command stamped ``stamp`` as its target."""
        assert self.spin_until(lambda: self.history(finger, stamp), timeout_s), \
            f'{finger} never took the command stamped {stamp}'

    def close(self):
        self.client.destroy()
        self.exe.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture(scope='module')
def planner(context, hand):
    p = Planner(context, f'planner_{uuid.uuid4().hex[:6]}')
    if not p.client.wait_ready(FINGERS, timeout_s=40.0):
        pytest.fail('the hand did not come up:\n'
                    + hand.log_path.read_text(errors='replace')[-3000:])
    # The publishers of this test have readers too.
    assert p.spin_until(lambda: p.trajectory_pub.get_subscription_count() >= 5
                        and p.setpoints_pub.get_subscription_count() >= 5)
    yield p
    p.close()


def trajectory(names, points, stamp_s=None):
    """A JointTrajectory of ``[(t_s, [forces])]``; ``stamp_s`` None leaves it zero."""
    msg = JointTrajectory(joint_names=list(names))
    for t, forces in points:
        sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(effort=[float(v) for v in forces],
                                               time_from_start=Duration(sec=sec,
                                                                        nanosec=nanosec)))
    if stamp_s is not None:
        sec, nanosec = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


def test_force_states_carry_all_fingers_per_round(planner):
    assert planner.spin_until(lambda: len(planner.states) >= 5)
    stamps = [stamp_s(m.header.stamp) for m in planner.states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    for msg in planner.states:
        assert list(msg.name) == list(FINGERS)
        assert len(msg.effort) == 5 and not msg.position and not msg.velocity
        assert all(math.isfinite(v) for v in msg.effort)
    # The same forces as the per-finger topics of the same round.
    forces = {}
    planner.node.create_subscription(
        WrenchStamped, '/hand/index/force',
        lambda m: forces.__setitem__(round(stamp_s(m.header.stamp), 3), m.wrench.force.z),
        qos_profile_sensor_data)
    planner.states.clear()
    assert planner.spin_until(lambda: len(forces) >= 3 and len(planner.states) >= 3)
    index = FINGERS.index('index')
    values = set(forces.values())
    assert any(m.effort[index] in values for m in planner.states)


def test_ramp_is_tracked_within_band_after_first_second(planner):
    client = planner.client
    # The ramp starts at 0 N: from a muscle another test of this module left loaded, it could
    # only be tracked once the muscle has cooled (in any order of the tests).
    stamp = client.set_forces({'index': 0.0, 'middle': 0.0})
    for finger in ('index', 'middle'):
        planner.wait_target(finger, stamp)
        assert planner.spin_until(
            lambda: planner.latest(finger) is not None and planner.latest(finger).force_n
            is not None and planner.latest(finger).force_n < 0.002, 30.0), planner.latest(finger)
    start = client.now_s() + 0.3
    ramp_s = 5.0
    stamp = client.follow(parse_profile(['index', 'middle'], [0.0, ramp_s],
                                        [[0.0, 0.0], [0.008, 0.01]]), start_s=start)
    assert planner.spin_until(lambda: any(s.stamp_s and s.stamp_s > start + ramp_s + 0.5
                                          for s in planner.history('index', stamp)),
                              ramp_s + 15.0)
    for finger, final in (('index', 0.008), ('middle', 0.01)):
        tracked = [s for s in planner.history(finger, stamp)
                   if s.stamp_s is not None and start + 1.0 <= s.stamp_s <= start + ramp_s
                   and s.error_n is not None]
        assert len(tracked) >= 10
        for s in tracked:
            expected = final * (s.stamp_s - start) / ramp_s
            assert s.target_n == pytest.approx(expected, abs=1e-5)
        worst = max(abs(s.error_n) for s in tracked)
        print(f'{finger}: largest |error| after the first second {worst * 1e3:.2f} mN')
        assert worst <= BAND_N, (finger, [(s.stamp_s - start, s.error_n) for s in tracked])
        assert all(s.mode == 'tracking' for s in tracked)


def test_preemption_is_per_finger(planner):
    client = planner.client
    first = client.follow([(0.0, {'thumb': 0.0, 'ring': 0.0}),
                           (30.0, {'thumb': 0.03, 'ring': 0.03})])
    planner.wait_target('thumb', first)
    planner.wait_target('ring', first)
    # A Float64 setpoint for ring: ring leaves the profile, thumb stays on it.
    pub = planner.node.create_publisher(Float64, '/hand/ring/force_setpoint', LATCHED_QOS)
    assert planner.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(Float64(data=0.005))
    assert planner.spin_until(lambda: planner.latest('ring').values['source'] == 'setpoint')
    assert planner.latest('ring').target_n == pytest.approx(0.005)
    assert planner.latest('thumb').values['source'] == 'trajectory'
    # A JointState setpoint for thumb preempts its profile.
    second = client.set_forces({'thumb': 0.004})
    planner.wait_target('thumb', second)
    assert planner.latest('thumb').values['source'] == 'setpoint'
    assert planner.latest('thumb').target_n == pytest.approx(0.004)
    # A newer trajectory for ring only: thumb keeps its setpoint.
    third = client.follow([(0.0, {'ring': 0.006})])
    planner.wait_target('ring', third)
    assert planner.latest('ring').values['source'] == 'trajectory'
    planner.spin_until(lambda: False, 0.5)
    thumb = planner.latest('thumb')
    assert thumb.target_stamp_s == pytest.approx(second, abs=1e-6)
    assert thumb.target_n == pytest.approx(0.004)
    # Its latched setpoint would reach later recorders of the shared hand.
    planner.node.destroy_publisher(pub)


BAD = [
    ('nan', ['little', 'ring'], [(0.0, [0.01, math.nan])]),
    ('negative', ['little', 'ring'], [(0.0, [0.01, -0.01])]),
    ('above max', ['little', 'ring'], [(0.0, [0.01, 0.25])]),
    ('unknown finger', ['little', 'pinky'], [(0.0, [0.01, 0.01])]),
    ('decreasing times', ['little', 'ring'], [(1.0, [0.01, 0.01]), (0.5, [0.02, 0.02])]),
    ('size mismatch', ['little', 'ring'], [(0.0, [0.01])]),
]


def test_refused_trajectories_keep_the_current_target(planner):
    client = planner.client
    stamp = client.set_forces({'little': 0.003, 'ring': 0.002})
    planner.wait_target('little', stamp)
    planner.wait_target('ring', stamp)
    diags = {}
    sub = planner.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: diags.update({s.name: {kv.key: kv.value for kv in s.values}
                                for s in m.status}), 20)

    def rejected(finger):
        values = diags.get(f'/hand/{finger}/force_controller')
        return None if values is None else int(values['rejected_trajectories'])
    assert planner.spin_until(lambda: rejected('little') is not None
                              and rejected('ring') is not None)
    before = {f: rejected(f) for f in ('little', 'ring')}
    for _, names, points in BAD:
        planner.trajectory_pub.publish(trajectory(names, points))
    # Every controller refuses each one (the whole message), not only the listed fingers.
    assert planner.spin_until(lambda: all(rejected(f) >= before[f] + len(BAD)
                                          for f in ('little', 'ring')), 15.0), diags
    planner.node.destroy_subscription(sub)
    for finger, value in (('little', 0.003), ('ring', 0.002)):
        st = planner.latest(finger)
        assert st.target_stamp_s == pytest.approx(stamp, abs=1e-6)
        assert st.target_n == pytest.approx(value) and st.values['source'] == 'setpoint'
    # A refused JointState setpoint (above max for ring) keeps both targets too.
    planner.setpoints_pub.publish(JointState(name=['little', 'ring'], effort=[0.01, 0.3]))
    planner.spin_until(lambda: False, 1.0)
    assert planner.latest('little').target_n == pytest.approx(0.003)


def test_settled_after_dwell_cleared_by_new_target_and_estop(planner):
    client = planner.client
    stamp = client.set_forces({'middle': 0.015})
    result = client.wait_settled(['middle'], timeout_s=25.0)
    assert result['middle'].settled, (result, planner.latest('middle'))
    # The test's own subscription hears the same status (maybe a spin later).
    assert planner.spin_until(lambda: any(s.settled for s in planner.history('middle', stamp)))
    history = planner.history('middle', stamp)
    first = next(i for i, s in enumerate(history) if s.settled)
    assert history[first].settled_for_s >= DWELL_S - 1e-3
    # Within the dwell before it, every reported error was inside the band.
    window = [s for s in history[:first]
              if s.stamp_s >= history[first].stamp_s - DWELL_S + 1e-6]
    assert window and all(abs(s.error_n) <= BAND_N for s in window)
    assert not any(s.settled for s in history[:first])
    # A new target, the same value: the first status for it is not settled.
    again = client.set_forces({'middle': 0.015})
    planner.wait_target('middle', again)
    assert not planner.history('middle', again)[0].settled
    # E-stop: never settled while latched.
    client.estop(True)
    try:
        assert planner.spin_until(lambda: planner.latest('middle').mode == 'estop')
        planner.spin_until(lambda: False, 1.5)
        latched = [s for s in planner.statuses[-30:] if s.finger == 'middle'
                   and s.mode == 'estop']
        assert latched and not any(s.settled for s in latched)
    finally:
        client.estop(False)
        assert planner.spin_until(lambda: planner.latest('middle').mode == 'idle')


def test_client_times_out_with_a_per_finger_result(planner):
    client = planner.client
    client.set_forces({'thumb': 0.15})
    start = time.monotonic()
    result = client.wait_settled(['thumb'], timeout_s=1.0)
    assert time.monotonic() - start < 10.0
    r = result['thumb']
    assert not r.settled and r.mode == 'tracking'
    assert r.time_s >= 1.0 - 1e-3
    assert r.error_n > BAND_N
    client.release(['thumb'])


def test_client_in_a_multithreaded_planner(context, hand):
    """A planner whose MultiThreadedExecutor spins elsewhere awaits settling in a callback."""
    exe = MultiThreadedExecutor(num_threads=2, context=context)
    group = ReentrantCallbackGroup()
    node = Node(f'mt_planner_{uuid.uuid4().hex[:6]}', context=context)
    client = HandClient(node, namespace='/hand', callback_group=group)
    exe.add_node(node)
    results = {}

    async def plan():
        timer.cancel()
        client.set_forces({'little': 0.004})
        results['async'] = await client.wait_settled_async(['little'], timeout_s=25.0)
        # The blocking form, inside a reentrant callback: other threads deliver the status.
        client.set_forces({'little': 0.005})
        results['blocking'] = client.wait_settled(['little'], timeout_s=25.0, spin=False)

    thread = threading.Thread(target=exe.spin, daemon=True)
    try:
        thread.start()
        assert client.wait_ready(['little'], timeout_s=30.0, spin=False)
        timer = node.create_timer(0.01, plan, callback_group=group)
        deadline = time.monotonic() + 60.0
        while 'blocking' not in results and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        exe.shutdown(timeout_sec=5.0)
        thread.join(5.0)
        client.destroy()
        node.destroy_node()
    assert results['async']['little'].settled, results
    assert results['blocking']['little'].settled, results


def test_grasp_exit_codes(hand, hand_env):
    def grasp(*args, timeout=60.0):
        return subprocess.run([sys.executable, '-m', 'tcp_muscle_control.tools.grasp', *args],
                              env=hand_env, capture_output=True, text=True, timeout=timeout,
                              cwd=str(REPO))
    bad = grasp('--forces', 'pinky=0.05')
    assert bad.returncode == 2, bad.stderr
    assert grasp('--forces', 'index=-1').returncode == 2
    above = grasp('--forces', 'index=0.5')
    assert above.returncode == 2 and 'max_force_n' in above.stdout, above.stdout
    late = grasp('--forces', 'index=0.12', '--ramp-s', '0', '--timeout-s', '0.5')
    assert late.returncode == 1, late.stdout + late.stderr
    assert 'NO' in late.stdout
    ok = grasp('--forces', 'ring=0.008', '--ramp-s', '0.5', '--timeout-s', '25')
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert 'ring' in ok.stdout.splitlines()[-2] and 'yes' in ok.stdout


def set_law(planner, finger, kind):
    """Switch ``finger``'s controller to ``kind`` over its set_parameters service."""
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=kind)
    answer = call_service(planner.node, planner.spin_until, SetParameters,
                          f'/hand/{finger}/force_controller/set_parameters',
                          SetParameters.Request(parameters=[Parameter(name='controller',
                                                                      value=value)]))
    assert answer.results[0].successful, answer.results[0].reason


def test_trajectory_is_recorded_and_regressed(planner, tmp_path):
    """
    record's topic table has the trajectory, and the offline regress replays it exactly.

    ring runs TSK for it: the MPC's moves also depend on when the driver's reports arrived
    (the actuation delay), which a bag does not carry to the sample (doc/bags.md).
    """
    from tcp_muscle_control.bag.recorder import Recorder
    from tcp_muscle_control.bag.regression import regress_bag
    from tcp_muscle_control.bag.storage import BagReader
    from tcp_muscle_control.bag.topics import TRAJECTORY_TOPIC
    client = planner.client
    # The replay must be able to know ring's state at the bag's start: idle (an e-stop
    # forgets every target and zeroes the integral), and no latched command of a live
    # publisher that would give it a target: the planner's last profile and its last
    # setpoints name thumb only (another test of this module may have set ring last).
    planner.wait_target('thumb', client.follow([(0.0, {'thumb': 0.0})]))
    planner.wait_target('thumb', client.set_forces({'thumb': 0.0}))
    set_law(planner, 'ring', 'tsk')
    client.estop(True)
    assert planner.spin_until(lambda: planner.latest('ring').mode == 'estop')
    client.estop(False)
    assert planner.spin_until(lambda: planner.latest('ring').mode == 'idle')
    recorder = Recorder(tmp_path / 'bag', fingers=['ring'], param_timeout_s=10.0,
                        context=planner.node.context)
    planner.exe.add_node(recorder)
    try:
        assert planner.spin_until(lambda: recorder.message_count > 10, 20.0)
        stamp = client.follow(parse_profile(['ring'], [0.0, 2.0], [[0.004], [0.008]]),
                              start_s=client.now_s() + 0.5)
        planner.wait_target('ring', stamp)
        planner.spin_until(lambda: False, 3.5)
    finally:
        planner.exe.remove_node(recorder)
        recorder.close()
        recorder.destroy_node()
    with BagReader(tmp_path / 'bag') as bag:
        assert TRAJECTORY_TOPIC in bag.topics
    set_law(planner, 'ring', load_finger_config(CONFIG, 'ring').kind)
    report = regress_bag(tmp_path / 'bag', fingers=['ring'])
    assert report.ok, report.text()
    assert len(report.results[0].pairs) >= 10, report.text()


class Muscle(Node):
    """The far side of a lone controller: force samples in, status out."""

    def __init__(self, context):
        super().__init__('muscle', context=context)
        self.pub = self.create_publisher(WrenchStamped, '/hand/index/force',
                                         qos_profile_sensor_data)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self)
        self.client = HandClient(self, namespace='/hand')

    def sample(self, force_n, t_s):
        """Publish one sample; return the status that answers it (None if none came)."""
        msg = WrenchStamped()
        sec, nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.wrench.force.z = float(force_n)

        def answered():
            st = self.client.status.get('index')
            return st is not None and st.stamp_s is not None and abs(st.stamp_s - t_s) < 1e-6
        # Samples are best effort: a lost one is sent again (a duplicate is dropped).
        for _ in range(3):
            self.pub.publish(msg)
            if spin_until(self.exe, answered, 1.0, 0.01):
                return self.client.status['index']
        return None


def test_settled_never_while_stale_or_faulted(processes, rclpy_context):
    """A lone controller fed by the test: perfect tracking, then silence, then NaN."""
    processes.start('tcp_muscle_control.nodes.force_controller', '-r', '__ns:=/hand/index',
                    '--params-file', str(CONFIG), '-p', 'status_period_s:=0.0',
                    name='force_controller')
    muscle = Muscle(rclpy_context)
    client = muscle.client
    # The test is the load cell: no force sample before it sends one.
    assert client.wait_ready(['index'], timeout_s=30.0, samples=False), client.not_ready(
        ['index'], samples=False)
    assert spin_until(muscle.exe, lambda: muscle.pub.get_subscription_count() > 0)
    stamp = client.set_forces({'index': 0.05})
    t = 100.0
    assert spin_until(muscle.exe, lambda: (client.status['index'].target_stamp_s or 0) > 0)

    def feed(value, seconds):
        nonlocal t
        seen = []
        for _ in range(int(round(seconds / 0.2))):
            t += 0.2
            st = muscle.sample(value, t)
            assert st is not None, f'no status for the sample at {t}'
            seen.append(st)
        return seen
    feed(0.05, 1.2)
    assert spin_until(muscle.exe, lambda: client.status['index'].settled, 5.0)
    assert client.status['index'].target_stamp_s == pytest.approx(stamp, abs=1e-6)
    # Silence: stale within the watchdog's timeout (1 s at T = 0.2 s), never settled.
    assert spin_until(muscle.exe, lambda: client.status['index'].mode == 'stale', 10.0)
    assert not client.status['index'].settled
    # Samples resume: tracking first, settled only after a full dwell again.
    seen = feed(0.05, 0.4)
    assert not any(s.settled for s in seen[:2])
    feed(0.05, 1.0)
    assert spin_until(muscle.exe, lambda: client.status['index'].settled, 5.0)
    # A non-finite sample: fault, and not settled while the fault is recent.
    seen = feed(math.nan, 0.2) + feed(0.05, 1.0)
    assert all(s.mode == 'fault' and not s.settled for s in seen)
    # The whole-message check knows another finger's max_force_n from its force_status.
    status_pub = muscle.create_publisher(DiagnosticArray, '/hand/force_status', STATUS_QOS)
    thumb = DiagnosticStatus(name='thumb', message='idle',
                             values=[KeyValue(key='max_force_n', value='0.050000')])
    rejected = []
    muscle.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: rejected.extend(int(kv.value) for st in m.status for kv in st.values
                                  if kv.key == 'rejected_trajectories'), 10)
    assert spin_until(muscle.exe, lambda: status_pub.get_subscription_count() > 0)
    status_pub.publish(DiagnosticArray(status=[thumb]))
    spin_until(muscle.exe, lambda: False, 0.5)
    before = client.status['index'].target_stamp_s
    client.follow([(0.0, {'thumb': 0.08, 'index': 0.03})])
    assert spin_until(muscle.exe, lambda: rejected and rejected[-1] >= 1, 10.0)
    assert client.status['index'].target_stamp_s == pytest.approx(before, abs=1e-6)
    accepted = client.follow([(0.0, {'thumb': 0.04, 'index': 0.03})])
    assert spin_until(muscle.exe, lambda: abs((client.status['index'].target_stamp_s or 0)
                                              - accepted) < 1e-6, 10.0)
    muscle.destroy_node()
