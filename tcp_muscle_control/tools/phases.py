"""
The phase report of ``make demo`` and ``make test``: how long each part of the run took.

``scripts/install.sh`` writes the install's phases to ``.venv/.phases``, one
``name<TAB>seconds<TAB>note`` a line: the venv, the locked packages, each interface package
(built, or from the cache) and this package. ``make demo`` runs the demo through this
module, which then prints those phases, the demo's own time and the total; ``make test``
has ``test/conftest.py`` print the same with the suite's time at the end of pytest's
summary. An install older than the make run (nothing to install this time) is shown as such.

    python -m tcp_muscle_control.tools.phases --phases .venv/.phases --since EPOCH_S
        --name demo -- COMMAND...
"""

import argparse
import os
import resource
import signal
import subprocess
import sys
import time


def read_phases(path):
    """Return ``[(name, seconds, note)]`` of a phase file ([] when there is none)."""
    try:
        with open(path) as lines:
            rows = [line.rstrip('\n').split('\t') for line in lines if line.strip()]
    except OSError:
        return []
    return [(row[0], float(row[1]), row[2] if len(row) > 2 else '')
            for row in rows if len(row) >= 2]


def report(phases_path, since_s, name, seconds, note=''):
    """
    Return the report's lines.

    :param phases_path: the install's phase file.
    :param since_s: when the make run started (epoch seconds): an install written before it
        was not part of this run.
    :param name: the run's own phase (``demo``, ``suite``); ``seconds`` its wall time.
    """
    phases = read_phases(phases_path)
    try:
        fresh = os.stat(phases_path).st_mtime >= since_s
    except OSError:
        fresh = False
    lines = ['phase report (wall time)']
    total = seconds
    if not phases:
        lines.append('  install       (no phase record)')
    elif not fresh:
        lines.append('  install       up to date: nothing installed this run; the last '
                     'install took ' + ', '.join(f'{p} {s:.1f} s' for p, s, _ in phases))
    else:
        for phase, secs, phase_note in phases:
            lines.append(f'  {phase:<13} {secs:7.1f} s  {phase_note}')
            total += secs
    lines.append(f'  {name:<13} {seconds:7.1f} s  {note}'.rstrip())
    lines.append(f'  {"total":<13} {total:7.1f} s')
    return lines


def main(argv=None):
    """Run a command, then print the phase report; exit with the command's status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--phases', required=True, help="the install's phase file")
    parser.add_argument('--since', type=float, required=True,
                        help='start of the make run, epoch seconds')
    parser.add_argument('--name', default='run', help="the command's phase name")
    parser.add_argument('command', nargs='+', help='the command (after --)')
    args = parser.parse_args(argv)
    start = time.monotonic()
    child = subprocess.Popen(args.command)
    # Ctrl-C reaches the command (same process group), which stops itself as it does alone;
    # this process only waits for it (the child started with the default handler).
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        status = child.wait()
    finally:
        signal.signal(signal.SIGINT, previous)
    seconds = time.monotonic() - start
    # The command and the processes it waited for (the demo's hand and recorder): its CPU
    # against its wall time shows how much of the wall time the machine's load took.
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    print('\n'.join(report(args.phases, args.since, args.name, seconds,
                           f'exit status {status}; CPU {used.ru_utime + used.ru_stime:.1f} s '
                           f'(load average {os.getloadavg()[0]:.1f})')))
    return status


if __name__ == '__main__':
    sys.exit(main())
