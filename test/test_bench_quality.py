"""
Smoke test of the control-quality benchmark: structure and sanity, never speed.

Runs the real benchmark with few repetitions and short records (seconds) and checks what its
outputs must satisfy whatever the numbers are: the settling bound is a lower bound, the
seeds make runs repeatable, and the command writes its JSON, tables and plots.
"""

import json
import math

import numpy as np
import pytest

from conftest import CONFIG, PAPER
from tcp_muscle_control.bench.control_quality import (MIN_REPETITIONS, paper_controllers,
                                                      QualitySettings, run_quality,
                                                      smooth_trajectory, time_constant_perturbed)
from tcp_muscle_control.control.laws import TABLE6
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.tools import bench

SMOKE = QualitySettings(repetitions=3, step_duration_s=20.0, sensitivity_duration_s=20.0,
                        tracking_duration_s=40.0, smoke=True)


@pytest.fixture(scope='module')
def result():
    return run_quality(PAPER, SMOKE)


@pytest.mark.unit
def test_repetitions_below_minimum_are_refused():
    with pytest.raises(ValueError, match='repetitions'):
        QualitySettings(repetitions=MIN_REPETITIONS - 1)


@pytest.mark.unit
def test_controllers_come_from_the_config():
    cases = paper_controllers(PAPER)
    kinds = [c.kind for c in cases]
    assert kinds[:4] == ['open_loop', 'p', 'fp', 'pi']
    tsk = [c.gains['tsk'] for c in cases if c.kind == 'tsk']
    # The paper's file carries Table 6's five sets, one per finger.
    assert sorted(tsk, key=lambda p: p.v_max_v) == sorted(TABLE6, key=lambda p: p.v_max_v)


@pytest.mark.system
def test_every_case_is_present(result):
    cases = paper_controllers(PAPER)
    pairs = {(r['controller'], r['step_n']) for r in result.fig7_steps}
    assert pairs == {(c.label, s) for c in cases for s in SMOKE.steps_n}
    sweeps = {r['sweep'] for r in result.fig7_sweeps}
    assert sweeps >= {'p_kp', 'fp_kp', 'pi_ki', 'tsk_v_max_v'}
    assert {r['controller'] for r in result.fig8} == {c.label for c in cases}
    assert {r['delta'] for r in result.fig9} == {0.5, 0.75, 1.0, 1.25, 1.5}


@pytest.mark.system
def test_settling_is_never_faster_than_the_bound(result):
    for row in result.fig7_steps + result.fig7_sweeps:
        settle = row['nominal']['settling_time_s']
        assert settle >= row['min_settling_time_s'] - 1e-9, row['controller']
        assert row['nominal_settling_ratio'] >= 1.0 - 1e-9


@pytest.mark.system
def test_bound_shrinks_with_more_voltage(result):
    for step in SMOKE.steps_n:
        bounds = [r['bound_s'] for r in sorted(result.bounds, key=lambda r: r['v_max_v'])
                  if r['step_n'] == step]
        assert all(b1 >= b2 for b1, b2 in zip(bounds, bounds[1:]))


@pytest.mark.system
def test_statistics_are_consistent(result):
    for row in result.fig7_steps:
        for stats in row['monte_carlo'].values():
            assert 0.0 <= stats['finite_fraction'] <= 1.0
            if stats['finite_fraction'] > 0:
                tol = 1e-9 * max(1.0, abs(stats['max']))
                assert stats['min'] - tol <= stats['median'] <= stats['max'] + tol
                assert stats['min'] - tol <= stats['mean'] <= stats['max'] + tol
        assert row['monte_carlo']['max_voltage_v']['max'] <= row['ceiling_v'] + 1e-9


@pytest.mark.system
def test_integrating_controllers_remove_the_mean_disturbance(result):
    # Open-loop ends about E[d] short; PI's integral removes it (model docstring).
    ol = [r for r in result.fig7_steps if r['controller'] == 'open_loop']
    pi = [r for r in result.fig7_steps if r['controller'] == 'pi']
    for o, p in zip(ol, pi):
        assert abs(p['monte_carlo']['steady_state_error_n']['mean']) < abs(
            o['monte_carlo']['steady_state_error_n']['mean'])


@pytest.mark.system
def test_claims_are_decided_with_evidence(result):
    assert result.claims
    for claim in result.claims:
        assert claim['holds'] in (True, False, None)
        assert claim['evidence']


@pytest.mark.system
def test_runs_are_repeatable():
    a = run_quality(PAPER, SMOKE)
    b = run_quality(PAPER, SMOKE)
    assert json.dumps(a.as_json(), default=str) == json.dumps(b.as_json(), default=str)


@pytest.mark.unit
def test_trajectory_is_positive_and_feasible():
    model = load_model(CONFIG)
    ref, needed = smooth_trajectory(model, 200.0, 4.5, seed=1)
    assert ref.shape == (1000,)
    assert np.all(ref[1:] > 0.0)
    assert 0.0 <= needed.min() and needed.max() <= 4.5 ** 2


@pytest.mark.unit
def test_time_constant_perturbation_keeps_dc_gain():
    model = load_model(CONFIG)
    slow = time_constant_perturbed(model, 1.5)
    assert math.isclose(slow.dc_gain, model.dc_gain, rel_tol=1e-9)
    assert model.poles[0] < slow.poles[0] < 1.0


@pytest.mark.system
def test_command_writes_outputs(tmp_path, capsys):
    code = bench.main(['quality', '--smoke', '--out', str(tmp_path), '--config', str(CONFIG)])
    assert code == 0
    data = json.loads((tmp_path / 'control_quality.json').read_text())
    assert data['machine']['nproc'] >= 1
    assert data['settings']['repetitions'] == 3
    for name in ('fig7_steps.png', 'fig7_sweeps.png', 'fig8_tracking.png',
                 'fig9_sensitivity.png', 'bound_ratio.png', 'mpc_targets.png'):
        assert (tmp_path / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    out = capsys.readouterr().out
    assert 'Fig. 7' in out and 'MPC beside TSK and PI' in out
    mpc = data['mpc_targets']
    labels = {(r['finger'], r['controller']) for r in mpc['rows']}
    assert {('thumb', 'mpc'), ('thumb', 'tsk_tuned'), ('thumb', 'pi'), ('index', 'mpc')} <= labels
    for row in mpc['rows']:
        # No law beats the minimum-time bound; each stays under its ceiling.
        assert min(row['settling_ratio']) >= 1.0 - 1e-9
        assert row['time_per_sample_s'] > 0.0 and row['eq11_n2'] > 0.0
    # Noise-free nominal steps: the MPC lands within the target on these two fingers.
    assert mpc['summary']['steps_within_settling_target'] == mpc['summary']['step_cases']
    # The first move comes before the gain is measured: no muscle of the Delta family is
    # overshot by more than 1 mN after it.
    assert mpc['summary']['delta_worst_first_move_overshoot_n'] <= 0.001
