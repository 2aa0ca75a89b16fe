"""
force_controller over real DDS: the node runs as a child process, this test is the muscle.

The test plays the load-cell driver and the muscle in lockstep: it publishes a force sample,
waits for the command, steps the pure-core muscle model with it and publishes the next
sample. The commands must be exactly those of the pure core (offline.simulation) with the same
configuration, since the node is a thin shell over FingerLoop.
"""

import math
from pathlib import Path
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger
import yaml

from conftest import call_service
from tcp_muscle_control.control.model import MuscleModel, MuscleSimulator
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS, LATCHED_QOS
from tcp_muscle_control.offline.simulation import simulate, step_metrics
from tcp_muscle_control.params.controller import FingerConfig, load_finger_config


pytestmark = pytest.mark.system

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'hbs2_hand.yaml'
MODULE = 'tcp_muscle_control.nodes.force_controller'
PERIOD_S = 0.05


class Harness(Node):
    """The far side of the controllers: setpoints, samples, e-stop in; commands, diags out."""

    def __init__(self, context, fingers=('index',)):
        super().__init__('test_harness', context=context)
        self.fingers = tuple(fingers)
        self.setpoint_pubs = {f: self.create_publisher(Float64, f'/hand/{f}/force_setpoint',
                                                       LATCHED_QOS) for f in fingers}
        self.force_pubs = {f: self.create_publisher(WrenchStamped, f'/hand/{f}/force',
                                                    qos_profile_sensor_data) for f in fingers}
        self.joint_pub = self.create_publisher(JointState, '/hand/force_setpoints',
                                               LATCHED_QOS)
        self.estop_pub = self.create_publisher(Bool, '/hand/estop', LATCHED_QOS)
        self.commands = {f: [] for f in fingers}
        for f in fingers:
            self.create_subscription(
                Float64, f'/hand/{f}/voltage_squared',
                lambda msg, f=f: self.commands[f].append(msg.data), COMMAND_QOS)
        self.diags = {}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self)

    def _on_diag(self, msg):
        for status in msg.status:
            self.diags[status.name] = status

    def spin_until(self, predicate, timeout_s=10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.exe.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def spin_for(self, duration_s):
        self.spin_until(lambda: False, duration_s)

    def wait_connected(self, timeout_s=20.0):
        """Wait until every controller subscribes to our samples and publishes commands."""
        def ready():
            return all(self.force_pubs[f].get_subscription_count() > 0
                       and self.setpoint_pubs[f].get_subscription_count() > 0
                       and self.count_publishers(f'/hand/{f}/voltage_squared') > 0
                       for f in self.fingers)
        assert self.spin_until(ready, timeout_s), 'controllers did not come up'

    def status(self, finger):
        return self.diags.get(f'/hand/{finger}/force_controller')

    def wait_status(self, finger, predicate, timeout_s=5.0):
        """Wait for a diagnostics status of ``finger`` that satisfies ``predicate``."""
        def check():
            st = self.status(finger)
            return st is not None and predicate(st)
        self.diags.pop(f'/hand/{finger}/force_controller', None)
        return self.spin_until(check, timeout_s)

    def send_setpoint(self, finger, force_n, confirm=True):
        self.setpoint_pubs[finger].publish(Float64(data=float(force_n)))
        if confirm:
            assert self.wait_status(finger, lambda st: status_value(st, 'setpoint_n') not in (
                'none',) and math.isclose(float(status_value(st, 'setpoint_n')), force_n,
                                          abs_tol=1e-4)), f'setpoint {force_n} not applied'

    def sample(self, finger, force_n, stamp_s, timeout_s=2.0):
        """Publish one force sample and return the command it produced (or None)."""
        msg = WrenchStamped()
        msg.header.frame_id = f'{finger}_load_cell'
        msg.header.stamp.sec = int(stamp_s)
        msg.header.stamp.nanosec = int(round((stamp_s - int(stamp_s)) * 1e9))
        msg.wrench.force.z = float(force_n)
        count = len(self.commands[finger])
        # Samples are best effort; a lost one is sent again (the same stamp is dropped by
        # the controller if the first one did arrive, so nothing is counted twice).
        for _ in range(3):
            self.force_pubs[finger].publish(msg)
            if self.spin_until(lambda: len(self.commands[finger]) > count, timeout_s / 3):
                return self.commands[finger][count]
        return None

    def close_loop(self, finger, model, steps, t0_s=100.0, sim=None):
        """Run ``steps`` lockstep samples against a noise-free simulator."""
        sim = sim or MuscleSimulator(model)
        forces, commands = [], []
        for k in range(steps):
            y, _ = sim.output()
            u = self.sample(finger, y, t0_s + k * model.period_s)
            assert u is not None, f'no command for sample {k}'
            sim.step(u)
            forces.append(y)
            commands.append(u)
        return np.array(forces), np.array(commands), sim

    def set_parameters(self, finger, values, atomic=False):
        """
        Set ``{name: value}`` through the node's service; return the results.

        ``set_parameters`` sets each one on its own; ``set_parameters_atomically`` all or
        none (one result).
        """
        srv = SetParametersAtomically if atomic else SetParameters
        service = 'set_parameters_atomically' if atomic else 'set_parameters'
        req = srv.Request(parameters=[
            ParameterMsg(name=name, value=to_parameter_value(value))
            for name, value in values.items()])
        result = self.call(srv, f'/hand/{finger}/force_controller/{service}', req)
        return [result.result] if atomic else result.results

    def call(self, srv_type, name, request):
        return call_service(self, self.spin_until, srv_type, name, request, 10.0)


def to_parameter_value(value):
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


def status_value(status, key):
    for kv in status.values:
        if kv.key == key:
            return kv.value
    return None


def test_config(finger='index', **overrides):
    """The finger's configuration from the YAML with the test's overrides."""
    cfg = load_finger_config(CONFIG, finger)
    values = dict(cfg.values, sample_period_s=PERIOD_S)
    values.update(overrides)
    return FingerConfig(finger, values)


test_config.__test__ = False


def write_overrides(path, fingers=FINGERS, hand=None, **controller):
    """
    Write a second params file that overrides the hand config, as a user would.

    rcl merges a second file's section into the first file's section of the same node name
    and applies sections in the order their names first appeared, so an exact node name
    beats ``/hand/*/force_controller`` whichever file it comes from, and ``-p`` (a ``/**``
    entry) loses to both. Per-controller values are therefore overridden under each exact
    node name.

    :param hand: parameters for every node (``/**``).
    :param controller: parameters for the controllers of ``fingers``; dotted names as ``a__b``.
    """
    hand = {'sample_period_s': PERIOD_S, **(hand or {})}
    controller = {'stale_timeout_periods': 200, **controller}
    params = {k.replace('__', '.'): v for k, v in controller.items()}
    doc = {'/**': {'ros__parameters': hand}}
    for finger in fingers:
        doc[f'/hand/{finger}/force_controller'] = {'ros__parameters': dict(params)}
    Path(path).write_text(yaml.safe_dump(doc), encoding='utf-8')
    return str(path)


def start_controller(processes, finger='index', **controller):
    overrides = write_overrides(processes.log_dir / f'overrides_{finger}.yaml', [finger],
                                **controller)
    return processes.start(MODULE, '-r', f'__ns:=/hand/{finger}', '--params-file', str(CONFIG),
                           '--params-file', overrides, name=f'fc_{finger}')


@pytest.fixture
def harness(rclpy_context):
    node = Harness(rclpy_context)
    yield node
    node.exe.shutdown()
    node.destroy_node()


@pytest.mark.timeout(90)
def test_closed_loop_matches_pure_core_and_settles(processes, harness):
    start_controller(processes)
    harness.wait_connected()
    cfg = test_config()
    model = MuscleModel.table2(PERIOD_S)
    final_n = 0.07
    harness.send_setpoint('index', final_n)
    steps = int(30.0 / PERIOD_S)
    forces, commands, _ = harness.close_loop('index', model, steps)
    expected = simulate(model, cfg.make_controller(), np.full(steps, final_n))
    np.testing.assert_allclose(commands, expected.u_v2[0], rtol=1e-9, atol=1e-12)
    t = np.arange(steps) * PERIOD_S
    got = step_metrics(t, forces, final_n)
    want = step_metrics(t, expected.force_n[0], final_n)
    assert math.isfinite(want['settling_time_s'])
    assert got['settling_time_s'] <= want['settling_time_s'] + PERIOD_S


@pytest.mark.timeout(60)
def test_bad_setpoints_are_refused(processes, harness):
    proc = start_controller(processes)
    harness.wait_connected()
    harness.send_setpoint('index', 0.05)
    for bad in (math.nan, math.inf, -math.inf, -0.01, 0.25):
        harness.send_setpoint('index', bad, confirm=False)
        # KEEP_LAST 1: let each one be taken before the next replaces it.
        harness.spin_for(0.1)
    assert harness.wait_status('index', lambda st: int(status_value(
        st, 'rejected_setpoints')) >= 5)
    st = harness.status('index')
    assert float(status_value(st, 'setpoint_n')) == pytest.approx(0.05)
    # The held setpoint still drives the law: u = K_p e for a P controller.
    results = harness.set_parameters('index', {'controller': 'p', 'p.kp': 100.0})
    assert all(r.successful for r in results)
    u = harness.sample('index', 0.01, 100.0)
    assert u == pytest.approx(100.0 * (0.05 - 0.01))
    assert proc.poll() is None
    assert 'refused' in processes.output(proc)


@pytest.mark.timeout(60)
def test_joint_state_setpoints(processes, harness):
    proc = start_controller(processes)
    harness.wait_connected()
    efforts = [0.04, 0.06, 0.07, 0.08, 0.09]
    harness.joint_pub.publish(JointState(name=list(FINGERS), effort=efforts))
    assert harness.wait_status('index', lambda st: status_value(st, 'setpoint_n') == '0.0600')
    bad = [JointState(name=['index', 'pinky'], effort=[0.05, 0.05]),
           JointState(name=['index', 'ring'], effort=[0.05]),
           JointState(name=['index', 'index'], effort=[0.05, 0.05]),
           JointState(name=['index', 'ring'], effort=[0.05, math.nan])]
    for msg in bad:
        harness.joint_pub.publish(msg)
        harness.spin_for(0.1)
    assert harness.wait_status('index', lambda st: int(status_value(
        st, 'rejected_setpoints')) >= len(bad))
    assert status_value(harness.status('index'), 'setpoint_n') == '0.0600'
    # A message naming other fingers only leaves this one alone.
    harness.joint_pub.publish(JointState(name=['ring'], effort=[0.05]))
    harness.spin_for(0.3)
    harness.joint_pub.publish(JointState(name=['index'], effort=[0.045]))
    assert harness.wait_status('index', lambda st: status_value(st, 'setpoint_n') == '0.0450')
    assert 'unknown finger' in processes.output(proc)


@pytest.mark.timeout(60)
def test_parameter_changes(processes, harness):
    start_controller(processes)
    harness.wait_connected()
    rejected = {'pi.ki': -1.0, 'controller': 'pid', 'tsk.m_pb_n': -0.01,
                'finger': 'ring', 'sample_period_s': 0.0, 'stale_timeout_periods': 0}
    for name, value in rejected.items():
        (result,) = harness.set_parameters('index', {name: value})
        assert not result.successful, name
        assert result.reason, name
    (result,) = harness.set_parameters('index', {'pi.ki': -1.0})
    assert 'pi.ki' in result.reason and '10000' in result.reason
    harness.send_setpoint('index', 0.05)
    # Atomically, a bad value next to a good one changes nothing.
    (result,) = harness.set_parameters('index', {'controller': 'p', 'p.kp': -3.0},
                                       atomic=True)
    assert not result.successful
    (result,) = harness.set_parameters('index', {'controller': 'p', 'max_force_n': 0.01},
                                       atomic=True)
    assert not result.successful and 'max_force_n' in result.reason
    u = harness.sample('index', 0.0, 100.0)
    shipped = load_finger_config(CONFIG, 'index').kind
    assert harness.wait_status('index', lambda st: status_value(st, 'controller') == shipped)
    # Accepted (an integer for a float gain too), applied at the next sample.
    results = harness.set_parameters('index', {'controller': 'p', 'p.kp': 200})
    assert all(r.successful for r in results)
    u = harness.sample('index', 0.02, 100.0 + PERIOD_S)
    assert u == pytest.approx(200.0 * (0.05 - 0.02))
    # Switching to PI is bumpless: with the same inputs the first PI output is the last P one.
    (result,) = harness.set_parameters('index', {'controller': 'pi'})
    assert result.successful
    u_pi = harness.sample('index', 0.02, 100.0 + 2 * PERIOD_S)
    assert u_pi == pytest.approx(u)


@pytest.mark.timeout(60)
def test_disable_enable_and_reset(processes, harness):
    start_controller(processes)
    harness.wait_connected()
    harness.send_setpoint('index', 0.06)
    model = MuscleModel.table2(PERIOD_S)
    _, commands, sim = harness.close_loop('index', model, 20)
    assert commands[-1] > 0.0
    n = len(harness.commands['index'])
    resp = harness.call(SetBool, '/hand/index/force_controller/enable',
                        SetBool.Request(data=False))
    assert resp.success
    # 0 is published at once, and every sample then gives 0.
    assert harness.spin_until(lambda: len(harness.commands['index']) > n, 5.0)
    assert harness.commands['index'][n] == 0.0
    _, off, sim = harness.close_loop('index', model, 5, t0_s=200.0, sim=sim)
    assert np.all(off == 0.0)
    assert harness.wait_status('index', lambda st: st.level == bytes([1])
                               and 'disabled' in st.message)
    resp = harness.call(SetBool, '/hand/index/force_controller/enable',
                        SetBool.Request(data=True))
    assert resp.success
    _, on, _ = harness.close_loop('index', model, 3, t0_s=300.0, sim=sim)
    assert on[-1] > 0.0
    resp = harness.call(Trigger, '/hand/index/force_controller/reset_integral',
                        Trigger.Request())
    assert resp.success
    assert harness.wait_status('index', lambda st: float(
        status_value(st, 'integral_n_s')) == 0.0)


@pytest.mark.timeout(90)
def test_adaptive_mpc_shows_its_estimate_and_saves_it(processes, harness):
    estimates = processes.log_dir / 'estimates'
    start_controller(processes, controller='mpc', mpc__adapt=True,
                     estimate_dir=str(estimates))
    harness.wait_connected()
    model = MuscleModel.table2(PERIOD_S).perturbed(0.8, 1.0)
    sim = None
    for k, target in enumerate((0.05, 0.09, 0.06, 0.1)):
        harness.send_setpoint('index', target)
        _, _, sim = harness.close_loop('index', model, 25, t0_s=100.0 * (k + 1), sim=sim)
    assert harness.wait_status('index', lambda st: status_value(
        st, 'estimate_updates') not in (None, '0') and status_value(st, 'estimate_fallbacks')
        == '0')
    resp = harness.call(Trigger, '/hand/index/force_controller/save_estimate',
                        Trigger.Request())
    assert resp.success, resp.message
    saved = load_finger_config(estimates / 'index.yaml', 'index')
    assert saved.mpc_model.order == 1
    assert saved.mpc_model.dc_gain > 0.0


@pytest.mark.timeout(60)
def test_stale_measurement_outputs_zero(processes, harness):
    start_controller(processes, 'index', stale_timeout_periods=4)
    harness.wait_connected()
    harness.send_setpoint('index', 0.08)
    model = MuscleModel.table2(PERIOD_S)
    base = time.time()
    _, commands, sim = harness.close_loop('index', model, 5, t0_s=base)
    assert commands[-1] > 0.0
    n = len(harness.commands['index'])
    # No more samples: within the timeout (plus slack for a loaded machine) a 0 arrives. On a
    # loaded machine the answer to the last sample can come after close_loop gave up waiting
    # for it, so the 0 need not be the very next command, only one that follows.
    assert harness.spin_until(lambda: 0.0 in harness.commands['index'][n:], 10.0), \
        harness.commands['index'][n:]
    assert harness.wait_status('index', lambda st: st.level == bytes([2])
                               and 'stale' in st.message)
    # Samples resume: so does control, with the setpoint kept.
    _, again, _ = harness.close_loop('index', model, 3, t0_s=base + 100.0, sim=sim)
    assert again[-1] > 0.0


@pytest.mark.timeout(60)
def test_estop_latch_and_resend(processes, harness):
    start_controller(processes)
    harness.wait_connected()
    harness.send_setpoint('index', 0.06)
    assert harness.sample('index', 0.0, 100.0) > 0.0
    n = len(harness.commands['index'])
    harness.estop_pub.publish(Bool(data=True))
    assert harness.spin_until(lambda: len(harness.commands['index']) > n, 5.0)
    assert harness.commands['index'][n] == 0.0
    assert harness.sample('index', 0.0, 100.0 + PERIOD_S) == 0.0
    harness.send_setpoint('index', 0.05, confirm=False)
    assert harness.wait_status('index', lambda st: 'e-stop' in st.message)
    assert harness.sample('index', 0.0, 100.0 + 2 * PERIOD_S) == 0.0
    harness.estop_pub.publish(Bool(data=False))
    assert harness.wait_status('index', lambda st: status_value(st, 'estop') == 'false')
    # Released, but the setpoint was forgotten: still 0 until a new one arrives.
    assert harness.sample('index', 0.0, 100.0 + 3 * PERIOD_S) == 0.0
    harness.send_setpoint('index', 0.05)
    assert harness.sample('index', 0.0, 100.0 + 4 * PERIOD_S) > 0.0


@pytest.mark.timeout(60)
def test_bad_startup_parameter_stops_the_node(processes):
    proc = start_controller(processes, 'index', pi__ki=-5.0)
    assert proc.wait(30.0) != 0
    out = processes.output(proc)
    assert 'pi.ki' in out and '[0, 10000]' in out
    proc = start_controller(processes, 'ring', tsk__m_pb_n=-0.05)
    assert proc.wait(30.0) != 0
    assert 'tsk.m_pb_n' in processes.output(proc)


@pytest.mark.timeout(60)
def test_sigterm_publishes_zero(processes, harness):
    proc = start_controller(processes)
    harness.wait_connected()
    harness.send_setpoint('index', 0.06)
    assert harness.sample('index', 0.0, 100.0) > 0.0
    n = len(harness.commands['index'])
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(15.0) == 0
    assert harness.spin_until(lambda: len(harness.commands['index']) > n, 5.0)
    assert harness.commands['index'][-1] == 0.0
