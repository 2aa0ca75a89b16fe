"""
Any death to 0 V: each muscle driver killed by each signal, to it, its group or its terminal.

For ``dac_driver``, ``pwm_driver`` and the composed ``hand`` (sim backend, each started by
hand as a shell starts a job: a process group of its own, no launch file, no systemd unit):
wait until its output guardian is armed, set every output of the emulated chip above 0 on
the sim bus (as a driver that was driving and then died leaves it: nothing but the guardian
writes the chip after a lethal signal), send one signal of :data:`CASES`,
:data:`MORE_CASES` or :data:`TERMINAL_CASES` to the process, to its whole group, or through
its terminal (started then in the foreground of a pseudo-terminal of its own), and poll the
chip's outputs on the sim bus until all are 0. Three times per kill: from the signal to the
death (its pidfd readable: for a killed process the kernel's teardown, for a clean stop the
whole exit), from the signal to 0 V, and from the death to 0 V (the guardian's share; 0
when the outputs were at 0 first: the driver's own exit zero, or the guardian woken by the
end of file on its socket, which the kernel closes before the pidfd turns readable).
``make bench-guardian`` runs it (doc/safety.md has the figures); ``test/test_guardian.py``
runs every case of :data:`CASES` once per driver, and the terminal's for the DAC driver,
through the same helpers.

Usage: ``python -m tcp_muscle_control.bench.guardian [--repeats 20] [--kind dac]
[--case SIGKILL:group] [--json out.json]``.
"""

import argparse
from dataclasses import dataclass
import fcntl
import json
import os
from pathlib import Path
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import termios
import time

from tcp_muscle_control.hand_names import check_namespace, DEFAULT_NAMESPACE, node_name
from tcp_muscle_control.params.yaml_text import scalar
from tcp_muscle_control.sim.sim_bus import SimBus

CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'hbs2_hand.yaml'
KINDS = ('dac', 'pwm', 'hand')
#: ``(signal name, target)``: each ends its driver; ``process`` is the driver's pid alone,
#: ``group`` its whole process group (``kill -9 -PGID``, a terminal's Ctrl-backslash, the
#: hang-up of its terminal). SIGINT and SIGTERM are the drivers' own clean exit.
CASES = (('SIGKILL', 'process'), ('SIGKILL', 'group'), ('SIGQUIT', 'process'),
         ('SIGQUIT', 'group'), ('SIGHUP', 'group'))
#: The bench's further cases: the clean stops (SIGTERM from systemd or launch, a terminal's
#: Ctrl-C to the group: the driver zeroes itself) and systemd's watchdog (SIGABRT). Not for
#: ``pwm``: its emulated chip keeps its registers in the driver's process, which a mark on
#: the bus does not reach, so the driver's own last write would not show (the guardian's
#: does: it takes the outputs from the bus).
MORE_CASES = (('SIGTERM', 'process'), ('SIGINT', 'group'), ('SIGABRT', 'process'))
#: A driver in the foreground of a terminal of its own (a pseudo-terminal), which sends the
#: signal itself: the quit key typed (SIGQUIT to the foreground group), the terminal hung
#: up (SIGHUP to the session).
TERMINAL_CASES = (('SIGQUIT', 'terminal'), ('SIGHUP', 'terminal'))
ALL_CASES = CASES + MORE_CASES + TERMINAL_CASES
#: The bound from the signal to every output at 0, s.
ZERO_FROM_SIGNAL_S = 0.100
#: The kernel's teardown of a killed driver process before anyone can see its death (the
#: signal to its pidfd readable), worst on the development machine under load, s: the bound
#: from the signal is judged on the kills whose teardown stayed within it, which leaves the
#: guardian 15 ms. A longer teardown is the machine's, and is reported instead.
TEARDOWN_WORST_S = 0.085
#: The guardian's own share, from the death to every output at 0, s: judged on every kill.
ZERO_FROM_DEATH_S = 0.050
#: What a driver logs once its guardian is armed and the chip is in its safe state; the
#: hand's line comes once its other nodes are built too and it spins.
ARMED_TEXT = b'output guardian armed'
UP_TEXT = {'hand': b'hand up in'}
#: The value every output is set to before the signal (V on the DAC, duty on the PWM).
MARK = {'dac': 1.0, 'pwm': 0.25, 'hand': 1.0}
_MODULES = {'dac': 'dac_driver', 'pwm': 'pwm_driver', 'hand': 'hand'}


def driver_command(kind, bus_name, workdir, namespace=DEFAULT_NAMESPACE, config=CONFIG):
    """
    Return the argv that starts a ``kind`` driver on sim bus ``bus_name`` in ``namespace``.

    The drivers take the bus from a params overlay written to ``workdir``, whose node key
    follows ``namespace``; the hand takes ``--sim-bus`` and composes the index controller
    only (the other channels hold what the bench or a test set).
    """
    if kind == 'hand':
        return [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--params-file',
                str(config), '--backend', 'sim', '--sim-bus', bus_name, '--fingers', 'index',
                '--namespace', namespace]
    module = _MODULES[kind]
    overlay = Path(workdir) / f'{kind}_{bus_name}.yaml'
    overlay.write_text(f'{node_name(namespace, module)}:\n  ros__parameters:\n'
                       f'    sim_bus: {scalar(bus_name)}\n')
    return [sys.executable, '-m', f'tcp_muscle_control.nodes.{module}', '--ros-args',
            '-r', f'__ns:={namespace}', '--params-file', str(config), '--params-file',
            str(overlay)]


def _default_actions():
    # In the child before exec: every signal of the cases has its default action, as under a
    # terminal or systemd. A parent started with one ignored (nohup: SIGHUP; a shell without
    # job control: SIGINT) would pass that on, and the signal would not end the driver.
    for name in {name for name, _ in CASES + MORE_CASES} - {'SIGKILL'}:
        signal.signal(signal.Signals[name], signal.SIG_DFL)


def _on_terminal():
    # In the child, a session leader already: its stdin, a pseudo-terminal's slave end,
    # becomes its controlling terminal, with the child's group in the foreground.
    _default_actions()
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


def start_driver(kind, bus_name, workdir, log_path, namespace=DEFAULT_NAMESPACE, env=None,
                 terminal=False):
    """
    Start a driver in a process group of its own, as a shell starts a job; return the Popen.

    The signals of the cases have their default actions in it, whatever this process ignores.

    Its output goes to ``log_path`` (``proc.log_path``), which :func:`wait_armed` reads; it
    runs in ``workdir``, where a core dump (SIGQUIT with core dumps on) would land.

    :param terminal: start it in the foreground of a fresh pseudo-terminal instead, as the
        session's leader (as a shell in a terminal window runs a command):
        ``proc.terminal`` is the terminal's master end, which :func:`send` types on and
        closes (:func:`close_terminal` when done).
    """
    env = dict(os.environ if env is None else env)
    # This package first, as ``python -m`` from its checkout finds it.
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(CONFIG.parents[1]),
                                                    env.get('PYTHONPATH')) if p)
    master, slave = os.openpty() if terminal else (None, None)
    try:
        with open(log_path, 'wb') as log:
            proc = subprocess.Popen(
                driver_command(kind, bus_name, workdir, namespace), stdout=log,
                stderr=subprocess.STDOUT, env=env, cwd=workdir,
                stdin=subprocess.DEVNULL if slave is None else slave,
                process_group=None if terminal else 0, start_new_session=terminal,
                preexec_fn=_on_terminal if terminal else _default_actions)
    except BaseException:
        if master is not None:
            os.close(master)
        raise
    finally:
        if slave is not None:
            os.close(slave)
    proc.log_path = Path(log_path)
    proc.kind = kind
    proc.terminal = master
    return proc


def close_terminal(proc):
    """Close ``proc``'s terminal (from :func:`start_driver`), if it has one still open."""
    if getattr(proc, 'terminal', None) is not None:
        os.close(proc.terminal)
        proc.terminal = None


def send(proc, sig, target='process'):
    """
    Send ``sig`` to ``proc``, to its process group, or through its terminal.

    :param target: ``process``, ``group`` or ``terminal``: there SIGHUP hangs the terminal
        up (its master end closed), SIGINT, SIGQUIT and SIGTSTP type the terminal's key for
        it (its ``termios`` settings: Ctrl-C, Ctrl-backslash, Ctrl-Z by default).
    """
    if target == 'group':
        os.killpg(proc.pid, sig)
    elif target == 'terminal':
        if sig == signal.SIGHUP:
            close_terminal(proc)
        else:
            key = {signal.SIGINT: termios.VINTR, signal.SIGQUIT: termios.VQUIT,
                   signal.SIGTSTP: termios.VSUSP}[sig]
            os.write(proc.terminal, termios.tcgetattr(proc.terminal)[6][key])
    else:
        os.kill(proc.pid, sig)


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


def wait_armed(proc, timeout_s=120.0):
    """
    Wait until ``proc`` (from :func:`start_driver`) reports its guardian armed; return its pid.

    The hand is waited for until it is up too (its other nodes built, its executor spinning).

    :raises RuntimeError: when it exits or does not report within ``timeout_s``, with its
        log's tail.
    """
    deadline = time.monotonic() + timeout_s
    wanted = (ARMED_TEXT, UP_TEXT.get(proc.kind, ARMED_TEXT))
    while not all(text in proc.log_path.read_bytes() for text in wanted):
        if proc.poll() is not None or time.monotonic() > deadline:
            tail = proc.log_path.read_bytes()[-3000:].decode(errors='replace')
            raise RuntimeError(f'{proc.args[2]}: no armed guardian (exit {proc.poll()}):\n'
                               f'{tail}')
        time.sleep(0.05)
    guardians = children(proc.pid)
    if len(guardians) != 1:
        raise RuntimeError(f'{proc.args[2]}: expected one guardian child, found {guardians}')
    return guardians[0]


def outputs(bus, kind):
    """Return the chip's outputs as the muscles see them (volts, or duties on the PWM)."""
    return bus.pwm_duties() if kind == 'pwm' else bus.dac_voltages()


def mark(bus, kind):
    """Set every output of the emulated chip above 0, as a driving driver leaves it."""
    setter = bus.set_pwm_duty if kind == 'pwm' else bus.set_dac_voltage
    for channel in range(len(outputs(bus, kind))):
        setter(channel, MARK[kind])


@dataclass(frozen=True)
class Kill:
    """The times of one kill, s: signal to death (the teardown), signal to 0 V, death to 0 V."""

    to_death_s: float
    from_signal_s: float
    from_death_s: float


def kill_and_time(proc, bus, kind, sig=signal.SIGKILL, target='process', limit_s=5.0):
    """
    Send ``sig`` to ``proc``, its whole process group or through its terminal (:func:`send`).

    Then time every output to 0.

    Until the death it looks at the outputs every millisecond (a driver that exits cleanly
    zeroes them itself, before its death), from the death on it busy-polls the sim bus, as a
    probe on the board would watch the pins.

    :return: a :class:`Kill` (``from_death_s`` 0 when the outputs were at 0 before it).
    :raises RuntimeError: when the process does not die within 30 s, or an output is not at
        0 ``limit_s`` after the death.
    """
    pidfd = os.pidfd_open(proc.pid)
    t_zero = None
    try:
        t_signal = time.monotonic()
        send(proc, sig, target)
        while not select.select([pidfd], [], [], 0.001)[0]:
            if t_zero is None and not any(outputs(bus, kind)):
                t_zero = time.monotonic()
            if time.monotonic() > t_signal + 30.0:
                raise RuntimeError(f'{kind}: {signal.Signals(sig).name} did not end the '
                                   'driver')
        t_dead = time.monotonic()
        deadline = t_dead + limit_s
        while t_zero is None and time.monotonic() < deadline:
            if not any(outputs(bus, kind)):
                t_zero = time.monotonic()
    finally:
        os.close(pidfd)
    if t_zero is None or any(outputs(bus, kind)):
        raise RuntimeError(f'{kind}: outputs {outputs(bus, kind)} not at 0 {limit_s:g} s '
                           'after the death')
    proc.wait(5.0)
    return Kill(t_dead - t_signal, t_zero - t_signal, max(t_zero - t_dead, 0.0))


def misses(kill):
    """
    Return what ``kill`` (a :class:`Kill`) missed, one line, or None when it met its bounds.

    The guardian's share (death to 0 V) is judged always, the bound from the signal only when
    the kernel's teardown stayed within :data:`TEARDOWN_WORST_S`.
    """
    if kill.from_death_s > ZERO_FROM_DEATH_S:
        return (f'death to 0 V took {kill.from_death_s * 1e3:.1f} ms '
                f'(> {ZERO_FROM_DEATH_S * 1e3:.0f} ms)')
    if kill.to_death_s <= TEARDOWN_WORST_S and kill.from_signal_s > ZERO_FROM_SIGNAL_S:
        return (f'signal to 0 V took {kill.from_signal_s * 1e3:.1f} ms '
                f'(> {ZERO_FROM_SIGNAL_S * 1e3:.0f} ms) after a '
                f'{kill.to_death_s * 1e3:.1f} ms teardown')
    return None


def describe(kill):
    """Return the three times of ``kill`` as one line, and whether the signal's bound applied."""
    judged = ('' if kill.to_death_s <= TEARDOWN_WORST_S else
              f' (teardown over {TEARDOWN_WORST_S * 1e3:.0f} ms: the bound from the signal '
              'not judged)')
    return (f'signal to death {kill.to_death_s * 1e3:.1f} ms, death to 0 V '
            f'{kill.from_death_s * 1e3:.2f} ms, signal to 0 V '
            f'{kill.from_signal_s * 1e3:.1f} ms{judged}')


def wait_gone(pid, timeout_s=5.0):
    """Return True once process ``pid`` has ended (False after ``timeout_s``)."""
    try:
        pidfd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([pidfd], [], [], timeout_s)[0])
    finally:
        os.close(pidfd)


def kill_once(kind, case, workdir, namespace=DEFAULT_NAMESPACE):
    """Start one ``kind`` driver, arm, mark, kill it by ``case``; return the :class:`Kill`."""
    name, target = case
    with SimBus.for_test(f'guardian_bench_{kind}') as bus:
        proc = start_driver(kind, bus.name, workdir, Path(workdir) / f'{kind}.log', namespace,
                            terminal=target == 'terminal')
        try:
            guardian = wait_armed(proc)
            mark(bus, kind)
            kill = kill_and_time(proc, bus, kind, signal.Signals[name], target)
            if not wait_gone(guardian):
                raise RuntimeError(f'{kind}: the guardian outlived its driver')
            return kill
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            close_terminal(proc)


def summary(kills):
    """Return the medians and worst cases of ``kills`` (a list of :class:`Kill`), in ms."""
    out = {'repeats': len(kills), 'missed': [m for m in map(misses, kills) if m],
           'teardown_over': sum(1 for k in kills if k.to_death_s > TEARDOWN_WORST_S)}
    for field in ('to_death_s', 'from_signal_s', 'from_death_s'):
        values = [getattr(k, field) for k in kills]
        key = field[:-2]
        out[key + '_s'] = values
        out[f'median_{key}_ms'] = 1e3 * statistics.median(values)
        out[f'worst_{key}_ms'] = 1e3 * max(values)
    return out


def run(repeats=20, kinds=KINDS, cases=ALL_CASES, namespace=DEFAULT_NAMESPACE):
    """
    Return ``{(kind, signal, target): summary}`` (see :func:`summary`).

    :param namespace: the hand namespace every driver is started in.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    result = {}
    with tempfile.TemporaryDirectory() as workdir:
        for kind in kinds:
            for case in cases:
                if kind == 'pwm' and case in MORE_CASES:
                    continue
                kills = [kill_once(kind, case, workdir, namespace) for _ in range(repeats)]
                result[(kind, *case)] = summary(kills)
    return result


def format_table(result):
    """Return the figures as a Markdown table."""
    lines = ['| driver | signal | to | kills | signal to death (teardown), median / worst '
             '| death to 0 V, median / worst | signal to 0 V, median / worst | teardown over '
             f'{TEARDOWN_WORST_S * 1e3:.0f} ms | missed |',
             '|---|---|---|---|---|---|---|---|---|']
    for (kind, name, target), r in result.items():
        lines.append(
            f'| {kind} | {name} | {target} | {r["repeats"]} | '
            + ' | '.join(f'{r["median_" + k + "_ms"]:.1f} / {r["worst_" + k + "_ms"]:.1f} ms'
                         for k in ('to_death', 'from_death', 'from_signal'))
            + f' | {r["teardown_over"]} | {len(r["missed"])} |')
    return '\n'.join(lines)


def _case(text):
    name, _, target = text.partition(':')
    case = (name.upper(), target or 'process')
    if case not in ALL_CASES:
        raise argparse.ArgumentTypeError(
            f'{text}: one of ' + ', '.join(f'{n}:{t}' for n, t in ALL_CASES))
    return case


def main(argv=None):
    """Run the benchmark and print its table; exit 1 when a kill missed its bounds."""
    parser = argparse.ArgumentParser(description='Kill each muscle driver by each signal, '
                                     'to it or to its group; time 0 V.')
    parser.add_argument('--repeats', type=int, default=20)
    parser.add_argument('--kind', action='append', choices=KINDS)
    parser.add_argument('--case', action='append', type=_case,
                        help='SIGNAL:process or SIGNAL:group (repeatable; default: all of '
                             + ', '.join(f'{n}:{t}' for n, t in ALL_CASES) + ')')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                        help='the hand namespace the drivers run in')
    parser.add_argument('--json', help='also write the figures here')
    opts = parser.parse_args(argv)
    result = run(opts.repeats, opts.kind or KINDS, opts.case or ALL_CASES,
                 check_namespace(opts.namespace))
    print(format_table(result))
    if opts.json:
        Path(opts.json).write_text(json.dumps({' '.join(k): v for k, v in result.items()},
                                              indent=1), encoding='utf-8')
    for key, r in result.items():
        for text in r['missed']:
            print(f'{" ".join(key)}: {text}')
    return 1 if any(r['missed'] for r in result.values()) else 0


if __name__ == '__main__':
    sys.exit(main())
