"""
Offline regression: replay a bag's recorded inputs through FingerLoop and compare commands.

For each finger that has recorded force samples, the bag's messages are turned into one
time-ordered event stream (receive time in the bag; ties keep the bag's order) and fed to
:class:`~tcp_muscle_control.control.finger_loop.FingerLoop` exactly as ``force_controller``'s
callbacks feed it (``<ns>`` is the hand's namespace, default ``/hand``):

========================================  ================================================
recorded topic                            what the loop gets
========================================  ================================================
``<ns>/<f>/force`` (WrenchStamped)       ``on_sample(force.z, header.stamp, t)``: one step
                                          per sample, its command is due
``<ns>/<f>/force_setpoint`` (Float64)    ``set_setpoint`` (a refused one changes nothing)
``<ns>/force_setpoints`` (JointState)    the same, after the node's whole-message checks
``<ns>/force_trajectory``                 ``follow`` after the same whole-message checks,
(JointTrajectory)                         from its stamp (a zero stamp: its receive time)
``<ns>/estop`` (Bool)                    ``set_estop``; latching makes a 0 command due
``/parameter_events`` for the node        ``reconfigure`` (effective at the next sample)
========================================  ================================================

**Matching rule.** The loop's commands and the recorded ``<ns>/<f>/voltage_squared``
messages are paired in order: the k-th command the loop produces with the k-th recorded one,
each compared within ``tolerance`` (V**2). A recorded command for which the loop has nothing
due is a watchdog zero when ``check_stale`` at its receive time (plus ``slack_s`` for the
transport) says the measurement is stale, else it is held until the loop produces its next
command (so a command that reached the recorder before its sample still pairs). Recorded
commands before the finger's first recorded sample are not compared (the node's state then
is unknown), nor are the loop's commands from the last ``slack_s`` of the bag that the
recording ended before receiving.

**Races.** An input and a sample received within ``slack_s`` of each other may have reached
the node in the other order; on a divergence such pairs are tried swapped, and a swap is
kept when the first divergence moves later (at most :data:`MAX_REORDERS`). The window grows
by the samples' backlog: a sample that reached the bag later after its stamp than the
finger's least lag shows the node (or the recorder) running behind by the difference, and
an input received then may have been handled that much later or earlier, so it may move
past several samples, one kept swap at a time.

**Where an input took effect.** Before that, each input is moved to the sample interval
where the finger's recorded ``<ns>/force_status`` shows it took effect: the status the node
publishes on applying it carries the stamp of the last sample it had handled
(:func:`place_inputs_where_they_took_effect`); this covers a node whose executor lagged its
loop, and a recorder that got a latched input long after the node.

**Where comparing starts.** At the first recorded sample from which the next
:data:`SYNC_SAMPLES` sample intervals each hold exactly one recorded command: before that the
node may not yet have received the samples the recorder got (discovery), or was still
sending start-up watchdog zeros. Earlier samples and commands are skipped (counted);
setpoints, e-stop and parameters before it still apply.

**Initial state.** The parameters in force are those of the bag's first
``/parameter_events`` message(s) for ``<ns>/<f>/force_controller`` (the recorder's
snapshot, or the node's own declarations when the recording began first), or a
``--params-file``. When a finger is already being driven at its first recorded sample (the
bag began mid-run), the integral before the bag is unknown: the law is preset bumplessly
so its first output equals the recorded one, and that first pair counts as *aligned*, not
compared.

Service calls (``~/enable``, ``~/reset_integral``, the ``<ns>/estop`` service) are not in
a bag; a run that used them shows up as divergences at those instants.

**Trajectories.** A trajectory is evaluated at the sample stamps, so one with a stamp
replays exactly. One with a zero stamp ("start now") started when the node received it,
which the replay takes to be when the recorder received it: a ramp then replays within the
transport delay of its start (HandClient and ``grasp`` always stamp theirs). A trajectory
stamped before the finger's first recorded sample but received later (a latched one the
recorder discovered late) is applied before that sample, in stamp order. The replay
checks hand-level messages against the finger's own ``max_force_n`` only; a message a node
refused for another finger's limit shows up as a divergence.
"""

from dataclasses import dataclass, field
import math
from typing import List, Optional

from tcp_muscle_control.bag.convert import event_changes, snapshot_yaml, stamp_ns
from tcp_muscle_control.bag.storage import BagError, BagReader
from tcp_muscle_control.bag.topics import (command_topic, estop_topic, force_topic,
                                           PARAMETER_EVENTS_TOPIC, resolve_namespace,
                                           setpoint_topic, setpoints_topic, status_topic,
                                           trajectory_topic)
from tcp_muscle_control.control.finger_loop import (FingerLoop, joint_setpoints_problem,
                                                    SetpointError)
from tcp_muscle_control.control.trajectory import (parse_profile, trajectory_content,
                                                   trajectory_start_s, TrajectoryError)
from tcp_muscle_control.hand_names import controller_node, DEFAULT_NAMESPACE, FINGERS
from tcp_muscle_control.params.controller import (CONTROLLER_PARAMS, load_finger_config,
                                                  make_finger_loop)
from tcp_muscle_control.params.spec import ParameterError

DEFAULT_TOLERANCE_V2 = 1e-6
DEFAULT_SLACK_S = 0.05
# Samples in a row, each answered by exactly one command, that mark where comparing starts.
SYNC_SAMPLES = 3
# At most this many input/sample orders are swapped to explain a race (see regress_bag).
MAX_REORDERS = 8
# The inputs the node's force_status announces, placed where they took effect.
_PLACED_INPUTS = ('setpoint', 'joint_setpoints', 'trajectory', 'estop')
_CONTROLLER_NAMES = frozenset(s.name for s in CONTROLLER_PARAMS)


@dataclass
class Pair:
    """One compared command: when, why it was due, recorded (expected) and regressed (got)."""

    time_s: float
    source: str
    expected: float
    got: Optional[float]

    def error(self):
        if self.got is None:
            return math.inf
        return abs(self.got - self.expected)


@dataclass
class FingerResult:
    """The comparison of one finger."""

    finger: str
    tolerance: float
    pairs: List[Pair] = field(default_factory=list)
    aligned: int = 0
    skipped: int = 0
    unmatched_recorded: List[Pair] = field(default_factory=list)
    unmatched_produced: List[Pair] = field(default_factory=list)
    error: str = ''
    reordered: int = 0

    @property
    def divergences(self):
        bad = [p for p in self.pairs if not p.error() <= self.tolerance]
        return sorted(bad + self.unmatched_recorded + self.unmatched_produced,
                      key=lambda p: p.time_s)

    @property
    def ok(self):
        return not self.error and not self.divergences

    @property
    def max_error(self):
        errors = [p.error() for p in self.pairs if p.got is not None]
        return max(errors) if errors else 0.0

    def first_divergence_text(self, t0_s=0.0):
        if self.error:
            return f'{self.finger}: {self.error}'
        bad = self.divergences
        if not bad:
            return ''
        p = bad[0]
        got = 'nothing' if p.got is None else f'{p.got:.9g}'
        expected = 'nothing' if math.isnan(p.expected) else f'{p.expected:.9g}'
        return (f'{self.finger}: first divergence at t = {p.time_s - t0_s:.3f} s '
                f'({p.source}): expected {expected} V^2, got {got} V^2')

    def summary(self):
        if self.error:
            return f'{self.finger:7s} ERROR {self.error}'
        state = 'ok  ' if self.ok else 'FAIL'
        return (f'{self.finger:7s} {state} {len(self.pairs)} compared, '
                f'{len(self.divergences)} outside {self.tolerance:g} V^2, '
                f'max |error| {self.max_error:.3g} V^2, {self.aligned} aligned, '
                f'{self.skipped} skipped'
                + (f', {self.reordered} input(s) reordered' if self.reordered else ''))


@dataclass
class Report:
    """The result of a regression run over a bag."""

    path: str
    start_s: float
    results: List[FingerResult]
    # Lines printed before the summary: the namespace used, topics skipped.
    notes: List[str] = field(default_factory=list)

    @property
    def ok(self):
        return bool(self.results) and all(r.ok for r in self.results)

    def text(self):
        lines = [f'regress {self.path}:'] + [f'  {note}' for note in self.notes]
        if not self.results:
            lines.append('  no finger has recorded force samples and commands')
        for result in self.results:
            lines.append('  ' + result.summary())
        firsts = [r for r in self.results if not r.ok]
        if firsts:
            first = min(firsts, key=lambda r: (r.divergences[0].time_s if r.divergences
                                               else -math.inf))
            lines.insert(1 + len(self.notes), first.first_divergence_text(self.start_s))
        lines.append('PASS' if self.ok else 'FAIL')
        return '\n'.join(lines)


@dataclass(order=True)
class _Event:
    t_ns: int
    order: int
    kind: str = field(compare=False)
    value: object = field(compare=False)


def input_topics(finger, namespace=DEFAULT_NAMESPACE):
    """Return ``{topic: event kind}``: what regress reads of one finger of the hand."""
    return {force_topic(finger, namespace): 'sample',
            setpoint_topic(finger, namespace): 'setpoint',
            command_topic(finger, namespace): 'command',
            setpoints_topic(namespace): 'joint_setpoints', estop_topic(namespace): 'estop',
            trajectory_topic(namespace): 'trajectory', PARAMETER_EVENTS_TOPIC: 'parameters',
            status_topic(namespace): 'status'}


def _finger_events(messages, finger, namespace=DEFAULT_NAMESPACE):
    """Split decoded bag messages into one finger's ordered event list."""
    node = controller_node(namespace, finger)
    topics = input_topics(finger, namespace)
    events = []
    for order, (item, msg) in enumerate(messages):
        kind = topics.get(item.topic)
        if kind is None:
            continue
        if kind == 'parameters':
            target, values, _ = event_changes(msg)
            if target != node:
                continue
            value = {k: v for k, v in values.items() if k in _CONTROLLER_NAMES}
        elif kind == 'sample':
            value = (float(msg.wrench.force.z), stamp_ns(msg.header.stamp))
        elif kind in ('setpoint', 'command', 'estop'):
            value = msg.data
        elif kind == 'status':
            value = next(({kv.key: kv.value for kv in st.values} for st in msg.status
                          if st.name == finger), None)
            if value is None:
                continue
        else:
            value = msg
        events.append(_Event(item.timestamp_ns, order, kind, value))
    events.sort()
    _latched_trajectories_first(events)
    statuses = [ev.value for ev in events if ev.kind == 'status']
    events = [ev for ev in events if ev.kind != 'status']
    return place_inputs_where_they_took_effect(events, statuses, finger)


def _announcements(statuses):
    """
    Yield ``(kind, status)`` for each status that shows an input taking effect.

    The node publishes ``force_status`` under its lock right after it applies a new target
    (its ``target_stamp`` changes; ``source`` says setpoint or trajectory) or latches or
    releases the e-stop (``mode`` enters or leaves ``estop``), and after every sample; one
    writer's messages reach the recorder in the order they were sent.
    """
    previous = None
    for status in statuses:
        if previous is not None:
            if status.get('target_stamp') != previous.get('target_stamp') and \
                    status.get('source') in ('setpoint', 'trajectory'):
                yield status['source'], status
            if (status.get('mode') == 'estop') != (previous.get('mode') == 'estop'):
                yield ('latch' if status.get('mode') == 'estop' else 'release'), status
        previous = status


def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _announces(kind, status, ev, finger):
    """Say whether input event ``ev`` is the one the status announcement shows."""
    if kind == 'latch' or kind == 'release':
        return ev.kind == 'estop' and bool(ev.value) == (kind == 'latch')
    if kind == 'trajectory':
        if ev.kind != 'trajectory':
            return False
        # A stamped profile starts at its stamp, which the status shows as target_stamp.
        stamp = stamp_ns(ev.value.header.stamp)
        target = _number(status.get('target_stamp'))
        return stamp <= 0 or target is None or abs(stamp - target * 1e9) <= 1000
    value = ev.value if ev.kind == 'setpoint' else None
    if ev.kind == 'joint_setpoints' and finger in list(ev.value.name):
        value = list(ev.value.effort)[list(ev.value.name).index(finger)]
    target = _number(status.get('target_n'))
    return value is not None and target is not None and abs(float(value) - target) <= 1e-6


def place_inputs_where_they_took_effect(events, statuses, finger):
    """
    Move each input to the sample interval where the node's own status shows it took effect.

    The recorder receives an input and the samples independently of the node: under load
    the node may take a setpoint several samples after the recorder got it, or the recorder
    get a (reliable, latched) setpoint long after the node acted on it. The finger's recorded
    ``force_status`` settles it: the status that announces the input (see
    :func:`_announcements`) carries ``stamp``, the stamp of the last sample the node had
    handled, so the input took effect after that sample and before the next one. Inputs are
    matched to announcements in order and by content (the target's value for a setpoint,
    the stamp of a stamped trajectory, latch or release for the e-stop); an input without an
    announcement (refused, or no status recorded) stays where the recorder put it. A
    trajectory stamped zero ("start now") started at the node's now, the announced
    ``target_stamp``, which then becomes its time, so it replays exactly.

    :param events: the finger's events in the recorder's order (no status events).
    :param statuses: the finger's ``force_status`` values (key -> text), in recorded order.
    :return: the events, the announced inputs moved before the first sample stamped after
        the announced ``stamp`` (before the first sample when none had been handled).
    """
    inputs = [ev for ev in events if ev.kind in _PLACED_INPUTS]
    placed = {}
    taken = set()
    for kind, status in _announcements(statuses):
        ev = next((e for e in inputs if e.order not in taken
                   and _announces(kind, status, e, finger)), None)
        if ev is None:
            continue
        taken.add(ev.order)
        after_s = _number(status.get('stamp'))
        placed[ev.order] = None if after_s is None else int(round(after_s * 1e9))
        start_s = _number(status.get('target_stamp'))
        if kind == 'trajectory' and start_s is not None and \
                stamp_ns(ev.value.header.stamp) <= 0:
            # "Start now" meant the node's now, which the status tells exactly.
            ev.t_ns = int(round(start_s * 1e9))
    if not placed:
        return events
    out = [ev for ev in events if ev.order not in placed]
    moved = [ev for ev in events if ev.order in placed]
    for ev in moved:
        after_ns = placed[ev.order]
        # Before the first sample stamped later than the announced one (1 us: the status
        # carries the stamp as decimal seconds); after everything if there is none.
        index = next((i for i, e in enumerate(out) if e.kind == 'sample'
                      and (after_ns is None or e.value[1] > after_ns + 1000)), len(out))
        out.insert(index, ev)
    return out


def effect_times(messages, finger, namespace=DEFAULT_NAMESPACE):
    """
    Return ``{message index: time, ns}``: when a replay should deliver each placed input.

    For a live replay, which can only publish at times: each of the finger's inputs whose
    place (:func:`place_inputs_where_they_took_effect`) is another sample interval than its
    receive time's gets the middle of that interval (receive times of the samples either
    side), far from both samples, so the node gets it there whatever the transport's jitter;
    before the first sample, it goes half a sample period before it, after the last one
    half a period after. A "start now" trajectory gets the time it started at.

    :param messages: the decoded ``(item, msg)`` of the bag, in its order; the returned
        indices are positions in this list.
    """
    events = _finger_events(messages, finger, namespace)
    samples = [i for i, ev in enumerate(events) if ev.kind == 'sample']
    if not samples:
        return {}
    times = [events[i].t_ns for i in samples]
    half_ns = (times[-1] - times[0]) // max(2 * (len(times) - 1), 1)
    out = {}
    for i, ev in enumerate(events):
        if ev.kind not in _PLACED_INPUTS:
            continue
        received = messages[ev.order][0].timestamp_ns
        before = sum(1 for j in samples if j < i)
        low = times[before - 1] if before else None
        high = times[before] if before < len(times) else None
        if ev.t_ns != received or not ((low is None or low < received)
                                       and (high is None or received < high)):
            if ev.kind == 'trajectory' and ev.t_ns != received:
                out[ev.order] = ev.t_ns
            elif low is None:
                out[ev.order] = high - half_ns
            elif high is None:
                out[ev.order] = low + half_ns
            else:
                out[ev.order] = (low + high) // 2
    return out


def _latched_trajectories_first(events, slack_ns=int(DEFAULT_SLACK_S * 1e9)):
    """
    Put trajectories sent before the first recorded sample before it, in stamp order.

    A recording started mid-run receives the planners' latched trajectories when it
    discovers them, which may be after the first samples; one whose stamp precedes the
    first sample (by more than the transport slack) was with the node before it.
    """
    first = next((e.t_ns for e in events if e.kind == 'sample'), None)
    if first is None:
        return
    moved = False
    for ev in events:
        if ev.kind == 'trajectory' and ev.t_ns > first:
            stamp = stamp_ns(ev.value.header.stamp)
            if 0 < stamp < first - slack_ns:
                ev.t_ns = stamp
                moved = True
    if moved:
        events.sort()


def sync_index(events, run=SYNC_SAMPLES):
    """
    Return the index of the first sample from which the node was answering every sample.

    That is the first sample after which each of the next ``run`` sample intervals holds
    exactly one recorded command. Before it, the node may not yet have been receiving the
    samples the recorder got (discovery), or was still sending watchdog zeros.
    Returns None when there is no such sample.
    """
    marks = [(i, e.kind) for i, e in enumerate(events) if e.kind in ('sample', 'command')]
    samples = [j for j, (_, kind) in enumerate(marks) if kind == 'sample']
    counts = []
    for a, j in enumerate(samples):
        end = samples[a + 1] if a + 1 < len(samples) else len(marks)
        counts.append(sum(1 for _, kind in marks[j + 1:end] if kind == 'command'))
    for a in range(len(samples)):
        window = counts[a:a + run]
        # A run cut short by the end of the bag still counts.
        complete = len(window) == run or a + len(window) == len(counts)
        if window and complete and all(c == 1 for c in window):
            return marks[samples[a]][0]
    return None


class _FingerReplay:
    """Runs one finger's events through a FingerLoop and pairs the commands."""

    def __init__(self, finger, base_values, params_file, tolerance, slack_s,
                 apply_parameter_events, namespace=DEFAULT_NAMESPACE):
        self.finger = finger
        self.namespace = namespace
        self.result = FingerResult(finger, tolerance)
        self.values = dict(base_values)
        self.params_file = params_file
        self.slack_s = slack_s
        self.apply_parameter_events = apply_parameter_events
        self.loop = None
        self.produced = []      # (t_s, source, u) due, not yet paired
        self.recorded = []      # (t_s, u) received, not yet paired
        self.seen_sample = False
        self.skipped_samples = 0
        self.driven_before = False

    def _make_loop(self):
        if self.params_file is not None:
            config = load_finger_config(self.params_file, self.finger, self.namespace)
            self.loop = FingerLoop(config)
        elif self.values:
            self.loop = make_finger_loop(self.finger, self.values)
        else:
            raise BagError(f'no recording-time parameters of '
                           f'{controller_node(self.namespace, self.finger)} in the bag; give '
                           '--params-file')

    def run(self, events, end_s):
        start = sync_index(events)
        if start is None:
            self.result.skipped = sum(1 for e in events if e.kind == 'command')
            return self.result
        # Parameters announced before the first sample are the configuration the run
        # starts with, whatever their order relative to setpoints at the same instant.
        first = next(i for i, e in enumerate(events) if e.kind == 'sample')
        for ev in events[:first]:
            if ev.kind == 'parameters' and self.params_file is None:
                self.values.update(ev.value)
        for index, ev in enumerate(events):
            t_s = ev.t_ns * 1e-9
            if index < first and ev.kind == 'parameters':
                continue
            if index < start and ev.kind in ('sample', 'command'):
                self.result.skipped += ev.kind == 'command'
                if ev.kind == 'sample':
                    self.skipped_samples += 1
                    # The node may have been integrating on this sample.
                    self.driven_before |= self.loop is not None and self._driven()
                continue
            if ev.kind == 'parameters':
                self._on_parameters(ev.value, t_s)
                continue
            if self.loop is None:
                self._make_loop()
            if ev.kind == 'sample':
                self._on_sample(ev, t_s, events, index)
            elif ev.kind == 'setpoint':
                self._setpoint(ev.value)
            elif ev.kind == 'joint_setpoints':
                msg = ev.value
                if (joint_setpoints_problem(msg.name, msg.effort) is None
                        and self.finger in list(msg.name)):
                    self._setpoint(list(msg.effort)[list(msg.name).index(self.finger)])
            elif ev.kind == 'trajectory':
                self._trajectory(ev.value, t_s)
            elif ev.kind == 'estop':
                if self.loop.set_estop(bool(ev.value)) is not None and self.seen_sample:
                    self._produce(t_s, 'e-stop', 0.0)
            elif ev.kind == 'command':
                self._on_command(t_s, float(ev.value))
        for t_s, source, u in self.produced:
            if t_s < end_s - self.slack_s:
                self.result.unmatched_produced.append(Pair(t_s, source, math.nan, u))
        for t_s, u in self.recorded:
            self.result.unmatched_recorded.append(Pair(t_s, 'unexplained command', u, None))
        return self.result

    def _on_parameters(self, values, t_s):
        if not values or (self.loop is not None and not self.apply_parameter_events):
            return
        if self.loop is None:
            # Before the first input: still the configuration the run starts with.
            if self.params_file is None:
                self.values.update(values)
            return
        try:
            self.loop.reconfigure(values)
        except ParameterError as exc:
            # The node only announces accepted changes; a refusal here is itself a finding.
            self.result.unmatched_recorded.append(
                Pair(t_s, f'parameter change refused by the loop: {exc}', math.nan, None))

    def _setpoint(self, value):
        try:
            self.loop.set_setpoint(value)
        except SetpointError:
            pass

    def _trajectory(self, msg, t_s):
        limits = {self.finger: self.loop.config.max_force_n}
        try:
            profile = parse_profile(*trajectory_content(msg), limits)
            self.loop.follow(profile, trajectory_start_s(msg, t_s))
        except TrajectoryError:
            pass

    def _on_sample(self, ev, t_s, events, index):
        measured, stamp = ev.value
        stamp_s = stamp * 1e-9 if stamp > 0 else t_s
        source = 'sample'
        if not self.seen_sample:
            self.seen_sample = True
            # Commands that reached the recorder before any sample answer samples it missed.
            self.result.skipped += len(self.recorded)
            self.recorded = []
            if self._align(measured, events, index):
                source = 'aligned'
        u = self.loop.on_sample(measured, stamp_s, t_s)
        if u is not None:
            self._produce(t_s, source, u)

    def _align(self, measured, events, index):
        """
        Preset an integrating law that is driven when the bag begins; True if done.

        Its first output is made to equal the recorded command that pairs with this sample
        (the next recorded one), since the integral before the bag is unknown.
        """
        loop = self.loop
        # Driven now, and either the bag begins here (mid-run) or the node was driven on
        # samples that were skipped: its integral is then unknown.
        if not self._driven() or (self.skipped_samples and not self.driven_before):
            return False
        recorded = next((e.value for e in events[index + 1:] if e.kind == 'command'), None)
        if recorded is None:
            return False
        return loop.preset(recorded, loop.setpoint_n, measured)

    def _driven(self):
        loop = self.loop
        return loop.setpoint_n is not None and not loop.estopped and loop.enabled

    def _produce(self, t_s, source, u):
        if self.recorded:
            rec_t, rec_u = self.recorded.pop(0)
            self._pair(rec_t, source, rec_u, u)
        else:
            self.produced.append((t_s, source, u))

    def _on_command(self, t_s, u):
        if not self.seen_sample:
            self.result.skipped += 1
            return
        if self.produced:
            _, source, got = self.produced.pop(0)
            self._pair(t_s, source, u, got)
            return
        if self.loop.check_stale(t_s + self.slack_s) is not None:
            self._pair(t_s, 'stale watchdog', u, 0.0)
            return
        self.recorded.append((t_s, u))

    def _pair(self, t_s, source, expected, got):
        if source == 'aligned':
            self.result.aligned += 1
            return
        self.result.pairs.append(Pair(t_s, source, expected, got))


def hand_in_bag(bag, namespace=None):
    """
    Return ``(namespace, note)``: where the hand's topics are in an open bag.

    :param namespace: the namespace asked for, or None to detect the bag's only hand.
    :raises NamespaceError: see :func:`~tcp_muscle_control.bag.topics.resolve_namespace`.
    """
    return resolve_namespace({n: t.msgtype for n, t in bag.topics.items()}, namespace,
                             str(bag.path))


def regress_bag(path, params_file=None, fingers=None, tolerance=DEFAULT_TOLERANCE_V2,
                slack_s=DEFAULT_SLACK_S, apply_parameter_events=True, namespace=None):
    """
    Run the offline regression on a bag.

    Only the hand's topics (and ``/parameter_events``) are read; a robot bag's other topics
    are left alone, whatever their types.

    :param path: the bag.
    :param params_file: an rcl params file to use instead of the recording-time parameters.
    :param fingers: fingers to check (default: every finger with recorded samples).
    :param tolerance: largest accepted |recorded - regressed| per command, V**2.
    :param slack_s: transport allowance for the watchdog and the bag's end, s.
    :param apply_parameter_events: follow recorded run-time parameter changes.
    :param namespace: the hand's namespace in the bag (default: detected, when the bag
        holds exactly one hand; ``/hand`` when it holds none).
    :return: a :class:`Report`; its notes say which namespace was used.
    :raises BagError: for an unreadable bag or a finger without parameters.
    :raises NamespaceError: for an invalid namespace, one without the hand's topics, or a
        bag with several hands and no namespace given.
    :raises ConfigError: for a bad params file; ParameterError for bad recorded values.
    """
    with BagReader(path) as bag:
        namespace, note = hand_in_bag(bag, namespace)
        present = set(bag.topics)
        wanted = [f for f in (fingers or FINGERS)
                  if force_topic(f, namespace) in present
                  and (fingers or command_topic(f, namespace) in present)]
        read = set()
        for finger in wanted:
            read |= set(input_topics(finger, namespace))
        messages = list(bag.decoded(read))
        start_s = bag.start_ns * 1e-9
        end_s = bag.end_ns * 1e-9
        notes = [note] + bag.skipped_lines()
        others = len(present - read)
    if others:
        notes.append(f'{others} other topic(s) in the bag not read')
    results = []
    for finger in wanted:
        def run(events, finger=finger):
            replay = _FingerReplay(finger, {}, params_file, tolerance, slack_s,
                                   apply_parameter_events, namespace)
            return replay.run(events, end_s)
        results.append(_run_resolving_races(
            run, _finger_events(messages, finger, namespace), int(slack_s * 1e9)))
    return Report(str(path), start_s, results, notes)


_INPUTS = _PLACED_INPUTS + ('parameters',)


def _first_bad_s(result):
    bad = result.divergences
    return bad[0].time_s if bad else math.inf


def _backlogs_ns(events):
    """
    Return ``{sample order: backlog, ns}``: how late each sample reached the bag, beyond the least.

    A sample's lag is its receive time in the bag less its stamp. The least lag of the finger
    is the transport's; more means the node (or the recorder) was behind by that much then,
    and an input it received near that sample may have been handled that much later (or,
    with the recorder behind, earlier) than the bag's order says.
    """
    lags = {ev.order: ev.t_ns - ev.value[1] for ev in events if ev.kind == 'sample'}
    least = min(lags.values(), default=0)
    return {order: lag - least for order, lag in lags.items()}


def _run_resolving_races(run, events, slack_ns, max_swaps=MAX_REORDERS):
    """
    Run, then retry races: an input and a sample received within ``slack_ns`` (plus backlog).

    The node may have seen such a pair in the other order than the recorder. An input
    next to a sample (commands aside) at or before the first divergence is moved to the
    sample's other side; the change is kept when the first divergence moves later. The
    window grows by the sample's backlog (:func:`_backlogs_ns`): a node that runs behind
    handles an input up to that much after the recorder got it, so one input may move past
    several samples, one kept move at a time.
    """
    result = run(events)
    backlog = _backlogs_ns(events)
    tried = set()
    while not result.ok and result.reordered < max_swaps:
        bad_ns = _first_bad_s(result) * 1e9 + slack_ns
        candidate = None
        for i, ev in enumerate(events):
            if ev.t_ns > bad_ns:
                break
            if ev.kind not in _INPUTS:
                continue
            for step in (-1, 1):
                j = i + step
                while 0 <= j < len(events) and events[j].kind == 'command':
                    j += step
                if (0 <= j < len(events) and events[j].kind == 'sample'
                        and abs(events[j].t_ns - ev.t_ns)
                        <= slack_ns + backlog[events[j].order]
                        and (ev.order, events[j].order) not in tried):
                    candidate = (i, j, step)
        if candidate is None:
            break
        i, j, step = candidate
        tried.add((events[i].order, events[j].order))
        moved = list(events)
        item = moved.pop(i)
        moved.insert(j if step > 0 else j, item)
        trial = run(moved)
        if _first_bad_s(trial) > _first_bad_s(result) or trial.ok:
            trial.reordered = result.reordered + 1
            events, result = moved, trial
    return result


def recorded_parameters(path, namespace=None):
    """
    Return the recording-time controller parameters of a bag as params-file YAML text.

    Per controller: the values its ``/parameter_events`` announced before its finger's first
    recorded force sample (the recorder's snapshot, or the node's own declarations).

    :param namespace: the hand's namespace (default: detected, as :func:`regress_bag`).
    :raises BagError: for an unreadable bag; NamespaceError as :func:`regress_bag`.
    """
    values = {}
    started = set()
    with BagReader(path) as bag:
        namespace, _ = hand_in_bag(bag, namespace)
        nodes = {controller_node(namespace, f): f for f in FINGERS}
        forces = {force_topic(f, namespace): f for f in FINGERS}
        for item, msg in bag.decoded({PARAMETER_EVENTS_TOPIC} | set(forces)):
            if item.topic != PARAMETER_EVENTS_TOPIC:
                started.add(forces[item.topic])
                continue
            node, changes, _ = event_changes(msg)
            if node in nodes and nodes[node] not in started:
                values.setdefault(node, {}).update(
                    {k: v for k, v in changes.items() if k in _CONTROLLER_NAMES})
    return snapshot_yaml(values)
