"""
Which samples a command input passes on: each sample once, and none that a reader reordered.

Pure (no rclpy): :class:`~tcp_muscle_control.contract_ros.CommandInput` feeds it what rclpy's
``MessageInfo`` says of each sample, and the hand's monotonic time.

Why a rule is needed at all. A command input reads its topic through two or three
subscriptions (one per reader QoS, so that every publisher QoS reaches it, doc/qos.md). A
publisher that two of them match delivers every sample twice, and the executor takes one
message per reader per wait, so the readers' copies of one burst come out interleaved. DDS
orders one writer's samples *within* a reader, never across readers: when the best-effort
reader has lost sample ``S`` (or a reliable reader is still recovering it) and delivers the
next sample ``P`` first, the reliable reader's ``S`` comes after ``P``. Passed on, it would
leave the older command in force, silently.

The two rules, and why each is safe:

* **copy**: a sample is known by its source timestamp and its writer's sequence number,
  which every reader of it sees alike; a second copy is dropped. Two writers would have to
  stamp the same nanosecond with the same sequence number to be mistaken for each other.
* **older**: ``S`` is dropped when a sample ``P`` passed on less than :data:`REORDER_WINDOW_S`
  ago (the hand's monotonic clock) is a later sample of what, by every sign a reader has, is
  the same writer: a higher sequence number, a source stamp later by at most the window,
  and a clock offset (receive minus source time) within the window of ``S``'s. Jazzy's
  ``MessageInfo`` carries no writer id, so these signs stand for it. Two writers whose
  clocks differ by more than the window (a planner on another computer without NTP) are
  never compared, nor are one writer's samples across a clock step larger than the window,
  nor samples more than the window apart: outside it, every first copy is passed on, in
  the order it arrives. Inside it, two writers on clocks in step within the window that
  command within the same half second are ordered by their stamps, as their samples would
  have been by the network.

An input whose callbacks get no ``MessageInfo`` (Jazzy's ``EventsExecutor``) uses
:class:`CopyFilter`: a copy is an equal message that another reader passed on within
:data:`COPY_WINDOW_S`; the order is not checked.
"""

import collections

#: How close, s, two samples must be (in stamp, clock offset and pass time) to be ordered.
REORDER_WINDOW_S = 0.5
#: How many recent samples are remembered to drop their other copies.
SEEN_WINDOW = 128
#: Without ``MessageInfo``: a message equal to one another reader passed on this recently
#: is a copy of it, s.
COPY_WINDOW_S = 0.5

#: The reasons a sample is dropped, as counted on ``/diagnostics`` (``dropped_<reason>``).
COPY = 'copy'
OLDER = 'older'
REASONS = (COPY, OLDER)

_NS = 1_000_000_000


class SampleOrder:
    """
    Decide, sample by sample, whether a command input passes a sample on.

    :param newest_only: apply the ``older`` rule (a command input); False keeps every
        first copy (a recorder).
    :param window_s: :data:`REORDER_WINDOW_S`.
    """

    def __init__(self, newest_only=True, window_s=REORDER_WINDOW_S):
        self.newest_only = newest_only
        self.window_ns = int(window_s * _NS)
        self._window_s = float(window_s)
        self._seen = collections.deque()
        self._seen_set = set()
        # (pass time s, source ns, sequence, clock offset ns or None), newest last.
        self._passed = collections.deque()

    def judge(self, source_ns, sequence, received_ns, now_s, exempt=False):
        """
        Return '' to pass a sample on, else the reason to drop it (:data:`COPY`, :data:`OLDER`).

        :param source_ns: the writer's source timestamp, ns (its own clock).
        :param sequence: the writer's publication sequence number.
        :param received_ns: when this host received it, ns (0: unknown).
        :param now_s: the hand's monotonic time, s.
        :param exempt: never drop as older (an e-stop that latches).
        """
        key = (source_ns, sequence)
        if key in self._seen_set:
            return COPY
        offset = received_ns - source_ns if received_ns else None
        passed = self._passed
        while passed and now_s - passed[0][0] > self._window_s:
            passed.popleft()
        # Its other copies are copies, whether this one is passed on or not.
        self._seen.append(key)
        self._seen_set.add(key)
        if len(self._seen) > SEEN_WINDOW:
            self._seen_set.discard(self._seen.popleft())
        if self.newest_only and not exempt and self._reordered(source_ns, sequence, offset):
            return OLDER
        if self.newest_only:
            passed.append((now_s, source_ns, sequence, offset))
        return ''

    def _reordered(self, source_ns, sequence, offset):
        window = self.window_ns
        for _, p_source, p_sequence, p_offset in self._passed:
            if not (p_sequence > sequence and 0 < p_source - source_ns <= window):
                continue
            if offset is None or p_offset is None or abs(p_offset - offset) <= window:
                return True
        return False


class CopyFilter:
    """
    Without ``MessageInfo``: drop a message equal to one another reader passed on just before.

    :param window_s: :data:`COPY_WINDOW_S`.
    """

    def __init__(self, window_s=COPY_WINDOW_S):
        self.window_s = float(window_s)
        self._recent = collections.deque()

    def judge(self, msg, reader, now_s):
        """Return '' to pass ``msg`` (from reader index ``reader``) on, else :data:`COPY`."""
        while self._recent and now_s - self._recent[0][0] > self.window_s:
            self._recent.popleft()
        for _, readers, seen in self._recent:
            if reader not in readers and seen == msg:
                readers.add(reader)
                return COPY
        self._recent.append((now_s, {reader}, msg))
        return ''


def drop_summary(counts_by_topic):
    """
    Return the ``/diagnostics`` values of a node's dropped input samples.

    :param counts_by_topic: ``{topic: {reason: count}}``.
    :return: ``{'dropped_copy': '3', 'dropped_older': '0', 'dropped_by_topic': '...'}``;
        ``dropped_by_topic`` names each topic with a drop (``/hand/estop: 2 copy``), or
        is ``none``.
    """
    totals = {reason: 0 for reason in REASONS}
    parts = []
    for topic, counts in sorted(counts_by_topic.items()):
        words = [f'{counts[r]} {r}' for r in REASONS if counts.get(r)]
        for reason in REASONS:
            totals[reason] += counts.get(reason, 0)
        if words:
            parts.append(f'{topic}: {", ".join(words)}')
    values = {f'dropped_{reason}': str(n) for reason, n in totals.items()}
    values['dropped_by_topic'] = '; '.join(parts) or 'none'
    return values
