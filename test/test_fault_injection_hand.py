"""
Fault injection through the composed ``hand`` executable: every node in one process.

The key cases of ``test_fault_injection.py`` again, on all five fingers at once: start-up
and exit zeroing (SIGINT and SIGTERM, with the chip pre-loaded as a crashed run would leave
it), ADC faults of every kind at the same time, the thermal guard, the e-stop service and
topic, and a bad parameter. Each asserts the DAC voltage on the sim bus and /diagnostics.
"""

import math
import signal
import subprocess

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool
from test_fault_injection import (ADC_FAULT_KINDS, assert_all_zero, assert_zero_first,
                                  assert_zero_last, cell_status_name, ERROR,
                                  finger_config_from, Hand, load_dac_config_from, OK,
                                  PERIOD_S, preload, spec_of, SPIKE_N, start_recorded,
                                  values_of, WARN, write_overlay)
from test_fault_injection import probe_fixture  # noqa: F401 (the probe fixture)

from conftest import CONFIG
from tcp_muscle_control.hand_names import FINGERS


pytestmark = pytest.mark.system

HAND = 'tcp_muscle_control.nodes.hand'
# One ADC fault per finger, all at once.
FAULT_OF = dict(zip(FINGERS, ADC_FAULT_KINDS))
SETPOINTS_N = dict(zip(FINGERS, (0.05, 0.06, 0.07, 0.08, 0.09)))


class HandProcess:
    """The ``hand`` executable under the write recorder, as the probe waits for it."""

    def __init__(self, processes, bus, overlay, record):
        self.processes = processes
        self.bus = bus
        self.overlay = overlay
        self.fingers = FINGERS
        self.proc = start_recorded(
            processes, record, HAND, '--backend', 'sim', '--sim-bus', bus.name,
            '--params-file', str(CONFIG), '--ros-args', '--params-file', overlay, name='hand')

    def alive(self):
        return self.proc.poll() is None

    def logs(self):
        return self.processes.output(self.proc)[-6000:]


def start_hand(processes, bus, probe, tmp_path, **sections):
    preload(bus)
    overlay = write_overlay(tmp_path / 'overlay.yaml', bus.name, **sections)
    record = tmp_path / 'dac_writes.txt'
    hand = HandProcess(processes, bus, overlay, record)
    probe.wait_up(hand, 60.0)
    assert_zero_first(record)
    return hand, Hand(bus, load_dac_config_from(overlay)), record


def send_joint_setpoints(probe, setpoints):
    probe.joint_pub.publish(JointState(name=list(setpoints), effort=list(setpoints.values())))


def all_driven(probe, hw, timeout_s=30.0):
    assert probe.spin_until(lambda: all(hw.muscle_v(f) > 0.0 for f in FINGERS), timeout_s), \
        [hw.muscle_v(f) for f in FINGERS]


def stop_hand(processes, hand, sig, record, bus):
    """Signal the hand; it must exit by itself with every channel's last write at 0."""
    code = processes.stop(hand.proc, sig, timeout=20.0)
    # Negative: it had to be killed after the timeout.
    assert code is not None and code >= 0, hand.logs()
    assert_zero_last(record, bus)
    assert 'DAC channels at 0; exiting' in hand.logs()
    # A signal only sets a flag the spin loop checks (nodes.common.StopSignals), so it can
    # no longer shut the context down between two waits: the exit status is always 0.
    assert code == 0, hand.logs()


@pytest.mark.timeout(150)
def test_hand_adc_faults_on_every_finger_at_once_then_sigint(processes, bus, probe, tmp_path):
    hand, hw, record = start_hand(processes, bus, probe, tmp_path)
    send_joint_setpoints(probe, SETPOINTS_N)
    all_driven(probe, hw)

    t_inject = probe.now_s()
    for finger, mode in FAULT_OF.items():
        bus.set_adc_fault(finger, mode, every=1, value_n=SPIKE_N)

    def all_faulted():
        sts = [probe.status(cell_status_name(f)) for f in FINGERS]
        return all(st is not None and st.level == ERROR
                   and values_of(st)['last_fault'].startswith(ADC_FAULT_KINDS[FAULT_OF[f]])
                   for f, st in zip(FINGERS, sts))

    for f in FINGERS:
        probe.diags.pop(cell_status_name(f), None)
    assert probe.spin_until(all_faulted, 15.0), {
        f: probe.status(cell_status_name(f)) for f in FINGERS}
    assert probe.spin_until(lambda: all(hw.muscle_v(f) == 0.0 for f in FINGERS), 10.0)
    for finger in FINGERS:
        st = probe.wait_status(f'/hand/{finger}/force_controller', lambda s: s.level == ERROR)
        assert st is not None and 'stale measurement' in st.message, finger
    summary = probe.status('/hand/load_cell_driver')
    assert summary.level == ERROR and all(f in summary.message for f in FINGERS)

    t_clear = probe.now_s()
    for finger in FINGERS:
        bus.set_adc_fault(finger, 'none')
    all_driven(probe, hw)
    for finger in FINGERS:
        st = probe.wait_status(cell_status_name(finger), lambda s: s.level == OK)
        assert st is not None, finger
        during = [x for s, x in probe.forces[finger]
                  if t_inject + PERIOD_S < s < t_clear - PERIOD_S]
        assert during == [], (finger, during)
        assert all(abs(x) <= 2.0 for _, x in probe.forces[finger])

    stop_hand(processes, hand, signal.SIGINT, record, bus)


@pytest.mark.timeout(150)
def test_hand_guard_and_estop_then_sigterm(processes, bus, probe, tmp_path):
    limit_v2 = 4.0
    hand, hw, record = start_hand(processes, bus, probe, tmp_path, dac_driver={
        'little.guard.time_constant_s': 1.0, 'little.guard.limit_v2': limit_v2})
    little = finger_config_from(hand.overlay, 'little')
    setpoints = dict(SETPOINTS_N, little=little.max_force_n)
    send_joint_setpoints(probe, setpoints)
    all_driven(probe, hw)

    # The little finger asks for more than its guard allows for long: derated.
    st = probe.wait_status('/hand/dac_driver: little',
                           lambda s: values_of(s)['guard_state'] in ('derating', 'limited'),
                           20.0)
    assert st is not None and st.level == WARN and 'thermal guard' in st.message
    assert float(values_of(st)['allowed_v']) < hw.config.fingers['little'].ceiling_v
    # Held near the sustained limit once the estimate has reached it (waited for: the
    # estimate's time constant is 1 s, and a loaded machine delays the words that follow it).
    ceiling_v = math.sqrt(limit_v2) + hw.lsb_v('little')
    assert probe.spin_until(lambda: 0.0 < hw.muscle_v('little') <= ceiling_v, 20.0), \
        hw.muscle_v('little')

    def held():
        assert hw.muscle_v('little') <= ceiling_v, hw.muscle_v('little')
    probe.watch = held
    probe.spin_for(1.0)
    probe.watch = None

    resp = probe.call(SetBool, '/hand/estop', SetBool.Request(data=True))
    assert resp.success, resp.message
    assert hw.all_zero(), hw.bus.dac_voltages()
    st = probe.wait_status('/hand/dac_driver', lambda s: values_of(s)['estop'] == 'true')
    assert st is not None and st.message == 'e-stop latched'
    for finger in FINGERS:
        st = probe.wait_status(f'/hand/{finger}/force_controller',
                               lambda s: values_of(s)['estop'] == 'true')
        assert st is not None and st.level == WARN and values_of(st)['setpoint_n'] == 'none'
    send_joint_setpoints(probe, setpoints)
    probe.watch = lambda: assert_all_zero(hw, 'latched')
    probe.spin_for(1.0)

    probe.estop_pub.publish(Bool(data=False))
    st = probe.wait_status('/hand/dac_driver', lambda s: values_of(s)['estop'] == 'false')
    assert st is not None
    probe.spin_for(1.0)
    probe.watch = None
    for finger in FINGERS:
        st = probe.wait_status(f'/hand/{finger}/force_controller', lambda s: True)
        # Released and idle: the e-stop dropped the setpoint. The message is the idle one
        # unless a sample gap on a loaded machine (WARN 'samples missed') outranks it.
        v = values_of(st)
        assert v['estop'] == 'false' and v['setpoint_n'] == 'none', (finger, st.message, v)
        assert st.message in ('idle: no setpoint', 'samples missed'), (finger, st.message)
    send_joint_setpoints(probe, setpoints)
    all_driven(probe, hw)

    stop_hand(processes, hand, signal.SIGTERM, record, bus)


@pytest.mark.timeout(90)
def test_hand_refuses_a_bad_parameter_and_leaves_the_dac_at_zero(processes, bus, tmp_path):
    preload(bus)
    name, value = 'stale_timeout_periods', 0
    overlay = write_overlay(tmp_path / 'overlay.yaml', bus.name, ring={name: value})
    record = tmp_path / 'dac_writes.txt'
    hand = HandProcess(processes, bus, overlay, record)
    try:
        code = hand.proc.wait(60.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f'the hand kept running with {name} = {value!r}')
    assert code == 2, hand.logs()
    spec = spec_of('force_controller', name)
    assert f"parameter '{name}': got {value!r}, expected {spec.allowed()}" in hand.logs()
    # The DAC node came first and zeroed the chip; the refusal zeroed it again on the way out.
    assert_zero_first(record)
    assert_zero_last(record, bus)
