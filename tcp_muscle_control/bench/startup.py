"""
Start-up and discovery times of the hand, against a plain rclpy publisher in the same run.

Three figures, each over ``tries`` tries (doc/performance.md, "Start-up and discovery"):

* **start**: from the start of a hand process (the composed ``hand``, or the launch file
  under the real ``launch_ros`` when it can be imported, see
  :mod:`~tcp_muscle_control.bench.launch_prefix`) to the first ``<ns>/index/force`` sample
  at a subscriber that was already waiting; a fresh namespace and sim bus per try, the
  process stopped after;
* **start_plain**: the same for the plain rclpy publisher process below, alternating with
  the composed hand's tries: what discovery alone costs a process that starts while its
  subscriber waits;
* **start_profiled**: the composed hand's start again, the waiting subscriber in a process
  of its own on the package's Fast DDS profile (a planner that opts in to it);
* **join**: on a hand that is up, from a new subscriber's creation (a new rclpy Context, so a
  new DDS participant, as a planner process would be) to its first sample;
* **join_plain**: the same for a plain rclpy publisher process of the same message type and
  rate (5 Hz) with rmw's defaults, measured in the same run, alternating with **join**.

The subscribers run in this process without the package's Fast DDS profile (a planner's
process has its own settings); the hand's processes use theirs unless ``profile`` is False,
which gives them an empty profile file instead (Fast DDS's defaults), for the comparison.
"""

import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from geometry_msgs.msg import WrenchStamped
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from tcp_muscle_control.bench.launch_prefix import LAUNCH_FILE, make_prefix, REPO, RUNNER
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.nodes.dds_profile import DDS_PROFILE_ENV, package_file, PROFILE_NAME
from tcp_muscle_control.sim.sim_bus import SimBus

#: How long one try may take before it counts as a failure, s.
TRY_TIMEOUT_S = 20.0

_EMPTY_PROFILE = ('<?xml version="1.0" encoding="UTF-8" ?>\n<dds xmlns="http://www.eprosima.'
                  'com/XMLSchemas/fastRTPS_Profiles"><profiles/></dds>\n')

_PLAIN_PUBLISHER = '''
import sys, rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = Node('plain_publisher', namespace=sys.argv[1])
pub = node.create_publisher(WrenchStamped, 'index/force', qos_profile_sensor_data)
node.create_timer(0.2, lambda: pub.publish(WrenchStamped()))
try:
    rclpy.spin(node)
except Exception:
    pass
'''


_PROFILED_SUBSCRIBER = '''
import sys, time, rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = Node('startup_subscriber')
got = []
node.create_subscription(WrenchStamped, sys.argv[1],
                         lambda m: got or got.append(time.monotonic()), qos_profile_sensor_data)
print('ready', flush=True)
deadline = time.monotonic() + float(sys.argv[2])
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.01)
print(got[0] if got else 'none', flush=True)
'''


#: The launch file's processes on the sim backend: (executable, how many, the log line it
#: prints once it is up). The DAC driver's output guardian is a process of its own.
LAUNCH_PROCESSES = (
    ('dac_driver', 1, 'output guardian armed'),
    ('muscle_sim', 1, 'simulating'),
    ('load_cell_driver', 1, 'sampling'),
    ('force_controller', 5, 'controller '),
)

#: The module of an executable whose entry is not its node's module (setup.py).
ENTRY_MODULES = {'dac_driver': 'dac_driver_entry'}

#: The least a Python ROS process of the hand does: rclpy, the force message, one node.
_FLOOR_PROCESS = '''
import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = Node('floor_process')
node.create_publisher(WrenchStamped, 'index/force', qos_profile_sensor_data)
print('ready', flush=True)
rclpy.spin(node)
'''


def process_cpu_s(pid):
    """Return the CPU seconds (user and system) that process ``pid`` has used (Linux)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _bus_name(namespace):
    """Return the sim bus name of the hand a try starts in ``namespace``."""
    return f'startup_{namespace.strip("/")}'


def summary(values):
    """Return ``{'n', 'median_s', 'worst_s', 'best_s', 'failed'}`` of a list (None = failed)."""
    ok = [v for v in values if v is not None]
    return {'n': len(values), 'failed': len(values) - len(ok),
            'median_s': statistics.median(ok) if ok else None,
            'worst_s': max(ok) if ok else None, 'best_s': min(ok) if ok else None}


class _FirstSample:
    """A subscription that records when its first message arrived."""

    def __init__(self, node, topic):
        self.at = None
        self.sub = node.create_subscription(WrenchStamped, topic, self._on,
                                            qos_profile_sensor_data)

    def _on(self, msg):
        if self.at is None:
            self.at = time.monotonic()


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return predicate()


class StartupBench:
    """
    Runs the measurements; ``env`` is the environment of the processes it starts.

    :param config: the hand's parameter file.
    :param profile: the hand's processes use the package's Fast DDS profile (their default).
    """

    def __init__(self, config, env=None, profile=True, out_dir=None):
        self.config = str(config)
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.env.setdefault('ROS_LOCALHOST_ONLY', '1')
        self.env.pop(DDS_PROFILE_ENV, None)
        self.plain_env = dict(self.env)
        if not profile:
            out = Path(out_dir or tempfile.mkdtemp(prefix='startup_bench'))
            path = out / 'empty_fastdds_profile.xml'
            path.write_text(_EMPTY_PROFILE, encoding='ascii')
            self.env[DDS_PROFILE_ENV] = str(path)
        # This process's own participants: rmw's defaults, as a planner's would be.
        os.environ.pop(DDS_PROFILE_ENV, None)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node('startup_bench', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._count = 0
        self._runner = None
        self.launch_env = None

    def close(self):
        """Release the bench's node and context."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def _namespace(self, tag):
        self._count += 1
        return f'/startup_{tag}_{os.getpid()}_{self._count}'

    def hand_command(self, namespace, launch=False):
        """Return the command that starts a simulated hand in ``namespace``."""
        bus = _bus_name(namespace)
        if launch:
            return [sys.executable, str(self._launch_runner()), str(LAUNCH_FILE),
                    'backend:=sim', f'namespace:={namespace.strip("/")}', f'sim_bus:={bus}',
                    f'params_file:={self.config}']
        return [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--backend', 'sim',
                '--sim-bus', bus, '--namespace', namespace, '--params-file', self.config]

    def _launch_runner(self):
        """Return the launch runner script, making it and an ament prefix the first time."""
        if self._runner is None:
            root = Path(tempfile.mkdtemp(prefix='startup_launch'))
            prefix = make_prefix(root / 'prefix', self.config)
            self._runner = root / 'run_launch.py'
            self._runner.write_text(RUNNER, encoding='utf-8')
            self.launch_env = dict(self.env, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=(
                os.pathsep.join(filter(None, [str(REPO), self.env.get('PYTHONPATH')]))))
        return self._runner

    @staticmethod
    def _stop(proc):
        stop(proc)

    def start_profiled_once(self):
        """Return the seconds from a hand's start to the first sample at a profiled reader."""
        namespace = self._namespace('profiled')
        env = dict(self.plain_env)
        env[DDS_PROFILE_ENV] = str(package_file(PROFILE_NAME))
        reader = subprocess.Popen(
            [sys.executable, '-c', _PROFILED_SUBSCRIBER, f'{namespace}/index/force',
             str(TRY_TIMEOUT_S)], env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True)
        proc = None
        try:
            if reader.stdout.readline().strip() != 'ready':
                return None
            t0 = time.monotonic()
            proc = subprocess.Popen(self.hand_command(namespace), env=self.env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            line = reader.stdout.readline().strip()
            return float(line) - t0 if line not in ('', 'none') else None
        finally:
            for p in (proc, reader):
                if p is not None:
                    self._stop(p)
            SimBus.unlink(_bus_name(namespace))

    def start_once(self, launch=False, plain=False):
        """
        Return the seconds from a hand's start to the first sample here (None: none).

        :param plain: start the plain rclpy publisher instead of a hand.
        """
        namespace = self._namespace('launch' if launch else 'plain' if plain else 'hand')
        first = _FirstSample(self.node, f'{namespace}/index/force')
        # Discovery of the subscription itself is local; let it settle before the clock runs.
        self.executor.spin_once(timeout_sec=0.05)
        if plain:
            command, env = [sys.executable, '-c', _PLAIN_PUBLISHER, namespace], self.plain_env
        else:
            command = self.hand_command(namespace, launch)
            env = self.launch_env if launch else self.env
        t0 = time.monotonic()
        proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=launch)
        try:
            got = _spin_until(self.executor, lambda: first.at is not None, TRY_TIMEOUT_S)
            return first.at - t0 if got else None
        finally:
            self._stop(proc)
            self.node.destroy_subscription(first.sub)
            SimBus.unlink(_bus_name(namespace))

    def cpu_to_ready_once(self, executable=None):
        """
        Return the CPU seconds a process uses from its start until it is up (None: never).

        :param executable: one of :data:`LAUNCH_PROCESSES`, started alone on the sim
            backend as the launch file starts it; None: the floor process (rclpy, the force
            message and one node with a publisher, nothing of the package).
        """
        namespace = self._namespace('cpu')
        bus = _bus_name(namespace)
        if executable is None:
            command, marker = [sys.executable, '-c', _FLOOR_PROCESS], 'ready'
        else:
            marker = next(m for name, _, m in LAUNCH_PROCESSES if name == executable)
            node_ns = f'{namespace}/index' if executable == 'force_controller' else namespace
            module = ENTRY_MODULES.get(executable, executable)
            command = [sys.executable, '-m', f'tcp_muscle_control.nodes.{module}',
                       '--ros-args', '--params-file', self.config, '-r', f'__ns:={node_ns}']
            if executable != 'force_controller':
                command += ['-p', f'sim_bus:={bus}']
        proc = subprocess.Popen(command, env=self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        # A process that never says it is up is killed, which ends the read below.
        timer = threading.Timer(TRY_TIMEOUT_S, proc.kill)
        timer.start()
        try:
            for line in proc.stdout:
                if marker in line:
                    return process_cpu_s(proc.pid)
            return None
        finally:
            timer.cancel()
            self._stop(proc)
            proc.stdout.close()
            SimBus.unlink(bus)

    def cpu_to_ready(self, tries):
        """
        Return ``{name: summary}`` of :meth:`cpu_to_ready_once` per executable, and the floor.

        Also ``launch_cpu_s``: the medians summed over the launch file's processes, and
        ``launch_cpu_bound_s``: that over this machine's cores, the least wall time in which
        all of them can be up when they start at once.
        """
        floor = [self.cpu_to_ready_once() for _ in range(tries)]
        out = {'floor': dict(summary(floor), values=floor)}
        total = 0.0
        for name, count, _ in LAUNCH_PROCESSES:
            values = [self.cpu_to_ready_once(name) for _ in range(tries)]
            out[name] = dict(summary(values), values=values)
            if out[name]['median_s'] is not None:
                total += count * out[name]['median_s']
        cores = os.cpu_count() or 1
        return out, {'launch_cpu_s': total, 'cores': cores,
                     'launch_cpu_bound_s': total / cores}

    @staticmethod
    def join_once(topic):
        """Return the seconds from a new participant's creation to its first sample."""
        t0 = time.monotonic()
        context = Context()
        rclpy.init(context=context)
        try:
            node = Node('late_joiner', context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            first = _FirstSample(node, topic)
            got = _spin_until(executor, lambda: first.at is not None, TRY_TIMEOUT_S)
            executor.shutdown()
            node.destroy_node()
            return first.at - t0 if got else None
        finally:
            rclpy.try_shutdown(context=context)

    def run(self, tries=20, launch=None, launch_tries=None, cpu_tries=0):
        """
        Measure all figures; return ``{name: summary(...) | {'values': [...]}}``.

        :param launch: also time the launch file (None: when launch_ros can be imported).
        :param launch_tries: tries of the launch file (default ``tries``).
        :param cpu_tries: also measure each process's CPU to ready this many times
            (:meth:`cpu_to_ready`: ``cpu_<name>`` entries, in CPU seconds, and
            ``self.launch_cpu``).
        """
        result = {}
        self.launch_cpu = None
        if cpu_tries:
            cpu, self.launch_cpu = self.cpu_to_ready(cpu_tries)
            result.update({f'cpu_{name}': value for name, value in cpu.items()})
        starts, plain_starts, profiled = [], [], []
        for _ in range(tries):
            starts.append(self.start_once())
            plain_starts.append(self.start_once(plain=True))
            profiled.append(self.start_profiled_once())
        result['start_hand'] = dict(summary(starts), values=starts)
        result['start_plain'] = dict(summary(plain_starts), values=plain_starts)
        result['start_profiled'] = dict(summary(profiled), values=profiled)
        if launch is None:
            launch = _have_launch()
        if launch:
            starts = [self.start_once(launch=True)
                      for _ in range(tries if launch_tries is None else launch_tries)]
            result['start_launch'] = dict(summary(starts), values=starts)
        hand_ns = self._namespace('up')
        plain_ns = self._namespace('plain')
        hand = subprocess.Popen(self.hand_command(hand_ns), env=self.env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        plain = subprocess.Popen([sys.executable, '-c', _PLAIN_PUBLISHER, plain_ns],
                                 env=self.plain_env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        try:
            # Both up (a first sample here), then a new participant per try, alternating.
            for ns in (hand_ns, plain_ns):
                first = _FirstSample(self.node, f'{ns}/index/force')
                _spin_until(self.executor, lambda: first.at is not None, TRY_TIMEOUT_S)
                self.node.destroy_subscription(first.sub)
            joins, plains = [], []
            for _ in range(tries):
                joins.append(self.join_once(f'{hand_ns}/index/force'))
                plains.append(self.join_once(f'{plain_ns}/index/force'))
            result['join_hand'] = dict(summary(joins), values=joins)
            result['join_plain'] = dict(summary(plains), values=plains)
        finally:
            self._stop(hand)
            self._stop(plain)
            SimBus.unlink(_bus_name(hand_ns))
        return result


def _have_launch():
    try:
        import launch_ros  # noqa: F401
    except ImportError:
        return False
    return True


def format_table(result):
    """Return the figures as a Markdown table."""
    lines = ['| figure | tries | failed | median, s | worst, s | best, s |',
             '|---|---|---|---|---|---|']
    for name, s in result.items():
        def num(v):
            return 'n/a' if v is None else f'{v:.2f}'
        lines.append(f'| {name} | {s["n"]} | {s["failed"]} | {num(s["median_s"])} | '
                     f'{num(s["worst_s"])} | {num(s["best_s"])} |')
    return '\n'.join(lines)


def main(argv=None):
    """``python -m tcp_muscle_control.bench.startup [--tries N] [--no-profile] [--config F]``."""
    import argparse
    import json
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--tries', type=int, default=20)
    parser.add_argument('--no-profile', action='store_true')
    parser.add_argument('--launch', choices=('auto', 'yes', 'no'), default='auto')
    parser.add_argument('--launch-tries', type=int)
    parser.add_argument('--config', default=str(
        Path(__file__).resolve().parents[2] / 'config' / 'hbs2_hand.yaml'))
    parser.add_argument('--cpu-tries', type=int, default=5,
                        help='CPU to ready of each process, this many times (0: not)')
    parser.add_argument('--json', help='also write the figures here')
    opts = parser.parse_args(argv)
    bench = StartupBench(opts.config, profile=not opts.no_profile)
    try:
        result = bench.run(opts.tries, launch={'auto': None, 'yes': True, 'no': False}[
            opts.launch], launch_tries=opts.launch_tries, cpu_tries=opts.cpu_tries)
    finally:
        bench.close()
    print(format_table(result))
    if bench.launch_cpu is not None:
        c = bench.launch_cpu
        print(f'\nThe launch file\'s processes need {c["launch_cpu_s"]:.2f} s of CPU to be up '
              f'(cpu_* medians): at least {c["launch_cpu_bound_s"]:.2f} s on {c["cores"]} '
              "cores when they start at once, before launch's own start.")
        result['launch_cpu'] = c
    if opts.json:
        Path(opts.json).write_text(json.dumps(result, indent=1), encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
