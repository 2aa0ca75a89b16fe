"""
The whole simulated hand over real DDS: composed (the ``hand`` executable) and as separate
processes (the graph launch/hand.launch.py starts).

The chain is the real one: controller -> DAC driver -> TLV5628 emulator -> sim bus -> muscle
simulator -> sim bus -> HX711 emulator -> load-cell driver -> controller. The settling time
of the index finger is compared with the one the pure core predicts for the same
configuration (offline.simulation), allowing for what the pure core does not model: the
asynchronous sampling, the DAC's 8-bit steps and the simulator's finer steps.
"""

import math
from pathlib import Path
import signal
import subprocess
import sys
import time
import uuid

from geometry_msgs.msg import WrenchStamped
import numpy as np
from pipeline_watch import MISSED_SAMPLE_SHARES, PipelineWatch
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool
from test_force_controller import (CONFIG, Harness, PERIOD_S, status_value, test_config,
                                   write_overrides)
import yaml

from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.hand import Hand
from tcp_muscle_control.offline.simulation import simulate, step_metrics
from tcp_muscle_control.sim.sim_bus import SimBus

HAND = 'tcp_muscle_control.nodes.hand'
BAND_N = 0.004
# Allowance over the pure-core prediction: a sample's command reaches the muscle a few ms
# late and in 8-bit steps, and the simulator steps at 10 ms inside each period.
SETTLE_SLACK_S = 1.0
SETTLE_SLACK_REL = 0.2


class HandHarness(Harness):
    """The harness, also listening to the forces and to what the DAC applied."""

    def __init__(self, context):
        super().__init__(context, FINGERS)
        self.forces = {f: [] for f in FINGERS}
        self.applied = {f: [] for f in FINGERS}
        for f in FINGERS:
            self.create_subscription(
                WrenchStamped, f'/hand/{f}/force',
                lambda msg, f=f: self.forces[f].append(
                    (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                     msg.wrench.force.z)), qos_profile_sensor_data)
            self.create_subscription(
                Float64, f'/hand/{f}/applied_voltage_squared',
                lambda msg, f=f: self.applied[f].append(msg.data), 10)

    def wait_hand(self, timeout_s=30.0):
        """Wait until every controller is connected and every finger publishes forces."""
        self.wait_connected(timeout_s)
        assert self.spin_until(lambda: all(self.forces[f] for f in FINGERS), timeout_s)


@pytest.fixture
def bus_name(domain_id):
    name = f'test_hand_{domain_id}_{uuid.uuid4().hex[:8]}'
    yield name
    SimBus.unlink(name)


@pytest.fixture
def overrides(tmp_path):
    path = write_overrides(tmp_path / 'overrides.yaml')
    doc = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    # T = 0.05 s needs the HX711s' 80 SPS rate and a data-ready wait within the period.
    doc['/hand/load_cell_driver'] = {'ros__parameters': {
        'rate_sps': 80, 'data_ready_timeout_s': 0.04}}
    Path(path).write_text(yaml.safe_dump(doc), encoding='utf-8')
    return path


@pytest.fixture
def harness(rclpy_context):
    node = HandHarness(rclpy_context)
    yield node
    node.exe.shutdown()
    node.destroy_node()


def start_hand(processes, bus_name, overrides, executor='single', extra=()):
    """
    Start ``python -m ...hand`` with its own options, in the test's process group.

    ``ProcessGroup.start`` puts ``--ros-args`` right after the module, and the hand's own
    options must come before it, so the command is built here the same way.
    """
    name = f'hand_{executor}'
    log = open(processes.log_dir / f'{name}.log', 'w+b')
    cmd = [sys.executable, '-m', HAND, '--backend', 'sim', '--sim-bus', bus_name,
           '--params-file', str(CONFIG), '--executor', executor, *extra,
           '--ros-args', '--params-file', overrides]
    proc = subprocess.Popen(cmd, env=processes.env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(CONFIG.parents[1]))
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


def predicted_settling_s(final_n, finger='index'):
    cfg = test_config(finger)
    model = MuscleModel.table2(PERIOD_S)
    steps = int(40.0 / PERIOD_S)
    sim = simulate(model, cfg.make_controller(), np.full(steps, final_n))
    t = np.arange(steps) * PERIOD_S
    return step_metrics(t, sim.force_n[0], final_n, band_n=BAND_N)['settling_time_s']


def measured_settling_s(samples, final_n, t0_s):
    """Settling time of recorded ``(stamp, force)`` after ``t0_s``: stays within the band."""
    t = np.array([s for s, _ in samples if s >= t0_s]) - t0_s
    y = np.array([f for s, f in samples if s >= t0_s])
    return step_metrics(t, y, final_n, band_n=BAND_N, tail_s=1.0)['settling_time_s']


def settle_index(harness, final_n, limit_s, bus=None, watch=None):
    """
    Send the index setpoint and record forces until settled for 2 s or ``limit_s``.

    ``watch``: a :class:`PipelineWatch` that looks at ``bus`` (a ``SimBus``) at every spin.
    :return: ``(settling time, s; whether the force held within the band for 2 s)``.
    """
    t0 = harness.get_clock().now().nanoseconds * 1e-9
    harness.send_setpoint('index', final_n, confirm=False)

    def settled():
        recent = [f for s, f in harness.forces['index'] if s >= t0]
        hold = int(2.0 / PERIOD_S)
        return len(recent) > hold and all(abs(f - final_n) <= BAND_N for f in recent[-hold:])
    held = harness.spin_until(settled if watch is None else watch.watching(bus, settled),
                              limit_s)
    return measured_settling_s(harness.forces['index'], final_n, t0), held


@pytest.fixture
def watch(bus_name):
    """A :class:`PipelineWatch` of the index finger; the test starts the hand after it."""
    watch = PipelineWatch(bus_name, ['index'], PERIOD_S)
    yield watch
    watch.close()


def assert_settles_in_time(harness, bus_name, watch, final_n):
    """
    Step the index finger to ``final_n``: it settles, within the pure core's time plus slack.

    The time is judged only if the machine missed none of the finger's samples
    (``pipeline_watch``); otherwise it is printed with the stall, and the finger must still
    settle within 3 s more.
    """
    predicted = predicted_settling_s(final_n)
    assert math.isfinite(predicted)
    limit = predicted * (1 + SETTLE_SLACK_REL) + SETTLE_SLACK_S
    since = time.monotonic()
    with SimBus(bus_name) as bus:
        measured, held = settle_index(harness, final_n, limit + 3.0, bus, watch)
        # Jitter within a period moves a settling time of seconds by little: only a missed
        # sample keeps it from being judged.
        stall = watch.stall('index', since, shares=MISSED_SAMPLE_SHARES)
        if not held and stall is not None:
            # The machine held the pipeline up: the finger must still settle, once it runs.
            print(f'index: the pipeline stalled ({stall}) before it settled; waiting again')
            measured, held = settle_index(harness, final_n, limit + 3.0, bus, watch)
    print(f'index: settled in {measured:.2f} s, pure core predicts {predicted:.2f} s')
    last = [round(f, 4) for _, f in harness.forces['index'][-8:]]
    assert held, (f'not settled within {limit + 3.0:.2f} s; predicted {predicted:.2f} s; '
                  f'stall: {stall}; last forces, N: {last}')
    if stall is not None:
        print(f'index: the pipeline stalled ({stall}): the settling time is not judged')
        return
    assert measured <= limit, f'settled in {measured:.2f} s, predicted {predicted:.2f} s'


@pytest.mark.system
@pytest.mark.timeout(120)
def test_index_settles_within_the_predicted_time(processes, harness, bus_name, overrides,
                                                 watch):
    start_hand(processes, bus_name, overrides)
    harness.wait_hand()
    assert_settles_in_time(harness, bus_name, watch, 0.07)
    # What the DAC applied is what the controller asked, in 8-bit steps.
    assert harness.applied['index'] and max(harness.applied['index']) > 0.0


@pytest.mark.system
@pytest.mark.timeout(120)
def test_joint_state_reaches_all_fingers_and_disable(processes, harness, bus_name, overrides):
    start_hand(processes, bus_name, overrides)
    harness.wait_hand()
    setpoints = dict(zip(FINGERS, (0.04, 0.055, 0.07, 0.085, 0.1)))
    harness.joint_pub.publish(JointState(name=list(setpoints), effort=list(setpoints.values())))
    for finger, value in setpoints.items():
        assert harness.wait_status(finger, lambda st: status_value(st, 'setpoint_n') not in (
            None, 'none') and math.isclose(float(status_value(st, 'setpoint_n')), value)), finger
    # Every finger is driven and its force rises towards its own setpoint.
    assert harness.spin_until(lambda: all(
        harness.forces[f] and harness.forces[f][-1][1] > 0.5 * v
        for f, v in setpoints.items()), 20.0)
    # Disabling one finger zeroes it at the DAC; the others keep going.
    resp = harness.call(SetBool, '/hand/ring/force_controller/enable',
                        SetBool.Request(data=False))
    assert resp.success
    n = len(harness.applied['ring'])
    assert harness.spin_until(lambda: len(harness.applied['ring']) > n + 3, 5.0)
    assert all(v == 0.0 for v in harness.applied['ring'][n + 1:])
    assert harness.commands['ring'][-1] == 0.0
    with SimBus(bus_name) as bus:
        assert bus.dac_voltage(3) == 0.0
        assert bus.dac_voltage(1) > 0.0


@pytest.mark.system
@pytest.mark.timeout(90)
def test_direct_path_applies_each_command_once_and_other_publishers_still(
        processes, harness, bus_name, overrides):
    # One finger composed, on the direct path (the default wiring).
    start_hand(processes, bus_name, overrides, extra=('--fingers', 'index'))
    assert harness.spin_until(
        lambda: harness.setpoint_pubs['index'].get_subscription_count() > 0
        and harness.forces['index'], 30.0)
    # The little finger has no controller here: the topic is its only source.
    assert harness.setpoint_pubs['little'].get_subscription_count() == 0
    harness.send_setpoint('index', 0.06, confirm=False)
    assert harness.spin_until(lambda: len(harness.commands['index']) > 40, 10.0)
    # Every command the controller published was applied once, not once directly and once
    # more from the topic: the DAC driver publishes one applied value per write.
    harness.spin_for(0.5)
    sent, applied = len(harness.commands['index']), len(harness.applied['index'])
    assert abs(sent - applied) <= 3, (sent, applied)
    assert max(harness.applied['index']) > 0.0
    external = harness.create_publisher(Float64, '/hand/little/voltage_squared', 10)
    assert harness.spin_until(lambda: external.get_subscription_count() > 0, 10.0)

    def little_applied():
        external.publish(Float64(data=4.0))
        return any(v > 0.0 for v in harness.applied['little'])
    assert harness.spin_until(little_applied, 10.0)
    with SimBus(bus_name) as bus:
        assert bus.dac_voltage(4) > 0.0


@pytest.mark.system
@pytest.mark.timeout(90)
@pytest.mark.parametrize('executor, wiring', [('single', 'direct'), ('multi', 'topics'),
                                              ('events', 'direct')])
def test_sigterm_zeroes_every_channel(processes, harness, bus_name, overrides, executor,
                                      wiring):
    proc = start_hand(processes, bus_name, overrides, executor, ('--wiring', wiring))
    harness.wait_hand()
    harness.send_setpoint('index', 0.08)
    assert harness.spin_until(lambda: any(v > 0.0 for v in harness.applied['index']), 10.0)
    with SimBus(bus_name) as bus:
        # Driven when the signal comes: the first command seen is not enough, as the shipped
        # MPC can ask 0 V**2 for a sample on its way up when its samples come late (a loaded
        # machine at T = 0.05 s read the bus in such a sample).
        assert harness.spin_until(lambda: bus.dac_voltage(1) > 0.0, 10.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20.0) == 0
        assert all(v == 0.0 for v in bus.dac_voltages())
    assert 'DAC channels at 0' in processes.output(proc)


@pytest.mark.system
@pytest.mark.timeout(120)
def test_separate_processes(processes, harness, bus_name, overrides, watch):
    # In the launch file's order: the DAC first.
    for module in ('dac_driver', 'muscle_sim', 'load_cell_driver'):
        processes.start(f'tcp_muscle_control.nodes.{module}', '--params-file', str(CONFIG),
                        '--params-file', overrides, '--params-file',
                        sim_bus_file(processes.log_dir, module, bus_name), name=module)
    for finger in FINGERS:
        processes.start('tcp_muscle_control.nodes.force_controller', '-r',
                        f'__ns:=/hand/{finger}', '--params-file', str(CONFIG),
                        '--params-file', overrides, name=f'fc_{finger}')
    harness.wait_hand(45.0)
    assert_settles_in_time(harness, bus_name, watch, 0.07)


def sim_bus_file(directory, module, bus_name):
    """A params file giving ``module``'s node this test's sim bus (beats the YAML's)."""
    path = Path(directory) / f'bus_{module}.yaml'
    doc = {f'/hand/{module}': {'ros__parameters': {'sim_bus': bus_name}}}
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return str(path)


@pytest.mark.dds
def test_hand_composes_a_subset_and_wires_it_directly(rclpy_context, domain_id):
    with SimBus.for_test(f'handwire{domain_id}') as bus:
        with pytest.raises(ValueError, match='wiring'):
            Hand('sim', bus.name, context=rclpy_context, wiring='dds')
        hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index', 'ring'))
        try:
            assert list(hand.controllers) == ['index', 'ring']
            assert set(hand.load_cell.sample_sinks) == {'index', 'ring'}
            for finger, node in hand.controllers.items():
                topics = {s.topic_name for s in node.subscriptions}
                # Samples come by direct call only; setpoints and e-stop still over DDS.
                assert f'/hand/{finger}/force' not in topics
                assert {f'/hand/{finger}/force_setpoint', '/hand/estop'} <= topics
            # One stale watchdog for both controllers, none of their own: a job of the
            # control loop thread; the diagnostics in a thread of their own, and no timer
            # on the executor at all.
            assert all(node._watchdog is None for node in hand.controllers.values())
            assert 'stale' in {job.name for job in hand.loop.jobs}
            assert hand._diagnostics.alive
            assert [len(list(n.timers)) for n in hand.nodes] == [0] * len(hand.nodes)
        finally:
            hand.shutdown()
        topics_hand = Hand('sim', bus.name, context=rclpy_context, wiring='topics')
        try:
            assert not topics_hand.load_cell.sample_sinks
            assert all(f'/hand/{f}/force' in {s.topic_name for s in n.subscriptions}
                       for f, n in topics_hand.controllers.items())
        finally:
            topics_hand.shutdown()
