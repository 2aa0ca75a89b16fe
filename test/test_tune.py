"""Tuning: vectorised TSK loop against TskController, robust PI, a short tune, fragments."""

from pathlib import Path

import numpy as np
import pytest

from tcp_muscle_control.control.laws import ANTI_WINDUP_MODES, TABLE6, TskController
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.offline.robust_pi import (closed_loop_matrix, design_robust_pi, family,
                                                  RobustPiProblem)
from tcp_muscle_control.offline.simulation import ramped_step, simulate
from tcp_muscle_control.offline.tuning import (BatchParams, fragment, make_scenario, Objective,
                                               random_references, simulate_tsk_batch, tune)
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.tools import tune as tune_cli


@pytest.fixture(scope='module')
def model():
    return MuscleModel.table2()


@pytest.mark.unit
@pytest.mark.parametrize('anti_windup', ANTI_WINDUP_MODES)
def test_batch_loop_agrees_with_tsk_controller(model, anti_windup):
    params = TABLE6[3]
    scenario = make_scenario(model, params.v_max_v, seed=4, trajectories=3, duration_s=30.0)
    refs, noise, dist = scenario.refs, scenario.noise, scenario.disturbance
    force, u = simulate_tsk_batch(model, BatchParams.from_sets([(params, anti_windup, 0.7)], 3),
                                  params.v_max_v ** 2, refs, noise, dist)
    ctl = TskController(params, model.period_s, anti_windup, 0.7)
    a, b, gain = model.a[0, 0], model.b[0, 0], model.dc_gain
    x = np.zeros(3)
    for k in range(refs.shape[1]):
        uk = ctl.step(refs[:, k], x + noise[:, k])
        assert np.allclose(force[:, k], x, rtol=0.0, atol=1e-12)
        assert np.allclose(u[:, k], uk, rtol=0.0, atol=1e-9)
        x = a * x + b * (uk + dist[:, k] / gain)


@pytest.mark.unit
def test_batch_loop_agrees_with_simulate_on_a_model_family(model):
    params = TABLE6[1]
    members = [m for _, _, m in family(model)]
    ref = ramped_step(0.07, 20.0, model.period_s)
    force, _ = simulate_tsk_batch(members, BatchParams.from_sets([(params, 'none', 1.0)],
                                                                 len(members)),
                                  params.v_max_v ** 2, np.tile(ref, (len(members), 1)))
    for i, member in enumerate(members):
        res = simulate(member, TskController(params, model.period_s), ref)
        assert np.allclose(force[i], res.force_n[0], atol=1e-12)


@pytest.mark.unit
def test_references_are_physically_possible(model):
    v_max = 5.0
    refs = random_references(model, v_max, 8, 60.0, np.random.default_rng(2))
    a, b = model.a[0, 0], model.b[0, 0]
    needed = (refs[:, 1:] - a * refs[:, :-1]) / b
    assert needed.min() >= -1e-9 and needed.max() <= v_max ** 2 + 1e-9
    assert np.ptp(refs) > 0.05


@pytest.mark.unit
def test_perturbation_family(model):
    fast = model.perturbed(dc_gain_factor=1.25, pole_factor=0.75)
    a_c = np.log(model.a[0, 0]) / model.period_s
    assert np.log(fast.a[0, 0]) / model.period_s == pytest.approx(a_c / 0.75)
    # B_C kept: the faster pole lowers the DC gain by 0.75 before the gain factor applies.
    assert fast.dc_gain == pytest.approx(1.25 * 0.75 * model.dc_gain)
    members = family(model)
    assert len(members) == 9 and members[0][:2] == (1.0, 1.0)


@pytest.mark.unit
def test_robust_pi_meets_its_bounds_on_the_whole_family(model):
    design = design_robust_pi(model, ms_max=1.6, mt_max=1.1)
    members = [m for _, _, m in family(model)]
    check = RobustPiProblem(members, points=800).margins(design.kp, design.ki)
    assert check.ms <= 1.6 + 1e-3 and check.mt <= 1.1 + 1e-3
    for member in members:
        radius = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(member, design.kp,
                                                                    design.ki))))
        assert radius < 1.0
    # MIGO: no larger integral gain at this k_p keeps the bounds.
    assert not RobustPiProblem(members).feasible(design.kp, design.ki * 1.05, 1.6, 1.1)


@pytest.mark.system
def test_short_tune_improves_eq11_and_writes_a_loadable_fragment(model, tmp_path):
    ticks = iter(range(10 ** 6))
    lines = []
    ref = TABLE6[2]
    result = tune(model, ref.v_max_v, ref, seed=3, budget_s=40.0, trajectories=4,
                  duration_s=30.0, cem_population=16, progress=lines.append,
                  clock=lambda: 0.25 * next(ticks))
    assert lines and any('CMA-ES' in line for line in lines)
    assert result.tuned['cost'] < result.start['cost']
    assert result.tuned['eq11'] < result.reference['eq11']
    path = tmp_path / 'middle.yaml'
    path.write_text(fragment(result, 'middle', 'Table 2'))
    assert 'seed 3' in path.read_text()
    cfg = load_finger_config(path, 'middle')
    assert cfg.kind == 'tsk' and cfg.values['anti_windup'] == result.anti_windup
    assert cfg.tsk.kp == pytest.approx(result.params.kp, rel=1e-5)
    assert cfg.tsk.v_max_v == ref.v_max_v
    # The loaded controller reproduces the tuned cost on the tuning draw.
    scenario = make_scenario(model, ref.v_max_v, 3, 4, 30.0)
    again = Objective(scenario, 1.0).eq11([(cfg.tsk, cfg.values['anti_windup'],
                                            cfg.values['tracking_time_s'])])[0]
    assert again == pytest.approx(result.tuned['eq11'], rel=1e-3)


@pytest.mark.system
def test_cli_writes_fragments_and_a_table(tmp_path, capsys):
    repo_config = Path(__file__).resolve().parents[1] / 'config' / \
        'hbs2_hand.yaml'
    code = tune_cli.main(['--finger', 'little', '--config', str(repo_config), '--budget-s',
                          '2', '--trajectories', '3', '--output-dir', str(tmp_path)])
    assert code == 0
    captured = capsys.readouterr()
    assert 'little' in captured.out and 'Table 6' in captured.out
    assert 'CEM' in captured.err
    cfg = load_finger_config(tmp_path / 'little.yaml', 'little')
    assert cfg.tsk.v_max_v == 6.5
