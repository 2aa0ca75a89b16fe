"""
Start-up and steady state at a quarter of a core, against a full one, in one run.

``make bench-startup`` runs this after :mod:`~tcp_muscle_control.bench.startup`
(doc/performance.md, "Start-up at a quarter of a core"). Each process under test joins a
cgroup of its own before it execs (:mod:`~tcp_muscle_control.bench.cpu_quota`): one with
the quota of a quarter of one core (2.5 ms per 10 ms, systemd ``CPUQuota=25%``) and one
without a limit, the same accounting for both. The measuring subscribers stay in this
process, outside the groups, as a planner's process would be.

* **hand**: from the exec of the composed ``hand`` (sim backend) to the first
  ``<ns>/index/force`` sample at a subscriber that was already waiting: wall time, and the
  CPU seconds the group (the hand and its output guardian) had used then, the figure that
  does not depend on the machine's other load; and per phase, the hand's CPU seconds and
  wall time at each of its start-up log lines (:data:`HAND_PHASES`).
* **respawn**: a ``dac_driver`` that was driving ``index`` at 1 V**2 is SIGKILLed (its
  guardian writes 0 V), and a new one is started in the group, as launch's ``respawn``
  does: the wall time and the group's CPU from its exec to its first word to the chip (the
  first write of the new driver or its guardian), read from the sim bus, and
  the largest output voltage the bus showed from the death to that word (0 V: the guardians
  held the outputs); and the wall time to its first word that applies index's command, which
  is published every 0.2 s throughout by a process on the package's DDS profile, as its
  controller's would be (discovery included). Both entries of :data:`DRIVER_ENTRIES`,
  alternating: the executable, which zeroes its chip before it imports rclpy, and the node
  module alone, whose first word waits for rclpy.
* **steady**: the composed hand at its shipped 0.2 s control period with index at 80 mN,
  through :func:`~tcp_muscle_control.bench.pipeline.run_case`: samples/s, the p99 deviation
  of the sample intervals from the period, and the latency from each ADC sample to its DAC
  word (p50/p99), from the emulators' timestamps.
* **imports**: the ten imports of the hand's start that took longest (``python -X
  importtime``, at a full core, outside the groups, the median of three starts; wall time,
  so it moves with the machine's load), and the CPU seconds of the imports alone and of the
  floor (rclpy, the force message, one node: section 3's floor process).
* **drivers**: each process of the launch file alone, at a full core: the CPU seconds to
  import its module, and to its start-up log line; the difference is rclpy, the DDS
  participant, the node and its chip.

The machine's CPU reference (:func:`cpu_reference_s`, the timeit line of
doc/performance.md, section 8) is reported with the figures: CPU seconds scale with it to another
machine, wall times at a quota are about the CPU seconds over the share.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import timeit

from tcp_muscle_control.bench.cpu_quota import core_share, CpuGroup, QUARTER_CORE, unavailable
from tcp_muscle_control.bench.pipeline import (channel_map, PipelineCase, PipelineSettings,
                                               run_case)
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.bench.report import fmt, table
from tcp_muscle_control.bench.startup import (_bus_name, _FirstSample, _spin_until,
                                              LAUNCH_PROCESSES, process_cpu_s, StartupBench,
                                              TRY_TIMEOUT_S)
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.dds_profile import package_file
from tcp_muscle_control.sim.sim_bus import SimBus

#: The hand's start-up phases: (name, text of the log line that ends it, how many).
HAND_PHASES = (
    ('interpreter, imports, rclpy, DDS participant, DAC driver: its first word',
     'channels at code 0; channels', 1),
    ('guardian armed', 'output guardian armed', 1),
    ('muscle simulator', 'simulating', 1),
    ('load-cell driver', 'sampling', 1),
    ('five force controllers', ': controller ', len(FINGERS)),
    ('action servers, wiring, control loop: hand up', 'hand up in', 1),
)
#: The cases: (label, quota).
CASES = (('full core', None), ('quarter core', QUARTER_CORE))
#: How a respawned DAC driver is started: (label, module). The executable (launch's and
#: systemd's) writes its chip's zeros before it imports rclpy; the node module alone, as
#: before, after rclpy, the participant and the node (its guardian's proving write first).
DRIVER_ENTRIES = (('dac_driver executable (0 V before rclpy)',
                   'tcp_muscle_control.nodes.dac_driver_entry'),
                  ('node module alone (rclpy first)', 'tcp_muscle_control.nodes.dac_driver'))
#: How often the respawn case reads the sim bus, s.
POLL_S = 0.001
#: How often the respawn case publishes index's command, s (its controller's period).
COMMAND_PERIOD_S = 0.2

#: Index's controller in the respawn case: 1 V**2 every period, on the package's profile.
_COMMANDER = '''
import sys, rclpy
from rclpy.node import Node
from std_msgs.msg import Float64
from tcp_muscle_control.nodes import dds_profile
dds_profile.prepare()
rclpy.init()
node = Node('respawn_commander')
pub = node.create_publisher(Float64, sys.argv[1], 10)
node.create_timer(float(sys.argv[2]), lambda: pub.publish(Float64(data=1.0)))
try:
    rclpy.spin(node)
except Exception:
    pass
'''

_IMPORTS = ('import time\n'
            'import tcp_muscle_control.nodes.hand\n'
            'import tcp_muscle_control.nodes.dac_driver\n'
            'import tcp_muscle_control.nodes.muscle_sim\n'
            'import tcp_muscle_control.nodes.load_cell_driver\n'
            'import tcp_muscle_control.nodes.force_controller\n'
            'import tcp_muscle_control.nodes.gripper_actions\n'
            'import tcp_muscle_control.nodes.control_loop\n'
            'print(time.process_time(), flush=True)\n')


def cpu_reference_s(repeat=3):
    """Return the machine's CPU reference: the best of ``repeat`` runs of the timeit line."""
    return min(timeit.repeat('for i in range(10**7): s+=i', 's=0', number=1, repeat=repeat))


def parse_importtime(text, top=10):
    """
    Return the ``top`` imports of ``python -X importtime`` output by their own time.

    :param top: how many (None: all).
    :return: ``[(module, self_ms, cumulative_ms)]``, longest first.
    """
    rows = []
    for line in text.splitlines():
        if not line.startswith('import time:'):
            continue
        parts = line[len('import time:'):].split('|')
        if len(parts) != 3 or not parts[0].strip().isdigit():
            continue
        rows.append((parts[2].strip(), int(parts[0]) / 1e3, int(parts[1]) / 1e3))
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def median_imports(texts, top=10):
    """
    Return the ``top`` imports over several ``-X importtime`` outputs, by their median.

    A module's median is over the runs that imported it: one run's stall does not rank it.

    :return: ``[(module, self_ms, cumulative_ms)]``, longest first.
    """
    runs = {}
    for text in texts:
        for module, own, cumulative in parse_importtime(text, None):
            runs.setdefault(module, []).append((own, cumulative))
    rows = [(m, statistics.median(o for o, _ in v), statistics.median(c for _, c in v))
            for m, v in runs.items()]
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def _median(values):
    ok = [v for v in values if v is not None]
    return statistics.median(ok) if ok else None


class _Lines:
    """Reads a process's output; stamps each line with the wall time and the process's CPU."""

    def __init__(self, proc, t0):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(proc, t0), daemon=True)
        self._thread.start()

    def _read(self, proc, t0):
        for line in proc.stdout:
            try:
                cpu = process_cpu_s(proc.pid)
            except (OSError, IndexError):
                cpu = None
            self.lines.append((time.monotonic() - t0, cpu, line))

    def join(self, timeout_s=5.0):
        self._thread.join(timeout_s)

    def phases(self):
        """Return ``[(phase, wall_s, cpu_s)]`` of :data:`HAND_PHASES` (None: not seen)."""
        out = []
        for name, marker, count in HAND_PHASES:
            seen = [(w, c) for w, c, line in self.lines if marker in line]
            w, c = seen[count - 1] if len(seen) >= count else (None, None)
            out.append((name, w, c))
        return out


class QuotaBench:
    """
    The quota cases, on a :class:`~tcp_muscle_control.bench.startup.StartupBench`'s node.

    :param bench: the start-up benchmark (its node subscribes, its env starts the hand).
    """

    def __init__(self, bench):
        self.bench = bench
        self._count = 0

    def _group(self, tag, quota):
        self._count += 1
        return CpuGroup(f'tcp_muscle_{tag}_{os.getpid()}_{self._count}', quota)

    def hand_once(self, quota):
        """Return one hand start in a group of ``quota``: wall, CPU and phases."""
        bench = self.bench
        namespace = bench._namespace('quota')
        first = _FirstSample(bench.node, f'{namespace}/index/force')
        bench.executor.spin_once(timeout_sec=0.05)
        group = self._group('hand', quota)
        t0 = time.monotonic()
        proc = subprocess.Popen(bench.hand_command(namespace), env=bench.env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                preexec_fn=group.preexec)
        lines = _Lines(proc, t0)
        try:
            got = _spin_until(bench.executor, lambda: first.at is not None,
                              TRY_TIMEOUT_S / (core_share(quota) or 1.0))
            row = {'wall_s': first.at - t0 if got else None,
                   'group_cpu_s': group.cpu_s() if got else None,
                   'hand_cpu_s': process_cpu_s(proc.pid) if got else None,
                   'throttled': group.throttled()}
            return row, lines
        finally:
            stop(proc)
            lines.join()
            proc.stdout.close()
            bench.node.destroy_subscription(first.sub)
            SimBus.unlink(_bus_name(namespace))
            group.close()

    def hand(self, tries):
        """Return ``{case: {'tries': [...], 'phases': [...]}}`` for both cases, alternating."""
        out = {label: {'tries': [], 'phase_runs': []} for label, _ in CASES}
        for _ in range(tries):
            for label, quota in CASES:
                row, lines = self.hand_once(quota)
                out[label]['tries'].append(row)
                out[label]['phase_runs'].append(lines.phases())
        for label in out:
            runs = out[label].pop('phase_runs')
            out[label]['phases'] = [
                (name, _median([r[i][1] for r in runs]), _median([r[i][2] for r in runs]))
                for i, (name, _, _) in enumerate(HAND_PHASES)]
            for key in ('wall_s', 'group_cpu_s', 'hand_cpu_s'):
                out[label][key] = _median([t[key] for t in out[label]['tries']])
        return out

    def _driver_command(self, namespace, bus, module=DRIVER_ENTRIES[0][1]):
        return [sys.executable, '-m', module, '--ros-args',
                '--params-file', self.bench.config, '-r', f'__ns:={namespace}',
                '-p', f'sim_bus:={bus}']

    def respawn_once(self, quota, module=DRIVER_ENTRIES[0][1]):
        """
        Kill a DAC driver that drives index, start a new one (``module``) in a group of ``quota``.

        Index's command is published every :data:`COMMAND_PERIOD_S` throughout by a process
        on the package's DDS profile, as its controller's would be.

        :return: ``{'wall_s'`` (exec to the first word), ``'group_cpu_s'`` (then),
            ``'commanded_s'`` (exec to the first word that applies the command),
            ``'held_max_v'`` (the largest output from the death to the first word),
            ``'killed_at_v'}``, or ``{'error'}``.
        """
        bench = self.bench
        namespace = bench._namespace('respawn')
        bus_name = _bus_name(namespace)
        bus = SimBus(bus_name, create=True)
        channel = channel_map(bench.config)['index']
        # Index's controller: a process of its own on the package's DDS profile.
        controller = subprocess.Popen(
            [sys.executable, '-c', _COMMANDER, f'{namespace}/index/voltage_squared',
             str(COMMAND_PERIOD_S)], env=bench.env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        old = subprocess.Popen(self._driver_command(namespace, bus_name), env=bench.env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        new = group = None
        try:
            # The old driver applies 1 V**2 to index: a grasp in progress.
            deadline = time.monotonic() + TRY_TIMEOUT_S
            while bus.dac_voltage(channel) == 0.0 and time.monotonic() < deadline:
                time.sleep(POLL_S)
            if bus.dac_voltage(channel) == 0.0:
                return {'error': 'the first driver never drove index'}
            killed_at_v = bus.dac_voltage(channel)
            old.send_signal(signal.SIGKILL)
            old.wait()
            # Its guardian writes the safe state at the death.
            deadline = time.monotonic() + TRY_TIMEOUT_S
            while bus.dac_voltage(channel) != 0.0 and time.monotonic() < deadline:
                time.sleep(POLL_S)
            writes0 = bus.dac_writes(channel)
            group = self._group('respawn', quota)
            t0 = time.monotonic()
            new = subprocess.Popen(self._driver_command(namespace, bus_name, module),
                                   env=bench.env,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   preexec_fn=group.preexec)
            row = {'held_max_v': 0.0, 'killed_at_v': killed_at_v}
            deadline = t0 + TRY_TIMEOUT_S / (core_share(quota) or 1.0)
            while 'commanded_s' not in row:
                now = time.monotonic()
                if 'wall_s' not in row:
                    row['held_max_v'] = max(row['held_max_v'],
                                            max(abs(v) for v in bus.dac_voltages()))
                    if bus.dac_writes(channel) > writes0:
                        row['group_cpu_s'] = group.cpu_s()
                        row['wall_s'] = bus.dac_write_times()[channel] - t0
                elif bus.dac_voltage(channel) > 0.0:
                    row['commanded_s'] = bus.dac_write_times()[channel] - t0
                    row['commanded_cpu_s'] = group.cpu_s()
                if now > deadline or new.poll() is not None:
                    return dict(row, error='the new driver wrote no word' if 'wall_s' not in row
                                else 'the new driver applied no command')
                time.sleep(POLL_S)
            return row
        finally:
            for proc in (old, new, controller):
                if proc is not None:
                    stop(proc)
            bus.close()
            SimBus.unlink(bus_name)
            if group is not None:
                group.close()

    def respawn(self, tries, entries=DRIVER_ENTRIES):
        """
        Return ``{entry: {case: {'tries', 'wall_s', 'group_cpu_s', 'commanded_s', ...}}}``.

        Every entry and case in turn, ``tries`` rounds.
        """
        out = {name: {label: {'tries': []} for label, _ in CASES} for name, _ in entries}
        for _ in range(tries):
            for name, module in entries:
                for label, quota in CASES:
                    out[name][label]['tries'].append(self.respawn_once(quota, module))
        for entry in (e for cases in out.values() for e in cases.values()):
            ok = [t for t in entry['tries'] if 'error' not in t]
            entry['failed'] = len(entry['tries']) - len(ok)
            for key in ('wall_s', 'group_cpu_s', 'commanded_s', 'commanded_cpu_s'):
                entry[key] = _median([t[key] for t in ok])
            entry['held_max_v'] = max((t['held_max_v'] for t in ok), default=None)
        return out

    def steady(self, duration_s=20.0):
        """Return ``{case: row}`` of the composed hand at 0.2 s, index at 80 mN."""
        out = {}
        case = PipelineCase('hand', FINGERS, 10, sample_period_s=0.2)
        for label, quota in CASES:
            group = self._group('steady', quota)
            log_dir = tempfile.mkdtemp(prefix='startup_quota_steady')
            try:
                settings = PipelineSettings(duration_s=duration_s, config=self.bench.config,
                                            setpoint_n=0.08, log_dir=log_dir,
                                            namespace=self.bench._namespace('steady'),
                                            preexec_fn=group.preexec)
                row = run_case(case, settings)
                row['group_cpu_s'] = group.cpu_s()
                row['throttled'] = group.throttled()
                out[label] = row
            finally:
                group.close()
        return out


def _importtime_once(bench):
    """Return the ``-X importtime`` output of one hand start, to its first sample."""
    namespace = bench._namespace('imports')
    first = _FirstSample(bench.node, f'{namespace}/index/force')
    bench.executor.spin_once(timeout_sec=0.05)
    command = bench.hand_command(namespace)
    with tempfile.TemporaryFile(mode='w+') as err:
        proc = subprocess.Popen(command[:1] + ['-X', 'importtime'] + command[1:],
                                env=bench.env, stdout=subprocess.DEVNULL, stderr=err, text=True)
        try:
            _spin_until(bench.executor, lambda: first.at is not None, TRY_TIMEOUT_S)
        finally:
            stop(proc)
            bench.node.destroy_subscription(first.sub)
            SimBus.unlink(_bus_name(namespace))
        err.seek(0)
        return err.read()


def imports(bench, top=10, runs=3):
    """Return the top imports of a hand start, and the CPU of the imports and the floor."""
    out = {'top': median_imports([_importtime_once(bench) for _ in range(runs)], top)}
    runs = [subprocess.run([sys.executable, '-c', _IMPORTS], env=bench.env, text=True,
                           capture_output=True) for _ in range(3)]
    out['imports_cpu_s'] = _median([float(r.stdout.split()[-1]) for r in runs
                                    if r.returncode == 0 and r.stdout.split()])
    floor = [bench.cpu_to_ready_once() for _ in range(3)]
    out['floor_cpu_s'] = _median(floor)
    return out


def _import_cpu_s(bench, module):
    """Return the CPU seconds of a process that imports ``module`` and exits (None: failed)."""
    code = f'import time\nimport {module}\nprint(time.process_time(), flush=True)\n'
    result = subprocess.run([sys.executable, '-c', code], env=bench.env, text=True,
                            capture_output=True)
    words = result.stdout.split()
    return float(words[-1]) if result.returncode == 0 and words else None


def driver_phases(bench, tries=3):
    """
    Return ``{executable: {'imports_cpu_s', 'ready_cpu_s'}}`` of each launch-file process.

    Its CPU to import its module (the interpreter's start included), and to its start-up
    log line (:meth:`~tcp_muscle_control.bench.startup.StartupBench.cpu_to_ready_once`:
    rclpy, the DDS participant, the node and its chip), medians of ``tries``, at a full core.
    """
    out = {}
    for name, _, _ in LAUNCH_PROCESSES:
        module = f'tcp_muscle_control.nodes.{name}'
        out[name] = {
            'imports_cpu_s': _median([_import_cpu_s(bench, module) for _ in range(tries)]),
            'ready_cpu_s': _median([bench.cpu_to_ready_once(name) for _ in range(tries)])}
    return out


#: What :func:`run` measures unless told otherwise.
PARTS = ('imports', 'hand', 'respawn', 'steady')


def run(bench, tries=5, respawn_tries=5, steady_s=20.0, parts=PARTS):
    """
    Run every quota case; return the result, or ``{'skipped': reason}`` without a group.

    :param bench: a :class:`~tcp_muscle_control.bench.startup.StartupBench`.
    :param parts: which of :data:`PARTS` to measure.
    """
    result = {'reference_s': cpu_reference_s(), 'load_average_1min': os.getloadavg()[0]}
    if 'imports' in parts:
        result.update(imports=imports(bench), drivers=driver_phases(bench))
    reason = unavailable()
    if reason is not None:
        result['skipped'] = reason
        return result
    quota = QuotaBench(bench)
    if 'hand' in parts:
        result['hand'] = quota.hand(tries)
    if 'respawn' in parts:
        result['respawn'] = quota.respawn(respawn_tries)
    if steady_s and 'steady' in parts:
        result['steady'] = quota.steady(steady_s)
    result['load_average_1min_end'] = os.getloadavg()[0]
    return result


def _s(value):
    return fmt(value, digits=2)


def format_report(result):
    """Return the quota cases as Markdown tables."""
    out = [f'CPU reference (timeit line): {result["reference_s"]:.3f} s; load average '
           f'{result["load_average_1min"]:.1f} at the start.']
    imp = result.get('imports')
    if imp:
        out += ['', "Imports of the hand's node modules alone: "
                f"{_s(imp['imports_cpu_s'])} CPU s; the floor process (rclpy, WrenchStamped, "
                f'one node): {_s(imp["floor_cpu_s"])} CPU s.',
                '', "Top ten imports of the hand's start (`-X importtime`, full core, wall ms, "
                'medians of 3 starts):', '',
                table(['module', 'self, ms', 'cumulative, ms'],
                      [[m, f'{s:.1f}', f'{c:.1f}'] for m, s, c in imp['top']])]
    drivers = result.get('drivers', {})
    if drivers:
        out += ['', 'Each process of the launch file alone, full core (CPU s, medians):', '',
                table(['process', 'imports (interpreter included)', 'to its start-up line',
                       'rclpy, participant, node'],
                      [[name, _s(d['imports_cpu_s']), _s(d['ready_cpu_s']),
                        _s(None if None in (d['imports_cpu_s'], d['ready_cpu_s'])
                           else d['ready_cpu_s'] - d['imports_cpu_s'])]
                       for name, d in drivers.items()])]
    if 'skipped' in result:
        out += ['', f'Quarter-core cases skipped: {result["skipped"]}.']
        return '\n'.join(out)
    hand, respawn = result.get('hand', {}), result.get('respawn', {})
    labels = [label for label, _ in CASES]
    rows = []
    if hand:
        rows += [['hand: exec to first force sample, wall s'] + [
                     _s(hand[c]['wall_s']) for c in labels],
                 ['hand: CPU s then (hand and guardian)'] + [
                     _s(hand[c]['group_cpu_s']) for c in labels],
                 ['hand: CPU s then (hand process)'] + [
                     _s(hand[c]['hand_cpu_s']) for c in labels]]
    for name, cases in respawn.items():
        rows += [[f'respawned DAC driver, {name}: exec to first word, wall s'] + [
                     _s(cases[c]['wall_s']) for c in labels],
                 ['  CPU s then (driver and guardian)'] + [
                     _s(cases[c]['group_cpu_s']) for c in labels],
                 ['  exec to the first commanded word, wall s'] + [
                     _s(cases[c]['commanded_s']) for c in labels],
                 ['  CPU s then'] + [_s(cases[c]['commanded_cpu_s']) for c in labels],
                 ['  largest output from the death to the first word, V'] + [
                     fmt(cases[c]['held_max_v'], digits=3) for c in labels]]
    steady = result.get('steady', {})
    if steady:
        def cell(c, get):
            row = steady.get(c, {})
            if 'error' in row:
                return row['error']
            try:
                return get(row)
            except (KeyError, TypeError):
                return '-'
        rows += [['steady: samples/s'] + [cell(c, lambda r: f'{r["samples_per_s_per_finger"]:.2f}')
                                          for c in labels],
                 ['steady: sample interval, p99 deviation from 0.2 s, ms'] + [
                     cell(c, lambda r: f'{r["jitter"]["p99_abs_dev_ms"]:.2f}') for c in labels],
                 ['steady: ADC sample to DAC word, p50 ms'] + [
                     cell(c, lambda r: f'{r["latency"]["p50_ms"]:.2f}') for c in labels],
                 ['steady: ADC sample to DAC word, p99 ms'] + [
                     cell(c, lambda r: f'{r["latency"]["p99_ms"]:.2f}') for c in labels],
                 ['steady: CPU, % of one core'] + [
                     cell(c, lambda r: f'{r["cpu"]["total_percent"]:.1f}') for c in labels]]
    counts = ([f"{len(hand[labels[0]]['tries'])} hand starts"] if hand else []) + [
        f"{len(cases[labels[0]]['tries'])} respawns ({name})" for name, cases in respawn.items()]
    out += ['', f'Medians of {" and ".join(counts)} per case, alternating:', '',
            table(['figure'] + labels, rows)]
    if hand:
        phase_rows = []
        for i, (name, _, _) in enumerate(HAND_PHASES):
            cells = [name]
            for c in labels:
                _, wall, cpu = hand[c]['phases'][i]
                cells += [_s(cpu), _s(wall)]
            phase_rows.append(cells)
        heads = ['hand phase (ends at its log line)']
        for c in labels:
            heads += [f'{c}: CPU s', f'{c}: wall s']
        out += ['', "The hand's own CPU and the wall time at each start-up log line (medians):",
                '', table(heads, phase_rows)]
    failed = {(name, c): cases[c]['failed'] for name, cases in respawn.items() for c in labels
              if cases[c]['failed']}
    if failed:
        out += ['', f'Respawns without a first word: {failed}.']
    out += ['', f'Load average at the end: {result["load_average_1min_end"]:.1f}.']
    return '\n'.join(out)


def main(argv=None):
    """``python -m tcp_muscle_control.bench.startup_quota [--tries N] [--json F]``."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--tries', type=int, default=5,
                        help='hand starts per case, full and quarter core alternating')
    parser.add_argument('--respawn-tries', type=int, default=5,
                        help='DAC driver respawns per case')
    parser.add_argument('--steady-s', type=float, default=20.0,
                        help='steady-state window per case, s (0: none)')
    parser.add_argument('--config', default=str(package_file('hbs2_hand.yaml')))
    parser.add_argument('--json', help='also write the figures here')
    parser.add_argument('--parts', nargs='+', choices=PARTS, default=list(PARTS),
                        help='what to measure (default: all)')
    opts = parser.parse_args(argv)
    bench = StartupBench(opts.config)
    try:
        result = run(bench, opts.tries, opts.respawn_tries, opts.steady_s, opts.parts)
    finally:
        bench.close()
    print(format_report(result))
    if opts.json:
        Path(opts.json).write_text(json.dumps(result, indent=1, default=str),
                                   encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
