"""
The output guardian: every muscle driver's outputs at 0 within 50 ms of its death, any death.

Each driver is started by hand (no launch file, no systemd unit), driven to non-zero outputs
over its topics, then SIGKILLed; the emulated chip's outputs are read on the sim bus, as a
probe on the board would read them. ``make bench-guardian`` repeats this 20 times per driver
and reports the worst case.
"""

import os
import select
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64

from conftest import CONFIG, spin_until
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS, LATCHED_QOS
from tcp_muscle_control.sim.tlv5628_emulator import dac_fault_code

pytestmark = pytest.mark.system

#: The issue's bound from a driver's death to every output at 0, s.
ZERO_WITHIN_S = 0.050
DRIVERS = {
    'dac': ('tcp_muscle_control.nodes.dac_driver', 'dac_driver'),
    'pwm': ('tcp_muscle_control.nodes.pwm_driver', 'pwm_driver'),
    'hand': ('tcp_muscle_control.nodes.hand', None),
}


@pytest.fixture
def ros(rclpy_context):
    node = rclpy.create_node('guardian_test', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


def outputs(bus, kind):
    """The chip's outputs as the muscles see them (volts or duties)."""
    return bus.pwm_duties() if kind == 'pwm' else bus.dac_voltages()


def start(processes, bus, kind, tmp_path, name=None):
    """Start one muscle driver process by hand, on the test's sim bus."""
    module, node = DRIVERS[kind]
    if kind == 'hand':
        # Only the index controller: the other channels take the test's commands.
        return processes.start(module, name=name or 'hand', args=(
            '--params-file', CONFIG, '--backend', 'sim', '--sim-bus', bus.name,
            '--fingers', 'index'))
    extra = tmp_path / f'{kind}_guardian.yaml'
    extra.write_text(f'/hand/{node}:\n  ros__parameters:\n    sim_bus: {bus.name}\n')
    return processes.start(module, '--params-file', str(CONFIG), '--params-file', str(extra),
                           name=name or node)


def children(pid):
    """Return the process ids whose parent is ``pid``."""
    found = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat', encoding='ascii') as stream:
                    fields = stream.read().rsplit(')', 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry))
    return found


def drive(ros, bus, kind, proc, processes):
    """Command every finger until five outputs are on; return the guardian's pid."""
    node, executor = ros
    pubs = [node.create_publisher(Float64, f'/hand/{f}/voltage_squared', COMMAND_QOS)
            for f in FINGERS if kind != 'hand' or f != 'index']
    if kind == 'hand':
        setpoint = node.create_publisher(Float64, '/hand/index/force_setpoint', LATCHED_QOS)
        setpoint.publish(Float64(data=0.1))

    def on():
        for pub in pubs:
            pub.publish(Float64(data=4.0))
        return sum(1 for v in outputs(bus, kind) if v > 0.0) == len(FINGERS)
    assert spin_until(executor, on, timeout_s=60.0, step_s=0.1), processes.output(proc)
    guardians = children(proc.pid)
    assert len(guardians) == 1, guardians
    return guardians[0]


def kill_and_time(proc, bus, kind, sig=signal.SIGKILL):
    """Send ``sig``; return (s from the signal, s from the death) until every output is 0."""
    pidfd = os.pidfd_open(proc.pid)
    try:
        t_signal = time.monotonic()
        os.kill(proc.pid, sig)
        died = select.select([pidfd], [], [], 10.0)[0]
        t_dead = time.monotonic()
        assert died, 'the driver did not die'
        deadline = t_dead + 5.0
        while any(outputs(bus, kind)) and time.monotonic() < deadline:
            pass
        t_zero = time.monotonic()
    finally:
        os.close(pidfd)
    assert not any(outputs(bus, kind)), outputs(bus, kind)
    proc.wait(5.0)
    return t_zero - t_signal, max(t_zero - t_dead, 0.0)


def wait_gone(pid, timeout_s=5.0):
    try:
        pidfd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([pidfd], [], [], timeout_s)[0])
    finally:
        os.close(pidfd)


@pytest.mark.parametrize('kind, repeats', [('dac', 2), ('pwm', 1), ('hand', 1)])
def test_sigkill_leaves_every_output_at_0_within_50_ms(processes, bus, ros, tmp_path, kind,
                                                       repeats):
    for attempt in range(repeats):
        proc = start(processes, bus, kind, tmp_path, name=f'{kind}_{attempt}')
        guardian = drive(ros, bus, kind, proc, processes)
        from_signal_s, from_death_s = kill_and_time(proc, bus, kind)
        assert from_death_s <= ZERO_WITHIN_S, (from_signal_s, from_death_s)
        # Its job done, the guardian is gone too.
        assert wait_gone(guardian)


def test_a_driver_without_its_guardian_zeroes_reports_error_and_exits(processes, bus, ros,
                                                                      tmp_path):
    node, executor = ros
    errors = []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: errors.extend(
        s for s in m.status if s.name == '/hand/dac_driver' and s.level[0] == 2), 50)
    proc = start(processes, bus, 'dac', tmp_path)
    guardian = drive(ros, bus, 'dac', proc, processes)
    os.kill(guardian, signal.SIGKILL)
    assert spin_until(executor, lambda: errors and proc.poll() is not None, 30.0), \
        processes.output(proc)
    assert 'output guardian lost' in errors[0].message, errors[0].message
    assert proc.returncode == 1, processes.output(proc)
    assert not any(bus.dac_voltages())


def test_a_guardian_that_cannot_reach_the_chip_stops_the_start_with_exit_2(processes, bus,
                                                                           tmp_path):
    bus.set_dac_fault(0, dac_fault_code('spi_error'))
    proc = start(processes, bus, 'dac', tmp_path)
    assert proc.wait(60.0) == 2, processes.output(proc)
    text = processes.output(proc)
    assert 'refusing to start without an output guardian' in text, text
    assert 'cannot open and zero the chip' in text, text
    # Nothing was written: the driver never ran unguarded.
    assert all(bus.dac_writes(c) == 0 for c in range(8))


def test_a_clean_exit_takes_the_guardian_with_it(processes, bus, ros, tmp_path):
    proc = start(processes, bus, 'pwm', tmp_path)
    guardian = drive(ros, bus, 'pwm', proc, processes)
    assert processes.stop(proc, signal.SIGINT) == 0, processes.output(proc)
    assert wait_gone(guardian)
    assert not any(bus.pwm_duties())
    # The guardian prints only when it writes; the driver wrote the last zeros itself.
    assert '[output guardian]' not in processes.output(proc)
