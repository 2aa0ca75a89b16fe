"""The no-windup rule of FingerLoop: the law integrates only while its commands are applied."""

import numpy as np
import pytest

from conftest import CONFIG
from tcp_muscle_control.control.finger_loop import FingerLoop, LOST_STEPS
from tcp_muscle_control.control.model import MuscleModel, MuscleSimulator
from tcp_muscle_control.params.controller import FingerConfig, load_finger_config

pytestmark = pytest.mark.unit

SETPOINT_N = 0.08
BAND_N = 0.002


def make_loop(kind, finger='index'):
    cfg = load_finger_config(CONFIG, finger)
    return FingerLoop(FingerConfig(finger, dict(cfg.values, controller=kind)))


def closed_loop(loop, steps, sim, t0_s=0.0, applied=lambda k, u: u, report=True,
                samples=lambda k: True):
    """Run ``steps`` samples; return the true forces and commands. ``applied`` may drop u."""
    period = loop.config.period_s
    forces, commands = [], []
    u = 0.0
    for k in range(steps):
        t = t0_s + k * period
        true, measured = sim.output()
        if samples(k):
            u = loop.on_sample(measured, t)
        elif loop.check_stale(t) is not None:
            u = 0.0
        got = applied(k, u)
        if report and got is not None:
            loop.on_applied(got)
        sim.step(0.0 if got is None else got)
        forces.append(true)
        commands.append(u)
    return np.array(forces), np.array(commands)


def settle_metrics(forces, period_s):
    outside = np.nonzero(np.abs(forces - SETPOINT_N) > BAND_N)[0]
    settle_s = (outside[-1] + 1) * period_s if outside.size else 0.0
    return (forces.max() - SETPOINT_N) * 1e3, settle_s


@pytest.mark.parametrize('kind', ['pi', 'tsk', 'mpc'])
def test_reports_that_match_the_commands_change_nothing(kind):
    # The rule is invisible while the actuator applies: bit for bit the law's own commands.
    period = make_loop(kind).config.period_s
    runs = []
    for report in (False, True):
        loop = make_loop(kind)
        loop.set_setpoint(SETPOINT_N)
        sim = MuscleSimulator(MuscleModel.table2(period))
        runs.append(closed_loop(loop, 100, sim, report=report)[1])
    assert runs[0].tobytes() == runs[1].tobytes()


@pytest.mark.parametrize('kind', ['pi', 'tsk', 'mpc'])
@pytest.mark.parametrize('outage', ['driver', 'load_cell'])
def test_an_outage_ends_without_windup(kind, outage):
    loop = make_loop(kind)
    period = loop.config.period_s
    sim = MuscleSimulator(MuscleModel.table2(period))
    loop.set_setpoint(SETPOINT_N)
    settle = int(30.0 / period)
    step_forces, _ = closed_loop(loop, settle, sim)
    step_over, step_settle = settle_metrics(step_forces, period)
    gap = int(2.5 / period)
    if outage == 'driver':
        # Dead driver: nothing applied (the guardian zeroed the chip), nothing reported.
        closed_loop(loop, gap, sim, settle * period, applied=lambda k, u: None)
        assert loop.counts['actuator_losses'] == 1
    else:
        # No samples: the loop goes stale and outputs 0, which the driver applies.
        closed_loop(loop, gap, sim, settle * period, samples=lambda k: False)
        assert loop.stale
    dropped = sim.output()[0]
    assert dropped < SETPOINT_N - 5 * BAND_N
    forces, _ = closed_loop(loop, int(30.0 / period), sim, (settle + gap) * period)
    over, settle_s = settle_metrics(forces, period)
    assert over <= 1.0, (over, step_over)
    assert settle_s <= max(step_settle, 2.0), (settle_s, step_settle)
    assert abs(forces[-1] - SETPOINT_N) < 1e-4


def test_an_integral_is_held_while_the_driver_applies_less():
    loop = make_loop('pi')
    period = loop.config.period_s
    loop.set_setpoint(SETPOINT_N)
    sim = MuscleSimulator(MuscleModel.table2(period))
    # Ceiling or thermal guard: 1 V**2 at most reaches the muscle.
    closed_loop(loop, 5, sim, applied=lambda k, u: min(u, 1.0))
    held = loop.controller.integral_n_s
    # A report may answer the command before the last one, so the first step from 0 V**2
    # is never judged short.
    assert loop.counts['not_applied_steps'] >= 3
    closed_loop(loop, 20, sim, 5 * period, applied=lambda k, u: min(u, 1.0))
    assert loop.controller.integral_n_s == pytest.approx(held, abs=0.2 * period * SETPOINT_N)
    # Applied again: it integrates again.
    closed_loop(loop, 5, sim, 25 * period)
    assert loop.controller.integral_n_s > held + period * BAND_N


def test_a_late_report_is_not_a_loss_and_a_replay_without_reports_never_holds():
    loop = make_loop('pi')
    loop.set_setpoint(SETPOINT_N)
    loop.on_applied(0.0)
    period = loop.config.period_s
    for k in range(LOST_STEPS - 1):
        loop.on_sample(0.0, k * period)
    assert loop.counts['actuator_losses'] == 0 and loop.counts['not_applied_steps'] == 0
    replay = make_loop('pi')
    replay.set_setpoint(SETPOINT_N)
    for k in range(10):
        replay.on_sample(0.0, k * period)
    assert replay.counts['not_applied_steps'] == 0
    assert replay.controller.integral_n_s == pytest.approx(10 * SETPOINT_N * period)
