"""
The recorder's CPU before and after the crash-safe checkpoints, in one run (doc/bags.md).

    python test/bench_recorder.py [--seconds 20] [--before REV] [--keep]

For each load (the hand at the config's defaults, then 5 fingers at 80 samples/s) the
composed simulated hand runs and four ``record`` processes record it side by side: the
package as it was before the checkpoints (``--before``, default the commit before
``bag/salvage.py`` was added, extracted with ``git archive``) and as it is now, each in MCAP
and sqlite3. Each recorder's CPU (user + system, from ``/proc/<pid>/stat``) is taken over
the same ``--seconds`` after every recorder is up; the messages each bag received in that
window, per second, show they recorded the same stream, and the index finger's force
samples per second show the rate the hand kept (a loaded machine does not keep 80
samples/s). Not part of ``make test``: it takes about a minute and a half.
"""

import argparse
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
sys.path.insert(0, str(REPO))

from tcp_muscle_control.bag.storage import BagReader  # noqa: E402
from tcp_muscle_control.bench.pipeline import overlay_params, PipelineCase  # noqa: E402
from tcp_muscle_control.hand_names import FINGERS  # noqa: E402
from tcp_muscle_control.sim.sim_bus import SimBus  # noqa: E402

TICKS = os.sysconf('SC_CLK_TCK')


def cpu_s(pid):
    """Return a process's user + system CPU time, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def before_tree(rev, into):
    """Extract the package at ``rev`` into ``into``; return ``into``."""
    if rev is None:
        added = subprocess.run(
            ['git', 'log', '--diff-filter=A', '--format=%H', '--',
             'tcp_muscle_control/bag/salvage.py'], cwd=REPO, capture_output=True, text=True,
            check=True).stdout.split()
        rev = f'{added[-1]}^'
    archive = subprocess.run(['git', 'archive', rev, 'tcp_muscle_control'], cwd=REPO,
                             capture_output=True, check=True).stdout
    into.mkdir(parents=True)
    subprocess.run(['tar', '-x', '-C', str(into)], input=archive, check=True)
    return into, rev


def run_load(name, case, seconds, before_dir, work, env):
    """Record the hand (at ``case``'s rate, or the config's for None) with all four."""
    bus = f'bench_rec_{os.getpid()}_{name}'
    hand_args = ['--params-file', str(CONFIG), '--sim-bus', bus]
    if case is not None:
        path = work / f'{name}.yaml'
        path.write_text(yaml.safe_dump(overlay_params(case, bus), sort_keys=False))
        hand_args = ['--params-file', str(CONFIG), '--sim-bus', bus, '--ros-args',
                     '--params-file', str(path)]
    logs = []

    def start(args, cwd, tag):
        log = open(work / f'{name}_{tag}.log', 'w')
        logs.append(log)
        return subprocess.Popen([sys.executable, '-m', *args], cwd=str(cwd), env=env,
                                stdout=log, stderr=subprocess.STDOUT)

    hand = start(['tcp_muscle_control.nodes.hand', *hand_args], REPO, 'hand')
    recorders = {}
    try:
        deadline = time.monotonic() + 180.0
        while 'hand up in' not in (work / f'{name}_hand.log').read_text():
            if time.monotonic() > deadline or hand.poll() is not None:
                raise SystemExit('the hand did not start')
            time.sleep(0.2)
        for variant, cwd in (('before', before_dir), ('after', REPO)):
            for storage in ('mcap', 'sqlite3'):
                bag = work / f'{name}_{variant}_{storage}'
                recorders[variant, storage] = (bag, start(
                    ['tcp_muscle_control.tools.record', '-o', str(bag), '-s', storage],
                    cwd, f'record_{variant}_{storage}'))
        # Every recorder up (a loaded machine takes long), then its parameter snapshot taken.
        deadline = time.monotonic() + 180.0
        while not all('recording' in (work / f'{name}_record_{v}_{s}.log').read_text()
                      for v, s in recorders):
            if time.monotonic() > deadline:
                raise SystemExit('the recorders did not start')
            time.sleep(0.2)
        time.sleep(4.0)
        first = {key: cpu_s(proc.pid) for key, (_, proc) in recorders.items()}
        window = [time.time_ns()]
        time.sleep(seconds)
        used = {key: cpu_s(proc.pid) - first[key] for key, (_, proc) in recorders.items()}
        window.append(time.time_ns())
    finally:
        for _, proc in recorders.values():
            proc.send_signal(signal.SIGINT)
        for _, proc in recorders.values():
            proc.wait(60)
        hand.send_signal(signal.SIGINT)
        hand.wait(30)
        SimBus.unlink(bus)
        for log in logs:
            log.close()
    rows = []
    for (variant, storage), (bag, _) in recorders.items():
        # What each recorder received in the CPU window (its receive stamps), not since its
        # start: a recorder started later under load discovers some publishers later.
        count = samples = 0
        with BagReader(bag, warn=False) as reader:
            for item in reader.messages():
                if window[0] <= item.timestamp_ns < window[1]:
                    count += 1
                    samples += item.topic == '/hand/index/force'
        rows.append((name, variant, storage, 100.0 * used[variant, storage] / seconds,
                     count / seconds, samples / seconds))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--before', default=None, metavar='REV')
    parser.add_argument('--keep', action='store_true', help='keep the bags and logs')
    opts = parser.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOCALHOST_ONLY='1',
               PYTHONUNBUFFERED='1')
    work = Path(tempfile.mkdtemp(prefix='bench_recorder_'))
    try:
        before_dir, rev = before_tree(opts.before, work / 'before')
        rows = []
        for name, case in (('defaults', None),
                           ('fast', PipelineCase('hand', FINGERS, 80, 'single'))):
            rows += run_load(name, case, opts.seconds, before_dir, work, env)
        print(f'recorder CPU over {opts.seconds:g} s, before = {rev}')
        print('| load | recorder | storage | CPU % of a core | messages/s | index samples/s |')
        print('| --- | --- | --- | --- | --- | --- |')
        for name, variant, storage, pct, rate, samples in rows:
            label = 'defaults' if name == 'defaults' else '5 fingers x 80 samples/s'
            print(f'| {label} | {variant} | {storage} | {pct:.1f} | {rate:.0f} | '
                  f'{samples:.1f} |')
    finally:
        if opts.keep:
            print(f'bags and logs in {work}')
        else:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
