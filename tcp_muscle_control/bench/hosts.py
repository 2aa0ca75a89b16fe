"""
Command latency across a link: a planner's publish to the DAC word, on one host and on two.

Two cases in one run, so their ratio compares like with like:

* ``one host``: the composed sim hand and a planner process
  (:mod:`tcp_muscle_control.bench.command_probe`) on this host, DDS on localhost (Fast DDS's
  shared-memory transport between them);
* ``two hosts``: the hand in one network namespace and the planner in another, joined by a
  veth pair, each with its own ``/dev/shm``, ROS's default discovery
  (:mod:`tcp_muscle_control.bench.netns`; needs root, else the case is skipped with the
  reason).

The planner publishes V**2 commands on ``<ns>/thumb/voltage_squared`` (thumb has no
controller in these hands, so the driver writes each command as it arrives) and stamps each
with CLOCK_MONOTONIC just before its publish; the TLV5628 emulator stamps every DAC update
on the same clock (:mod:`tcp_muscle_control.sim.stamp_ring`, in a directory both namespaces
see). A command's latency is the time to the first update of thumb's channel after it; one
with no update before the next command counts as unanswered.
"""

from dataclasses import dataclass
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import uuid

from tcp_muscle_control.bench.netns import default_discovery_env, Hosts, unavailable
from tcp_muscle_control.bench.pipeline import channel_map, latency_stats_ms
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.bench.report import fmt, table
from tcp_muscle_control.sim.sim_bus import DIRECTORY_ENV
from tcp_muscle_control.sim.stamp_ring import dac_stream, StampRing

FINGER = 'thumb'


@dataclass(frozen=True)
class HostsSettings:
    """
    How the cases run.

    :param count: commands per case and round.
    :param rounds: the cases run alternately this many times each (one host, two hosts,
        one host, ...), so a drift of the machine's load falls on both alike.
    :param period_s: time between commands, s.
    :param config: the hand's params file.
    :param log_dir: where the processes' output goes.
    :param timeout_s: how long a case may take at most, s.
    """

    count: int = 100
    rounds: int = 2
    period_s: float = 0.05
    config: str = 'config/hbs2_hand.yaml'
    log_dir: str = 'bench_out/hosts_logs'
    timeout_s: float = 180.0


def match_commands(published_ns, updates_ns):
    """
    Pair each command with the first DAC update after it and before the next command.

    :return: ``(latencies in ms, unanswered count)``.
    """
    updates = sorted(updates_ns)
    latencies, unanswered, j = [], 0, 0
    for i, sent in enumerate(published_ns):
        limit = published_ns[i + 1] if i + 1 < len(published_ns) else None
        while j < len(updates) and updates[j] <= sent:
            j += 1
        if j < len(updates) and (limit is None or updates[j] < limit):
            latencies.append((updates[j] - sent) * 1e-6)
        else:
            unanswered += 1
    return latencies, unanswered


def run_case(name, settings, hosts=None):
    """Run one case; return its row (``skipped`` with the reason when it cannot run)."""
    log_dir = Path(settings.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    bus = f'hosts_{uuid.uuid4().hex[:8]}'
    with tempfile.TemporaryDirectory(prefix='tcpm_hosts_') as shared:
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
        env[DIRECTORY_ENV] = shared
        env.setdefault('ROS_DOMAIN_ID', str(40 + os.getpid() % 50))
        if hosts is None:
            env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOCALHOST_ONLY='1')
        else:
            env = default_discovery_env(env)
        saved = os.environ.get(DIRECTORY_ENV)
        os.environ[DIRECTORY_ENV] = shared
        try:
            ring = StampRing(bus, create=True)
        finally:
            if saved is None:
                os.environ.pop(DIRECTORY_ENV, None)
            else:
                os.environ[DIRECTORY_ENV] = saved
        hand = [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--sim-bus', bus,
                '--fingers', 'index', '--params-file', str(settings.config)]
        probe = [sys.executable, '-m', 'tcp_muscle_control.bench.command_probe', '--finger',
                 FINGER, '--count', str(settings.count), '--period-s', str(settings.period_s)]
        if hosts is not None:
            hand, probe = hosts.command(hosts.a, *hand), hosts.command(hosts.b, *probe)
        slug = name.replace(' ', '_')
        with open(log_dir / f'{slug}_hand.log', 'wb') as log:
            proc = subprocess.Popen(hand, env=env, stdout=log, stderr=subprocess.STDOUT)
            try:
                done = subprocess.run(probe, env=env, capture_output=True, text=True,
                                      timeout=settings.timeout_s)
            finally:
                stop(proc)
        lines = [line for line in done.stdout.splitlines() if line.startswith('{')]
        result = json.loads(lines[-1]) if lines else {'error': done.stderr[-500:]}
        channel = channel_map(settings.config)[FINGER]
        entries, lost = ring.read_since(dac_stream(channel), 0)
        ring.close()
    if 'error' in result:
        return {'case': name, 'error': result['error']}
    latencies, unanswered = match_commands(result['published_ns'], [e[1] for e in entries])
    return {'case': name, 'commands': len(result['published_ns']), 'unanswered': unanswered,
            'lost_stamps': lost, 'latencies_ms': latencies}


def merged(name, results):
    """Return one row of a case from its rounds' results."""
    failed = [r for r in results if 'error' in r]
    if failed:
        return {'case': name, 'error': failed[0]['error']}
    latencies = [v for r in results for v in r['latencies_ms']]
    return {'case': name, 'rounds': len(results),
            **{key: sum(r[key] for r in results)
               for key in ('commands', 'unanswered', 'lost_stamps')},
            **latency_stats_ms(latencies)}


def run_hosts(settings, progress=print):
    """Run both cases, alternately; return the rows and the two-host/one-host ratios."""
    reason = unavailable()
    hosts = None
    if not reason:
        hosts = Hosts()
        reason = hosts.setup()
    results = {'one host': [], 'two hosts': []}
    try:
        for _ in range(settings.rounds):
            results['one host'].append(run_case('one host', settings))
            if not reason:
                results['two hosts'].append(run_case('two hosts', settings, hosts))
    finally:
        if hosts is not None:
            hosts.teardown()
    one = merged('one host', results['one host'])
    two = merged('two hosts', results['two hosts']) if not reason else \
        {'case': 'two hosts', 'skipped': reason}
    rows = [one, two]
    for row in rows:
        progress(f'hosts: {row}')
    ratios = {}
    if 'p50_ms' in one and 'p50_ms' in two:
        ratios = {key: two[key] / one[key] for key in ('p50_ms', 'p99_ms') if one[key] > 0}
    return rows, ratios


def hosts_report(rows, ratios):
    """Return the Markdown report of a run."""
    body = []
    for row in rows:
        if 'skipped' in row or 'error' in row:
            body.append([row['case'], row.get('skipped') or row['error'], '', '', '', ''])
            continue
        body.append([row['case'], str(row['commands']), str(row['unanswered']),
                     fmt(row['p50_ms'], digits=3), fmt(row['p99_ms'], digits=3),
                     fmt(row['max_ms'], digits=3)])
    text = ('Planner publish -> DAC word (V**2 commands on `<ns>/thumb/voltage_squared`, '
            'default QoS), composed sim hand:\n\n'
            + table(['case', 'commands', 'unanswered', 'p50 ms', 'p99 ms', 'max ms'], body))
    if ratios:
        text += ('\n\nTwo hosts over one host, same run: p50 '
                 f'{ratios["p50_ms"]:.2f}x, p99 {ratios.get("p99_ms", float("nan")):.2f}x.')
    return text + '\n'
