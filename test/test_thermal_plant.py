"""The thermo-electric muscle, calibrated to the seed: linearisation, curves, fitness, heat."""

import numpy as np
import pytest

from tcp_muscle_control.bench.thermal import excitation
from tcp_muscle_control.control.model import TABLE2_A_C, TABLE2_B_C
from tcp_muscle_control.offline.identify import (IdentificationError, identify, IoData,
                                                 NotExcitingError)
from tcp_muscle_control.sim.thermal_plant import (PAPER_GUST_AIR_SPEED_M_S, ThermalMuscle,
                                                  ThermalMuscleParams, ThermalParameterError)

pytestmark = pytest.mark.unit

TABLE2_TAU_S = -1.0 / TABLE2_A_C
TABLE2_GAIN = -TABLE2_B_C / TABLE2_A_C
T = 0.2


@pytest.fixture(scope='module')
def params():
    return ThermalMuscleParams.calibrated()


def test_small_step_about_70_mN_has_table2_time_constant_and_gain(params):
    # Measured on the simulated muscle, not read off the calibration's formula: settle at
    # 70 mN, add 2 % of V**2, and read the gain and the 63 % time off the response.
    muscle = ThermalMuscle(params)
    muscle.reset(0.070)
    u0 = float(params.steady_v2_for_force(0.070))
    f0 = float(muscle.force_n)
    du = 0.02 * u0
    dt = 0.005
    forces = []
    for _ in range(int(60.0 / dt)):
        muscle.step(u0 + du, dt)
        forces.append(float(muscle.force_n))
    forces = np.array(forces) - f0
    gain = forces[-1] / du
    tau = dt * (1 + np.argmax(forces >= (1.0 - np.exp(-1.0)) * forces[-1]))
    assert gain == pytest.approx(TABLE2_GAIN, rel=0.05)
    assert tau == pytest.approx(TABLE2_TAU_S, rel=0.05)


def _deviation_from_line(x, force):
    """Largest deviation from the least-squares line through the origin, / full scale."""
    k = np.dot(x, force) / np.dot(x, x)
    return float(np.max(np.abs(force - k * x)) / np.max(force))


def test_steady_state_v2_is_linear_to_5_12_percent_and_power_to_5(params):
    force = np.linspace(0.0, 0.110, 221)
    u = params.steady_v2_for_force(force)
    theta = params.theta_for_force(force)
    power = u / params.resistance(theta)
    # Steady states of the dynamics agree with the closed form.
    assert params.steady_force(u[-1]) == pytest.approx(0.110, rel=1e-9)
    assert 0.05 <= _deviation_from_line(u, force) <= 0.12
    assert _deviation_from_line(power, force) <= 0.05


@pytest.mark.parametrize('gust_m_s', [0.0, PAPER_GUST_AIR_SPEED_M_S])
def test_first_order_identify_scores_85_to_95_percent_held_out(params, gust_m_s):
    data = excitation(params, 400.0, np.random.default_rng(3), T, gust_m_s=gust_m_s)
    result = identify(data, orders=[1])
    fitness = result.models[0].fitness_validation_pct
    assert 85.0 <= fitness <= 95.0


def test_identify_refuses_a_thermal_recording_that_does_not_excite(params):
    data = excitation(params, 120.0, np.random.default_rng(4), T, level_v2=(3.0, 3.0))
    with pytest.raises(NotExcitingError):
        identify(data, orders=[1])


def test_identify_refuses_a_thermal_recording_that_is_too_short(params):
    # Eight samples across one change of level: exciting, but far too few to fit.
    data = excitation(params, 60.0, np.random.default_rng(5), T)
    change = int(np.flatnonzero(np.diff(data.u_v2))[0]) + 1
    short = IoData(data.u_v2[change - 4:change + 4], data.y_n[change - 4:change + 4], T)
    with pytest.raises(IdentificationError, match='too few samples'):
        identify(short, orders=[1])


def _pulse_train(params, period_s, cycles, v2=36.0, on_s=0.2, dt=0.02):
    muscle = ThermalMuscle(params)
    before = []
    steps, on = int(round(period_s / dt)), int(round(on_s / dt))
    for _ in range(cycles):
        before.append(float(muscle.theta))
        for k in range(steps):
            muscle.step(v2 if k < on else 0.0, dt)
    pulse_rise = v2 / params.resistance_ohm * on_s / params.heat_capacity_j_per_k
    return np.array(before), pulse_rise


def test_pulses_every_2_s_accumulate_heat_and_every_40_s_do_not(params):
    # Fig. 1h-i: 0.2 s on; at a 2 s period the muscle has no time to cool and the response
    # becomes a step's; at 40 s it is back at ambient before each pulse.
    fast, rise = _pulse_train(params, 2.0, 30)
    slow, _ = _pulse_train(params, 40.0, 3)
    assert fast[-1] > 1.5 * rise
    assert slow[-1] < 0.01 * rise


def test_air_flow_and_ambient_move_the_steady_force(params):
    u = float(params.steady_v2_for_force(0.070))
    assert float(params.steady_force(u, air_speed_m_s=0.1)) < 0.9 * 0.070
    assert float(params.steady_force(u, ambient_k=5.0)) > 0.070


@pytest.mark.parametrize('field,value,fragment', [
    ('resistance_ohm', -11.0, "'resistance_ohm'"),
    ('heat_capacity_j_per_k', 0.0, "'heat_capacity_j_per_k'"),
    ('force_peak_k', 80.0, "'force_peak_k'"),
    ('resistance_tempco_per_k', -0.02, "'resistance_tempco_per_k'"),
])
def test_physically_impossible_muscles_are_refused_naming_the_parameter(
        field, value, fragment):
    with pytest.raises(ThermalParameterError, match=fragment) as info:
        ThermalMuscleParams.calibrated(**{field: value})
    assert 'expected' in str(info.value)


def test_guard_limit_keeps_a_muscle_held_at_it_below_the_ceiling(params):
    # Held at the guard's limit forever, the muscle settles at or below theta_max.
    assert float(params.steady_theta(params.guard_limit_v2())) <= params.max_temperature_rise_k


def test_muscle_sim_defaults_are_the_thermal_plants():
    from tcp_muscle_control.params.muscle_sim import THERMAL_PARAMS, thermal_physical
    defaults = {spec.name: spec.default for spec in THERMAL_PARAMS}
    plant = ThermalMuscleParams(loss_w_per_k=1.0, force_n_per_k=1.0)
    for key, value in thermal_physical(defaults).items():
        assert value == pytest.approx(getattr(plant, key), rel=1e-4), key


def test_paper_gusts_take_about_the_papers_mean_disturbance_from_70_mN(params):
    # Open loop at the V**2 that holds 70 mN in still air; the paper's disturbance has a mean
    # of -25 mN.
    muscles = ThermalMuscle(params, (100,))
    muscles.reset(0.070)
    u = float(params.steady_v2_for_force(0.070))
    rng = np.random.default_rng(7)
    forces = []
    for k in range(400):
        muscles.step(u, T, rng.uniform(0.0, PAPER_GUST_AIR_SPEED_M_S, 100))
        if k >= 150:
            forces.append(np.mean(muscles.force_n))
    assert 0.018 < 0.070 - np.mean(forces) < 0.030


def test_hand_plant_advanced_on_demand_follows_its_fixed_steps():
    # The composed hand advances its simulator when the load cells are read, not on a timer:
    # the thermal plant must heat the same over one long interval as over its fixed steps.
    from tcp_muscle_control.sim.muscle_plant import FingerPlant
    from tcp_muscle_control.sim.thermal_plant import ThermalHandPlant
    from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration

    def plant():
        fingers = {'index': FingerPlant(1, AmplifierCalibration(4.0, 0.0), TABLE2_A_C,
                                        TABLE2_B_C, 1)}
        return ThermalHandPlant(fingers, 0.01)

    dac = [0.0, 1.25, 0, 0, 0, 0, 0, 0]  # 5 V at the muscle
    stepped, advanced = plant(), plant()
    for _ in range(300):
        stepped.step(dac)
    for _ in range(15):
        advanced.advance(0.2, dac)
    force = stepped.true_force('index')
    assert force > 0.05
    assert abs(advanced.true_force('index') - force) < 1e-6 * force
    assert abs(advanced.time_s - 3.0) < 1e-9
