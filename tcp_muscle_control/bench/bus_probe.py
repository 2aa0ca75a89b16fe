"""
Time the pipeline from outside (pure: never imports rclpy).

Two ways. The pipeline benchmark uses the emulators' timestamp hook
(:mod:`tcp_muscle_control.sim.stamp_ring`): exact CLOCK_MONOTONIC stamps of every conversion
read and every DAC update, each update tagged with the newest sample of its finger read
before it, read back after the window (:func:`read_stamps`, :func:`match_tagged`). The
polling :class:`BusProbe` below is the fallback that needs no hook.

The HX711 emulator counts every conversion it answers (``conversions`` of a finger slot) and
the TLV5628 emulator counts every update it applies to a channel (``writes`` of a channel
slot). :class:`BusProbe` polls those counters in its own process and stamps each change with
``time.monotonic_ns()`` (CLOCK_MONOTONIC, the same clock in every process), so the latency
from an ADC sample to the DAC word written for it is the time from a conversion to the next
update of that finger's channel. Both ends are seen up to one poll interval late, so a
latency is exact to about one interval; :attr:`BusProbe.poll_intervals_ns` records it.

A conversion is answered by the first update of its channel after it. When that update
comes after the next conversion, the probe cannot tell a late answer from a lost one (the
command carries no sample stamp): such a conversion counts as ``unanswered`` and the
conservative latency statistics count it at the time to that update (see
:func:`match_latencies`).
"""

import bisect
import time

import numpy as np


class BusProbe:
    """
    Poll a :class:`~tcp_muscle_control.sim.sim_bus.SimBus` and stamp counter changes.

    :param bus: an attached SimBus.
    :param fingers: finger indices (or names) to watch.
    :param channels: DAC channels to watch.
    :param clock_ns: monotonic clock in ns (injected for tests).
    """

    def __init__(self, bus, fingers, channels, clock_ns=time.monotonic_ns):
        self.bus = bus
        self.fingers = list(fingers)
        self.channels = list(channels)
        self.clock_ns = clock_ns
        self.conversions = {f: [] for f in self.fingers}
        self.writes = {c: [] for c in self.channels}
        self.skipped = 0
        self.poll_intervals_ns = []
        self._last_conv = {f: bus.conversions(f) for f in self.fingers}
        self._last_write = {c: bus.dac_writes(c) for c in self.channels}
        self._last_poll = None

    def poll(self):
        """Read every counter once; stamp the ones that changed."""
        now = self.clock_ns()
        if self._last_poll is not None:
            self.poll_intervals_ns.append(now - self._last_poll)
        self._last_poll = now
        for f in self.fingers:
            count = self.bus.conversions(f)
            if count != self._last_conv[f]:
                # Two changes between polls cannot be told apart in time; count them.
                self.skipped += count - self._last_conv[f] - 1
                self._last_conv[f] = count
                self.conversions[f].append(now)
        for c in self.channels:
            count = self.bus.dac_writes(c)
            if count != self._last_write[c]:
                self.skipped += count - self._last_write[c] - 1
                self._last_write[c] = count
                self.writes[c].append(now)

    def run(self, duration_s, interval_s=100e-6, sleep=time.sleep):
        """Poll for ``duration_s``, sleeping ``interval_s`` between polls."""
        end = self.clock_ns() + int(duration_s * 1e9)
        while self.clock_ns() < end:
            self.poll()
            sleep(interval_s)


def match_latencies(conversions_ns, writes_ns):
    """
    Pair each conversion with the DAC updates of its channel that follow it.

    :param conversions_ns: sorted conversion stamps of one finger, ns.
    :param writes_ns: sorted update stamps of that finger's channel, ns.
    :return: ``(within_ns, unanswered, every_ns)``. ``within_ns``: for each conversion
        answered before the next one, the time to that answer. ``unanswered``: conversions
        (except the last, whose answer may fall after the window) with no update before the
        next conversion. ``every_ns``: for every conversion that has a later update, the time
        to the first one; for an unanswered conversion that update may be its own late answer
        or the next sample's, so this is the conservative figure (it counts a late or lost
        answer as at least the time to the next update).
    """
    within, every, unanswered = [], [], 0
    for k, t in enumerate(conversions_ns):
        i = bisect.bisect_left(writes_ns, t)
        limit = conversions_ns[k + 1] if k + 1 < len(conversions_ns) else None
        if i < len(writes_ns):
            every.append(writes_ns[i] - t)
        if i < len(writes_ns) and (limit is None or writes_ns[i] < limit):
            within.append(writes_ns[i] - t)
        elif limit is not None:
            unanswered += 1
    return within, unanswered, every


def read_stamps(ring, fingers, channels, start_ns, end_ns):
    """
    Read the stamps a window recorded in a stamp ring.

    :param ring: a :class:`~tcp_muscle_control.sim.stamp_ring.StampRing`.
    :param fingers: finger indices.
    :param channels: DAC channels.
    :param start_ns: window start, CLOCK_MONOTONIC ns.
    :param end_ns: window end, CLOCK_MONOTONIC ns.
    :return: ``(conversions, writes, lost)``: ``{finger: [(seq, ns)]}``,
        ``{channel: [(seq, ns, tag)]}`` (entries stamped in ``[start_ns, end_ns]``) and how
        many entries had been overwritten before they were read.
    """
    from tcp_muscle_control.sim.stamp_ring import dac_stream

    lost = 0
    conversions, writes = {}, {}
    for f in fingers:
        entries, n = ring.read_since(f, 0)
        lost += n
        conversions[f] = [(q, t) for q, t, _ in entries if start_ns <= t <= end_ns]
    for c in channels:
        entries, n = ring.read_since(dac_stream(c), 0)
        lost += n
        writes[c] = [e for e in entries if start_ns <= e[1] <= end_ns]
    return conversions, writes, lost


def match_tagged(conversions, writes):
    """
    Pair each conversion with the DAC updates tagged with it (exact stamps).

    :param conversions: ``[(seq, ns)]`` of one finger, in order.
    :param writes: ``[(seq, ns, tag)]`` of that finger's channel, in order; ``tag`` is the
        finger's conversion count when the word was latched.
    :return: ``(answered_ns, unanswered, late, every_ns)``. ``answered_ns``: for each
        conversion with an update tagged with it, the time to the first such update.
        ``unanswered``: conversions (except the last) with none. ``late``: of those, how
        many are followed by an update tagged with the *next* sample that is not that
        sample's own answer, i.e. a late answer written after the next sample was read
        (over DDS the controller's answer can fall behind the next read), rather than a
        lost one. ``every_ns``: for every conversion, the time to the first update after
        it, whatever its tag (the conservative figure, as :func:`match_latencies`).
    """
    first_by_tag, count_by_tag = {}, {}
    for _, t, tag in writes:
        first_by_tag.setdefault(tag, t)
        count_by_tag[tag] = count_by_tag.get(tag, 0) + 1
    write_ns = [t for _, t, _ in writes]
    answered, every, unanswered, late = [], [], 0, 0
    for k, (seq, t) in enumerate(conversions):
        i = bisect.bisect_left(write_ns, t)
        if i < len(write_ns):
            every.append(write_ns[i] - t)
        if seq in first_by_tag:
            answered.append(first_by_tag[seq] - t)
        elif k + 1 < len(conversions):
            unanswered += 1
            if count_by_tag.get(conversions[k + 1][0], 0) > 1:
                late += 1
    return answered, unanswered, late, every


def latency_stats(latencies_ns):
    """Return p50, p99, max and mean of latencies, in ms (empty input: no keys but count)."""
    arr = np.asarray(latencies_ns, dtype=float) / 1e6
    out = {'count': int(arr.size)}
    if arr.size:
        out.update({'p50_ms': float(np.percentile(arr, 50)),
                    'p99_ms': float(np.percentile(arr, 99)), 'max_ms': float(arr.max()),
                    'mean_ms': float(arr.mean())})
    return out


def period_jitter(stamps_ns, period_s):
    """
    Jitter of a periodic event: deviations of its intervals from the nominal period.

    :return: ``{'count', 'mean_period_ms', 'std_ms', 'p99_abs_dev_ms', 'max_abs_dev_ms'}``.
    """
    intervals = np.diff(np.asarray(stamps_ns, dtype=float)) / 1e6
    out = {'count': int(intervals.size)}
    if intervals.size:
        dev = np.abs(intervals - period_s * 1e3)
        out.update({'mean_period_ms': float(intervals.mean()), 'std_ms': float(intervals.std()),
                    'p99_abs_dev_ms': float(np.percentile(dev, 99)),
                    'max_abs_dev_ms': float(dev.max())})
    return out
