"""The pure goal semantics of the action servers: refusals, commands, how a goal ends."""

import math

import pytest

from tcp_muscle_control.control import gripper_goals as goals

pytestmark = pytest.mark.unit

LIMITS = {f: 0.2 for f in ('thumb', 'index', 'middle', 'ring', 'little')}


def refused(call, *args, **kwargs):
    with pytest.raises(goals.GoalRefused) as info:
        call(*args, **kwargs)
    return info.value


@pytest.mark.parametrize('names, efforts, code, why', [
    ([], [], goals.INVALID_JOINTS, 'no finger'),
    (['thumb', 'wrist'], [0.1, 0.1], goals.INVALID_JOINTS, "unknown finger name(s) 'wrist'"),
    (['thumb', 'thumb'], [0.1, 0.1], goals.INVALID_JOINTS, 'repeated'),
    (['thumb'], [0.3], goals.INVALID_GOAL, 'above its max_force_n = 0.2 N'),
    (['thumb'], [math.nan], goals.INVALID_GOAL, 'not a finite force'),
    (['thumb'], [-0.01], goals.INVALID_GOAL, 'not a finite force'),
    (['thumb', 'index'], [0.1], goals.INVALID_GOAL, '2 names but 1 efforts'),
])
def test_parallel_goal_refusals(names, efforts, code, why):
    exc = refused(goals.parallel_goal, names, [], [], efforts, LIMITS)
    assert exc.code == code and why in exc.reason


def test_parallel_goal_takes_forces_only_and_needs_known_limits():
    assert goals.parallel_goal(['index', 'thumb'], [], [], [0.05, 0.02], LIMITS) == {
        'index': 0.05, 'thumb': 0.02}
    assert 'must be empty' in refused(goals.parallel_goal, ['index'], [0.01], [], [0.05],
                                      LIMITS).reason
    assert 'must be empty' in refused(goals.parallel_goal, ['index'], [], [0.01], [0.05],
                                      LIMITS).reason
    assert 'no max_force_n known for index' in refused(
        goals.parallel_goal, ['index'], [], [], [0.05], {'thumb': 0.2}).reason


def test_gripper_goal_closes_above_the_threshold_and_releases_at_or_below():
    fingers = ['ring', 'little']
    assert goals.gripper_goal(1.0, 0.06, 0.0, fingers, 0.05, LIMITS) == (
        True, {'ring': 0.06, 'little': 0.06})
    assert goals.gripper_goal(1.0, 0.0, 0.0, fingers, 0.05, LIMITS) == (
        True, {'ring': 0.05, 'little': 0.05})
    assert goals.gripper_goal(0.0, 0.06, 0.0, fingers, 0.05, LIMITS) == (
        False, {'ring': 0.0, 'little': 0.0})
    assert 'not finite' in refused(goals.gripper_goal, math.nan, 0.06, 0.0, fingers, 0.05,
                                   LIMITS).reason
    assert 'above its max_force_n' in refused(goals.gripper_goal, 1.0, 0.5, 0.0, fingers,
                                              0.05, LIMITS).reason


def point(t, effort, positions=()):
    return (t, list(positions), [], [], [effort])


def test_trajectory_goal_checks_like_the_joint_trajectory_controller():
    goal = goals.trajectory_goal(['index'], [point(0.0, 0.02), point(1.0, 0.06)], LIMITS,
                                 path_tolerance=[('index', 0.01)],
                                 goal_tolerance=[('index', 0.002)], goal_time_tolerance_s=0.5)
    assert goal.profile.final() == {'index': 0.06}
    assert goal.path_tolerance_n == {'index': 0.01}
    assert goal.goal_tolerance_n == {'index': 0.002}
    # 0 = unspecified, -1 = erased: no tolerance either way.
    erased = goals.trajectory_goal(['index'], [point(1.0, 0.06)], LIMITS,
                                   goal_tolerance=[('index', -1.0)], path_tolerance=[
                                       ('index', 0.0)])
    assert erased.goal_tolerance_n == {} and erased.path_tolerance_n == {}
    cases = [
        (dict(names=['index'], points=[]), goals.INVALID_GOAL, 'no points'),
        (dict(names=['wrist'], points=[point(1.0, 0.06)]), goals.INVALID_JOINTS, 'unknown'),
        (dict(names=['index'], points=[point(1.0, 0.06, [0.1])]), goals.INVALID_GOAL,
         'must be empty'),
        (dict(names=['index'], points=[point(1.0, 0.6)]), goals.INVALID_GOAL, 'max_force_n'),
        (dict(names=['index'], points=[point(1.0, 0.06)], multi_dof_names=['x']),
         goals.INVALID_JOINTS, 'multi_dof'),
        (dict(names=['index'], points=[point(1.0, 0.06)], goal_tolerance=[('thumb', 0.1)]),
         goals.INVALID_JOINTS, 'not one of'),
        (dict(names=['index'], points=[point(1.0, 0.06)], goal_time_tolerance_s=-1.0),
         goals.INVALID_GOAL, 'negative'),
        (dict(names=['index'], points=[point(1.0, 0.06)], start_s=10.0, now_s=20.0),
         goals.OLD_HEADER_TIMESTAMP, 'before now'),
    ]
    for kwargs, code, why in cases:
        exc = refused(goals.trajectory_goal, limits_n=LIMITS, **kwargs)
        assert exc.code == code and why in exc.reason, (kwargs, exc.reason)


def test_a_setpoint_goal_succeeds_on_its_own_settled_reports_only():
    targets = {'thumb': 0.05, 'index': 0.0}
    run = goals.GoalRun(['thumb', 'index'], 100.0, 110.0, targets_n=targets)
    # A settled report for an older command does not count.
    assert run.on_status('thumb', 'settled', True, 99.0) is None
    # A release is reached once the controller takes it.
    assert run.on_status('index', 'tracking', False, 100.0) is None
    desired, errors, outcome = run.on_sample(100.2, {'thumb': 0.04, 'index': 0.01})
    assert desired == {'thumb': 0.05, 'index': 0.0} and errors['thumb'] == pytest.approx(0.01)
    assert outcome is None
    outcome = run.on_status('thumb', 'settled', True, 100.0)
    assert outcome.status == goals.SUCCEEDED and outcome.code == goals.SUCCESSFUL
    assert run.samples == 1


@pytest.mark.parametrize('mode', goals.FAILING_MODES)
def test_a_failing_finger_aborts_the_goal(mode):
    run = goals.GoalRun(['thumb'], 100.0, 110.0, targets_n={'thumb': 0.05})
    outcome = run.on_status('thumb', mode, False, 100.0)
    assert outcome.status == goals.ABORTED and outcome.text == f'thumb is {mode}'


def test_the_deadline_ends_a_goal_stalled_and_cancel_and_abort_say_why():
    run = goals.GoalRun(['thumb'], 100.0, 101.0, targets_n={'thumb': 0.05})
    run.on_status('thumb', 'tracking', False, 100.0)
    assert run.on_sample(100.8, {'thumb': 0.03})[2] is None
    outcome = run.on_sample(101.2, {'thumb': 0.03})[2]
    assert outcome.status == goals.ABORTED and outcome.stalled and 'timeout' in outcome.text
    # The first end stands.
    assert run.cancel() is outcome
    other = goals.GoalRun(['thumb'], 100.0, 101.0, targets_n={'thumb': 0.05})
    assert other.expire_if_due(100.5) is None
    assert other.abort('preempted by x').text == 'preempted by x'
    assert goals.GoalRun(['thumb'], 0.0, 1.0, {'thumb': 0.0}).cancel().status == goals.CANCELED


def test_a_trajectory_goal_follows_its_path_and_tolerances():
    traj = goals.trajectory_goal(['index'], [point(0.0, 0.0), point(2.0, 0.04)], LIMITS,
                                 path_tolerance=[('index', 0.01)],
                                 goal_tolerance=[('index', 0.002)], goal_time_tolerance_s=1.0)
    run = goals.GoalRun(['index'], 100.0, 103.0, targets_n={'index': 0.0}, trajectory=traj)
    desired, errors, outcome = run.on_sample(101.0, {'index': 0.015})
    assert desired['index'] == pytest.approx(0.02) and outcome is None
    # Within the goal tolerance after the last point: succeeded.
    outcome = run.on_sample(102.2, {'index': 0.0395})[2]
    assert outcome.status == goals.SUCCEEDED
    off = goals.GoalRun(['index'], 100.0, 103.0, targets_n={'index': 0.0}, trajectory=traj)
    outcome = off.on_sample(101.0, {'index': 0.0})[2]
    assert outcome.code == goals.PATH_TOLERANCE_VIOLATED and 'path_tolerance' in outcome.text
    late = goals.GoalRun(['index'], 100.0, 103.0, targets_n={'index': 0.0}, trajectory=traj)
    assert late.on_sample(102.5, {'index': 0.03})[2] is None
    assert late.on_sample(103.1, {'index': 0.03})[2].code == goals.GOAL_TOLERANCE_VIOLATED
