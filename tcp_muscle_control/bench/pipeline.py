"""
Pipeline benchmark: latency from an ADC sample to its DAC word, period jitter, CPU per process.

Every case starts the real executables on the ``sim`` backend as child processes, on a sim
bus of its own, with DDS on localhost only, the hand in ``PipelineSettings.namespace``
(default ``/hand``); the benchmark process publishes the setpoints
(``<ns>/force_setpoints``, transient-local), sleeps through the window, and then reads the
emulators' timestamp hook (:mod:`tcp_muscle_control.sim.stamp_ring`: the exact
CLOCK_MONOTONIC time of every conversion read and of every DAC update, each update tagged
with the sample it answers), while :mod:`psutil` reads each process's CPU time over the same
window. Cases differ in composition (the one-process ``hand`` executable, with its direct
in-process path or with every hop over DDS, against one process per node), the number of
fingers, the sample rate and the executor; all run in one invocation so their ratios compare
like with like.

The **floor** cases (:mod:`tcp_muscle_control.bench.floor`) do only the work each sample
physically needs, in a plain loop without an executor, for the same fingers and rate; every
case is also given as a ratio to the floor of its fingers and rate in the same run. The
``control only`` cases run the simulator as a process of its own (``hand --external-sim``, or
the floor with ``--no-plant``), and their ratio is the control process's CPU alone over the
floor's: what a robot, which runs no simulator, would pay. ``executor loop`` is the hand with
``--control-loop executor`` (every job in the nodes' timers, as before the loop thread).

The planner-interface cases (``+planner``) add a subscriber in the benchmark process to
``<ns>/force_states`` and ``<ns>/force_status``, as a grasp planner would: it measures the
delay from a sample (the message's ``header.stamp``, the round's last read) to the arrival of
its ``force_states`` message, and the same case with the state topics at their minimum
(``no-state``: no force_states, force_status on changes only) gives their extra CPU as a
ratio within the run.
"""

from dataclasses import asdict, dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
import uuid

import psutil

from tcp_muscle_control.bench.bus_probe import (latency_stats, match_tagged, period_jitter,
                                                read_stamps)
from tcp_muscle_control.bench.report import fmt, table
from tcp_muscle_control.bench.spinner import ThreadSpinner
from tcp_muscle_control.hand_names import (controller_node, DEFAULT_NAMESPACE, FINGERS, hand_topic,
                                           join, node_name)
from tcp_muscle_control.params.yaml_text import dump
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.stamp_ring import StampRing

EXECUTORS = ('single', 'events', 'multi')
#: The flood cases: rate, s, and their measurement window, s.
FLOOD_HZ = 10000
FLOOD_WINDOW_S = 10.0
TARGET_P99_MS = 1.0
TARGET_CPU_PERCENT = 30.0
#: The composed hand's CPU over the floor's, 5 fingers, by samples/s (issue: near the floor).
FLOOR_TARGETS = {10: 2.0, 80: 1.5}


@dataclass(frozen=True)
class PipelineCase:
    """
    One configuration of the running pipeline.

    :param composition: ``hand`` (the ``hand`` executable: one process, one executor, the
        controllers of ``fingers``) or ``separate`` (a process per node).
    :param fingers: the fingers driven.
    :param rate_sps: HX711 sample rate, 10 or 80 samples/s (the control period is its
        inverse).
    :param executor: ``single``, ``events`` or ``multi`` (the hand's executor option; the
        separate processes each spin their own node as their ``main()`` does).
    :param sample_period_s: the load-cell timer period, s; 0 for ``1 / rate_sps``. A
        diagnostic case sets it a little longer than the conversion period.
    :param wiring: ``hand`` only: ``direct`` (its default) or ``topics``.
    :param state_topics: False: no ``force_states`` and ``force_status`` only on changes
        (``publish_force_states`` false, ``status_period_s`` 10 s).
    :param planner: also subscribe to the state topics from the benchmark process and
        measure the sample-to-``force_states`` delay.
    :param flood_hz: flood the first finger's ``force_setpoint`` at this rate through the
        window (default QoS, the case's setpoint value): the sample-to-command delay of a
        hand whose command input is flooded (:mod:`~tcp_muscle_control.bench.flood`).
    :param control_loop: ``hand`` only: ``thread`` (its default) or ``executor``.
    :param simulator: ``inprocess`` (the hand's own simulator, the floor's plant) or
        ``process`` (a ``muscle_sim`` process beside the hand or the floor).
    """

    composition: str
    fingers: tuple
    rate_sps: int
    executor: str = 'single'
    sample_period_s: float = 0.0
    wiring: str = 'direct'
    state_topics: bool = True
    planner: bool = False
    flood_hz: int = 0
    control_loop: str = 'thread'
    simulator: str = 'inprocess'

    @property
    def name(self):
        ex = f'/{self.executor}' if self.composition == 'hand' else ''
        extra = f' T={self.sample_period_s * 1e3:g}ms' if self.sample_period_s else ''
        extra += ' topics' if self.composition == 'hand' and self.wiring == 'topics' else ''
        extra += ' executor loop' if self.control_loop == 'executor' else ''
        extra += ' control only' if self.simulator == 'process' else ''
        extra += '' if self.state_topics else ' no-state'
        extra += ' +planner' if self.planner else ''
        extra += f' flood {self.flood_hz / 1e3:g} kHz' if self.flood_hz else ''
        return f'{self.composition}{ex} {len(self.fingers)}f {self.rate_sps}sps{extra}'

    @property
    def period_s(self):
        return self.sample_period_s or 1.0 / self.rate_sps


def default_cases(smoke=False):
    """
    Return the cases of one run.

    Full: for 1 and 5 fingers at 10 and 80 samples/s, the floor, the ``hand`` with each
    executor (direct wiring and the control loop thread, its defaults), the ``hand`` with its
    control path in the executor (``executor loop``), the ``hand`` with every hop over DDS
    (``topics``), and separate processes; for 5 fingers, the floor and the hand with the
    simulator in a process of its own (``control only``); plus one diagnostic case, the
    load-cell timer 4 % slower than the chip, and the state topics' pair. Smoke: one finger at
    80 sps, the floor, the hand direct and over topics, and separate processes.
    """
    if smoke:
        return [PipelineCase('floor', ('index',), 80),
                PipelineCase('hand', ('index',), 80, 'single', planner=True),
                PipelineCase('hand', ('index',), 80, 'single', wiring='topics'),
                PipelineCase('separate', ('index',), 80)]
    cases = []
    for fingers in (('index',), FINGERS):
        for rate in (10, 80):
            cases.append(PipelineCase('floor', fingers, rate))
            for executor in EXECUTORS:
                cases.append(PipelineCase('hand', fingers, rate, executor))
            cases.append(PipelineCase('hand', fingers, rate, 'single', control_loop='executor'))
            cases.append(PipelineCase('hand', fingers, rate, 'single', wiring='topics'))
            cases.append(PipelineCase('separate', fingers, rate))
            if len(fingers) == len(FINGERS):
                cases.append(PipelineCase('floor', fingers, rate, simulator='process'))
                cases.append(PipelineCase('hand', fingers, rate, simulator='process'))
    cases.append(PipelineCase('hand', FINGERS, 80, 'single', 0.013))
    # The state topics' cost: with them, and at their minimum, both with a planner listening.
    cases.append(PipelineCase('hand', FINGERS, 80, 'single', planner=True))
    cases.append(PipelineCase('hand', FINGERS, 80, 'single', state_topics=False, planner=True))
    # A command topic flooded at 10 kHz for the window (FLOOD_WINDOW_S), against the same
    # case without the flood.
    for composition in ('hand', 'separate'):
        cases.append(PipelineCase(composition, ('index',), 80, flood_hz=FLOOD_HZ))
    return cases


@dataclass
class PipelineSettings:
    """
    How each case is run.

    :param duration_s: measurement window, s.
    :param warmup_s: time after the chain is live before the window opens, s.
    :param config: the hand's params file.
    :param setpoint_n: force every driven finger is asked for, N.
    :param start_timeout_s: how long to wait for the chain to come alive, s (a deadline,
        not a wait: nine interpreters starting at once on a loaded 2-core machine took more
        than 15 s).
    :param profile: also run the composed 5-finger 80 sps case under cProfile.
    :param log_dir: where the processes' output goes.
    :param namespace: the hand's namespace.
    :param preexec_fn: run in each process of the case before it execs (``Popen``'s): the
        quota cases move it into a cgroup (:mod:`~tcp_muscle_control.bench.cpu_quota`).
    """

    duration_s: float = 6.0
    warmup_s: float = 1.5
    config: str = 'config/hbs2_hand.yaml'
    setpoint_n: float = 0.05
    start_timeout_s: float = 60.0
    profile: bool = False
    log_dir: str = 'bench_out/pipeline_logs'
    extra_env: dict = field(default_factory=dict)
    namespace: str = DEFAULT_NAMESPACE
    preexec_fn: object = None


def _ros_env(settings):
    env = dict(os.environ)
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1',
                'PYTHONUNBUFFERED': '1', 'RCUTILS_LOGGING_BUFFERED_STREAM': '0'})
    env.setdefault('ROS_DOMAIN_ID', str(40 + os.getpid() % 50))
    env.update(settings.extra_env)
    return env


def overlay_params(case, bus_name, namespace=DEFAULT_NAMESPACE):
    """
    Return the case's parameters as an rcl params tree, one section per node.

    Passed as a second ``--params-file`` after the hand's config: a node-specific entry of
    a params file outranks a ``-p`` override (which rcl treats as ``/**``), so the case's
    settings must be node-specific too to win over the config's.
    """
    period = case.period_s
    timing = {'sample_period_s': period}
    sim = {'sim_bus': bus_name}
    tree = {
        '/**': {'ros__parameters': dict(timing)},
        node_name(namespace, 'load_cell_driver'): {'ros__parameters': {
            **timing, **sim, 'rate_sps': case.rate_sps,
            # The driver refuses a data-ready wait longer than its period.
            'data_ready_timeout_s': min(0.12, period)}},
        node_name(namespace, 'dac_driver'): {'ros__parameters': dict(sim)},
        node_name(namespace, 'muscle_sim'): {'ros__parameters': {**timing, **sim}},
    }
    for finger in FINGERS:
        tree[controller_node(namespace, finger)] = {'ros__parameters': dict(timing)}
    if not case.state_topics:
        tree[node_name(namespace, 'load_cell_driver')]['ros__parameters'][
            'publish_force_states'] = False
        for finger in FINGERS:
            tree[controller_node(namespace, finger)]['ros__parameters']['status_period_s'] = 10.0
    return tree


def _common_args(case, settings, bus_name, overlay_path):
    """ROS arguments every process of the case takes."""
    with open(overlay_path, 'w', encoding='utf-8') as stream:
        dump(overlay_params(case, bus_name, settings.namespace), stream)
    return ['--params-file', str(settings.config), '--params-file', str(overlay_path)]


def process_commands(case, settings, bus_name, profile_path=None):
    """
    Return ``[(name, argv)]``: the processes a case starts.

    :param profile_path: run the composed hand under ``cProfile`` writing here.
    """
    py = [sys.executable]
    overlay = Path(settings.log_dir) / f'{_slug(case)}.params.yaml'
    common = _common_args(case, settings, bus_name, overlay)
    head = py + (['-m', 'cProfile', '-o', str(profile_path)] if profile_path else [])
    ns = settings.namespace
    in_hand = ['-r', f'__ns:={ns}']
    sim = [('muscle_sim', py + ['-m', 'tcp_muscle_control.nodes.muscle_sim', '--ros-args',
                                *common, *in_hand])]
    external = sim if case.simulator == 'process' else []
    if case.composition == 'floor':
        return external + [('floor', head + [
            '-m', 'tcp_muscle_control.bench.floor', '--params-file', str(settings.config),
            '--params-file', str(overlay), '--sim-bus', bus_name, '--namespace', ns,
            '--fingers', *case.fingers, '--setpoint-n', str(settings.setpoint_n),
            '--plant' if case.simulator == 'inprocess' else '--no-plant'])]
    if case.composition == 'hand':
        moved = [] if ns == DEFAULT_NAMESPACE else ['-r', f'__ns:={ns}']
        return external + [('hand', head + [
            '-m', 'tcp_muscle_control.nodes.hand', '--backend', 'sim',
            '--params-file', str(settings.config), '--executor', case.executor,
            '--sim-bus', bus_name, '--wiring', case.wiring,
            '--control-loop', case.control_loop,
            *(['--external-sim'] if external else []), '--fingers', *case.fingers,
            '--ros-args', *common[2:], *moved])]
    out = list(sim)
    # The driver always samples all five load cells (one timer, one deadline).
    out.append(('load_cell_driver', py + ['-m', 'tcp_muscle_control.nodes.load_cell_driver',
                                          '--ros-args', *common, *in_hand]))
    # The executable's entry, as the launch file runs it: the chip at 0 V before rclpy.
    out.append(('dac_driver', py + ['-m', 'tcp_muscle_control.nodes.dac_driver_entry',
                                    '--ros-args', *common, *in_hand]))
    for finger in case.fingers:
        out.append((f'force_controller_{finger}', py + [
            '-m', 'tcp_muscle_control.nodes.force_controller', '--ros-args', *common,
            '-r', f'__ns:={join(ns, finger)}']))
    return out


def _slug(case):
    return case.name.replace(' ', '_').replace('/', '-')


def channel_map(config):
    """Return ``{finger: DAC channel}`` from the DAC driver's section of ``config``."""
    try:
        from tcp_muscle_control.params.dac import load_dac_config
        dac = load_dac_config(config)
        return {f: dac.fingers[f].channel for f in FINGERS}
    except (ImportError, AttributeError, KeyError, TypeError, ValueError):
        return {f: i for i, f in enumerate(FINGERS)}


class _Setpoints:
    """A short-lived rclpy node in this process that latches the setpoints of a case."""

    def __init__(self, fingers, setpoint_n, domain_id, namespace=DEFAULT_NAMESPACE):
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('bench_setpoints', namespace=namespace,
                                      context=self.context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub = self.node.create_publisher(JointState, hand_topic(namespace, 'force_setpoints'),
                                         qos)
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(fingers)
        msg.effort = [float(setpoint_n)] * len(fingers)
        pub.publish(msg)

    def close(self):
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class _StateProbe:
    """
    A planner's subscriptions in this process, spun in a thread of their own for the window.

    Records each ``force_states`` message's delay (arrival on the ROS clock minus its
    ``header.stamp``) and counts both state topics' messages.
    """

    def __init__(self, context, namespace=DEFAULT_NAMESPACE):
        import threading

        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from sensor_msgs.msg import JointState

        from tcp_muscle_control.nodes.common import COMMAND_QOS, STATUS_SUB_QOS
        self.node = rclpy.create_node('bench_planner', context=context)
        self.delays_ms = []
        self.status_count = 0
        self.counting = False
        self.node.create_subscription(JointState, hand_topic(namespace, 'force_states'),
                                      self._on_states, COMMAND_QOS)
        self.node.create_subscription(DiagnosticArray, hand_topic(namespace, 'force_status'),
                                      self._on_status, STATUS_SUB_QOS)
        # Set by the first message of either topic (force_status is transient-local, so it
        # comes at discovery even when force_states is off): discovery is done.
        self.heard = threading.Event()
        self._spinner = ThreadSpinner(context, [self.node])

    def _on_states(self, msg):
        self.heard.set()
        if self.counting:
            now_ns = self.node.get_clock().now().nanoseconds
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.delays_ms.append((now_ns - stamp_ns) * 1e-6)

    def _on_status(self, msg):
        self.heard.set()
        if self.counting:
            self.status_count += 1

    def close(self):
        self._spinner.close()
        self.node.destroy_node()


def _cpu_s(proc):
    """User + system CPU time of a process and its children, s (0 once it is gone)."""
    total = 0.0
    try:
        for p in [proc] + proc.children(recursive=True):
            t = p.cpu_times()
            total += t.user + t.system
    except psutil.Error:
        pass
    return total


def _stop(procs, timeout_s=10.0):
    for _, popen, _ in procs:
        if popen.poll() is None:
            popen.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for _, popen, log in procs:
        try:
            popen.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(5.0)
        log.close()


def _wait_live(bus, fingers, channels, procs, timeout_s):
    """Wait until every finger converts and its channel is written; return the reason if not."""
    start_conv = {f: bus.conversions(f) for f in fingers}
    start_write = {c: bus.dac_writes(c) for c in channels}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        dead = [name for name, p, _ in procs if p.poll() is not None]
        if dead:
            return f'exited early: {", ".join(dead)}'
        if all(bus.conversions(f) > start_conv[f] + 2 for f in fingers) and all(
                bus.dac_writes(c) > start_write[c] + 2 for c in channels):
            return None
        time.sleep(0.05)
    return f'no conversions or DAC writes within the start timeout ({timeout_s:g} s)'


def run_case(case, settings, profile_path=None):
    """
    Start a case, measure it and stop it.

    :return: a row: case fields, ``latency`` (p50/p99/max/mean ms), ``unanswered``,
        ``jitter`` (ADC sample intervals), ``dac_jitter``, ``cpu`` (percent of one core per
        process and total), ``stamps`` (entries lost to the ring), or ``error``.
    """
    row = {'case': case.name, **asdict(case)}
    row['fingers'] = list(case.fingers)
    bus_name = f'bench_{os.getpid()}_{uuid.uuid4().hex[:10]}'
    bus = SimBus(bus_name, create=True)
    # Made before the nodes start, so their emulators attach to it: the timestamp hook.
    stamps = StampRing(bus_name, create=True)
    log_dir = Path(settings.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    env = _ros_env(settings)
    chans = channel_map(settings.config)
    finger_idx = [FINGERS.index(f) for f in case.fingers]
    channels = [chans[f] for f in case.fingers]
    procs, setpoints, probe = [], None, None
    try:
        for name, argv in process_commands(case, settings, bus_name, profile_path):
            log = open(log_dir / f'{_slug(case)}.{name}.log', 'w+b')
            procs.append((name, subprocess.Popen(argv, env=env, stdout=log,
                                                 stderr=subprocess.STDOUT,
                                                 preexec_fn=settings.preexec_fn), log))
        setpoints = _Setpoints(case.fingers, settings.setpoint_n, int(env['ROS_DOMAIN_ID']),
                               settings.namespace)
        if case.planner:
            probe = _StateProbe(setpoints.context, settings.namespace)
        problem = _wait_live(bus, finger_idx, channels, procs, settings.start_timeout_s)
        if problem is None and probe is not None and not probe.heard.wait(
                settings.start_timeout_s):
            problem = 'the planner probe heard no state topic within the start timeout'
        if problem:
            row['error'] = problem
            return row
        time.sleep(settings.warmup_s)
        window_s = FLOOD_WINDOW_S if case.flood_hz else settings.duration_s
        if case.flood_hz:
            problem = _start_flood(case, settings, env, log_dir, procs, window_s)
            if problem:
                row['error'] = problem
                return row
        # The flooder is the load, not the hand: its CPU is not counted.
        handles = {name: psutil.Process(p.pid) for name, p, _ in procs if name != 'flood'}
        cpu0 = {name: _cpu_s(h) for name, h in handles.items()}
        own0 = time.process_time()
        wall0 = time.monotonic()
        start_ns = time.monotonic_ns()
        if probe is not None:
            probe.counting = True
        # Nothing to poll: the emulators stamp every event themselves.
        time.sleep(window_s)
        if probe is not None:
            probe.counting = False
        end_ns = time.monotonic_ns()
        wall = time.monotonic() - wall0
        cpu = {name: 100.0 * (_cpu_s(h) - cpu0[name]) / wall for name, h in handles.items()}
        own = time.process_time() - own0
        conversions, writes, lost = read_stamps(stamps, finger_idx, sorted(set(channels)),
                                                start_ns, end_ns)
        row.update(_analyse(case, conversions, writes, finger_idx, channels))
        total = sum(cpu.values())
        # The control path alone: everything but a simulator process.
        row['cpu'] = {'per_process_percent': cpu, 'total_percent': total,
                      'control_percent': total - cpu.get('muscle_sim', 0.0),
                      'bench_percent': 100.0 * own / wall}
        row['stamps'] = {'lost': lost}
        row['window_s'] = wall
        # Other work on the machine delays every process; the load says how much there was.
        row['load_average_1min'] = os.getloadavg()[0]
        row['samples_per_s_per_finger'] = row['conversions'] / max(len(finger_idx), 1) / wall
        if case.flood_hz:
            row['flood'] = _flood_result(procs)
        if probe is not None:
            row['force_states'] = dict(latency_stats_ms(probe.delays_ms),
                                       per_s=len(probe.delays_ms) / wall)
            row['force_status_per_s'] = probe.status_count / wall
        return row
    finally:
        if probe is not None:
            probe.close()
        if setpoints is not None:
            setpoints.close()
        _stop(procs)
        bus.close()
        SimBus.unlink(bus_name)
        stamps.close()
        StampRing.unlink(bus_name)


def _start_flood(case, settings, env, log_dir, procs, window_s):
    """Start the flooder (it runs through the window); return a problem or None."""
    from tcp_muscle_control.bench.flood import READY

    topic = hand_topic(settings.namespace, f'{case.fingers[0]}/force_setpoint')
    log = open(log_dir / f'{_slug(case)}.flood.log', 'w+b')
    proc = subprocess.Popen([sys.executable, '-m', 'tcp_muscle_control.bench.flood', topic,
                             str(case.flood_hz), str(window_s), str(settings.setpoint_n)],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    procs.append(('flood', proc, log))
    deadline = time.monotonic() + settings.start_timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        log.seek(0)
        if READY in log.read().decode(errors='replace'):
            return None
        time.sleep(0.05)
    return 'the flooder never matched the hand'


def _flood_result(procs):
    """Wait for the flooder's count: ``{'sent', 'rate_hz'}``."""
    for name, proc, log in procs:
        if name != 'flood':
            continue
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            return {'error': 'the flooder did not finish'}
        log.seek(0)
        for line in log.read().decode(errors='replace').splitlines():
            if line.startswith('sent '):
                sent, seconds = float(line.split()[1]), float(line.split()[3])
                return {'sent': int(sent), 'rate_hz': sent / seconds}
    return {'error': 'no flooder output'}


def latency_stats_ms(values_ms):
    """Return count, p50, p99, max and mean of delays given in ms."""
    if not values_ms:
        return {'count': 0}
    ordered = sorted(values_ms)

    def pct(q):
        return ordered[min(int(round(q * (len(ordered) - 1))), len(ordered) - 1)]
    return {'count': len(ordered), 'p50_ms': pct(0.5), 'p99_ms': pct(0.99),
            'max_ms': ordered[-1], 'mean_ms': sum(ordered) / len(ordered)}


def state_topics_summary(rows):
    """
    Return the planner-interface figures of a run, or None without both state cases.

    Delay from a sample to its ``force_states`` message, the state topics' message rates,
    and the CPU of the composed hand with them over the CPU at their minimum (same run).
    """
    on = PipelineCase('hand', FINGERS, 80, 'single', planner=True).name
    off = PipelineCase('hand', FINGERS, 80, 'single', state_topics=False, planner=True).name
    ok = {r['case']: r for r in rows if 'error' not in r}
    if on not in ok:
        return None
    out = {'case': on, 'force_states': ok[on].get('force_states', {}),
           'force_status_per_s': ok[on].get('force_status_per_s'),
           'cpu_percent': ok[on]['cpu']['total_percent']}
    if off in ok:
        base = ok[off]['cpu']['total_percent']
        out.update(reference=off, reference_cpu_percent=base,
                   cpu_ratio=_ratio(out['cpu_percent'], base))
    return out


def _analyse(case, conversions, writes, finger_idx, channels):
    lat, answered, unanswered, late, conv_total = [], [], 0, 0, 0
    jitter_stamps = []
    per_finger = {}
    for f, c in zip(finger_idx, channels):
        conv = conversions[f]
        conv_total += len(conv)
        tagged, missing, behind, every = match_tagged(conv, writes[c])
        lat += every
        answered += tagged
        unanswered += missing
        late += behind
        per_finger[FINGERS[f]] = latency_stats(every)
        jitter_stamps.append([t for _, t in conv])
    jit = [period_jitter(s, case.period_s) for s in jitter_stamps]
    first = jit[0] if jit else {}
    dac = (period_jitter([t for _, t, _ in writes[channels[0]]], case.period_s)
           if channels else {})
    return {'latency': latency_stats(lat), 'latency_answered': latency_stats(answered),
            'latency_per_finger': per_finger,
            'conversions': conv_total, 'unanswered': unanswered, 'late': late,
            'jitter': first, 'jitter_worst_ms': max((j.get('max_abs_dev_ms', 0.0)
                                                     for j in jit), default=None),
            'dac_jitter': dac}


def run_pipeline(cases, settings, progress=None):
    """
    Run every case in turn (one at a time: the machine is shared).

    :param progress: optional ``progress(text)`` called as cases finish.
    :return: ``(rows, extra)``; ``extra`` holds ``ratios`` within this run and, with
        ``settings.profile``, the ``profile`` of the composed 5-finger 80 sps case.
    """
    rows = []
    for case in cases:
        row = run_case(case, settings)
        rows.append(row)
        if progress:
            progress(_progress_line(row))
    extra = {'ratios': ratios(rows), 'floor_ratios': floor_ratios(rows),
             'simulator_share': simulator_share(rows),
             'targets': {'p99_ms': TARGET_P99_MS,
                         'cpu_percent_of_one_core': TARGET_CPU_PERCENT,
                         'floor_cpu_ratio': FLOOR_TARGETS}}
    states = state_topics_summary(rows)
    if states is not None:
        extra['state_topics'] = states
    if settings.profile:
        extra['profile'] = profile_hand(settings)
    return rows, extra


def _progress_line(row):
    if 'error' in row:
        return f'{row["case"]}: ERROR {row["error"]}'
    lat = row['latency']
    return (f'{row["case"]}: p50 {fmt(lat.get("p50_ms"), 1, 3)} ms, p99 '
            f'{fmt(lat.get("p99_ms"), 1, 3)} ms, CPU {row["cpu"]["total_percent"]:.1f} %')


def ratios(rows):
    """
    Ratios within one run: each case's p99 latency and CPU over a reference case.

    Reference: the ``hand`` as it runs by default (single-threaded executor, direct wiring)
    at the same fingers and rate.
    """
    ok = {r['case']: r for r in rows if 'error' not in r and r['latency'].get('count')}
    out = []
    for r in ok.values():
        ref = PipelineCase('hand', tuple(r['fingers']), r['rate_sps'], 'single').name
        if r.get('flood_hz'):
            # A flooded case against itself without the flood.
            ref = PipelineCase(r['composition'], tuple(r['fingers']), r['rate_sps'],
                               r['executor']).name
        if ref == r['case'] or ref not in ok:
            continue
        base = ok[ref]
        out.append({'case': r['case'], 'reference': ref,
                    'p99_ratio': _ratio(r['latency']['p99_ms'], base['latency']['p99_ms']),
                    'p50_ratio': _ratio(r['latency']['p50_ms'], base['latency']['p50_ms']),
                    'cpu_ratio': _ratio(r['cpu']['total_percent'],
                                        base['cpu']['total_percent'])})
    return out


def floor_case(row):
    """Return the floor case a row is compared with: same fingers and rate, same simulator."""
    r = row
    return PipelineCase('floor', tuple(r['fingers']), r['rate_sps'],
                        simulator=r.get('simulator', 'inprocess'))


def floor_ratios(rows):
    """
    Ratios within one run: each case's CPU and p99 latency over the floor of its fingers and rate.

    A ``control only`` case and its floor are compared without their simulator processes
    (``cpu.control_percent``); every other case by its total CPU, against the floor that
    advances the plant itself.
    """
    ok = {r['case']: r for r in rows if 'error' not in r and r['latency'].get('count')}
    out = []
    for r in ok.values():
        if r['composition'] == 'floor':
            continue
        ref = floor_case(r).name
        if ref not in ok:
            continue
        base = ok[ref]
        key = 'control_percent' if r.get('simulator') == 'process' else 'total_percent'
        # On a loaded machine a process may read fewer samples than the rate: the CPU per
        # sample read compares the work done, not the time it was given.
        per_sample = _ratio(r['cpu'][key] / max(r.get('conversions', 0), 1),
                            base['cpu'][key] / max(base.get('conversions', 0), 1))
        out.append({'case': r['case'], 'reference': ref, 'cpu_percent': r['cpu'][key],
                    'floor_cpu_percent': base['cpu'][key],
                    'cpu_ratio': _ratio(r['cpu'][key], base['cpu'][key]),
                    'cpu_per_sample_ratio': per_sample,
                    'samples': r.get('conversions'), 'floor_samples': base.get('conversions'),
                    'p99_ratio': _ratio(r['latency']['p99_ms'], base['latency']['p99_ms'])})
    return out


def simulator_share(rows):
    """
    Return the in-process simulator's CPU: the hand with it minus the hand with it apart.

    :return: per rate, ``{'case', 'with_percent', 'without_percent', 'share_percent',
        'process_percent'}`` (the last: the separate ``muscle_sim`` process, on its timer).
    """
    ok = {r['case']: r for r in rows if 'error' not in r}
    out = []
    for rate in (10, 80):
        with_sim = PipelineCase('hand', FINGERS, rate).name
        apart = PipelineCase('hand', FINGERS, rate, simulator='process').name
        if with_sim in ok and apart in ok:
            a, b = ok[with_sim]['cpu'], ok[apart]['cpu']
            out.append({'case': with_sim, 'with_percent': a['total_percent'],
                        'without_percent': b['control_percent'],
                        'share_percent': a['total_percent'] - b['control_percent'],
                        'process_percent': b['per_process_percent'].get('muscle_sim')})
    return out


def _ratio(value, reference):
    # A latency below the probe's resolution reads as 0; its ratio is undefined.
    return value / reference if reference > 0.0 else float('nan')


def profile_hand(settings, top=25):
    """
    Run the composed 5-finger 80 sps hand under cProfile and summarise where time goes.

    :return: ``{'case', 'top_cumulative': [...], 'top_self': [...]}`` or ``{'error'}``.
    """
    import pstats

    case = PipelineCase('hand', FINGERS, 80, 'single')
    path = Path(settings.log_dir) / 'hand_5f_80sps.prof'
    row = run_case(case, settings, profile_path=path)
    if 'error' in row or not path.is_file():
        return {'case': case.name, 'error': row.get('error', 'no profile written')}
    stats = pstats.Stats(str(path))
    total = stats.total_tt

    def rows(key):
        entries = []
        for func, (cc, nc, tt, ct, _) in stats.stats.items():
            entries.append({'function': f'{Path(func[0]).name}:{func[1]}({func[2]})',
                            'calls': nc, 'self_s': tt, 'cumulative_s': ct})
        entries.sort(key=lambda e: e[key], reverse=True)
        return entries[:top]

    return {'case': case.name, 'profiled_row': row, 'total_s': total,
            'top_self': rows('self_s'), 'top_cumulative': rows('cumulative_s')}


def pipeline_report(rows, extra):
    """All pipeline tables as one Markdown string."""
    headers = ['case', 'samples', 'unanswered (late)', 'p50 ms', 'p99 ms', 'max ms',
               'p99 tagged ms',
               'period jitter std ms', 'jitter max ms', 'CPU total %', 'CPU per process %',
               'load avg']
    body = []
    for r in rows:
        if 'error' in r:
            body.append([r['case']] + ['-'] * 9 + [r['error'], '-'])
            continue
        lat, jit, cpu = r['latency'], r['jitter'], r['cpu']
        per = ', '.join(f'{k} {v:.1f}' for k, v in cpu['per_process_percent'].items())
        body.append([r['case'], str(r['conversions']), f'{r["unanswered"]} ({r["late"]})',
                     fmt(lat.get('p50_ms'), 1, 3), fmt(lat.get('p99_ms'), 1, 3),
                     fmt(lat.get('max_ms'), 1, 3),
                     fmt(r['latency_answered'].get('p99_ms'), 1, 3),
                     fmt(jit.get('std_ms'), 1, 3),
                     fmt(r.get('jitter_worst_ms'), 1, 3), f'{cpu["total_percent"]:.1f}', per,
                     f'{r["load_average_1min"]:.2f}'])
    parts = ['### Latency (ADC sample -> DAC word), jitter and CPU', table(headers, body)]
    if extra.get('ratios'):
        parts += ['### Ratios within this run (reference: the hand as it runs by default, '
                  'single-threaded executor and direct wiring, same fingers and rate)',
                  table(['case', 'reference', 'p50 ratio', 'p99 ratio', 'CPU ratio'],
                        [[x['case'], x['reference'], fmt(x['p50_ratio']),
                          fmt(x['p99_ratio']), fmt(x['cpu_ratio'])]
                         for x in extra['ratios']])]
    if extra.get('floor_ratios'):
        parts += ['### Ratios to the floor within this run (the floor: only the work each '
                  'sample needs, no executor; same fingers and rate; `control only` cases '
                  'without their simulator process)',
                  table(['case', 'floor', 'CPU %', 'floor CPU %', 'CPU ratio', 'samples',
                         'floor samples', 'CPU per sample ratio', 'p99 ratio'],
                        [[x['case'], x['reference'], fmt(x['cpu_percent'], 1, 1),
                          fmt(x['floor_cpu_percent'], 1, 1), fmt(x['cpu_ratio']),
                          str(x['samples']), str(x['floor_samples']),
                          fmt(x['cpu_per_sample_ratio']), fmt(x['p99_ratio'])]
                         for x in extra['floor_ratios']])]
        by_case = {x['case']: x for x in extra['floor_ratios']}
        for rate, limit in FLOOR_TARGETS.items():
            x = by_case.get(PipelineCase('hand', FINGERS, rate).name)
            if x is not None:
                verdict = 'met' if x['cpu_ratio'] <= limit else 'missed'
                parts.append(f'Target (composed hand, 5 fingers, {rate} sps): CPU '
                             f'{x["cpu_ratio"]:.2f}x the floor, '
                             f'{x["cpu_per_sample_ratio"]:.2f}x per sample read (target '
                             f'<= {limit:g}x: {verdict}).')
    if extra.get('simulator_share'):
        parts += ['### Share of the simulator (composed hand, 5 fingers)',
                  table(['case', 'hand with its simulator %', 'hand, simulator apart %',
                         'share %', 'muscle_sim process (100 Hz timer) %'],
                        [[x['case'], fmt(x['with_percent'], 1, 1),
                          fmt(x['without_percent'], 1, 1), fmt(x['share_percent'], 1, 1),
                          fmt(x['process_percent'], 1, 1)] for x in extra['simulator_share']])]
    target = next((r for r in rows if r['case'] == PipelineCase(
        'hand', FINGERS, 80, 'single').name and 'error' not in r), None)
    if target is not None:
        p99 = target['latency'].get('p99_ms', float('inf'))
        cpu = target['cpu']['total_percent']
        lat_ok = 'met' if p99 <= TARGET_P99_MS else 'missed'
        cpu_ok = 'met' if cpu <= TARGET_CPU_PERCENT else 'missed'
        parts.append(f'Target (composed hand, 5 fingers, 80 sps): p99 {p99:.3f} ms '
                     f'(target <= {TARGET_P99_MS} ms: {lat_ok}), CPU {cpu:.1f} % of one core '
                     f'(target <= {TARGET_CPU_PERCENT} %: {cpu_ok}).')
    states = extra.get('state_topics')
    if states:
        fs = states['force_states']
        parts += ['### Planner interface: state topics at 5 fingers x 80 sps (composed hand)',
                  table(['measure', 'value'], [
                      ['sample -> force_states delay p50 / p99 / max ms',
                       f'{fmt(fs.get("p50_ms"), 1, 3)} / {fmt(fs.get("p99_ms"), 1, 3)} / '
                       f'{fmt(fs.get("max_ms"), 1, 3)}'],
                      ['force_states messages/s', fmt(fs.get('per_s'), 1, 1)],
                      ['force_status messages/s (5 fingers)',
                       fmt(states.get('force_status_per_s'), 1, 1)],
                      ['CPU with the state topics %', f'{states["cpu_percent"]:.1f}'],
                      ['CPU at their minimum %',
                       fmt(states.get('reference_cpu_percent'), 1, 1)],
                      ['CPU ratio (with / minimum)', fmt(states.get('cpu_ratio'))]])]
    floods = [r for r in rows if r.get('flood_hz') and 'error' not in r]
    if floods:
        ref = {x['case']: x for x in extra.get('ratios', [])}
        parts += ['### A command topic flooded (one default-QoS publisher on '
                  '`<ns>/index/force_setpoint`)',
                  table(['case', 'sent/s', 'p99 ms', 'p99 ratio to no flood', 'CPU ratio'],
                        [[r['case'], fmt(r['flood'].get('rate_hz'), 1, 0),
                          fmt(r['latency'].get('p99_ms'), 1, 3),
                          fmt(ref.get(r['case'], {}).get('p99_ratio')),
                          fmt(ref.get(r['case'], {}).get('cpu_ratio'))] for r in floods])]
    prof = extra.get('profile')
    if prof and 'top_self' in prof:
        parts += [f'### Profile of {prof["case"]} (cProfile, by own time)',
                  table(['function', 'calls', 'self s', 'cumulative s'],
                        [[e['function'], str(e['calls']), f'{e["self_s"]:.3f}',
                          f'{e["cumulative_s"]:.3f}'] for e in prof['top_self']])]
    return '\n\n'.join(parts) + '\n'
