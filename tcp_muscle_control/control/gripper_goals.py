"""
What a control_msgs goal means for the hand: the pure core of its action servers.

The node :mod:`~tcp_muscle_control.nodes.gripper_actions` serves three actions and turns
each goal into the hand's own commands (``force_setpoints``, ``force_trajectory``); this
module decides everything that is not ROS plumbing, on plain values, and never imports
rclpy:

* whether a goal is refused, and why (:class:`GoalRefused`, with the
  joint_trajectory_controller's error code): an unknown or repeated finger, positions or
  velocities where only forces are taken, a force that is NaN, negative or above its
  finger's ``max_force_n``, a finger whose limit is not known yet;
* what each goal commands: :func:`parallel_goal` (a force per named finger),
  :func:`gripper_goal` (close the configured fingers at ``max_effort``, or release them) and
  :func:`trajectory_goal` (a timed force profile with tolerances);
* how a running goal ends (:class:`GoalRun`): succeeded when every finger of it is settled
  (the controllers' settled flag for the goal's own command, or within the goal's effort
  tolerance after the profile's end), aborted by a finger that is e-stopped, stale, faulted
  or disabled, by a path tolerance, or by its deadline.

Error codes are FollowJointTrajectory's (control_msgs 5.x), which the gripper actions have
no field for; their refusals and ends say the same in text.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, Optional, Tuple

from tcp_muscle_control.control.trajectory import (
    DISABLED, ESTOP, FAULT, ForceProfile, names_problem, profile_problem, STALE, Track)
from tcp_muscle_control.hand_names import FINGERS

SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5

#: Finger modes in which no goal on that finger can be reached: the goal aborts.
FAILING_MODES = (ESTOP, STALE, FAULT, DISABLED)

# Two command stamps closer than this are the same command, s (the status prints 9 decimals).
SAME_STAMP_S = 1e-6

SUCCEEDED = 'succeeded'
ABORTED = 'aborted'
CANCELED = 'canceled'


class GoalRefused(ValueError):
    """A goal refused before it starts: ``code`` (FollowJointTrajectory's) and ``reason``."""

    def __init__(self, code, reason):
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True)
class Outcome:
    """How a goal ended: ``status`` (succeeded, aborted, canceled), ``code`` and ``text``."""

    status: str
    code: int
    text: str
    #: Ended by its deadline with every finger still following (GripperCommand's stalled).
    stalled: bool = False


def check_names(names):
    """Return ``names`` as a list, or refuse: none, unknown or repeated (INVALID_JOINTS)."""
    names = list(names)
    if not names:
        raise GoalRefused(INVALID_JOINTS, 'no finger named (joint names are empty)')
    problem = names_problem(names)
    if problem:
        raise GoalRefused(INVALID_JOINTS, f'{problem}; the fingers are {", ".join(FINGERS)}')
    return names


def _check_limits(names, limits_n):
    unknown = [n for n in names if limits_n.get(n) is None]
    if unknown:
        raise GoalRefused(INVALID_GOAL, f'no max_force_n known for {", ".join(unknown)} '
                                        '(no force_status heard from its controller)')


def parallel_goal(names, positions, velocities, efforts, limits_n):
    """
    Return ``{finger: force_n}`` of a ParallelGripperCommand goal's ``command``.

    :param names: ``command.name``, the fingers.
    :param positions: ``command.position``, must be empty.
    :param velocities: ``command.velocity``, must be empty.
    :param efforts: ``command.effort``, one force per finger, N.
    :param limits_n: ``{finger: max_force_n}`` known from the controllers.
    :raises GoalRefused: saying why.
    """
    names = check_names(names)
    if len(positions) or len(velocities):
        raise GoalRefused(INVALID_GOAL, 'command.position and command.velocity must be '
                                        'empty: the hand takes a force per finger in '
                                        'command.effort, N')
    efforts = list(efforts)
    if len(efforts) != len(names):
        raise GoalRefused(INVALID_GOAL, f'{len(names)} names but {len(efforts)} efforts')
    _check_limits(names, limits_n)
    problem = profile_problem(names, [0.0], [efforts], limits_n)
    if problem:
        raise GoalRefused(INVALID_GOAL, problem.removeprefix('point 0: '))
    return {n: float(v) for n, v in zip(names, efforts)}


def gripper_goal(position, max_effort, threshold, fingers, default_n, limits_n):
    """
    Return ``(closing, {finger: force_n})`` of a GripperCommand goal.

    ``position`` above ``threshold`` closes ``fingers`` at ``max_effort`` N each
    (``default_n`` when it is 0); at or below it releases them (0 N).

    :raises GoalRefused: for a NaN position, a bad effort, or a force above a limit.
    """
    position = float(position)
    max_effort = float(max_effort)
    if not math.isfinite(position):
        raise GoalRefused(INVALID_GOAL, f'command.position {position!r} is not finite')
    if not math.isfinite(max_effort) or max_effort < 0.0:
        raise GoalRefused(INVALID_GOAL,
                          f'command.max_effort {max_effort!r} is not a finite force >= 0')
    closing = position > threshold
    force = (max_effort if max_effort > 0.0 else float(default_n)) if closing else 0.0
    names = check_names(fingers)
    _check_limits(names, limits_n)
    problem = profile_problem(names, [0.0], [[force] * len(names)], limits_n)
    if problem:
        raise GoalRefused(INVALID_GOAL, problem.removeprefix('point 0: '))
    return closing, {n: force for n in names}


@dataclass(frozen=True)
class TrajectoryGoal:
    """
    A checked FollowJointTrajectory goal.

    :param profile: the force profile (``joint_names``, ``points[].effort``).
    :param start_s: the trajectory's ``header.stamp``, s (None: start now).
    :param path_tolerance_n: ``{finger: N}``, checked from the start to the last point.
    :param goal_tolerance_n: ``{finger: N}``, the band that ends the goal after the last point.
    :param goal_time_tolerance_s: how long after the last point the goal may still succeed
        (0: the server's timeout).
    """

    profile: ForceProfile
    start_s: Optional[float]
    path_tolerance_n: Dict[str, float] = field(default_factory=dict)
    goal_tolerance_n: Dict[str, float] = field(default_factory=dict)
    goal_time_tolerance_s: float = 0.0


def _effort_tolerances(kind, tolerances, names):
    """``[(name, effort)]`` -> ``{finger: N}``: 0 = unspecified, -1 = erased (none)."""
    out = {}
    for name, effort in tolerances:
        if name not in names:
            raise GoalRefused(INVALID_JOINTS, f'{kind} names {name!r}, which is not one of '
                                              "the trajectory's joint_names")
        effort = float(effort)
        if math.isnan(effort) or (effort < 0.0 and effort != -1.0):
            raise GoalRefused(INVALID_GOAL, f'{kind} effort {effort!r} for {name}: expected '
                                            '> 0 N, 0 (unspecified) or -1 (erased)')
        if effort > 0.0:
            out[name] = effort
        else:
            out.pop(name, None)
    return out


def trajectory_goal(names, points, limits_n, path_tolerance=(), goal_tolerance=(),
                    goal_time_tolerance_s=0.0, start_s=None, now_s=None,
                    multi_dof_names=()):
    """
    Check a FollowJointTrajectory goal and return it as a :class:`TrajectoryGoal`.

    :param names: ``trajectory.joint_names``.
    :param points: per point ``(time_from_start_s, positions, velocities, accelerations,
        effort)``; only ``effort`` may be filled.
    :param path_tolerance: ``[(name, effort)]`` of ``path_tolerance``.
    :param goal_tolerance: ``[(name, effort)]`` of ``goal_tolerance``.
    :param start_s: the trajectory's stamp, s (None or 0: now).
    :param now_s: the server's time, s: a stamped trajectory that ended before it is
        refused (OLD_HEADER_TIMESTAMP).
    :param multi_dof_names: ``multi_dof_trajectory.joint_names``: must be empty.
    :raises GoalRefused: saying why, with the joint_trajectory_controller's code.
    """
    if len(multi_dof_names):
        raise GoalRefused(INVALID_JOINTS, 'multi_dof_trajectory must be empty: the fingers '
                                          'are single force joints')
    names = check_names(names)
    points = list(points)
    if not points:
        raise GoalRefused(INVALID_GOAL, 'the trajectory has no points')
    for i, (_, positions, velocities, accelerations, _) in enumerate(points):
        if len(positions) or len(velocities) or len(accelerations):
            raise GoalRefused(INVALID_GOAL, f'point {i}: positions, velocities and '
                                            'accelerations must be empty: the hand follows '
                                            'forces (effort, N)')
    _check_limits(names, limits_n)
    times = [float(p[0]) for p in points]
    efforts = [list(p[4]) for p in points]
    problem = profile_problem(names, times, efforts, limits_n)
    if problem:
        raise GoalRefused(INVALID_GOAL, problem)
    goal_time = float(goal_time_tolerance_s)
    if not math.isfinite(goal_time) or goal_time < 0.0:
        raise GoalRefused(INVALID_GOAL, f'goal_time_tolerance {goal_time!r} s is negative')
    start = float(start_s) if start_s else None
    if start is not None and now_s is not None and start + times[-1] < now_s:
        raise GoalRefused(OLD_HEADER_TIMESTAMP, f'the trajectory ended at {start + times[-1]:.3f}'
                                                f' s, before now ({now_s:.3f} s)')
    profile = ForceProfile(tuple(names), tuple(times),
                           tuple(tuple(float(v) for v in p) for p in efforts))
    return TrajectoryGoal(profile, start,
                          _effort_tolerances('path_tolerance', path_tolerance, names),
                          _effort_tolerances('goal_tolerance', goal_tolerance, names),
                          goal_time)


@dataclass
class FingerView:
    """The latest status of one finger, as a running goal reads it."""

    mode: str = 'unknown'
    settled: bool = False
    target_stamp_s: Optional[float] = None


class GoalRun:
    """
    One accepted goal while it runs: feedback at each sample, and how it ends.

    :param fingers: the goal's fingers.
    :param stamp_s: the stamp of the command the server sent for it (its ``target_stamp``).
    :param deadline_s: when it aborts unless it succeeded, s (same clock as the samples).
    :param targets_n: ``{finger: N}`` for a setpoint goal.
    :param trajectory: a :class:`TrajectoryGoal` (then ``targets_n`` is the ramp's origin).
    """

    def __init__(self, fingers, stamp_s, deadline_s, targets_n=None, trajectory=None):
        self.fingers = tuple(fingers)
        self.stamp_s = float(stamp_s)
        self.deadline_s = float(deadline_s)
        self.trajectory = trajectory
        self.targets_n = dict(targets_n or {})
        self.tracks = {}
        if trajectory is not None:
            profile = trajectory.profile
            origin = targets_n or {}
            self.tracks = {f: Track(self.stamp_s, profile.times_s, profile.values(f),
                                    prior_n=origin.get(f), from_n=origin.get(f) or 0.0)
                           for f in profile.fingers}
        self.views = {f: FingerView() for f in self.fingers}
        self.reached = set()
        self.samples = 0
        self.outcome: Optional[Outcome] = None

    @property
    def end_s(self):
        """When the commanded target stops moving, s (the stamp for a setpoint goal)."""
        if self.trajectory is None:
            return self.stamp_s
        return self.stamp_s + self.trajectory.profile.duration_s

    def desired(self, t_s):
        """Return ``{finger: target}`` at ``t_s``, N (None before a profile's start)."""
        if self.trajectory is None:
            return dict(self.targets_n)
        return {f: track.value(t_s) for f, track in self.tracks.items()}

    def _ours(self, view):
        return (view.target_stamp_s is not None
                and abs(view.target_stamp_s - self.stamp_s) < SAME_STAMP_S)

    def on_status(self, finger, mode, settled, target_stamp_s):
        """Take one finger's status; return the :class:`Outcome` it ends the goal with."""
        if finger not in self.views or self.outcome is not None:
            return self.outcome
        view = self.views[finger]
        view.mode, view.settled, view.target_stamp_s = mode, bool(settled), target_stamp_s
        if mode in FAILING_MODES:
            return self._end(ABORTED, INVALID_GOAL, f'{finger} is {mode}')
        tolerance = self._goal_tolerance(finger)
        if tolerance is None and self._ours(view) and (view.settled or self.releases(finger)):
            self.reached.add(finger)
        return self._check_reached()

    def releases(self, finger):
        """
        Say whether the goal releases ``finger`` (a setpoint of 0 N).

        A released muscle is unpowered (0 V**2) once its controller takes the target, and
        its passive force stays where the muscle leaves it, so a release is reached then,
        not when the force settles at 0.
        """
        return self.trajectory is None and self.targets_n.get(finger) == 0.0

    def _goal_tolerance(self, finger):
        if self.trajectory is None:
            return None
        return self.trajectory.goal_tolerance_n.get(finger)

    def on_sample(self, t_s, forces_n):
        """
        Take one sampling round; return ``(desired, errors, outcome)``.

        :param t_s: the round's stamp, s.
        :param forces_n: ``{finger: N}`` measured (NaN for a cell without a sample).
        :return: ``desired`` and ``errors`` (desired - measured) per goal finger, N (None
            where there is no target yet), and the :class:`Outcome` when it ends here.
        """
        self.samples += 1
        desired = self.desired(t_s)
        errors = {}
        for f in self.fingers:
            want, have = desired.get(f), forces_n.get(f, math.nan)
            errors[f] = None if want is None else want - have
        if self.outcome is not None:
            return desired, errors, self.outcome
        if self.trajectory is not None:
            outcome = self._check_tolerances(t_s, desired, errors)
            if outcome is not None:
                return desired, errors, outcome
        if t_s > self.deadline_s:
            return desired, errors, self._expire()
        return desired, errors, None

    def _check_tolerances(self, t_s, desired, errors):
        goal = self.trajectory
        started = t_s >= self.stamp_s
        for f in self.fingers:
            error = errors[f]
            if error is None or not started:
                continue
            path = goal.path_tolerance_n.get(f)
            if t_s <= self.end_s and path is not None and not abs(error) <= path:
                return self._end(ABORTED, PATH_TOLERANCE_VIOLATED,
                                 f'{f}: force {desired[f] - error:.6f} N is {abs(error):.6f} N '
                                 f'from its path {desired[f]:.6f} N, beyond path_tolerance '
                                 f'{path:g} N')
            tolerance = goal.goal_tolerance_n.get(f)
            if tolerance is not None and t_s >= self.end_s:
                if abs(error) <= tolerance:
                    self.reached.add(f)
                else:
                    self.reached.discard(f)
        return self._check_reached()

    def _check_reached(self):
        if self.outcome is None and self.reached.issuperset(self.fingers):
            return self._end(SUCCEEDED, SUCCESSFUL, 'every finger settled: '
                             + ', '.join(self.fingers))
        return self.outcome

    def _expire(self):
        missing = [f for f in self.fingers if f not in self.reached]
        if self.trajectory is not None:
            return self._end(ABORTED, GOAL_TOLERANCE_VIOLATED,
                             f'{", ".join(missing)} not within goal tolerance (or settled) by '
                             f'{self.deadline_s - self.end_s:g} s after the last point')
        following = all(v.mode not in FAILING_MODES for v in self.views.values())
        return self._end(ABORTED, GOAL_TOLERANCE_VIOLATED,
                         f'timeout: {", ".join(missing)} not settled within '
                         f'{self.deadline_s - self.stamp_s:g} s', stalled=following)

    def expire_if_due(self, now_s):
        """End the goal by its deadline when ``now_s`` is past it and no sample did."""
        if self.outcome is None and now_s > self.deadline_s:
            return self._expire()
        return self.outcome

    def abort(self, text, code=INVALID_GOAL):
        """End the goal aborted (preempted, a lost driver), saying by what."""
        return self._end(ABORTED, code, text)

    def cancel(self, text='canceled: the force commanded at the cancel is held'):
        """End the goal canceled."""
        return self._end(CANCELED, SUCCESSFUL, text)

    def _end(self, status, code, text, stalled=False):
        if self.outcome is None:
            self.outcome = Outcome(status, code, text, stalled)
        return self.outcome


def fingers_of(goal_fingers, other) -> Tuple[str, ...]:
    """Return the fingers ``goal_fingers`` shares with ``other``, in the goal's order."""
    other = set(other)
    return tuple(f for f in goal_fingers if f in other)
