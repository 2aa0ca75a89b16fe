"""Controllers: TSK memberships and outputs by hand, and the paper's simulation findings."""

import math

import numpy as np
import pytest

from tcp_muscle_control.control.factory import make_controller
from tcp_muscle_control.control.laws import (FeedforwardPController, gaussian, mu_negative_large,
                                             mu_positive_large, mu_small, OpenLoopController,
                                             PController, PIController, TABLE6, TskController,
                                             TskParams)
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.offline.simulation import (minimum_settling_time_s, PAPER_STEPS_N,
                                                   ramped_step, simulate, step_metrics)


pytestmark = pytest.mark.unit

CONT3 = TABLE6[2]
MODEL = MuscleModel.table2()


def test_gaussian_is_eq5():
    assert gaussian(0.3, 0.1, 0.2) == pytest.approx(math.exp(-0.04 / 0.08))


def test_memberships_by_hand():
    assert mu_small(0.0, 0.02) == 1.0
    assert mu_small(0.02, 0.02) == pytest.approx(math.exp(-0.5))
    # Shoulders: 1 beyond their means, continuous at them.
    assert mu_positive_large(0.05, 0.037, 0.002) == 1.0
    assert mu_positive_large(0.037, 0.037, 0.002) == 1.0
    assert mu_positive_large(0.037 - 1e-9, 0.037, 0.002) == pytest.approx(1.0)
    assert mu_positive_large(0.035, 0.037, 0.002) == pytest.approx(math.exp(-0.5))
    assert mu_negative_large(-0.2, -0.1, 0.01) == 1.0
    assert mu_negative_large(-0.1 + 1e-9, -0.1, 0.01) == pytest.approx(1.0)
    assert mu_negative_large(-0.09, -0.1, 0.01) == pytest.approx(math.exp(-0.5))


def test_tsk_output_is_eq9_by_hand():
    ctrl = TskController(CONT3, period_s=0.2)
    e = 0.02
    mu_nl = math.exp(-(e + 0.1) ** 2 / (2 * 0.01 ** 2))
    mu_s = math.exp(-e ** 2 / (2 * 0.02 ** 2))
    mu_pl = math.exp(-(e - 0.037) ** 2 / (2 * 0.002 ** 2))
    # h[0] = 0: Rule 2 is k_p e only.
    expected = (mu_s * 375.0 * e + mu_pl * 5.5 ** 2) / (mu_nl + mu_s + mu_pl)
    assert ctrl.step(0.05, 0.03) == pytest.approx(expected, rel=1e-12)
    # h[1] = e[0] T enters the next step.
    e1 = 0.01
    mu_s1 = math.exp(-e1 ** 2 / (2 * 0.02 ** 2))
    mu_pl1 = math.exp(-(e1 - 0.037) ** 2 / (2 * 0.002 ** 2))
    mu_nl1 = math.exp(-(e1 + 0.1) ** 2 / (2 * 0.01 ** 2))
    rule2 = 375.0 * e1 + 75.0 * e * 0.2
    expected1 = (mu_s1 * rule2 + mu_pl1 * 5.5 ** 2) / (mu_nl1 + mu_s1 + mu_pl1)
    assert ctrl.step(0.05, 0.04) == pytest.approx(expected1, rel=1e-12)


def test_tsk_large_errors_give_vmax_and_zero():
    ctrl = TskController(CONT3)
    assert ctrl.step(0.2, 0.0) == pytest.approx(5.5 ** 2)
    ctrl.reset()
    assert ctrl.step(0.0, 0.2) == 0.0


def test_outputs_are_never_negative_and_capped():
    p = PController(300.0, v_max_v=2.0)
    assert p.step(0.0, 0.1) == 0.0
    assert p.step(1.0, 0.0) == pytest.approx(4.0)


def test_integral_uses_past_errors_only_and_resets():
    pi = PIController(300.0, 70.0, period_s=0.2)
    assert pi.step(0.1, 0.0) == pytest.approx(30.0)
    assert pi.integral_n_s == pytest.approx(0.02)
    assert pi.step(0.1, 0.1) == pytest.approx(70.0 * 0.02)
    pi.reset()
    assert pi.integral_n_s == 0.0


def test_conditional_anti_windup_freezes_integral_in_saturation():
    free = PIController(300.0, 70.0, v_max_v=1.0)
    held = PIController(300.0, 70.0, v_max_v=1.0, anti_windup='conditional')
    for _ in range(10):
        free.step(0.1, 0.0)
        held.step(0.1, 0.0)
    assert free.integral_n_s == pytest.approx(0.2)
    assert held.integral_n_s == 0.0


def test_back_calculation_bounds_the_integral():
    ctrl = PIController(300.0, 70.0, v_max_v=1.0, anti_windup='back_calculation',
                        tracking_time_s=0.5)
    for _ in range(200):
        ctrl.step(0.1, 0.0)
    free = PIController(300.0, 70.0, v_max_v=1.0)
    for _ in range(200):
        free.step(0.1, 0.0)
    assert ctrl.integral_n_s < 0.2 * free.integral_n_s


def test_bumpless_transfer_matches_previous_output():
    for ctrl in (PIController(300.0, 70.0), TskController(CONT3)):
        ctrl.bumpless_transfer(7.5, 0.05, 0.045)
        assert ctrl.step(0.05, 0.045) == pytest.approx(7.5)


def test_steps_are_vectorised_over_trajectories():
    scalar = [TskController(CONT3) for _ in range(3)]
    vector = TskController(CONT3)
    r = np.array([0.04, 0.07, 0.1])
    for y in (0.0, 0.02, 0.05):
        out = vector.step(r, np.full(3, y))
        for i, c in enumerate(scalar):
            assert out[i] == pytest.approx(c.step(r[i], y))


def test_tsk_params_are_validated():
    with pytest.raises(ValueError, match='sigma_s_n'):
        TskParams(5.5, -0.1, 0.01, 0.0, 0.037, 0.002, 375, 75)
    with pytest.raises(ValueError, match='m_nb_n < 0 < m_pb_n'):
        TskParams(5.5, 0.1, 0.01, 0.02, 0.037, 0.002, 375, 75)
    with pytest.raises(ValueError, match='one of'):
        make_controller('pid', {})


def _run(ctrl, final_n, noise=0.0, disturbance=0.0, reps=1, seed=0, duration_s=40.0):
    ref = ramped_step(final_n, duration_s, 0.2)
    res = simulate(MODEL, ctrl, ref, trajectories=reps, noise_n=noise, disturbance_n=disturbance,
                   rng=np.random.default_rng(seed))
    return [step_metrics(res.t_s[j], res.force_n[j], final_n, res.u_v2[j]) for j in range(reps)]


def _mean(metrics, key):
    return float(np.mean([m[key] for m in metrics]))


@pytest.mark.parametrize('final_n', PAPER_STEPS_N)
def test_paper_findings_under_noise_and_disturbance(final_n):
    """Fig. 7: P keeps an error, FP a smaller one, PI and TSK converge."""
    args = dict(noise=0.004, disturbance=0.05, reps=20, seed=7)
    err = {
        'p': _mean(_run(PController(300.0), final_n, **args), 'steady_state_error_n'),
        'fp': _mean(_run(FeedforwardPController(43.0, 300.0), final_n, **args),
                    'steady_state_error_n'),
        'pi': _mean(_run(PIController(300.0, 70.0), final_n, **args), 'steady_state_error_n'),
        'ol': _mean(_run(OpenLoopController(1.0 / MODEL.dc_gain), final_n, **args),
                    'steady_state_error_n'),
    }
    for params in TABLE6[:4]:
        err['tsk'] = _mean(_run(TskController(params), final_n, **args), 'steady_state_error_n')
        assert abs(err['tsk']) < 0.001
    assert err['p'] > 2 * err['fp'] > 0.001
    assert abs(err['pi']) < 0.001
    # Open loop ends short by the disturbance's mean: it does nothing against it.
    assert err['ol'] > err['p']


def test_tsk_cont3_settles_faster_than_pi_at_100mn():
    tsk = _run(TskController(CONT3), 0.1)[0]
    pi = _run(PIController(300.0, 70.0), 0.1)[0]
    assert tsk['settling_time_s'] < pi['settling_time_s']
    assert tsk['steady_state_error_n'] == pytest.approx(0.0, abs=1e-4)


def test_cont5_overshoots():
    """Fig. 12: the highest V_max overshoots; Cont. 3 does not, by the 2 mN band."""
    assert _run(TskController(TABLE6[4]), 0.1)[0]['overshoot_n'] > 0.002
    assert _run(TskController(CONT3), 0.1)[0]['overshoot_n'] < 0.002


def test_nothing_beats_the_minimum_time_bound():
    for params in TABLE6:
        for final_n in PAPER_STEPS_N:
            ctrl = TskController(params)
            res = simulate(MODEL, ctrl, np.full(200, final_n))
            metrics = step_metrics(res.t_s[0], res.force_n[0], final_n)
            bound = minimum_settling_time_s(MODEL, final_n, params.v_max_v)
            assert 0.0 < bound <= metrics['settling_time_s']
