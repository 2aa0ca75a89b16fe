"""The online estimator and the adaptive MPC (mpc.adapt): learning, safety, config path."""

import copy
from pathlib import Path

import numpy as np
import pytest

from tcp_muscle_control.bench import drift
from tcp_muscle_control.control.estimator import EstimatorParams, RlsEstimator
from tcp_muscle_control.control.finger_loop import estimate_values
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.params.controller import (estimate_fragment, load_finger_config,
                                                  make_finger_loop, write_finger_fragment)
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import ParameterError

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'hbs2_hand.yaml'
TABLE2 = MuscleModel.table2()
A0, B0 = float(TABLE2.a[0, 0]), float(TABLE2.b[0, 0])


def drifted(gain=0.7, tau=1.5):
    a_c, b_c = TABLE2.continuous()
    return MuscleModel.from_continuous(a_c / tau, b_c * gain / tau, 1.0, 0.0, 0.2)


def excite(est, model, samples, rng, noise_n=0.0, level_v2=(0.0, 30.0), hold=25, offset=0.0):
    """Feed ``est`` a linear muscle under random held levels; return the last force."""
    a, b = float(model.a[0, 0]), float(model.b[0, 0])
    y, u = 0.0, 0.0
    for k in range(samples):
        if k % hold == 0:
            u = rng.uniform(*level_v2)
        y1 = a * y + b * u + offset
        est.update(y + rng.uniform(-noise_n, noise_n) * 0.5,
                   u, y1 + rng.uniform(-noise_n, noise_n) * 0.5)
        y = y1
    return y


def test_estimator_converges_with_excitation():
    est = RlsEstimator(A0, B0, 0.2)
    truth = drifted()
    excite(est, truth, 3000, np.random.default_rng(1))
    e = est.estimate
    tau = -0.2 / np.log(float(truth.a[0, 0]))
    assert e.tau_s == pytest.approx(tau, rel=0.05)
    assert e.dc_gain_at(0.0) == pytest.approx(truth.dc_gain, rel=0.05)
    assert e.linearised(0.07)[0] == pytest.approx(tau, rel=0.05)
    # One sample ahead, over the forces and inputs the data visited: within 0.5 mN of the
    # muscle's own prediction (moves of up to 25 mN a sample).
    a, b = float(truth.a[0, 0]), float(truth.b[0, 0])
    for y in np.linspace(0.0, 0.1, 11):
        for u in np.linspace(0.0, 30.0, 11):
            assert e.predict(y, u) == pytest.approx(a * y + b * u, abs=0.0005)
    assert est.fallbacks == 0


def test_estimator_holds_still_at_rest_and_at_a_hold():
    est = RlsEstimator(A0, B0, 0.2)
    rng = np.random.default_rng(2)
    before = est.estimate
    # At rest, then holding a steady force: nothing the model does not already predict.
    for y in (0.0, 0.07):
        u = y / TABLE2.dc_gain
        for _ in range(3000):
            est.update(y + rng.uniform(-0.0002, 0.0002), u, y + rng.uniform(-0.0002, 0.0002))
    assert est.updates == 0
    assert est.estimate == before
    assert est.covariance_trace == pytest.approx(RlsEstimator(A0, B0, 0.2).covariance_trace)


def test_estimator_bounded_under_noise_for_hours():
    est = RlsEstimator(A0, B0, 0.2, EstimatorParams(forgetting=0.98))
    rng = np.random.default_rng(3)
    # Two hours of 5 Hz samples with the HX711's 4 mN of noise and steps of the input.
    excite(est, TABLE2, 36000, rng, noise_n=drift.HX711_NOISE_N, hold=50)
    e = est.estimate
    assert 0.0 < est.covariance_trace <= 4.0 + 1e-9
    assert est.covariance_trace >= 4 * est.params.min_covariance * 0.999
    assert e.tau_s == pytest.approx(-0.2 / np.log(A0), rel=0.2)
    assert e.dc_gain_at(0.0) == pytest.approx(TABLE2.dc_gain, rel=0.2)


def test_implausible_estimate_falls_back_and_says_why():
    est = RlsEstimator(A0, B0, 0.2)
    rng = np.random.default_rng(4)
    # A "muscle" whose force falls with the input: a wrong sign.
    wrong = MuscleModel(A0, -B0, 1.0, 0.0, 0.2)
    excite(est, wrong, 60, rng, level_v2=(0.0, 30.0), hold=5, offset=0.002)
    assert est.fallbacks >= 1
    assert est.last_fallback != 'none'
    e = est.estimate
    assert e.b > 0.0 and 0.0 < e.a < 1.0


def test_reset_returns_to_the_configured_model():
    est = RlsEstimator(A0, B0, 0.2)
    excite(est, drifted(), 300, np.random.default_rng(5))
    assert est.estimate != est.configured
    est.reset()
    assert est.estimate == est.configured


def test_params_file_builds_the_adaptive_controller(tmp_path):
    text = CONFIG.read_text(encoding='utf-8') + (
        '\n/**/index/force_controller:\n  ros__parameters:\n    controller: mpc\n'
        '    mpc:\n      adapt: true\n')
    path = tmp_path / 'hand.yaml'
    path.write_text(text, encoding='utf-8')
    ctrl = load_finger_config(path, 'index').make_controller('mpc')
    assert ctrl.estimator is not None
    assert load_finger_config(CONFIG, 'index').make_controller('mpc').estimator is None
    ctrl.step(0.05, 0.0)
    values = estimate_values(ctrl)
    assert float(values['estimate_tau_s']) == pytest.approx(-0.2 / np.log(A0), rel=1e-3)
    assert float(values['force_ceiling_n']) > 0.05


def test_adapt_refuses_a_higher_order_model():
    cfg = load_finger_config(CONFIG, 'index')
    values = {**cfg.values, 'mpc.adapt': True, 'mpc.model.a_d': [0.9, 0.0, 0.0, 0.8],
              'mpc.model.b_d': [0.001, 0.001], 'mpc.model.c_d': [1.0, 0.0]}
    with pytest.raises(ParameterError, match='mpc.adapt'):
        cfg.revised(values, 'test')
    text = ('/**/index/force_controller:\n  ros__parameters:\n    mpc:\n'
            '      adapt_forgetting: 1.5\n')
    with pytest.raises(ConfigError, match='mpc.adapt_forgetting'):
        load_finger_config(ParamFile.from_text(text, 'x.yaml'), 'index')


def test_reset_of_the_law_keeps_the_estimate():
    cfg = drift.controller_configs(CONFIG, 'index')['adaptive']
    ctrl = cfg.make_controller()
    plant = drift.Plant('linear', TABLE2, drift.DRIFT)
    refs = drift.ordinary_steps(np.random.default_rng(6), 60.0, 0.2)
    drift.run_loop(ctrl, plant, refs, np.zeros(refs.size), 0.2)
    learned = ctrl.estimator.estimate
    assert learned != ctrl.estimator.configured
    ctrl.reset()
    assert ctrl.estimator.estimate == learned
    ctrl.reset_estimate()
    assert ctrl.estimator.estimate == ctrl.estimator.configured
    assert np.allclose(ctrl.model.a, ctrl.configured_model.a)


def judged(finger, kind, scenario, label):
    settings = drift.DriftSettings(fingers=(finger,))
    return drift.judge(CONFIG, finger, kind, scenario, settings, label)


@pytest.mark.parametrize('finger', drift.FINGERS)
def test_adaptive_matches_fixed_on_the_design_model(finger):
    rows = {label: judged(finger, 'linear', 'design', label) for label in ('fixed', 'adaptive')}
    assert max(rows['fixed']['settling_ratio']) == pytest.approx(1.0)
    assert max(rows['adaptive']['settling_ratio']) == pytest.approx(1.0)
    assert rows['adaptive']['max_command_v2'] <= rows['adaptive']['v_max_v2'] + 1e-9


@pytest.mark.parametrize('finger', drift.FINGERS)
def test_adaptive_beats_fixed_on_a_drifted_thermal_muscle(finger):
    rows = {label: judged(finger, 'thermal', 'step', label) for label in ('fixed', 'adaptive')}
    fixed, adaptive = rows['fixed'], rows['adaptive']
    assert max(adaptive['overshoot_n']) < max(fixed['overshoot_n'])
    assert adaptive['max_command_v2'] <= adaptive['v_max_v2'] + 1e-9
    assert adaptive['fallbacks'] == 0


def test_copy_of_a_learned_controller_is_independent():
    ctrl = drift.controller_configs(CONFIG, 'thumb')['adaptive'].make_controller()
    plant = drift.Plant('linear', TABLE2, drift.DRIFT)
    refs = drift.ordinary_steps(np.random.default_rng(8), 60.0, 0.2)
    drift.run_loop(ctrl, plant, refs, np.zeros(refs.size), 0.2)
    learned = ctrl.estimator.estimate
    twin = copy.deepcopy(ctrl)
    twin.reset_estimate()
    assert twin.estimator.estimate == twin.estimator.configured
    assert ctrl.estimator.estimate == learned != ctrl.estimator.configured


def test_estimate_saved_as_a_config_the_controller_reads_back(tmp_path):
    cfg = drift.controller_configs(CONFIG, 'index')['adaptive']
    ctrl = cfg.make_controller()
    plant = drift.Plant('linear', TABLE2, drift.DRIFT)
    refs = drift.ordinary_steps(np.random.default_rng(7), 120.0, 0.2)
    drift.run_loop(ctrl, plant, refs, np.zeros(refs.size), 0.2)
    assert ctrl.adaptations > 0
    path = tmp_path / 'index.yaml'
    saved = write_finger_fragment(path, estimate_fragment(ctrl, 'index'), 'index')
    assert np.allclose(saved.mpc_model.a, ctrl.model.a)
    assert np.allclose(saved.mpc_model.b, ctrl.model.b)


@pytest.fixture(scope='module')
def adaptive_file(tmp_path_factory):
    """The hand config with ``mpc.adapt: true`` (and the MPC) for every finger."""
    path = tmp_path_factory.mktemp('adapt') / 'hand.yaml'
    path.write_text(CONFIG.read_text(encoding='utf-8') + (
        '\n/**/force_controller:\n  ros__parameters:\n    controller: mpc\n'
        '    mpc:\n      adapt: true\n'), encoding='utf-8')
    return path


@pytest.mark.parametrize('finger', drift.FINGERS)
def test_done_on_a_drifted_thermal_muscle_and_on_the_design_model(adaptive_file, finger):
    """
    Built from a file that sets mpc.adapt as the nodes build it; 3 minutes of ordinary steps.

    On a thermal muscle drifted by gain -30 % and time constant +50 % every plain step from
    40 to 100 mN settles within 1.2x the drifted muscle's own bound with at most 1 mN of
    overshoot; on the design model at 1.00x.
    """
    settings = drift.DriftSettings(fingers=(finger,))
    assert settings.use_s <= 180.0
    assert load_finger_config(adaptive_file, finger).make_controller('mpc').estimator
    drifted_row = drift.judge(adaptive_file, finger, 'thermal', 'step', settings,
                              drift.AS_CONFIGURED)
    assert max(drifted_row['settling_ratio']) <= drift.SETTLING_TARGET + 1e-9
    assert max(drifted_row['overshoot_n']) <= drift.OVERSHOOT_TARGET_N
    assert drifted_row['max_command_v2'] <= drifted_row['v_max_v2'] + 1e-9
    design_row = drift.judge(adaptive_file, finger, 'linear', 'design', settings,
                             drift.AS_CONFIGURED)
    assert max(design_row['settling_ratio']) == pytest.approx(1.0)
    assert max(design_row['overshoot_n']) <= drift.OVERSHOOT_TARGET_N


def test_a_fallback_is_a_warning_on_the_finger_status():
    loop = make_finger_loop('index', {'controller': 'mpc', 'mpc.adapt': True})
    status = loop.status(0.0)
    assert status.level == 0
    assert status.values['estimate_fallbacks'] == '0'
    loop.controller.estimator.fallback('wrong sign: the gain is not positive up to 0.1 N')
    status = loop.status(0.0)
    assert status.level == 1
    assert 'configured model' in status.message
    assert status.values['estimate_last_fallback'].startswith('wrong sign')
