"""
The output guardian: no signal to a muscle driver, its process group or its terminal leaves
a chip driven.

Each driver is started by hand as a shell starts a job (a process group of its own; no
launch file, no systemd unit). For every case of ``bench.guardian.CASES`` (SIGKILL and
SIGQUIT to the process and to its group, SIGHUP to the group) one driver of each kind is
armed, its emulated chip set above 0 on the sim bus, and the signal sent; the outputs are
read on the sim bus, as a probe on the board would read them. Before that, each driver's
group gets the terminal's stop signals and one guardian every terminal signal, which must
stop and end nothing. DAC drivers in the foreground of a pseudo-terminal of their own are
ended from it (``TERMINAL_CASES``: the quit key typed, the terminal hung up) after a Ctrl-Z
typed there. ``make bench-guardian`` repeats every case for every driver and reports the
worst.
"""

from contextlib import ExitStack
import json
import os
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from std_msgs.msg import Float64

from conftest import spin_until
from tcp_muscle_control.backends.guardian import (Guardian, GuardianError, IGNORED_SIGNALS,
                                                  TERMINAL_STOPS)
from tcp_muscle_control.bench.guardian import (CASES, children, close_terminal, describe,
                                               driver_command, kill_and_time, KINDS, mark,
                                               misses, outputs, send, start_driver,
                                               TERMINAL_CASES, wait_armed, wait_gone)
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS
from tcp_muscle_control.params.dac import all_specs as dac_specs
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.tlv5628_emulator import dac_fault_code

pytestmark = pytest.mark.system


def start(processes, bus, kind, tmp_path, name=None):
    """Start one muscle driver process by hand, on the test's sim bus (``bench.guardian``)."""
    argv = driver_command(kind, bus.name, tmp_path)
    # python -m <module> --ros-args <ros args>
    return processes.start(argv[2], *argv[4:], name=name or argv[2].rsplit('.', 1)[-1])


def drive(ros, bus, kind, proc, processes):
    """Command every finger until five outputs are on; return the guardian's pid."""
    node, executor = ros
    pubs = [node.create_publisher(Float64, f'/hand/{f}/voltage_squared', COMMAND_QOS)
            for f in FINGERS]

    def on():
        for pub in pubs:
            pub.publish(Float64(data=4.0))
        return sum(1 for v in outputs(bus, kind) if v > 0.0) == len(FINGERS)
    assert spin_until(executor, on, timeout_s=60.0, step_s=0.1), processes.output(proc)
    guardians = children(proc.pid)
    assert len(guardians) == 1, guardians
    return guardians[0]


def reaped(stack):
    """Return a list of drivers that ``stack``'s close kills if running, waits for, and closes."""
    procs = []

    def reap():
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10.0)
            close_terminal(proc)
    stack.callback(reap)
    return procs


def status_mask(pid, field):
    """Return the signal numbers of ``field`` (SigIgn, SigBlk, ...) of /proc/<pid>/status."""
    with open(f'/proc/{pid}/status', encoding='ascii') as stream:
        line = next(x for x in stream if x.startswith(field + ':'))
    bits = int(line.split()[1], 16)
    return {n for n in range(1, 65) if bits & (1 << (n - 1))}


def state(pid):
    """The process state letter of ``pid`` (R, S, D, T stopped, ...)."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as stream:
        return stream.read().rsplit(')', 1)[1].split()[0]


@pytest.mark.parametrize('kind', KINDS)
def test_every_signal_to_a_driver_or_its_group_ends_at_0_v(kind, ros_env, tmp_path,
                                                           domain_id):
    """
    One driver per case, started together; each killed by its case, its chip timed.

    The kernel's teardown of the killed process (signal to death) is the machine's, not the
    guardian's: the bound from the signal is judged where the teardown stayed within its
    worst measured on this machine, the guardian's share (death to 0 V) always
    (``bench.guardian.misses``).
    """
    with ExitStack() as stack:
        procs = reaped(stack)
        buses = []
        for i, case in enumerate(CASES):
            buses.append(stack.enter_context(SimBus.for_test(f'guard{domain_id}_{i}')))
            procs.append(start_driver(kind, buses[i].name, tmp_path,
                                      tmp_path / f'{kind}_{i}.log', f'/guard{i}', ros_env))
        guardians = [wait_armed(proc) for proc in procs]
        for proc, guardian in zip(procs, guardians):
            # Its own session: no group signal or terminal of the driver's reaches it.
            assert os.getsid(guardian) == guardian != os.getsid(proc.pid)
            assert os.getpgid(guardian) != os.getpgid(proc.pid) == proc.pid
            assert set(IGNORED_SIGNALS) <= status_mask(guardian, 'SigIgn')
            assert set(TERMINAL_STOPS) <= status_mask(proc.pid, 'SigIgn')
            for sig in TERMINAL_STOPS:
                os.killpg(proc.pid, sig)
        # Every terminal signal sent to a guardian by name stops and ends nothing either.
        for sig in IGNORED_SIGNALS:
            os.kill(guardians[0], sig)
        for proc, guardian, bus, (name, target) in zip(procs, guardians, buses, CASES):
            assert 'T' not in (state(proc.pid), state(guardian)), (name, target)
            mark(bus, kind)
            kill = kill_and_time(proc, bus, kind, signal.Signals[name], target)
            print(f'{kind} {name} to the {target}: {describe(kill)}')
            assert misses(kill) is None, (name, target, misses(kill))
            # Its job done, the guardian is gone too, and it said what it did.
            assert wait_gone(guardian), (name, target)
            text = proc.log_path.read_text(errors='replace')
            assert 'safe state written' in text, text[-3000:]


def test_the_drivers_terminal_neither_stops_it_nor_leaves_its_chip_driven(ros_env, tmp_path,
                                                                          domain_id):
    # A driver in the foreground of its own terminal: Ctrl-Z typed first (it must run on),
    # then the quit key typed, or the terminal hung up. The DAC driver only: every muscle
    # driver and the hand start the same guardian (make bench-guardian ends all three so).
    kind = 'dac'
    with ExitStack() as stack:
        procs = reaped(stack)
        buses = [stack.enter_context(SimBus.for_test(f'tty{domain_id}_{i}'))
                 for i in range(len(TERMINAL_CASES))]
        procs.extend(start_driver(kind, bus.name, tmp_path, tmp_path / f'{kind}_tty{i}.log',
                                  f'/tty{i}', ros_env, terminal=True)
                     for i, bus in enumerate(buses))
        guardians = [wait_armed(proc) for proc in procs]
        for proc, guardian, bus, (name, target) in zip(procs, guardians, buses,
                                                       TERMINAL_CASES):
            assert os.getsid(proc.pid) == proc.pid != os.getsid(guardian)
            send(proc, signal.SIGTSTP, 'terminal')
            mark(bus, kind)
            kill = kill_and_time(proc, bus, kind, signal.Signals[name], target)
            print(f'{kind} {name} from its terminal: {describe(kill)}')
            assert misses(kill) is None, (name, misses(kill))
            assert wait_gone(guardian), name
            assert 'safe state written' in proc.log_path.read_text(errors='replace')


def test_a_guardian_that_cannot_leave_its_drivers_group_refuses_to_arm(bus, tmp_path):
    # An interpreter wrapper that puts the guardian in a process group of its own inside
    # the driver's new session: setsid then fails (EPERM), as it would for any group leader.
    wrapper = tmp_path / 'python_in_a_group'
    wrapper.write_text(f'#!{sys.executable}\nimport os, sys\npid = os.fork()\nif pid == 0:\n'
                       '    os.setpgid(0, 0)\n    os.execv(sys.executable, [sys.executable]'
                       ' + sys.argv[1:])\nsys.exit(os.waitstatus_to_exitcode('
                       'os.waitpid(pid, 0)[1]))\n')
    wrapper.chmod(0o755)
    values = {spec.name: spec.default for spec in dac_specs()}
    values.update(backend='sim', sim_bus=bus.name)
    with pytest.raises(GuardianError, match="cannot leave its driver's process group"):
        Guardian.start('tlv5628', values, python=str(wrapper))
    # It refused before it opened the chip: nothing was written.
    assert all(bus.dac_writes(c) == 0 for c in range(8))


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


def test_a_driver_started_outside_the_source_tree_arms_its_guardian(bus, tmp_path):
    # A driver whose cwd and sys.path hold no copy of the package (an editable install is
    # found through a site hook, which the guardian's `python -S` skips): its guardian must
    # still import the package, open the chip and arm.
    values = {spec.name: spec.default for spec in dac_specs()}
    values.update(backend='sim', sim_bus=bus.name)
    code = ('import json, sys\n'
            'from tcp_muscle_control.backends.guardian import Guardian\n'
            'guardian = Guardian.start("tlv5628", json.loads(sys.argv[1]))\n'
            'print("armed", guardian.pid)\n'
            'guardian.release()\n')
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    done = subprocess.run([sys.executable, '-c', code, json.dumps(values)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('armed '), done.stdout
    # The guardian zeroed the chip when it armed.
    assert bus.dac_writes(0) > 0
