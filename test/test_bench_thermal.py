"""Smoke test of the thermal-plant benchmark: structure and the MPC's targets (seconds)."""

import json

import numpy as np
import pytest

from conftest import CONFIG
from tcp_muscle_control.bench.thermal import (minimum_settling_time_s, OVERSHOOT_TARGET_N,
                                              simulate_thermal)
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.sim.thermal_plant import ThermalMuscleParams
from tcp_muscle_control.tools import bench

pytestmark = pytest.mark.system


def test_thermal_bench_smoke_writes_its_outputs_and_the_mpc_holds_its_targets(tmp_path):
    code = bench.main(['thermal', '--smoke', '--out', str(tmp_path), '--config', str(CONFIG)])
    assert code == 0
    data = json.loads((tmp_path / 'thermal_plant.json').read_text())
    assert (tmp_path / 'thermal_plant.md').read_text().count('| thumb ') == 5
    assert (tmp_path / 'thermal_plant.png').stat().st_size > 0
    labels = {r['controller'] for r in data['rows']}
    assert labels == {'tsk_table6', 'tsk_tuned', 'pi', 'mpc', 'mpc_identified'}
    for row in data['rows']:
        assert len(row['settling_ratio']) == 5 and row['eq11_n2'] > 0.0
        assert all(b > 0.0 for b in row['bound_s'])
    for label in ('mpc', 'mpc_identified'):
        s = data['summary'][label]
        assert s['worst_overshoot_n'] <= OVERSHOOT_TARGET_N
        assert s['worst_fan_mean_error_n'] < 1e-4
        assert max(s['eq11_vs_table6']) < 0.5
    ident = [r['identified'] for r in data['rows'] if r['controller'] == 'mpc_identified']
    assert all(85.0 <= i['fitness_validation_pct'] <= 95.0 for i in ident)


def test_the_thermal_bound_is_what_v_max_squared_does_on_the_thermal_muscle():
    params = ThermalMuscleParams.calibrated()
    bound = minimum_settling_time_s(params, 0.070, 5.5)
    cfg = load_finger_config(ParamFile(CONFIG), 'middle')
    # Full power from rest: the force enters the band exactly at the bound, not before.
    always_on = type('AlwaysOn', (), {'reset': lambda self: None,
                                      'step': lambda self, r, y: np.full_like(r, 5.5 ** 2)})
    res = simulate_thermal(params, always_on(), np.full(20, 0.070), 1, period_s=cfg.period_s)
    k = int(round(bound / cfg.period_s))
    assert res.force_n[0, k] >= 0.068 > res.force_n[0, k - 1]
    assert bound == pytest.approx(0.6, abs=0.21)
