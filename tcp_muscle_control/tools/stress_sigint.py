"""
``make stress-sigint``: start the composed ``hand`` and stop it with SIGINT, many times.

Each cycle starts ``hand --backend sim`` on a sim bus of its own, waits until it logs
``hand up`` (or, for a share of the cycles, signals it while it is still starting), lets it
run for a random time, sends SIGINT and waits for the exit. It counts the exit codes
(-11 is a SIGSEGV, -6 a SIGABRT), checks on the sim bus that every DAC channel ended at
0 V (it marks every channel, the unused ones too, at 1 V on the bus before the signal,
so only the hand's exit zero can clear them), keeps the log of every cycle that did not
exit 0, and, when a cycle dumped a core, the gdb backtrace of all its threads next to that
log. A hand that has not exited 30 s after the SIGINT is counted as hung and sent SIGABRT,
so its log and core show where every thread was.

    python -m tcp_muscle_control.tools.stress_sigint --cycles 300 --out stress_out
    make stress-sigint CYCLES=300

The hand runs with ``python -X faulthandler``, so a fatal signal also prints the Python stack
of every thread into the cycle's log. The summary is printed and written to
``<out>/summary.json``. Exit status: 0 when every cycle exited 0 (or -2: a signal that
landed before the hand had installed its handlers, when nothing is open yet), none hung and
every channel ended at 0 V; 1 otherwise.
"""

import argparse
import collections
import json
import os
from pathlib import Path
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid

from tcp_muscle_control.sim.sim_bus import N_CHANNELS, SimBus

HAND = 'tcp_muscle_control.nodes.hand'
UP_TEXT = b'hand up'
# Bounds of one cycle, s; generous: two shared cores.
STARTUP_TIMEOUT_S = 60.0
EXIT_TIMEOUT_S = 30.0
# A hung hand gets a SIGABRT (stack dumps), then this long before a SIGKILL, s.
HUNG_DUMP_S = 20.0
# Written onto every channel of the sim bus before the signal; the exit zero must clear it.
MARK_V = 1.0


def _child_setup():
    # In the child before exec: a crash leaves a core file in the cycle's directory, and
    # SIGINT has its default action, as under a terminal or systemd. A shell without job
    # control starts background jobs with SIGINT ignored, and a Python started so keeps
    # ignoring it until a handler is installed: a signal that lands before that would be
    # lost and the hand would look hung.
    resource.setrlimit(resource.RLIMIT_CORE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def backtrace(core, out_path):
    """Write gdb's backtrace of every thread in ``core`` to ``out_path``; True on success."""
    gdb = shutil.which('gdb')
    if gdb is None:
        return False
    cmd = [gdb, '-batch', '-nx', '-ex', 'set pagination off', '-ex', 'info threads',
           '-ex', 'thread apply all bt 30', sys.executable, str(core)]
    try:
        text = subprocess.run(cmd, capture_output=True, text=True, timeout=300).stdout
    except (OSError, subprocess.TimeoutExpired):
        return False
    Path(out_path).write_text(text)
    return True


def wait_for_text(log_path, text, proc, timeout_s):
    """Wait until ``text`` is in the log or the process ends; return True when seen."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in Path(log_path).read_bytes():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def one_cycle(index, opts, rng, work):
    """Run one start/SIGINT cycle; return a dict describing it."""
    name = f'stress_{os.getpid()}_{uuid.uuid4().hex[:10]}'
    bus = SimBus(name, create=True)
    cycle_dir = Path(work) / f'cycle_{index:04d}'
    cycle_dir.mkdir()
    log_path = cycle_dir / 'hand.log'
    early = rng.random() < opts.early_share
    cmd = [sys.executable, '-X', 'faulthandler', '-m', HAND, '--backend', 'sim',
           '--sim-bus', name, '--executor', opts.executor, *opts.hand_args]
    env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    result = {'cycle': index, 'early': early}
    proc = None
    try:
        with open(log_path, 'wb') as log:
            started = time.monotonic()
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    cwd=str(cycle_dir), preexec_fn=_child_setup)
            if early:
                # Somewhere inside start-up: after rclpy.init, before or while nodes build.
                time.sleep(rng.uniform(0.3, 1.5))
                result['up'] = UP_TEXT in log_path.read_bytes()
            else:
                result['up'] = wait_for_text(log_path, UP_TEXT, proc, STARTUP_TIMEOUT_S)
                time.sleep(rng.uniform(0.0, opts.max_run_s))
                if result['up']:
                    # Only the hand's exit zero writes the unused channels again.
                    for channel in range(N_CHANNELS):
                        bus.set_dac_voltage(channel, MARK_V)
            result['signalled_s'] = round(time.monotonic() - started, 3)
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(EXIT_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                result['hung'] = True
                # faulthandler prints every thread's Python stack on SIGABRT, and the
                # core it leaves gives the native one.
                proc.send_signal(signal.SIGABRT)
                try:
                    proc.wait(HUNG_DUMP_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10.0)
        result['code'] = proc.returncode
        result['volts_at_exit'] = max(abs(v) for v in bus.dac_voltages())
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
        bus.close()
        SimBus.unlink(name)
    cores = sorted(cycle_dir.glob('core*'))
    if cores:
        result['backtrace'] = backtrace(cores[0], cycle_dir / 'backtrace.txt')
        for core in cores:
            core.unlink()
    keep = result['code'] != 0 or result['volts_at_exit'] != 0.0
    if keep and opts.out:
        dest = Path(opts.out) / cycle_dir.name
        shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(cycle_dir, dest)
    shutil.rmtree(cycle_dir, ignore_errors=True)
    return result


def summarise(results):
    """Return the summary dict: exit-code counts, cycles not zeroed, hung cycles."""
    codes = collections.Counter(r['code'] for r in results)
    return {
        'cycles': len(results),
        'exit_codes': {str(k): v for k, v in sorted(codes.items())},
        'sigsegv': codes.get(-signal.SIGSEGV, 0),
        'sigabrt': codes.get(-signal.SIGABRT, 0),
        'not_zeroed': sum(1 for r in results if r['volts_at_exit'] != 0.0),
        'hung': sum(1 for r in results if r.get('hung')),
        'early_cycles': sum(1 for r in results if r['early']),
        # Python's default SIGINT action before the hand installed its handlers: nothing
        # had been opened yet.
        'sigint_before_handlers': codes.get(-signal.SIGINT, 0),
        'failed_cycles': [r['cycle'] for r in results if r['code'] != 0],
    }


def main(argv=None):
    """Run the stress loop; exit 0 when every cycle exited 0 with the channels at 0 V."""
    parser = argparse.ArgumentParser(prog='stress_sigint', description=__doc__.split('\n')[1])
    parser.add_argument('--cycles', type=int, default=300, help='start/SIGINT cycles (300)')
    parser.add_argument('--out', default='stress_out',
                        help='directory for the summary and the logs of failed cycles')
    parser.add_argument('--executor', default='single', choices=('single', 'events', 'multi'))
    parser.add_argument('--max-run-s', type=float, default=1.5,
                        help='run each hand for a random time up to this after it is up (1.5)')
    parser.add_argument('--early-share', type=float, default=0.2,
                        help='share of cycles signalled during start-up (0.2)')
    parser.add_argument('--seed', type=int, default=None)
    parser.add_argument('hand_args', nargs='*', help='extra arguments for hand (after --)')
    opts = parser.parse_args(argv)
    # A SIGTERM to the loop ends it through the finally branches (child killed, bus removed).
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(1))
    rng = random.Random(opts.seed)
    Path(opts.out).mkdir(parents=True, exist_ok=True)
    results = []
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix='stress_sigint_') as work:
        for index in range(opts.cycles):
            result = one_cycle(index, opts, rng, work)
            results.append(result)
            if result['code'] != 0 or result['volts_at_exit'] != 0.0:
                print(f'cycle {index}: exit {result["code"]}, max |V| at exit '
                      f'{result["volts_at_exit"]:g}, early={result["early"]}', flush=True)
            if (index + 1) % 25 == 0:
                print(f'{index + 1}/{opts.cycles} cycles, {time.monotonic() - started:.0f} s: '
                      f'{summarise(results)["exit_codes"]}', flush=True)
    summary = summarise(results)
    summary['executor'] = opts.executor
    summary['wall_s'] = round(time.monotonic() - started, 1)
    (Path(opts.out) / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    print(json.dumps(summary, indent=2))
    ok = (summary['not_zeroed'] == 0 and summary['hung'] == 0
          and all(r['code'] in (0, -signal.SIGINT) for r in results))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
