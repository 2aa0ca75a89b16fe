"""
Timed force profiles and the settled flag: the pure core of ``<ns>/force_trajectory``.

A :class:`ForceProfile` is what a trajectory_msgs/JointTrajectory carries for the hand:
``fingers`` (the ``joint_names``, any subset of the five), ``times_s`` (each point's
``time_from_start``) and ``forces_n`` (each point's ``effort``, one force per finger). The
node and the offline regression build it with :func:`parse_profile`, which refuses a bad
message whole (:func:`profile_problem`), and hand each finger its :class:`Track`:

* a track starts at an absolute time (the message's ``header.stamp``, or the time it was
  received when that stamp is zero); before it the finger keeps its previous target;
* from the start it interpolates linearly between points, sample by sample, and holds the
  last point for good; a first point after ``t = 0`` is reached by a ramp from the target
  the finger had when the profile arrived (its last measured force when it had none);
* two points at the same time make a step.

:class:`SettleMonitor` decides the settled flag: the error stayed within ``band_n`` for
``dwell_s`` of sample time while the target stood still. :data:`MODES` are the finger modes
the status reports. This module never imports rclpy.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

from tcp_muscle_control.hand_names import FINGERS

# Finger modes (the ``mode`` of ``<ns>/force_status``), most severe first.
ESTOP = 'estop'
STALE = 'stale'
FAULT = 'fault'
DISABLED = 'disabled'
IDLE = 'idle'
TRACKING = 'tracking'
SETTLED = 'settled'
MODES = (ESTOP, STALE, FAULT, DISABLED, IDLE, TRACKING, SETTLED)

DEFAULT_BAND_N = 0.002
DEFAULT_DWELL_S = 0.6


class TrajectoryError(ValueError):
    """A trajectory was refused; ``reason`` says why (the same text as the message)."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


def force_problem(name, value, limit_n=None):
    """
    Return why ``value`` is not an acceptable force for finger ``name``, or None.

    :param limit_n: the finger's ``max_force_n``, or None when it is not known here.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        return f'force {value!r} for {name} is not a number'
    if not math.isfinite(value) or value < 0.0:
        return f'force {value!r} for {name} is not a finite force >= 0'
    if limit_n is not None and value > limit_n:
        return f'force {value:g} N for {name} is above its max_force_n = {limit_n:g} N'
    return None


def names_problem(names):
    """Return why ``names`` is not a set of distinct finger names, or None."""
    unknown = [n for n in names if n not in FINGERS]
    if unknown:
        return f'unknown finger name(s) {", ".join(map(repr, unknown))}'
    if len(set(names)) != len(names):
        return 'repeated finger names'
    return None


def profile_problem(names, times_s, efforts, limits_n=None):
    """
    Return why a trajectory must be refused whole, or None.

    Every controller runs this same check on the whole message, so a trajectory is applied
    by all its fingers or by none.

    :param names: the ``joint_names``.
    :param times_s: each point's ``time_from_start``, s.
    :param efforts: each point's ``effort`` (a sequence per point), N.
    :param limits_n: ``{finger: max_force_n}`` of the fingers whose limit is known.
    """
    names = list(names)
    limits_n = limits_n or {}
    if not names:
        return 'no joint_names'
    problem = names_problem(names)
    if problem:
        return problem
    times = list(times_s)
    if not times:
        return 'no points'
    if len(efforts) != len(times):
        return f'{len(times)} times but {len(efforts)} points'
    previous = 0.0
    for i, (t, point) in enumerate(zip(times, efforts)):
        if not math.isfinite(t) or t < 0.0:
            return f'point {i}: time_from_start {t!r} s is not a finite time >= 0'
        if t < previous:
            return f'point {i}: time_from_start {t:g} s is before the previous {previous:g} s'
        previous = t
        if len(point) != len(names):
            return f'point {i}: {len(names)} joint_names but {len(point)} efforts'
        for name, value in zip(names, point):
            problem = force_problem(name, value, limits_n.get(name))
            if problem:
                return f'point {i}: {problem}'
    return None


@dataclass(frozen=True)
class ForceProfile:
    """
    A validated timed force profile for some fingers (not yet given a start time).

    :param fingers: the fingers it drives, in the message's order.
    :param times_s: time from start of each point, s (non-decreasing, >= 0).
    :param forces_n: per point, one force per finger, N.
    """

    fingers: Tuple[str, ...]
    times_s: Tuple[float, ...]
    forces_n: Tuple[Tuple[float, ...], ...]

    @property
    def duration_s(self):
        """Time from the start to the last point, s."""
        return self.times_s[-1]

    def final(self):
        """Return ``{finger: force}`` of the last point, N."""
        return dict(zip(self.fingers, self.forces_n[-1]))

    def values(self, finger):
        """Return the forces of ``finger`` at each point, N."""
        i = self.fingers.index(finger)
        return tuple(point[i] for point in self.forces_n)


def trajectory_content(msg):
    """
    Return ``(names, times_s, efforts)`` of a trajectory_msgs/JointTrajectory.

    Duck-typed: works on rclpy messages and on bag (rosbags) messages alike.
    """
    return (list(msg.joint_names),
            [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points],
            [list(p.effort) for p in msg.points])


def trajectory_start_s(msg, received_s):
    """Return the start time of a trajectory message: its stamp, or ``received_s`` if zero."""
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return stamp if stamp > 0.0 else float(received_s)


#: A publisher whose clock differs from this host's by more than this, s, has its start
#: stamps moved onto this host's clock (:func:`start_on_this_clock`).
CLOCK_SKEW_S = 0.5


def start_on_this_clock(start_s, source_ns, received_ns):
    """
    Return a start time stamped on a publisher's clock, moved onto this host's clock.

    A trajectory's stamp and its DDS source timestamp are both read off the publisher's
    clock, and the receive timestamp off this host's, so their difference is the offset of
    the two clocks plus the transport's latency. Clocks that agree within
    :data:`CLOCK_SKEW_S` are taken as in step and the stamp is kept as it is (a bag replayed
    later, or a stamp from this host, starts where it says); beyond it the stamp is moved by
    the offset, so a planner on a computer whose clock runs ahead or behind starts its
    trajectory when it meant to, not seconds later or with its ramps skipped.

    :param start_s: the start on the publisher's clock, s.
    :param source_ns: the sample's source timestamp, ns (0: unknown).
    :param received_ns: when this host received it, ns (0: unknown).
    :return: ``(start on this host's clock, s; the offset applied, s)``.
    """
    if not source_ns or not received_ns:
        return float(start_s), 0.0
    offset_s = (received_ns - source_ns) * 1e-9
    if abs(offset_s) <= CLOCK_SKEW_S:
        return float(start_s), 0.0
    return float(start_s) + offset_s, offset_s


def parse_profile(names, times_s, efforts, limits_n=None):
    """
    Check a trajectory's content and return it as a :class:`ForceProfile`.

    :raises TrajectoryError: with the reason of :func:`profile_problem`; nothing is built.
    """
    efforts = [list(p) for p in efforts]
    times = [float(t) for t in times_s]
    reason = profile_problem(names, times, efforts, limits_n)
    if reason:
        raise TrajectoryError(reason)
    return ForceProfile(tuple(names), tuple(times),
                        tuple(tuple(float(v) for v in p) for p in efforts))


def ramp_profile(forces_n, ramp_s=1.0, hold_s=None, release=False, release_s=None):
    """
    Build the everyday grasp: ramp every finger to its force, hold, optionally release.

    :param forces_n: ``{finger: force}``, N.
    :param ramp_s: duration of the linear ramp from the current target, s (0: a step).
    :param hold_s: how long the force is held before the release, s (only with ``release``).
    :param release: end with a ramp to 0 N after ``hold_s``.
    :param release_s: duration of that release ramp, s (default ``ramp_s``).
    :raises TrajectoryError: for a bad finger, force or duration.
    """
    names = list(forces_n)
    final = [float(forces_n[n]) for n in names]
    ramp_s = float(ramp_s)
    if not (math.isfinite(ramp_s) and ramp_s >= 0.0):
        raise TrajectoryError(f'ramp of {ramp_s!r} s is not a finite time >= 0')
    times, points = [ramp_s], [final]
    if release:
        hold = float(hold_s or 0.0)
        down = ramp_s if release_s is None else float(release_s)
        if not (math.isfinite(hold) and hold >= 0.0 and math.isfinite(down) and down >= 0.0):
            raise TrajectoryError(f'hold {hold_s!r} s or release {release_s!r} s is not a '
                                  'finite time >= 0')
        times += [ramp_s + hold, ramp_s + hold + down]
        points += [final, [0.0] * len(names)]
    return parse_profile(names, times, points)


class Track:
    """
    One finger's part of a profile, placed in time: the target at any sample time.

    :param start_s: absolute start time, s (on the samples' clock).
    :param times_s: time from start of each point, s.
    :param values_n: the finger's force at each point, N.
    :param prior_n: the target before the start (None: no target), N.
    :param from_n: where the ramp to a first point after ``t = 0`` begins, N.
    """

    def __init__(self, start_s, times_s, values_n, prior_n=None, from_n=0.0):
        self.start_s = float(start_s)
        self.prior_n = prior_n
        times = list(times_s)
        values = list(values_n)
        if times[0] > 0.0:
            times.insert(0, 0.0)
            values.insert(0, float(from_n))
        self.times_s = tuple(times)
        self.values_n = tuple(values)

    @property
    def end_s(self):
        """Absolute time of the last point, s: from then on the target holds."""
        return self.start_s + self.times_s[-1]

    def value(self, t_s):
        """Return the target at absolute time ``t_s`` (``prior_n`` before the start), N."""
        tau = t_s - self.start_s
        if tau < 0.0:
            return self.prior_n
        times, values = self.times_s, self.values_n
        if tau >= times[-1]:
            return values[-1]
        # The last point at or before tau: equal times make a step to the later point.
        i = max(j for j, t in enumerate(times) if t <= tau)
        t0, t1 = times[i], times[i + 1]
        v0, v1 = values[i], values[i + 1]
        return v0 + (v1 - v0) * (tau - t0) / (t1 - t0)

    def stationary(self, t_s):
        """
        Say whether the target stands still at ``t_s``: on a flat part, or after the end.

        Before the start it is False: the target is about to change, so the finger is not
        reported settled on the previous one.
        """
        tau = t_s - self.start_s
        if tau < 0.0:
            return False
        if tau >= self.times_s[-1]:
            return True
        times, values = self.times_s, self.values_n
        i = max(j for j, t in enumerate(times) if t <= tau)
        return values[i] == values[i + 1]


class SettleMonitor:
    """
    The settled flag: ``|target - force| <= band_n`` for ``dwell_s`` with a still target.

    :meth:`update` is called at each sample with the sample time; :meth:`reset` clears the
    flag (a new target, a stale measurement, a fault, the e-stop, disabling).

    :param band_n: half-width of the band, N.
    :param dwell_s: how long the error must stay inside it, s (sample time).
    """

    def __init__(self, band_n=DEFAULT_BAND_N, dwell_s=DEFAULT_DWELL_S):
        self.band_n = float(band_n)
        self.dwell_s = float(dwell_s)
        self.inside_since_s: Optional[float] = None
        self.last_s: Optional[float] = None

    def reset(self):
        self.inside_since_s = None

    def update(self, t_s, error_n, still=True, eligible=True):
        """
        Account one sample; return whether the finger is settled now.

        :param error_n: target - measured force, N.
        :param still: the target does not move at ``t_s``.
        :param eligible: False while the finger cannot be settled (no target, stale, fault,
            e-stop, disabled): the dwell starts over.
        """
        self.last_s = float(t_s)
        if not (eligible and still and math.isfinite(error_n)
                and abs(error_n) <= self.band_n):
            self.inside_since_s = None
            return False
        if self.inside_since_s is None:
            self.inside_since_s = self.last_s
        return self.settled

    @property
    def settled_for_s(self):
        """How long the error has been inside the band, s (0 outside it)."""
        if self.inside_since_s is None or self.last_s is None:
            return 0.0
        return self.last_s - self.inside_since_s

    @property
    def settled(self):
        # A tolerance of a microsecond, so a dwell of k sample periods is reached at the
        # k-th sample despite rounding in the stamps.
        return self.inside_since_s is not None and self.settled_for_s >= self.dwell_s - 1e-6
