"""
Live regression: replay a bag's inputs into running force_controller nodes over DDS.

The nodes (``<ns>/<finger>/force_controller``, freshly started, nothing else of the hand
running) first get the recording-time parameters (SetParameters; or those of a params
file), then the bag's force samples, setpoints, trajectories and e-stop messages are
published with their recorded timing while their ``<ns>/<finger>/voltage_squared`` is
collected. The bag's hand may have been recorded in another namespace: its topics are then
published under ``<ns>``.

**Matching rule (live).** Timing over DDS is not repeatable to the sample, so commands are
attributed to samples: in both the bag and the live run, the first command received after
sample k and before sample k+1 is sample k's command, and the two are compared within the
tolerance. Any further commands in that interval (e-stop and watchdog zeros, whose count
depends on the watchdog timer's phase) must have the same distinct values in both runs. A
node that ran behind (no command after sample k, two after sample k+1) answered sample k
late: the first of the two is k's (:func:`attribute`).
Comparing starts at the first sample from which both runs answer the next
:data:`~tcp_muscle_control.bag.regression.SYNC_SAMPLES` samples with exactly one command each
(a freshly started node sends watchdog zeros until samples arrive); commands before it are
skipped.

**Where inputs are published.** As offline (doc/bags.md), each input is delivered where the
finger's recorded ``force_status`` shows it took effect, not at its receive time in the bag:
one the node applied in another sample interval than the recorder received it in is
published in the middle of that interval
(:func:`~tcp_muscle_control.bag.regression.effect_times`). The recorded ``force_status``
itself, like the commands, is the node's output and is not replayed.
"""

import math
import threading
import time

from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from tcp_muscle_control.bag.convert import event_changes
from tcp_muscle_control.bag.player import Player
from tcp_muscle_control.bag.recorder import rclpy_qos
from tcp_muscle_control.bag.regression import (effect_times, FingerResult, hand_in_bag,
                                               input_topics, Pair, Report, SYNC_SAMPLES)
from tcp_muscle_control.bag.storage import BagError, BagReader
from tcp_muscle_control.bag.topics import (COMMAND, command_topic, force_topic, move_topic,
                                           PARAMETER_EVENTS_TOPIC)
from tcp_muscle_control.hand_names import check_namespace, controller_node, FINGERS
from tcp_muscle_control.params.controller import CONTROLLER_PARAMS, load_finger_config

_SETTABLE = frozenset(s.name for s in CONTROLLER_PARAMS if not s.read_only)


def attribute(samples_s, commands):
    """
    Split commands by sample interval.

    The first command received after sample k and before sample k+1 is sample k's. A node
    that ran behind answers samples after the next ones were published: a run of intervals
    without a command, followed by an interval with more commands than the run is long, gets
    its commands back in order, one each, from that interval, when what that interval keeps
    holds a command other than 0 (its own answer, not a watchdog or e-stop zero).

    :param samples_s: sorted sample times, s.
    :param commands: ``[(t_s, u)]`` sorted by time.
    :return: ``[(first command or None, set of the other values)]`` per sample.
    """
    per = [[] for _ in samples_s]
    k = -1
    for t_s, u in commands:
        while k + 1 < len(samples_s) and samples_s[k + 1] <= t_s:
            k += 1
        if k >= 0:
            per[k].append((t_s, u))
    k = 0
    while k < len(per):
        if per[k]:
            k += 1
            continue
        late = k
        while late < len(per) and not per[late]:
            late += 1
        # The interval must keep a command that is not a zero: a lost sample (no answer)
        # followed by the next one's answer and a watchdog or e-stop zero is not a lag.
        if late < len(per) and any(u != 0.0 for _, u in per[late][late - k:]):
            for m in range(k, late):
                per[m].append(per[late].pop(0))
        k = late
    return [[p[0] if p else None, {round(u, 6) for _, u in p[1:]}] for p in per]


def _sync(rec, live, run=SYNC_SAMPLES):
    """First sample from which both runs answer ``run`` samples in a row exactly once."""
    def single(item):
        return item[0] is not None and not item[1]

    for k in range(min(len(rec), len(live))):
        window = range(k, min(k + run, len(rec), len(live)))
        if all(single(rec[j]) and single(live[j]) for j in window):
            return k
    return 0


def compare_attributed(finger, tolerance, rec_samples, rec_cmds, live_samples, live_cmds):
    """Compare two attributed runs sample by sample; return a FingerResult."""
    result = FingerResult(finger, tolerance)
    rec = attribute(rec_samples, rec_cmds)
    live = attribute(live_samples, live_cmds)
    if len(live) < len(rec):
        result.error = (f'{len(rec)} samples recorded but only {len(live)} reached the live '
                        'run (is the force controller running?)')
    start = _sync(rec, live)
    for k, ((r_first, r_rest), (l_first, l_rest)) in enumerate(zip(rec, live)):
        t_s = rec_samples[k]
        if k < start:
            result.skipped += (r_first is not None) + len(r_rest)
            continue
        if r_first is None and (l_first is None or k == len(rec) - 1):
            # Nothing either side, or the recording ended before the last command.
            continue
        expected = math.nan if r_first is None else r_first[1]
        got = None if l_first is None else l_first[1]
        pair = Pair(t_s, 'sample', expected, got)
        if r_first is None:
            result.unmatched_produced.append(pair)
        else:
            result.pairs.append(pair)
        # After the last sample both sides are cut short, by the end of the recording and by
        # the settle wait: the live controller's stale-watchdog zero may fall in one and not
        # in the other, and says nothing about the law.
        if r_rest != l_rest and k < len(rec) - 1:
            result.unmatched_recorded.append(Pair(
                t_s, f'other commands after the sample: recorded {sorted(r_rest)}, '
                f'live {sorted(l_rest)}', math.nan, None))
    return result


def replay_gap(rec_samples, live_samples, rate, timeout_s):
    """
    Find where the live replay itself stalled longer than the stale timeout.

    That is the first gap between published samples that exceeds the timeout where the
    recorded gap (at ``rate``) did not. A node then sends a watchdog zero the recording does
    not have: a finding about the machine (too busy to publish in time), not about the
    controller.

    :return: ``(recorded time of the sample after the gap, live gap s, recorded gap s)``,
        or None.
    """
    for k in range(1, min(len(rec_samples), len(live_samples))):
        live = live_samples[k] - live_samples[k - 1]
        recorded = (rec_samples[k] - rec_samples[k - 1]) / rate
        if live > timeout_s >= recorded:
            return rec_samples[k], live, recorded
    return None


class _Collector(Node):
    """Collects live commands and the sample publication times."""

    def __init__(self, fingers, namespace, **kwargs):
        super().__init__('regress_live', **kwargs)
        self.namespace = namespace
        self.lock = threading.Lock()
        self.commands = {f: [] for f in fingers}
        for finger in fingers:
            self.create_subscription(Float64, command_topic(finger, namespace),
                                     self._callback(finger), rclpy_qos(COMMAND))

    def _callback(self, finger):
        def callback(msg):
            with self.lock:
                self.commands[finger].append((time.monotonic(), float(msg.data)))
        return callback

    def set_parameters(self, finger, values, executor, timeout_s):
        node = controller_node(self.namespace, finger)
        client = self.create_client(SetParameters, f'{node}/set_parameters')
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise BagError(f'{node} is not running')
        params = [Parameter(n, value=v).to_parameter_msg() for n, v in sorted(values.items())
                  if n in _SETTABLE and v is not None]
        future = client.call_async(SetParameters.Request(parameters=params))
        while not future.done():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise BagError(f'{node}: set_parameters timed out')
        refused = [r.reason for r in future.result().results if not r.successful]
        self.destroy_client(client)
        if refused:
            raise BagError(f'{node} refused the parameters: ' + '; '.join(refused))


class _TimedPlayer(Player):
    """
    A Player that notes when it published each force sample.

    :param retime: ``{(topic, recorded ns): ns}``: messages to publish at another time.
    """

    def __init__(self, *args, sample_topics=(), retime=None, **kwargs):
        super().__init__(*args, **kwargs)
        if retime:
            self._messages = sorted(
                ((topic, retime.get((topic, t_ns), t_ns), data)
                 for topic, t_ns, data in self._messages), key=lambda m: m[1])
        self.sample_times = {t: [] for t in sample_topics}
        for topic in self.sample_times:
            if topic in self._bag_publishers:
                self._bag_publishers[topic] = _Noting(self._bag_publishers[topic],
                                                      self.sample_times[topic])


class _Noting:
    def __init__(self, publisher, times):
        self.publisher = publisher
        self.times = times

    def publish(self, data):
        self.times.append(time.monotonic())
        self.publisher.publish(data)


def live_retiming(path, fingers, namespace):
    """
    Return ``{(topic, recorded ns): ns}``: the inputs a live replay publishes elsewhere.

    Each finger's inputs go where its recorded ``force_status`` shows they took effect
    (:func:`~tcp_muscle_control.bag.regression.effect_times`). A hand-level input (all
    fingers at once, the e-stop) is published once: the first finger that moves it decides.
    """
    read = set()
    for finger in fingers:
        read |= set(input_topics(finger, namespace))
    with BagReader(path) as bag:
        messages = list(bag.decoded(read))
    out = {}
    for finger in fingers:
        for index, t_ns in effect_times(messages, finger, namespace).items():
            item = messages[index][0]
            out.setdefault((item.topic, item.timestamp_ns), t_ns)
    return out


def _recorded_runs(path, fingers, namespace):
    with BagReader(path) as bag:
        present = set(bag.topics)
        fingers = [f for f in (fingers or FINGERS)
                   if force_topic(f, namespace) in present
                   and command_topic(f, namespace) in present]
        runs = {f: ([], []) for f in fingers}
        params = {f: {} for f in fingers}
        kinds = {}
        for finger in fingers:
            kinds[force_topic(finger, namespace)] = (finger, 'sample')
            kinds[command_topic(finger, namespace)] = (finger, 'command')
        nodes = {controller_node(namespace, f): f for f in fingers}
        started = set()
        for item, msg in bag.decoded(set(kinds) | {PARAMETER_EVENTS_TOPIC}):
            t_s = item.timestamp_ns * 1e-9
            if item.topic == PARAMETER_EVENTS_TOPIC:
                finger = nodes.get(msg.node)
                if finger is not None and finger not in started:
                    params[finger].update(event_changes(msg)[1])
                continue
            finger, kind = kinds[item.topic]
            if kind == 'sample':
                runs[finger][0].append(t_s)
                started.add(finger)
            else:
                runs[finger][1].append((t_s, float(msg.data)))
    return fingers, runs, params


def regress_live(path, params_file=None, fingers=None, tolerance=1e-6, rate=1.0,
                 context=None, timeout_s=10.0, settle_s=1.0, namespace=None,
                 bag_namespace=None):
    """
    Replay a bag into running force controllers and compare what they publish.

    :param params_file: parameters to set instead of the recorded ones; the sections that
        apply are those of the recorded controllers (``<bag_namespace>/<f>/...``).
    :param context: an rclpy Context (default: the global one, already initialised).
    :param settle_s: wait this long for discovery before, and for late commands after.
    :param namespace: the running controllers' hand namespace (default: the bag's).
    :param bag_namespace: the hand's namespace in the bag (default: detected).
    :return: a :class:`~tcp_muscle_control.bag.regression.Report`.
    :raises BagError: for an unreadable bag or a controller that is missing or refuses.
    :raises NamespaceError: for an invalid namespace, or none found in the bag.
    """
    with BagReader(path) as bag:
        bag_namespace, note = hand_in_bag(bag, bag_namespace)
    namespace = check_namespace(namespace) if namespace is not None else bag_namespace
    fingers, runs, params = _recorded_runs(path, fingers, bag_namespace)
    if not fingers:
        raise BagError(f'{path}: no finger has recorded force samples and commands')
    kwargs = {} if context is None else {'context': context}
    executor = SingleThreadedExecutor(**kwargs)
    collector = _Collector(fingers, namespace, **kwargs)
    executor.add_node(collector)
    inputs = set()
    for finger in fingers:
        inputs |= {t for t, kind in input_topics(finger, bag_namespace).items()
                   if kind not in ('command', 'parameters', 'status')}
    player = None
    timeouts = {}
    try:
        for finger in fingers:
            values = (load_finger_config(params_file, finger, bag_namespace).values
                      if params_file else params[finger])
            timeouts[finger] = (values.get('stale_timeout_periods', math.inf)
                                * values.get('sample_period_s', math.inf))
            if not values:
                raise BagError(f'no recording-time parameters of '
                               f'{controller_node(bag_namespace, finger)} in the bag; give '
                               '--params-file')
            collector.set_parameters(finger, values, executor, timeout_s)
        with BagReader(path) as bag:
            topics = [t for t in bag.topics if t in inputs]
        remap = {t: move_topic(t, bag_namespace, namespace) for t in topics}
        player = _TimedPlayer(path, rate, topics, remap=remap, delay_s=settle_s,
                              sample_topics=[force_topic(f, bag_namespace) for f in fingers],
                              retime=live_retiming(path, fingers, bag_namespace),
                              node_name='regress_live_player', **kwargs)
        executor.add_node(player)
        player.start()
        while not player.done.is_set():
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        results = []
        start_s = min((runs[f][0][0] for f in fingers if runs[f][0]), default=0.0)
        for finger in fingers:
            rec_samples, rec_cmds = runs[finger]
            live_samples = player.sample_times[force_topic(finger, bag_namespace)]
            with collector.lock:
                live_cmds = list(collector.commands[finger])
            result = compare_attributed(finger, tolerance, rec_samples, rec_cmds,
                                        live_samples, live_cmds)
            gap = replay_gap(rec_samples, live_samples, rate, timeouts[finger])
            if gap is not None and not result.ok:
                result.error = (
                    f'the replay fell behind: {gap[1]:.2f} s without a published sample '
                    f'before t = {gap[0] - start_s:.3f} s (recorded {gap[2]:.2f} s), longer '
                    f'than the stale timeout of {timeouts[finger]:g} s; this machine was too '
                    'busy for a live comparison, rerun it')
            results.append(result)
        notes = [f'bag {note}'] + ([f'replayed into {namespace}']
                                   if namespace != bag_namespace else [])
        return Report(f'{path} (live)', start_s, results, notes)
    finally:
        if player is not None:
            player.destroy_node()
        collector.destroy_node()
        executor.shutdown()
