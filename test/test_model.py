"""Muscle model: exact ZOH discretisation (Table 2), perturbations, noise and disturbance."""

import math

import numpy as np
import pytest

from tcp_muscle_control.control.model import (MuscleModel, MuscleSimulator, TABLE2_A_C, TABLE2_B_C,
                                              zoh_discretize)


pytestmark = pytest.mark.unit


def test_table2_zoh_gives_the_papers_discrete_model():
    model = MuscleModel.table2()
    assert model.order == 1
    assert model.a[0, 0] == pytest.approx(0.9639, abs=5e-5)
    assert model.b[0, 0] == pytest.approx(0.0008469, rel=1e-3)
    assert model.dc_gain == pytest.approx(0.02348, rel=1e-3)
    assert model.c[0, 0] == 1.0 and model.d[0, 0] == 0.0


def test_zoh_matches_the_first_order_closed_form():
    a_d, b_d = zoh_discretize(TABLE2_A_C, TABLE2_B_C, 0.2)
    assert a_d[0, 0] == pytest.approx(math.exp(TABLE2_A_C * 0.2), rel=1e-12)
    assert b_d[0, 0] == pytest.approx(TABLE2_B_C / TABLE2_A_C * (math.exp(TABLE2_A_C * 0.2) - 1),
                                      rel=1e-12)


def test_zoh_of_higher_order_model_keeps_its_dc_gain():
    a_c = np.array([[-0.5, 0.2], [0.0, -2.0]])
    b_c = np.array([[0.0], [1.0]])
    c = np.array([[1.0, 0.0]])
    model = MuscleModel.from_continuous(a_c, b_c, c, 0.0, 0.1)
    continuous_gain = float(-(c @ np.linalg.solve(a_c, b_c))[0, 0])
    assert model.order == 2
    assert model.dc_gain == pytest.approx(continuous_gain, rel=1e-9)


def test_zoh_works_with_a_singular_state_matrix():
    a_d, b_d = zoh_discretize(0.0, 2.0, 0.5)
    assert a_d[0, 0] == pytest.approx(1.0)
    assert b_d[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize('bad', [0.0, -0.2, float('nan')])
def test_period_must_be_positive(bad):
    with pytest.raises(ValueError, match='period_s'):
        zoh_discretize(-1.0, 1.0, bad)


def test_dc_gain_perturbation_keeps_the_pole():
    model = MuscleModel.table2()
    gain = model.perturbed(dc_gain_factor=1.25)
    assert gain.dc_gain == pytest.approx(1.25 * model.dc_gain)
    assert gain.a[0, 0] == pytest.approx(model.a[0, 0])


@pytest.mark.parametrize('delta', [0.5, 0.75, 1.25, 1.5])
def test_pole_perturbation_scales_the_time_constant(delta):
    model = MuscleModel.table2()
    pole = model.perturbed(pole_factor=delta)
    expected = MuscleModel.from_continuous(TABLE2_A_C / delta, TABLE2_B_C, period_s=0.2)
    assert pole.a[0, 0] == pytest.approx(expected.a[0, 0], rel=1e-9)
    assert pole.b[0, 0] == pytest.approx(expected.b[0, 0], rel=1e-9)
    # Delta > 1: closer to the unit circle, still stable, and B_C kept raises the DC gain.
    assert (pole.a[0, 0] > model.a[0, 0]) == (delta > 1.0)
    assert abs(pole.a[0, 0]) < 1.0
    assert pole.dc_gain == pytest.approx(delta * model.dc_gain, rel=1e-9)


def test_continuous_equivalent_round_trips():
    a_c = np.array([[-0.5, 0.2], [0.0, -2.0]])
    b_c = np.array([[0.0], [1.0]])
    model = MuscleModel.from_continuous(a_c, b_c, [[1.0, 0.0]], 0.0, 0.1)
    a_back, b_back = model.continuous()
    np.testing.assert_allclose(a_back, a_c, atol=1e-9)
    np.testing.assert_allclose(b_back, b_c, atol=1e-9)
    with pytest.raises(ValueError, match='> 0'):
        model.perturbed(pole_factor=0.0)


def test_noise_is_zero_mean_and_bounded():
    sim = MuscleSimulator(MuscleModel.table2(), noise_n=0.004, rng=np.random.default_rng(3),
                          initial_force_n=0.05)
    samples = np.array([sim.output()[1] for _ in range(4000)]) - 0.05
    assert np.max(np.abs(samples)) <= 0.002 + 1e-12
    assert abs(np.mean(samples)) < 1e-4
    assert sim.force_n == pytest.approx(0.05)


def test_disturbance_shifts_the_steady_state_by_its_mean():
    model = MuscleModel.table2()
    sim = MuscleSimulator(model, disturbance_n=0.05, rng=np.random.default_rng(4))
    u = 0.1 / model.dc_gain
    forces = []
    for k in range(3000):
        sim.step(u)
        if k > 1000:
            forces.append(sim.force_n)
    assert np.mean(forces) == pytest.approx(0.1 - 0.025, abs=1e-3)


def test_input_is_voltage_squared_and_never_negative():
    model = MuscleModel.table2()
    sim = MuscleSimulator(model, initial_force_n=0.05)
    sim.step(-100.0)
    assert sim.force_n == pytest.approx(0.05 * model.a[0, 0])


def test_a_first_order_continuous_equivalent_is_scipys_logm():
    from scipy.linalg import logm
    for period_s in (0.05, 0.2, 1.0):
        model = MuscleModel.table2(period_s)
        a_c, b_c = model.continuous()
        expected = np.real(logm(model.a)) / period_s
        assert a_c == pytest.approx(expected, rel=1e-12)
        assert a_c[0, 0] == pytest.approx(TABLE2_A_C, rel=1e-12)
        assert b_c[0, 0] == pytest.approx(TABLE2_B_C, rel=1e-12)
    with pytest.raises(ValueError, match='no real matrix logarithm'):
        MuscleModel(-0.5, 1.0, 1.0, 0.0, 0.2).continuous()
