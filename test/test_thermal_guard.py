"""The thermal guard from physics: its constants are the thermal model's, and they hold."""

import pytest

from tcp_muscle_control.control.guard import ThermalGuard, ThermalGuardParams
from tcp_muscle_control.sim.thermal_plant import ThermalMuscle, ThermalMuscleParams

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def muscle_params():
    return ThermalMuscleParams.calibrated()


def test_guard_defaults_are_derived_from_the_thermal_model(muscle_params):
    defaults = ThermalGuardParams()
    assert defaults.time_constant_s == pytest.approx(muscle_params.time_constant_s, rel=1e-3)
    assert defaults.limit_v2 == pytest.approx(muscle_params.guard_limit_v2(), rel=1e-3)


@pytest.mark.parametrize('v_max_v,air_m_s', [(6.5, 0.0), (8.0, 0.0), (8.0, 0.1)])
def test_asking_v_max_squared_forever_never_overheats_the_thermal_muscle(
        muscle_params, v_max_v, air_m_s):
    # The controller asks V_max**2 at every 0.2 s sample; the guard is checked every 50 ms
    # (the drivers' watchdog period) and the muscle steps at 10 ms, for ten time constants.
    guard = ThermalGuard(ThermalGuardParams(ceiling_v=8.0), 0.0)
    muscle = ThermalMuscle(muscle_params)
    dt, check_every = 0.01, 5
    hottest, applied = 0.0, 0.0
    for k in range(int(60.0 / dt)):
        now = k * dt
        if k % check_every == 0:
            applied = min(v_max_v ** 2, guard.allowed_v2())
            guard.set_applied(applied, now)
        muscle.step(applied, dt, air_m_s)
        hottest = max(hottest, float(muscle.theta))
    assert guard.state in ('derating', 'limited')
    assert hottest <= muscle_params.max_temperature_rise_k
    # Derating in time, not a cut to zero: the muscle still holds most of its ceiling's heat.
    assert hottest > 0.5 * muscle_params.max_temperature_rise_k


def test_a_short_burst_at_v_max_passes_the_guard_untouched():
    guard = ThermalGuard(ThermalGuardParams(ceiling_v=8.0), 0.0)
    t = 0.0
    while t < 0.6:
        assert guard.allowed_v2() == pytest.approx(6.5 ** 2) or guard.allowed_v2() >= 6.5 ** 2
        guard.set_applied(6.5 ** 2, t)
        t += 0.05
    assert guard.state == 'ok'
