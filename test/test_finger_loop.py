"""Pure tests of the per-finger control loop (no ROS)."""

import math
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle_control.control.finger_loop import (ERROR, FingerLoop, joint_setpoints_problem, OK,
                                                    SetpointError, WARN)
from tcp_muscle_control.control.model import MuscleModel, MuscleSimulator
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.simulation import ramped_step, simulate
from tcp_muscle_control.params.controller import load_finger_config, make_finger_loop
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.spec import ParameterError


pytestmark = pytest.mark.unit

SHIPPED = Path(__file__).resolve().parents[1] / 'config' / 'hbs2_hand.yaml'
#: The paper's controllers (Table 6 TSK, no anti-windup) over the shipped file: most tests
#: here pin how the loop treats an integrating law.
CONFIG = ParamFile([SHIPPED, SHIPPED.parent / 'paper_table6.yaml'])


@pytest.fixture
def cfg():
    return load_finger_config(CONFIG, 'index')


def run(loop, model, setpoints, t0=0.0, sim=None):
    """Close the loop around a noise-free simulator; return (forces, commands)."""
    sim = sim or MuscleSimulator(model)
    forces, commands = [], []
    for k, r in enumerate(setpoints):
        if r is not None and r != loop.setpoint_n:
            loop.set_setpoint(r)
        y, _ = sim.output()
        u = loop.on_sample(y, t0 + k * model.period_s)
        sim.step(u)
        forces.append(y)
        commands.append(u)
    return np.array(forces), np.array(commands)


@pytest.mark.parametrize('finger', FINGERS)
def test_loop_reproduces_core_simulation(finger):
    cfg = load_finger_config(CONFIG, finger)
    model = MuscleModel.table2(cfg.period_s)
    ref = ramped_step(0.07, 20.0, cfg.period_s)
    expected = simulate(model, cfg.make_controller(), ref)
    forces, commands = run(FingerLoop(cfg), model, list(ref))
    np.testing.assert_allclose(commands, expected.u_v2[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(forces, expected.force_n[0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, -0.001, 0.2001, 'x', None])
def test_bad_setpoints_refused_and_previous_kept(cfg, bad):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    with pytest.raises(SetpointError) as info:
        loop.set_setpoint(bad)
    assert info.value.reason
    assert loop.setpoint_n == 0.05
    assert loop.counts['rejected_setpoints'] == 1
    assert loop.last_fault == info.value.reason


def test_setpoint_limit_is_max_force(cfg):
    loop = FingerLoop(cfg)
    assert loop.set_setpoint(cfg.max_force_n) == cfg.max_force_n
    assert loop.set_setpoint(0.0) == 0.0


def test_no_setpoint_outputs_zero(cfg):
    loop = FingerLoop(cfg)
    for k in range(5):
        assert loop.on_sample(0.0, k * cfg.period_s) == 0.0
    assert loop.status(1.0).message.startswith('idle')


def test_disable_gives_zero_and_resets_integral(cfg):
    loop = FingerLoop(cfg)
    model = MuscleModel.table2(cfg.period_s)
    sim = MuscleSimulator(model)
    _, u = run(loop, model, [0.06] * 20, sim=sim)
    assert u[-1] > 0.0
    assert loop.set_enabled(False) == 0.0
    assert loop.controller.integral_n_s == 0.0
    t = 20 * cfg.period_s
    for k in range(5):
        assert loop.on_sample(sim.output()[0], t + k * cfg.period_s) == 0.0
    assert loop.status(t + 1.0).level == WARN
    assert loop.set_enabled(True) is None
    assert loop.on_sample(sim.output()[0], t + 5 * cfg.period_s) > 0.0


@pytest.mark.parametrize('law', ['tsk', 'pi', 'mpc'])
def test_a_0_n_target_releases_without_winding_up(cfg, law):
    # A 15 mN grasp, released to 0 N while the muscle cools for 10 s, then a ramp: the law
    # starts as from idle. The paper's integral ran on through the cooling, and the ramp
    # after it got 0 V**2 for seconds (test_planner_interface's ramp after its e-stop test).
    config = cfg.revised({'controller': law}, 'index')
    model = MuscleModel.table2(cfg.period_s)
    sim = MuscleSimulator(model)
    loop = FingerLoop(config)
    run(loop, model, [0.015] * 50, sim=sim)
    forces, u = run(loop, model, [0.0] * 50, t0=50 * cfg.period_s, sim=sim)
    assert np.all(u == 0.0) and forces[-1] > 0.0
    assert loop.mode(100 * cfg.period_s) in ('tracking', 'settled')
    ramp = [0.001 * k for k in range(1, 11)]
    forces, after = run(loop, model, ramp, t0=100 * cfg.period_s, sim=sim)
    # Driven from the first sample at which the target is above the muscle's force.
    above = np.flatnonzero(np.array(ramp) > forces + 1e-4)
    assert above.size >= 5 and np.all(after[above[0] + 1:] > 0.0), (forces, after)


@pytest.mark.parametrize('finger', FINGERS)
def test_a_step_down_with_conditional_integration_does_not_undershoot(finger):
    # Table 6's TSK holding 90 mN for 60 s, then asked for 30 mN: the muscle can only cool.
    # Paper-faithful (no anti-windup) the integral runs on through the cooling and the force
    # passes the target by far; conditional integration freezes it while the output is held
    # at 0 V. Printed: lowest force and settling (+-2 mN) after the step, both ways.
    figures = {}
    for aw in ('none', 'conditional'):
        config = load_finger_config(CONFIG, finger).revised({'anti_windup': aw}, finger)
        model = MuscleModel.table2(config.period_s)
        forces, _ = run(FingerLoop(config), model, [0.09] * 300 + [0.03] * 300)
        after = forces[300:]
        outside = np.flatnonzero(np.abs(after - 0.03) > 0.002)
        figures[aw] = (after.min(), (outside[-1] + 1) * config.period_s if outside.size else 0.0)
    print(finger, {aw: f'lowest {lo * 1e3:.1f} mN, settled in {t:.1f} s'
                   for aw, (lo, t) in figures.items()})
    lowest, settle_s = figures['conditional']
    assert lowest >= 0.03 - 0.002
    assert settle_s < figures['none'][1]


@pytest.mark.parametrize('finger', FINGERS)
def test_the_shipped_law_lowers_a_grip_without_sagging(finger):
    # The shipped defaults (the MPC), held at 90 mN and lowered to 30 mN, on Table 2 and on
    # muscles 25 % weaker and stronger: never more than 1 mN below the target.
    config = load_finger_config(SHIPPED, finger)
    for gain in (0.75, 1.0, 1.25):
        model = MuscleModel.table2(config.period_s).perturbed(dc_gain_factor=gain)
        forces, _ = run(FingerLoop(config), model, [0.09] * 300 + [0.03] * 300)
        assert abs(forces[299] - 0.09) < 0.002, (gain, forces[299])
        assert forces[300:].min() >= 0.029, (gain, forces[300:].min())
        assert abs(forces[-1] - 0.03) < 0.002, (gain, forces[-1])


def test_estop_latches_and_needs_new_setpoint(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.08)
    assert loop.on_sample(0.0, 0.0) > 0.0
    assert loop.set_estop(True) == 0.0
    assert loop.setpoint_n is None
    with pytest.raises(SetpointError):
        loop.set_setpoint(0.05)
    assert loop.on_sample(0.0, 0.2) == 0.0
    assert loop.status(0.2).level == WARN
    assert loop.set_estop(False) is None
    assert loop.on_sample(0.0, 0.4) == 0.0
    loop.set_setpoint(0.05)
    assert loop.on_sample(0.0, 0.6) > 0.0


def test_stale_measurement_outputs_zero_and_recovers(cfg):
    loop = FingerLoop(cfg)
    timeout = loop.stale_timeout_s
    assert timeout == pytest.approx(cfg.values['stale_timeout_periods'] * cfg.period_s)
    # Before any sample the watchdog counts from its first call.
    assert loop.check_stale(100.0) is None
    assert 'stale' in loop.check_stale(100.0 + timeout * 1.01)
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    loop.on_sample(0.0, 10.0)
    loop.on_sample(0.0, 10.2)
    assert loop.controller.integral_n_s != 0.0
    assert loop.check_stale(10.2 + 0.99 * timeout) is None
    reason = loop.check_stale(10.2 + 1.01 * timeout)
    assert reason and 'stale' in reason
    assert loop.stale and loop.last_u_v2 == 0.0
    assert loop.controller.integral_n_s == 0.0
    st = loop.status(10.2 + timeout)
    assert st.level == ERROR and 'stale' in st.message
    # The setpoint is kept; the next sample resumes control.
    assert loop.setpoint_n == 0.05
    assert loop.on_sample(0.0, 20.0) > 0.0
    assert not loop.stale
    assert loop.counts['missed_samples'] > 0


def test_a_restarted_watch_counts_from_the_activation(cfg):
    # The lifecycle activate after a pause: no sample was taken meanwhile.
    loop = FingerLoop(cfg)
    timeout = loop.stale_timeout_s
    loop.set_setpoint(0.05)
    loop.on_sample(0.0, 10.0)
    loop.pause()
    loop.restart_watch(50.0)
    assert loop.check_stale(50.0 + 0.99 * timeout) is None and not loop.stale
    assert loop.counts['stale_events'] == 0
    # A load cell that stays silent after the activation is still caught.
    assert 'stale' in loop.check_stale(50.0 + 1.01 * timeout)
    # A sample after the restart counts from itself.
    loop.on_sample(0.0, 60.0)
    assert loop.check_stale(60.0 + 0.99 * timeout) is None


@pytest.mark.parametrize('kind', ['pi', 'tsk'])
def test_resume_after_stale_is_bumpless(cfg, kind):
    """The first step after an outage outputs the last command that drove the finger."""
    loop = make_finger_loop('index', dict(cfg.values, controller=kind))
    loop.set_setpoint(0.05)
    period = loop.config.period_s
    # Close to the setpoint, so TSK's small-error rule carries weight at the resume.
    measured = [0.0, 0.02, 0.035, 0.044, 0.048]
    for k, y in enumerate(measured):
        u_before = loop.on_sample(y, 10.0 + k * period)
    assert u_before > 0.0
    last = 10.0 + (len(measured) - 1) * period
    assert loop.check_stale(last + 2.0 * loop.stale_timeout_s)
    assert loop.controller.integral_n_s == 0.0
    # The force fell during the outage; a zero integral would not give u_before.
    fresh = 0.045
    zero_integral = make_finger_loop('index', dict(cfg.values, controller=kind))
    zero_integral.set_setpoint(0.05)
    u_cold = zero_integral.on_sample(fresh, 0.0)
    u_resumed = loop.on_sample(fresh, last + 3.0 * loop.stale_timeout_s)
    assert u_resumed == pytest.approx(u_before, rel=1e-9)
    assert abs(u_cold - u_before) > 0.1 * u_before
    assert loop.counts['bumpless_resumes'] == 1


def test_resume_after_stale_starts_cold_after_an_estop_or_disable(cfg):
    for action in ('estop', 'disable', 'reset'):
        loop = make_finger_loop('index', dict(cfg.values, controller='pi'))
        loop.set_setpoint(0.05)
        for k in range(5):
            loop.on_sample(0.02, 1.0 + k * 0.2)
        assert loop.check_stale(100.0)
        if action == 'estop':
            loop.set_estop(True)
            loop.set_estop(False)
            loop.set_setpoint(0.05)
        elif action == 'disable':
            loop.set_enabled(False)
            loop.set_enabled(True)
        else:
            loop.reset_integral()
        pi = loop.controller
        assert loop.on_sample(0.02, 200.0) == pytest.approx(pi.kp * 0.03)
        assert loop.counts['bumpless_resumes'] == 0


def test_gaps_and_out_of_order(cfg):
    loop = FingerLoop(cfg)
    period = cfg.period_s
    loop.set_setpoint(0.05)
    loop.on_sample(0.0, 1.0)
    loop.on_sample(0.0, 1.0 + period * 1.3)   # late but within tolerance
    assert loop.counts['missed_samples'] == 0
    h = loop.controller.integral_n_s
    loop.on_sample(0.0, 1.0 + period * 4.3)   # two samples missing
    assert loop.counts['missed_samples'] == 2
    # The integral advances one nominal period per sample, whatever the gap.
    assert loop.controller.integral_n_s - h == pytest.approx(0.05 * period)
    assert loop.on_sample(0.0, 1.0) is None
    assert loop.counts['dropped_samples'] == 1
    assert loop.status(1.0 + period * 4.3).level == WARN


def test_non_finite_measurement(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    assert loop.on_sample(math.nan, 0.0) == 0.0
    assert loop.status(0.0).level == ERROR
    assert loop.on_sample(0.0, 0.2) > 0.0
    assert loop.status(0.2 + 10.0).level == OK


def test_reconfigure_rejected_as_a_whole(cfg):
    loop = FingerLoop(cfg)
    before = dict(loop.config.values)
    with pytest.raises(ParameterError, match='pi.ki'):
        loop.reconfigure({'controller': 'pi', 'pi.ki': -1.0})
    with pytest.raises(ParameterError, match='controller'):
        loop.reconfigure({'controller': 'pid'})
    with pytest.raises(ParameterError, match='tsk.m_pb_n'):
        loop.reconfigure({'tsk.m_pb_n': 0.0})
    with pytest.raises(ParameterError, match='finger'):
        loop.reconfigure({'finger': 'ring'})
    with pytest.raises(ParameterError, match='unknown'):
        loop.reconfigure({'nonsense': 1.0})
    loop.set_setpoint(0.15)
    with pytest.raises(ParameterError, match='max_force_n'):
        loop.reconfigure({'max_force_n': 0.1})
    assert loop.config.values == before


def test_reconfigure_applies_at_next_step(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    loop.on_sample(0.0, 0.0)
    loop.reconfigure({'controller': 'p', 'p.kp': 100.0})
    assert loop.controller.kind == 'tsk'
    assert loop.config.kind == 'p'
    u = loop.on_sample(0.01, 0.2)
    assert loop.controller.kind == 'p'
    assert u == pytest.approx(100.0 * (0.05 - 0.01))


def test_a_new_law_is_built_when_installed_not_at_the_sample(cfg, monkeypatch):
    # An MPC's set-up (Riccati equation, prediction matrices, scipy's first import) must run
    # in the thread that installs the configuration, never inside the sample's step.
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    loop.on_sample(0.0, 0.0)
    new = loop.config.revised({'controller': 'mpc'}, 'index')
    built = []
    original = type(new).make_controller
    monkeypatch.setattr(type(new), 'make_controller',
                        lambda self, *a, **k: built.append(1) or original(self, *a, **k))
    loop.install(new)
    assert built == [1]
    loop.on_sample(0.01, 0.2)
    assert built == [1] and loop.controller.kind == 'mpc'
    # A law built beforehand (the node builds it outside its lock) is the one swapped in.
    law = loop.config.revised({'controller': 'pi'}, 'index').make_controller()
    loop.install(loop.config.revised({'controller': 'pi'}, 'index'), law)
    loop.on_sample(0.02, 0.4)
    assert loop.controller is law and built == [1, 1]


@pytest.mark.parametrize('old,new', [('pi', 'tsk'), ('tsk', 'pi'), ('pi', 'pi')])
def test_switch_is_bumpless(cfg, old, new):
    loop = FingerLoop(cfg)
    loop.reconfigure({'controller': old})
    model = MuscleModel.table2(cfg.period_s)
    sim = MuscleSimulator(model)
    forces, u = run(loop, model, [0.06] * 60, sim=sim)
    last_y = forces[-1]
    change = {'controller': new}
    if new == old:
        change['pi.ki'] = 2.0 * cfg.values['pi.ki']
    loop.reconfigure(change)
    # Same inputs as the last sample: the new law continues from the last output.
    u_new = loop.on_sample(last_y, 60 * cfg.period_s)
    assert loop.controller.kind == new
    assert u[-1] > 0.0
    assert u_new == pytest.approx(u[-1], rel=1e-9)


def test_from_values_defaults():
    loop = make_finger_loop('ring', {'controller': 'pi'})
    assert loop.finger == 'ring'
    assert loop.controller.kind == 'pi'
    with pytest.raises(ParameterError, match='finger'):
        make_finger_loop('ring', {'finger': 'index'})


def test_status_values(cfg):
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.05)
    for k in range(10):
        loop.on_sample(0.0, k * cfg.period_s)
    st = loop.status(9 * cfg.period_s)
    assert st.level == OK and st.message == 'regulating'
    for key in ('sample_rate_hz', 'last_fault', 'controller', 'setpoint_n', 'voltage_squared'):
        assert key in st.values
    assert float(st.values['sample_rate_hz']) > 0.0


def test_joint_setpoints_problem_refuses_whole_messages():
    assert joint_setpoints_problem(['index', 'ring'], [0.05, 0.07]) is None
    assert 'unknown' in joint_setpoints_problem(['index', 'pinky'], [0.05, 0.07])
    assert 'repeated' in joint_setpoints_problem(['index', 'index'], [0.05, 0.07])
    assert '2 names but 1 efforts' in joint_setpoints_problem(['index', 'ring'], [0.05])
    assert 'not a finite force' in joint_setpoints_problem(['index'], [float('nan')])
    assert 'not a finite force' in joint_setpoints_problem(['index'], [-0.01])


def test_preset_survives_a_pending_reconfiguration():
    loop = FingerLoop(load_finger_config(CONFIG, 'index'))
    loop.set_setpoint(0.05)
    loop.reconfigure({'controller': 'pi'})
    assert loop.preset(6.0, 0.05, 0.045)
    assert loop.on_sample(0.045, 1.0) == pytest.approx(6.0)
    loop.reconfigure({'controller': 'p'})
    assert not loop.preset(6.0, 0.05, 0.045)


@pytest.mark.parametrize('kind', ['mpc', 'tsk', 'pi'])
def test_a_paused_loop_comes_back_from_the_force_it_measures(kind):
    # Held at 60 mN, paused (a lifecycle deactivate: the muscle cools at 0 V and the loop is
    # not stepped) for 0.6 s and 2 s, on muscles 25 % weaker and stronger than the model.
    # Stepped on from where it stopped, the MPC came back 5.7-7.2 mN over; re-acquired from
    # the fresh force, every law comes back within 1 mN of the target either way.
    config = load_finger_config(SHIPPED, 'index').revised({'controller': kind}, kind)
    for off in (3, 10):
        for gain in (0.75, 1.0, 1.25):
            model = MuscleModel.table2(config.period_s).perturbed(dc_gain_factor=gain)
            sim = MuscleSimulator(model)
            loop = FingerLoop(config)
            run(loop, model, [0.06] * 200, sim=sim)
            assert loop.pause() == 0.0
            for _ in range(off):
                sim.step(0.0)
            assert sim.output()[0] < 0.06 - 0.002 * (off > 3)
            after, _ = run(loop, model, [0.06] * 150, t0=(200 + off) * config.period_s,
                           sim=sim)
            reached = np.flatnonzero(after >= 0.06 - 0.0005)
            assert reached.size, (off, gain)
            assert after.max() <= 0.061, (off, gain, after.max())
            assert after[reached[0]:].min() >= 0.059, (off, gain, after[reached[0]:].min())
            assert loop.counts['missed_samples'] == 0
