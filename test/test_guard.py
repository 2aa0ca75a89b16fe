"""The muscle thermal guard (pure): heat estimate, derating, limits, cooling."""

import math
import random

import pytest

from tcp_muscle_control.control.guard import (GUARD_DERATING, GUARD_DISABLED, GUARD_LIMITED,
                                              GUARD_OK, HOLD_WINDOW_S, ThermalGuard,
                                              ThermalGuardParams)


pytestmark = pytest.mark.unit

PARAMS = ThermalGuardParams(time_constant_s=10.0, limit_v2=30.0, derate_start=0.8,
                            ceiling_v=8.0)


def test_heat_follows_a_first_order_step_response():
    guard = ThermalGuard(PARAMS, 0.0)
    guard.set_applied(20.0, 0.0)
    for t in (1.0, 5.0, 10.0, 30.0):
        guard.advance(t)
        assert guard.heat_v2 == pytest.approx(20.0 * (1.0 - math.exp(-t / 10.0)))


def test_advance_is_independent_of_step_size():
    coarse, fine = ThermalGuard(PARAMS, 0.0), ThermalGuard(PARAMS, 0.0)
    coarse.set_applied(25.0, 0.0)
    fine.set_applied(25.0, 0.0)
    coarse.advance(7.0)
    for k in range(1, 701):
        fine.advance(k * 0.01)
    assert fine.heat_v2 == pytest.approx(coarse.heat_v2)


def test_cold_muscle_gets_the_full_ceiling():
    guard = ThermalGuard(PARAMS, 0.0)
    assert guard.state == GUARD_OK
    assert guard.allowed_v() == pytest.approx(PARAMS.ceiling_v)


def test_short_burst_passes_untouched():
    # TSK's Rule 3 at V_max = 6.5 V for two seconds during a rise.
    guard = ThermalGuard(PARAMS, 0.0)
    guard.set_applied(6.5 ** 2, 0.0)
    guard.advance(2.0)
    assert guard.state == GUARD_OK
    assert guard.allowed_v() == pytest.approx(PARAMS.ceiling_v)


def test_sustained_excess_is_derated_and_heat_stays_at_the_limit():
    guard = ThermalGuard(PARAMS, 0.0)
    states = set()
    t = 0.0
    for _ in range(4000):  # 200 s at 20 Hz, always asking for the ceiling
        u = min(PARAMS.ceiling_v ** 2, guard.allowed_v2())
        guard.set_applied(u, t)
        t += 0.05
        guard.advance(t)
        states.add(guard.state)
        assert guard.heat_v2 <= PARAMS.limit_v2 * 1.001
    assert GUARD_DERATING in states
    assert guard.heat_v2 == pytest.approx(PARAMS.limit_v2, rel=1e-3)
    assert guard.allowed_v2() == pytest.approx(PARAMS.limit_v2, rel=1e-3)


def test_derating_is_linear_between_start_and_limit():
    guard = ThermalGuard(PARAMS, 0.0)
    start = PARAMS.derate_start * PARAMS.limit_v2
    ceiling2 = PARAMS.ceiling_v ** 2
    guard.heat_v2 = start
    assert guard.allowed_v2() == pytest.approx(ceiling2)
    guard.heat_v2 = (start + PARAMS.limit_v2) / 2
    assert guard.state == GUARD_DERATING
    assert guard.allowed_v2() == pytest.approx((ceiling2 + PARAMS.limit_v2) / 2)
    guard.heat_v2 = PARAMS.limit_v2 * 1.2
    assert guard.state == GUARD_LIMITED
    assert guard.allowed_v2() == pytest.approx(PARAMS.limit_v2)


@pytest.mark.parametrize('period_s', [0.05, 0.1, 0.25])
def test_a_quantised_output_does_not_chatter_above_the_limit(period_s):
    # The test_dac_driver case: a 0.3 s time constant, a 4 V**2 limit under a 6.5 V ceiling,
    # updates every period, and each output one DAC step (0.039 V) at or below what is
    # allowed. Without hysteresis, a code just under the limit let the estimate sag below it,
    # the steep derating line allowed several V**2 more, and the output cycled above 2 V.
    # The highest code at or below 2 V is 1.992 V: an estimate within 0.031 V**2 of the
    # limit is as close as the output can hold it (output_gap_v2), so it counts as there.
    lsb_v = 0.0390625
    below_v = math.floor(2.0 / lsb_v) * lsb_v
    params = ThermalGuardParams(time_constant_s=0.3, limit_v2=4.0, derate_start=0.8,
                                ceiling_v=6.5, hold_s=period_s, output_gap_v2=4.0 - below_v ** 2)
    guard = ThermalGuard(params, 0.0)
    worst_v = 0.0
    for k in range(1, 400):
        t = k * period_s
        guard.advance(t)
        volts = math.floor(guard.allowed_v() / lsb_v) * lsb_v
        guard.set_applied(volts * volts, t)
        assert guard.heat_v2 <= params.limit_v2 * (1.0 + 1e-9)
        if t > 5.0:
            worst_v = max(worst_v, volts)
            assert guard.state == GUARD_LIMITED
    assert worst_v <= math.sqrt(params.limit_v2)


# test_dac_driver's settings: 0.3 s against a 4 V**2 limit, looks every 50 ms, 0.1 s hold.
SHORT = ThermalGuardParams(time_constant_s=0.3, limit_v2=4.0, derate_start=0.8,
                           ceiling_v=6.5, hold_s=0.1)


def _drive(guard, t, intervals, demand_v2=36.0):
    """From ``t``, ask ``demand_v2`` at looks ``intervals`` apart; return (end, hottest)."""
    hottest = 0.0
    guard.set_applied(min(demand_v2, guard.allowed_v2()), t)
    for dt in intervals:
        t += dt
        guard.advance(t)
        hottest = max(hottest, guard.heat_v2)
        guard.set_applied(min(demand_v2, guard.allowed_v2()), t)
    return t, hottest


@pytest.mark.parametrize('seed', range(5))
def test_the_limit_holds_for_any_timing_of_the_looks_within_the_hold(seed):
    # Looks at random intervals up to the hold, some at the hold itself: the estimate may
    # reach the limit but never pass it, whatever the timing. The old derating line alone
    # let one 50 ms step in the band carry the estimate 27 % past it.
    rng = random.Random(seed)
    intervals = [rng.choice((0.1, rng.uniform(0.001, 0.1))) for _ in range(300)]
    guard = ThermalGuard(SHORT, 0.0)
    assert _drive(guard, 0.0, intervals)[1] <= SHORT.limit_v2 * (1.0 + 1e-9)
    assert guard.state in (GUARD_DERATING, GUARD_LIMITED)
    assert guard.heat_v2 >= SHORT.limit_v2 * 0.99


def test_a_late_look_makes_the_guard_careful_for_a_while():
    guard = ThermalGuard(SHORT, 0.0)
    t, _ = _drive(guard, 0.0, [0.05] * 4)
    assert guard.hold_s == SHORT.hold_s
    # A 0.4 s stall with the output driven: the next HOLD_WINDOW_S assume a 0.4 s hold.
    t, hottest = _drive(guard, t, [0.05] * 4 + [0.4] + [0.05] * 20)
    assert guard.hold_s == pytest.approx(0.4)
    # Only that first stall could carry it past the limit; from then on it only falls back
    # towards the limit, however the looks are spaced within the hold.
    before = guard.heat_v2
    t, after = _drive(guard, t, [0.05, 0.4, 0.05, 0.4] * 5)
    assert after <= max(before, SHORT.limit_v2) * (1.0 + 1e-9)
    print(f'hottest after the first 0.4 s stall: {hottest:.3f} V**2')
    # Looks on time again for longer than the window: back to the configured hold.
    _drive(guard, t, [0.05] * int((HOLD_WINDOW_S + 1.0) / 0.05), demand_v2=1.0)
    assert guard.hold_s == SHORT.hold_s


def test_an_interval_at_zero_output_does_not_count():
    guard, fresh = ThermalGuard(SHORT, 0.0), ThermalGuard(SHORT, 60.0)
    guard.advance(60.0)  # idle, or the driver inactive, for a minute
    assert guard.hold_s == SHORT.hold_s
    assert guard.allowed_v2() == pytest.approx(fresh.allowed_v2())
    # Cold, a 0.1 s hold allows what heats it to the limit in 0.1 s, not more.
    assert guard.allowed_v2() == pytest.approx(4.0 / -math.expm1(-0.1 / 0.3))


def test_limited_until_the_estimate_falls_to_the_derating_start():
    guard = ThermalGuard(PARAMS, 0.0)
    start = PARAMS.derate_start * PARAMS.limit_v2
    guard.set_applied(PARAMS.limit_v2 * 1.5, 0.0)
    guard.advance(60.0)
    assert guard.state == GUARD_LIMITED
    guard.set_applied(0.0, 60.0)
    # Below the limit but above the start: still limited (no jump back up the line).
    t = 60.0 + PARAMS.time_constant_s * math.log(guard.heat_v2 / ((start + PARAMS.limit_v2) / 2))
    guard.advance(t)
    assert start < guard.heat_v2 < PARAMS.limit_v2
    assert guard.state == GUARD_LIMITED and guard.allowed_v2() == pytest.approx(PARAMS.limit_v2)
    guard.advance(t + 30.0)
    assert guard.heat_v2 < start and guard.state == GUARD_OK
    assert guard.allowed_v2() == pytest.approx(PARAMS.ceiling_v ** 2)


def test_cooling_restores_the_ceiling():
    guard = ThermalGuard(PARAMS, 0.0)
    guard.heat_v2 = PARAMS.limit_v2
    guard.set_applied(0.0, 0.0)
    guard.advance(60.0)
    assert guard.state == GUARD_OK
    assert guard.heat_v2 == pytest.approx(PARAMS.limit_v2 * math.exp(-6.0))


def test_limit_above_the_ceiling_never_lifts_it():
    params = ThermalGuardParams(10.0, 100.0, 0.5, 6.0)
    guard = ThermalGuard(params, 0.0)
    guard.heat_v2 = 90.0
    assert guard.allowed_v2() <= 36.0


def test_disabled_guard_tracks_but_never_derates():
    params = ThermalGuardParams(10.0, 30.0, 0.8, 8.0, enabled=False)
    guard = ThermalGuard(params, 0.0)
    guard.set_applied(64.0, 0.0)
    guard.advance(100.0)
    assert guard.heat_v2 > params.limit_v2
    assert guard.state == GUARD_DISABLED
    assert guard.allowed_v() == pytest.approx(8.0)


def test_reconfigure_keeps_the_heat():
    guard = ThermalGuard(PARAMS, 0.0)
    guard.set_applied(30.0, 0.0)
    guard.advance(10.0)
    heat = guard.heat_v2
    guard.reconfigure(ThermalGuardParams(5.0, 20.0, 0.5, 7.0))
    assert guard.heat_v2 == heat
    # 19 V**2 of heat is below the new 20 V**2 limit but above its 50 % derating start.
    assert guard.state == GUARD_DERATING


def test_clock_stepping_back_is_ignored():
    guard = ThermalGuard(PARAMS, 10.0)
    guard.set_applied(30.0, 10.0)
    guard.advance(5.0)
    assert guard.heat_v2 == 0.0


@pytest.mark.parametrize('kwargs', [{'time_constant_s': 0.0}, {'limit_v2': -1.0},
                                    {'derate_start': 0.0}, {'derate_start': 1.5},
                                    {'ceiling_v': math.nan}, {'hold_s': 0.0},
                                    {'output_gap_v2': -0.1}])
def test_bad_params_are_refused(kwargs):
    with pytest.raises(ValueError):
        ThermalGuardParams(**kwargs)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -0.1])
def test_bad_input_is_refused(bad):
    with pytest.raises(ValueError):
        ThermalGuard(PARAMS, 0.0).set_applied(bad, 1.0)
