"""Pure tests of timed force profiles, preemption and the settled flag (no ROS)."""

import math
from pathlib import Path

import pytest

from tcp_muscle_control.control.finger_loop import (FingerLoop, joint_setpoints_problem,
                                                    SetpointError)
from tcp_muscle_control.control.model import MuscleModel, MuscleSimulator
from tcp_muscle_control.control.trajectory import (parse_profile, profile_problem, ramp_profile,
                                                   SettleMonitor, Track, TrajectoryError)
from tcp_muscle_control.params.controller import load_finger_config, make_finger_loop


pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'hbs2_hand.yaml'


@pytest.fixture
def cfg():
    return load_finger_config(CONFIG, 'index')


def closed_loop(loop, seconds, t0=0.0, sim=None, each=None):
    """Run ``loop`` against a noise-free muscle; return [(t, target, force, mode)]."""
    period = loop.config.period_s
    sim = sim or MuscleSimulator(MuscleModel.table2(period))
    out = []
    for k in range(int(round(seconds / period))):
        t = t0 + k * period
        if each is not None:
            each(t)
        y, _ = sim.output()
        u = loop.on_sample(y, t)
        sim.step(u)
        out.append((t, loop.setpoint_n, y, loop.mode(t)))
    return out, sim


def test_track_interpolates_holds_and_steps():
    track = Track(10.0, [1.0, 2.0, 2.0, 4.0], [0.04, 0.04, 0.08, 0.02], prior_n=0.01,
                  from_n=0.01)
    assert track.value(9.9) == 0.01
    assert track.value(10.0) == pytest.approx(0.01)
    assert track.value(10.5) == pytest.approx(0.025)
    assert track.value(11.5) == pytest.approx(0.04)
    assert track.value(12.0) == pytest.approx(0.08)   # equal times: a step to the later point
    assert track.value(13.0) == pytest.approx(0.05)
    assert track.value(14.0) == pytest.approx(0.02)
    assert track.value(99.0) == pytest.approx(0.02)   # the last point is held
    assert not track.stationary(9.9)                  # about to move: never settled
    assert not track.stationary(10.5)
    assert track.stationary(11.5)                     # the flat segment
    assert track.stationary(20.0)
    assert track.end_s == 14.0


@pytest.mark.parametrize('names, times, efforts, limits, words', [
    (['thumb'], [0.0], [[math.nan]], None, 'not a finite'),
    (['thumb'], [0.0], [[-0.01]], None, 'not a finite'),
    (['thumb'], [0.0], [[math.inf]], None, 'not a finite'),
    (['thumb', 'index'], [0.0], [[0.01, 0.3]], {'index': 0.2}, 'above'),
    (['thumb', 'pinky'], [0.0], [[0.01, 0.01]], None, 'unknown finger'),
    (['thumb', 'thumb'], [0.0], [[0.01, 0.01]], None, 'repeated'),
    (['thumb'], [1.0, 0.5], [[0.01], [0.01]], None, 'before the previous'),
    (['thumb'], [-1.0], [[0.01]], None, 'time_from_start'),
    (['thumb', 'index'], [0.0, 1.0], [[0.01, 0.01], [0.01]], None, 'efforts'),
    (['thumb'], [0.0, 1.0], [[0.01]], None, 'points'),
    ([], [0.0], [[]], None, 'no joint_names'),
    (['thumb'], [], [], None, 'no points'),
])
def test_profile_problems(names, times, efforts, limits, words):
    reason = profile_problem(names, times, efforts, limits)
    assert reason is not None and words in reason
    with pytest.raises(TrajectoryError):
        parse_profile(names, times, efforts, limits)


def test_ramp_profile_shape():
    prof = ramp_profile({'thumb': 0.05, 'index': 0.08}, ramp_s=1.0, hold_s=3.0, release=True)
    assert prof.fingers == ('thumb', 'index')
    assert prof.times_s == (1.0, 4.0, 5.0)
    assert prof.values('index') == (0.08, 0.08, 0.0)
    assert prof.final() == {'thumb': 0.0, 'index': 0.0}
    with pytest.raises(TrajectoryError):
        ramp_profile({'thumb': 0.05}, ramp_s=-1.0)


def test_joint_setpoints_check_uses_known_limits():
    assert joint_setpoints_problem(['thumb', 'index'], [0.05, 0.3]) is None
    assert 'above' in joint_setpoints_problem(['thumb', 'index'], [0.05, 0.3], {'index': 0.2})


def test_ramp_is_tracked_within_band_after_first_second(cfg):
    loop = FingerLoop(cfg)
    loop.follow(parse_profile(['index'], [5.0], [[0.01]]), start_s=0.0)
    out, _ = closed_loop(loop, 7.0)
    errors = [abs(target - y) for t, target, y, _ in out if t >= 1.0]
    assert max(errors) <= cfg.values['settle_band_n']
    assert out[-1][1] == pytest.approx(0.01)


def test_trajectory_starts_at_its_stamp_and_keeps_prior_target(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.02)
    loop.on_sample(0.0, 0.0)
    track = loop.follow(parse_profile(['index'], [0.0, 1.0], [[0.04], [0.06]]), start_s=2.0)
    assert track.prior_n == 0.02
    loop.on_sample(0.0, 1.0)
    assert loop.setpoint_n == 0.02                    # before the start: the previous target
    loop.on_sample(0.0, 2.4)
    assert loop.setpoint_n == pytest.approx(0.048)
    loop.on_sample(0.0, 9.0)
    assert loop.setpoint_n == pytest.approx(0.06)


def test_first_point_later_ramps_from_the_current_target(cfg):
    loop = FingerLoop(cfg)
    loop.on_sample(0.01, 0.0)                          # no target: ramps from the force
    loop.follow(parse_profile(['index'], [2.0], [[0.05]]), start_s=0.0)
    loop.on_sample(0.01, 1.0)
    assert loop.setpoint_n == pytest.approx(0.03)


def test_setpoint_and_newer_trajectory_preempt(cfg):
    loop = FingerLoop(cfg)
    loop.follow(parse_profile(['index'], [0.0, 10.0], [[0.0], [0.1]]), start_s=0.0)
    loop.on_sample(0.0, 1.0)
    assert loop.setpoint_n == pytest.approx(0.01)
    loop.set_setpoint(0.03)
    assert loop.track is None and loop.target_source == 'setpoint'
    loop.on_sample(0.0, 2.0)
    assert loop.setpoint_n == 0.03
    loop.follow(parse_profile(['index'], [0.0], [[0.07]]), start_s=2.0)
    loop.follow(parse_profile(['index'], [0.0], [[0.05]]), start_s=2.0)
    loop.on_sample(0.0, 3.0)
    assert loop.setpoint_n == 0.05


def test_profile_of_other_fingers_changes_nothing(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.03)
    assert loop.follow(parse_profile(['thumb'], [0.0], [[0.07]]), start_s=0.0) is None
    assert loop.setpoint_n == 0.03 and loop.target_source == 'setpoint'


@pytest.mark.parametrize('estop', [False, True])
def test_refused_trajectory_keeps_target(cfg, estop):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.03)
    if estop:
        loop.set_estop(True)
        before = None
        prof = parse_profile(['index'], [0.0], [[0.05]])
    else:
        before = 0.03
        prof = parse_profile(['index'], [0.0, 1.0], [[0.05], [0.25]])   # above max_force_n
    with pytest.raises(TrajectoryError):
        loop.follow(prof, start_s=0.0)
    assert loop.setpoint_n == before and loop.track is None
    assert loop.counts['rejected_trajectories'] == 1


def test_max_force_cannot_drop_below_a_trajectory_point(cfg):
    loop = FingerLoop(cfg)
    loop.follow(parse_profile(['index'], [0.0, 5.0], [[0.0], [0.15]]), start_s=0.0)
    with pytest.raises(Exception, match='max_force_n'):
        loop.reconfigure({'max_force_n': 0.1})


def test_settle_monitor_rules():
    mon = SettleMonitor(band_n=0.002, dwell_s=0.6)
    for k in range(3):
        assert not mon.update(k * 0.2, 0.001)
    assert mon.update(0.6, 0.001)
    assert mon.settled_for_s == pytest.approx(0.6)
    assert not mon.update(0.8, 0.003)                 # outside the band: starts over
    assert not mon.update(1.0, 0.0, still=False)      # a moving target
    assert not mon.update(1.2, 0.0, eligible=False)


def test_settled_after_dwell_and_cleared_by_new_target(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.02)
    out, sim = closed_loop(loop, 30.0)
    modes = [m for *_, m in out]
    assert modes[0] == 'tracking' and modes[-1] == 'settled'
    first = next(i for i, m in enumerate(modes) if m == 'settled')
    t_first = out[first][0]
    # Settled exactly when the error has stayed in the band for the dwell.
    inside = [abs(r - y) <= 0.002 for _, r, y, _ in out[:first + 1]]
    start = max(i for i, ok in enumerate(inside) if not ok) + 1
    assert t_first - out[start][0] == pytest.approx(cfg.values['settle_dwell_s'])
    loop.set_setpoint(0.02)                           # a new target, even the same value
    assert loop.mode(30.0) == 'tracking'
    out, _ = closed_loop(loop, 1.0, t0=30.0, sim=sim)
    assert [m for *_, m in out][-1] == 'settled'


def test_settled_never_while_stale_faulted_or_estopped(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.02)
    _, sim = closed_loop(loop, 30.0)
    assert loop.mode(29.8) == 'settled'
    assert loop.check_stale(40.0) is not None
    assert loop.mode(40.0) == 'stale' and not loop.settle.settled
    # Samples resume, then a non-finite one: fault for RECENT_S, dwell starts over.
    out, sim = closed_loop(loop, 1.0, t0=41.0, sim=sim)
    assert loop.mode(42.0) == 'settled'
    loop.on_sample(math.nan, 42.0)
    assert loop.mode(42.0) == 'fault'
    out, sim = closed_loop(loop, 0.4, t0=42.2, sim=sim)
    assert loop.mode(42.6) == 'fault' and not loop.settle.settled
    loop.set_estop(True)
    out, sim = closed_loop(loop, 2.0, t0=45.0, sim=sim)
    assert {m for *_, m in out} == {'estop'}
    loop.set_estop(False)
    assert loop.mode(47.0) == 'idle'
    with pytest.raises(SetpointError):
        loop.set_estop(True) or loop.set_setpoint(0.01)


def test_status_due_rules(cfg):
    loop = make_finger_loop('index', dict(cfg.values, status_period_s=1.0))
    loop.set_setpoint(0.02)
    loop.on_sample(0.0, 0.0)
    assert loop.status_due(0.0, 0.0)
    loop.on_sample(0.0, 0.2)
    assert not loop.status_due(0.2, 0.2)
    loop.set_setpoint(0.03)                           # a new target: at once
    assert loop.status_due(0.25)
    loop.on_sample(0.0, 0.4)
    assert not loop.status_due(0.4, 0.4)
    loop.on_sample(0.0, 1.0)
    assert loop.status_due(1.0, 1.0)                  # the period
    status = loop.planner_status(1.0)
    assert status.message == 'tracking'
    assert status.values['target_n'] == '0.030000'
    assert status.values['source'] == 'setpoint'
    assert float(status.values['error_n']) == pytest.approx(0.03)
