"""The step-down benchmark: every case for every law on both plants, and the defaults' targets."""

import json
import math

import numpy as np
import pytest

from conftest import CONFIG, PAPER
from tcp_muscle_control.bench.step_down import (_cases, linear_cooling, MISSED_SAMPLES,
                                                run_step_down, SETTLING_TARGET,
                                                thermal_cooling, UNDERSHOOT_TARGET_N)
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.sim.thermal_plant import ThermalMuscle, ThermalMuscleParams
from tcp_muscle_control.tools import bench


@pytest.fixture(scope='module')
def result():
    return run_step_down(CONFIG, PAPER[1])


@pytest.mark.system
def test_every_case_runs_for_every_kind_on_both_plants(result):
    _, cases = _cases(0.2)
    assert result['cases'] == [c.name for c in cases]
    assert len(cases) == 8
    kinds = {(r['plant'], r['kind']) for r in result['rows']}
    assert kinds == {(p, k) for p in ('linear', 'thermal')
                     for k in ('open_loop', 'p', 'fp', 'pi', 'tsk', 'mpc')}
    for row in result['rows']:
        assert set(row['cases']) == set(result['cases'])
    for bounds in result['bounds'].values():
        assert all(0.0 < b < math.inf for b in bounds.values())
    # The rise with one sample missed, for every controller of the rows.
    assert len(result['rises']) == len(result['rows']) // 2
    for rise in result['rises']:
        assert len(rise['missed_overshoot_n']) == MISSED_SAMPLES


@pytest.mark.system
def test_the_shipped_law_lowers_every_case_at_the_bound_without_sagging(result):
    mpc = result['summary']['mpc']
    assert mpc['within_targets'] == mpc['cases'] == 80
    assert mpc['worst_undershoot_n'] <= UNDERSHOOT_TARGET_N
    assert mpc['worst_ratio'] <= SETTLING_TARGET
    # The paper's TSK keeps integrating at 0 V: it passes below the target on the way down.
    assert result['summary']['tsk paper']['worst_undershoot_n'] > 0.010
    # Every sample read, it rises without overshoot too.
    assert all(r['overshoot_n'] <= 0.001 for r in result['rises'] if r['controller'] == 'mpc')


@pytest.mark.unit
def test_the_cooling_bound_is_what_zero_volts_does_on_each_plant():
    model = load_model(CONFIG)
    k = linear_cooling(model, 0.090, 0.030)
    force = 0.090 * float(model.a[0, 0]) ** np.arange(k + 1)
    assert force[k] <= 0.032 < force[k - 1]
    # Table 2: 5.44 s x ln(90 / 32), to the next sample.
    assert k * model.period_s == pytest.approx(5.44 * math.log(90.0 / 32.0), abs=0.2)
    a_c, b_c = model.continuous()
    params = ThermalMuscleParams.calibrated(float(a_c[0, 0]), float(b_c[0, 0]))
    k = thermal_cooling(params, 0.090, 0.030, 0.2)
    muscle = ThermalMuscle(params)
    muscle.reset(0.090)
    trace = [float(muscle.force_n)]
    for _ in range(k):
        muscle.step(0.0, 0.2)
        trace.append(float(muscle.force_n))
    assert trace[k] <= 0.032 < trace[k - 1]


@pytest.mark.system
def test_command_writes_outputs(tmp_path):
    code = bench.main(['step_down', '--no-plots', '--out', str(tmp_path), '--config',
                       str(CONFIG)])
    assert code == 0
    data = json.loads((tmp_path / 'step_down.json').read_text())
    assert data['summary']['mpc']['cases'] == 80
    assert '90->30' in (tmp_path / 'step_down.md').read_text()
