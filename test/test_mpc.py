"""The constrained MPC controller: QP exactness, time-optimal steps, offset-free tracking."""

import numpy as np
import pytest
from scipy.optimize import minimize

from tcp_muscle_control.control import mpc as mpc_module
from tcp_muscle_control.control.factory import make_controller
from tcp_muscle_control.control.finger_loop import FingerLoop
from tcp_muscle_control.control.model import (MuscleModel, PAPER_DISTURBANCE_N, PAPER_NOISE_N,
                                              zoh_discretize)
from tcp_muscle_control.control.mpc import (HeldInput, MpcController, MpcParams,
                                            prediction_matrices, solve_dare)
from tcp_muscle_control.offline.robust_pi import family
from tcp_muscle_control.offline.simulation import minimum_settling_time_s, PAPER_STEPS_N, simulate
from tcp_muscle_control.offline.tuning import settling_times
from tcp_muscle_control.params.controller import load_finger_config, mpc_model_values
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import ParameterError


pytestmark = pytest.mark.unit

CONFIG = 'config/hbs2_hand.yaml'
MODEL = MuscleModel.table2()
STEPS = np.array(PAPER_STEPS_N)
V_MAX = (4.5, 5.0, 5.5, 6.0, 6.5)


def plain_steps(model, ctrl, samples=150):
    refs = np.repeat(STEPS[:, None], samples, axis=1)
    return simulate(model, ctrl, refs, STEPS.size)


@pytest.mark.parametrize('v_max', V_MAX)
def test_nominal_steps_settle_at_the_minimum_time_bound_without_overshoot(v_max):
    res = plain_steps(MODEL, MpcController(MpcParams(v_max_v=v_max), MODEL))
    settle = settling_times(res.force_n, STEPS, MODEL.period_s)
    bound = np.array([minimum_settling_time_s(MODEL, s, v_max) for s in STEPS])
    assert np.all(settle <= 1.1 * bound + 1e-9), (settle, bound)
    assert np.max(res.force_n - STEPS[:, None]) <= 0.001
    assert np.all(res.u_v2 >= 0.0) and np.all(res.u_v2 <= v_max ** 2 + 1e-12)


def test_delta_family_is_stable_and_offset_free():
    params = MpcParams(v_max_v=5.5)
    for _, _, model in family(MODEL):
        res = plain_steps(model, MpcController(params, MODEL), samples=200)
        assert np.all(np.isfinite(settling_times(res.force_n, STEPS, MODEL.period_s)))
        assert np.max(np.abs(res.force_n[:, -25:] - STEPS[:, None])) < 1e-4


def test_zero_steady_state_error_under_the_papers_noise_and_disturbance():
    ctrl = MpcController(MpcParams(v_max_v=5.5), MODEL)
    ref = np.full(400, 0.07)
    res = simulate(MODEL, ctrl, ref, 40, PAPER_NOISE_N, PAPER_DISTURBANCE_N,
                   np.random.default_rng(3))
    tail = ref[-200:] - res.force_n[:, -200:]
    # The disturbance has a mean of -25 mN: without the estimate the error would be ~1 mN per
    # sample at the least; with it the mean error over 40 s x 40 trajectories vanishes.
    assert abs(np.mean(tail)) < 2e-4
    assert np.mean(np.abs(tail)) < 1.5e-3
    assert ctrl.offset_n.mean() == pytest.approx(-PAPER_DISTURBANCE_N / 2, abs=0.003)


def _bounds(ctrl, u_prev, scale):
    p = ctrl.params
    steps = p.rate_limit_v2_per_s * ctrl.period_s * np.arange(1, p.control_moves + 1)
    if steps[0] > 0:
        return (np.maximum(u_prev - steps, 0.0) * scale,
                np.minimum(u_prev + steps, ctrl.u_max_v2) * scale)
    return np.zeros(p.control_moves), np.full(p.control_moves, ctrl.u_max_v2 * scale)


@pytest.mark.parametrize('moves, weight, rate', [(1, 0.0, 0.0), (3, 0.0, 0.0), (4, 0.05, 0.0),
                                                 (3, 0.01, 40.0)])
def test_the_active_set_solution_is_the_qp_optimum(moves, weight, rate):
    ctrl = MpcController(MpcParams(v_max_v=5.0, horizon=15, control_moves=moves,
                                   move_weight=weight, rate_limit_v2_per_s=rate), MODEL)
    p = ctrl.params
    psi_x, psi_d, g = prediction_matrices(MODEL, p.horizon, p.control_moves)
    cb = float(MODEL.c[0] @ MODEL.b[:, 0])
    rng = np.random.default_rng(moves)
    for _ in range(25):
        z = np.array([rng.uniform(0.0, 0.12), rng.uniform(-0.2, 0.2), rng.uniform(-3.0, 1.0)])
        r, u_prev = rng.uniform(0.0, 0.15), rng.uniform(0.0, 25.0)
        scale = 1.0 + z[1]
        free = psi_x @ z[:1] + psi_d * z[-1]

        def cost(v):
            du = np.diff(np.concatenate(([u_prev * scale], v)))
            return np.sum((free + g @ v - r) ** 2) / cb ** 2 + weight * np.sum(du ** 2)

        def gradient(v):
            # The exact gradient of the quadratic cost (finite differences cost 10x the time).
            du = np.diff(np.concatenate(([u_prev * scale], v)))
            return (2.0 * g.T @ (free + g @ v - r) / cb ** 2
                    + 2.0 * weight * (du - np.append(du[1:], 0.0)))

        lo, hi = _bounds(ctrl, u_prev, scale)
        best = min((minimize(cost, x0, jac=gradient, bounds=list(zip(lo, hi)),
                             method='L-BFGS-B',
                             options={'ftol': 1e-15, 'gtol': 1e-12, 'maxiter': 5000})
                    for x0 in (lo, hi, 0.5 * (lo + hi))), key=lambda out: out.fun)
        sol = ctrl.solve(np.array([r]), z[None, :], np.array([u_prev]), full=True)[0]
        assert np.all(sol >= lo - 1e-9) and np.all(sol <= hi + 1e-9)
        assert cost(sol) <= best.fun + 1e-9 * max(1.0, abs(best.fun))
        u = float(ctrl.solve(np.array([r]), z[None, :], np.array([u_prev]))[0])
        assert u == pytest.approx(sol[0] / scale)


def test_rate_limit_holds_on_every_applied_move():
    rate = 20.0
    ctrl = MpcController(MpcParams(v_max_v=6.0, rate_limit_v2_per_s=rate), MODEL)
    res = plain_steps(MODEL, ctrl)
    du = np.diff(np.concatenate((np.zeros((STEPS.size, 1)), res.u_v2), axis=1), axis=1)
    assert np.max(np.abs(du)) <= rate * MODEL.period_s + 1e-9
    assert np.max(res.u_v2) > 0.5 * 36.0


def test_vectorised_rows_match_scalar_controllers():
    params = MpcParams(v_max_v=5.5)
    vector = MpcController(params, MODEL)
    scalars = [MpcController(params, MODEL) for _ in range(3)]
    r = np.array([0.04, 0.07, 0.1])
    rng = np.random.default_rng(1)
    for _ in range(20):
        y = rng.uniform(0.0, 0.1, 3)
        out = vector.step(r, y)
        for i, c in enumerate(scalars):
            assert out[i] == pytest.approx(c.step(r[i], y[i]), rel=1e-9, abs=1e-12)


def test_bumpless_transfer_matches_the_previous_output():
    ctrl = MpcController(MpcParams(v_max_v=5.5), MODEL)
    for u, r, y in ((7.5, 0.05, 0.045), (2.0, 0.07, 0.069), (25.0, 0.1, 0.02)):
        ctrl.bumpless_transfer(u, r, y)
        assert ctrl.step(r, y) == pytest.approx(u, rel=1e-6)


@pytest.mark.parametrize('old,new', [('pi', 'mpc'), ('mpc', 'tsk'), ('tsk', 'mpc')])
def test_live_switch_is_bumpless(old, new):
    cfg = load_finger_config(CONFIG, 'middle')
    loop = FingerLoop(cfg)
    loop.reconfigure({'controller': old})
    loop.set_setpoint(0.06)
    x = 0.0
    for k in range(60):
        u = loop.on_sample(x, k * cfg.period_s)
        x = float(MODEL.a[0, 0] * x + MODEL.b[0, 0] * u)
    loop.reconfigure({'controller': new})
    # The same inputs as the last sample: the new law continues from the last output.
    u_new = loop.on_sample(loop.last_measured_n, 60 * cfg.period_s)
    assert loop.controller.kind == new
    assert u > 0.0
    assert u_new == pytest.approx(u, rel=1e-6)


@pytest.mark.parametrize('start_n', [0.040, 0.046, 0.050])
def test_a_step_from_a_decaying_muscle_more_sensitive_than_the_model(start_n):
    # The live-tuning smoke test's last step, on time: the index loop, after an e-stop, is
    # switched to mpc while idle and steps to 70 mN on a muscle with gain and pole 1.25
    # while the force still decays, without drive, from where the e-stop left it.
    plant = MODEL.perturbed(1.25, 1.25)
    cfg = load_finger_config(CONFIG, 'index')
    loop = FingerLoop(cfg)
    loop.set_setpoint(0.06)
    assert loop.set_estop(True) == 0.0
    loop.set_estop(False)
    x, t = start_n, 0.0
    for _ in range(5):
        assert loop.on_sample(x, t) == 0.0
        x, t = float(plant.a[0, 0] * x), t + cfg.period_s
    loop.reconfigure({'controller': 'mpc'})
    assert loop.on_sample(x, t) == 0.0
    x, t = float(plant.a[0, 0] * x), t + cfg.period_s
    loop.set_setpoint(0.07)
    forces = []
    for _ in range(40):
        forces.append(x)
        u = loop.on_sample(x, t)
        assert 0.0 <= u <= cfg.values['mpc.v_max_v'] ** 2
        x, t = float(plant.a[0, 0] * x + plant.b[0, 0] * u), t + cfg.period_s
    assert loop.controller.kind == 'mpc'
    # The first move stays below the setpoint (the cautious cap), and the move that lands
    # after it, sized with the gain the first sample measured, passes it by at most 1 mN.
    assert forces[1] <= 0.07
    assert max(forces) < 0.07 + 0.001
    assert all(abs(y - 0.07) < 0.002 for y in forces[2:])


@pytest.mark.parametrize('late_s', [0.04, -0.04])
def test_a_late_or_early_sample_is_not_taken_for_a_gain_error(late_s):
    # On a loaded machine a sample may be read 40 ms late (or the next one early): the last
    # command was held for that interval. The finger loop passes the stamps' interval and
    # the estimator predicts over it, so the model's own muscle keeps its gain of 1 (read
    # as one period, the same force meant a gain of 1.18 or 0.82 and a wrong next move).
    a_c, b_c = MODEL.continuous()
    cfg = load_finger_config(CONFIG, 'index')
    loop = FingerLoop(cfg)
    loop.reconfigure({'controller': 'mpc'})
    loop.set_setpoint(0.1)
    u = loop.on_sample(0.0, 10.0)
    assert u == pytest.approx(cfg.values['mpc.v_max_v'] ** 2)
    _, b_d = zoh_discretize(a_c, b_c, cfg.period_s + late_s)
    loop.on_sample(float(b_d[0, 0] * u), 10.0 + cfg.period_s + late_s)
    assert loop.controller.gain_factor == pytest.approx(1.0, abs=1e-6)
    assert loop.controller.disturbance_n == pytest.approx(0.0, abs=1e-9)


def test_a_late_round_then_an_early_one_is_not_a_muscle_without_gain():
    # The live-tuning smoke test under load: the round that takes the 70 mN setpoint is read
    # 180 ms late and the next one, on schedule, 20 ms after it, on a muscle with gain and
    # pole 1.25 decaying from 46 mN. Read as one period, the 2.6 mN rise of those 20 ms
    # meant almost no gain, and the next move held V_max**2 for a period: 47 -> 76 mN.
    plant = MODEL.perturbed(1.25, 1.25)
    a_c, b_c = plant.continuous()
    cfg = load_finger_config(CONFIG, 'index')
    loop = FingerLoop(cfg)
    loop.reconfigure({'controller': 'mpc'})
    x, last, u, forces = 0.046, 0.0, 0.0, []
    for k, stamp in enumerate([0.0, 0.2, 0.38, 0.4] + [0.4 + 0.2 * i for i in range(1, 20)]):
        if k:
            a_d, b_d = zoh_discretize(a_c, b_c, stamp - last)
            x = float(a_d[0, 0] * x + b_d[0, 0] * u)
        last = stamp
        if k == 2:
            loop.set_setpoint(0.07)
        forces.append(x)
        u = loop.on_sample(x, stamp)
    assert forces[3] < 0.05 and loop.controller.kind == 'mpc'
    assert max(forces) < 0.07 + 0.002
    assert all(abs(y - 0.07) < 0.002 for y in forces[5:])


def test_a_sample_interval_near_one_period_or_a_gap_uses_the_sampled_model():
    def second_move(interval):
        ctrl = MpcController(MpcParams(v_max_v=5.0), MODEL)
        ctrl.step(0.1, 0.0)
        ctrl.sample_interval(interval)
        return ctrl.step(0.1, 0.02), ctrl.gain_factor

    on_time = second_move(None)
    for interval in (0.2, 0.201, 0.0, -0.2, 5.0, float('nan'), 'late'):
        assert second_move(interval) == on_time
    assert second_move(0.24)[1] < on_time[1] < second_move(0.02)[1]


def test_config_builds_mpc_at_the_fingers_v_max():
    for finger, v_max in zip(('thumb', 'index', 'middle', 'ring', 'little'), V_MAX):
        cfg = load_finger_config(CONFIG, finger)
        ctrl = cfg.make_controller('mpc')
        assert ctrl.kind == 'mpc' and ctrl.v_max_v == v_max
        assert ctrl.model.a == pytest.approx(MODEL.a)
        assert ctrl.step(0.2, 0.0) == pytest.approx(v_max ** 2)


def second_order_model():
    a_c = np.array([[-0.1837, 0.0], [1.5, -1.5]])
    a, b = zoh_discretize(a_c, [[0.004313], [0.0]], 0.2)
    return MuscleModel(a, b, [0.0, 1.0], 0.0, 0.2)


def test_an_identified_model_of_any_order_is_used_from_the_config(tmp_path):
    model = second_order_model()
    values = mpc_model_values(model)
    lines = ['/**/ring/force_controller:', '  ros__parameters:', '    controller: mpc',
             '    mpc:', '      model:']
    for key in ('a_d', 'b_d', 'c_d', 'period_s'):
        lines.append(f'        {key}: {values["mpc.model." + key]}')
    path = tmp_path / 'ring.yaml'
    path.write_text('\n'.join(lines) + '\n')
    pfile = ParamFile(CONFIG)
    pfile.sections += ParamFile(path).sections
    cfg = load_finger_config(pfile, 'ring')
    ctrl = cfg.make_controller()
    assert ctrl.kind == 'mpc' and ctrl.model.order == 2
    res = simulate(model, ctrl, np.full(200, 0.08), 1, PAPER_NOISE_N, PAPER_DISTURBANCE_N,
                   np.random.default_rng(5))
    assert abs(np.mean(0.08 - res.force_n[0, -100:])) < 5e-4
    assert np.max(res.force_n) < 0.08 + 0.003


def test_bad_models_and_horizons_are_refused(tmp_path):
    body = ('/hand/ring/force_controller:\n  ros__parameters:\n    mpc:\n      model:\n'
            '        a_d: [0.9, 0.1]\n        b_d: [0.001]\n        c_d: [1.0]\n')
    path = tmp_path / 'bad.yaml'
    path.write_text(body)
    with pytest.raises(ConfigError, match='mpc.model.a_d'):
        load_finger_config(path, 'ring')
    path.write_text(body.replace('[0.9, 0.1]', '[1.2]'))
    with pytest.raises(ConfigError, match='stable'):
        load_finger_config(path, 'ring')
    loop = FingerLoop(load_finger_config(CONFIG, 'ring'))
    with pytest.raises(ParameterError, match='mpc.horizon'):
        loop.reconfigure({'mpc.horizon': 2, 'mpc.control_moves': 3})
    with pytest.raises(ValueError, match='control_moves'):
        make_controller('mpc', {'mpc': MpcParams(control_moves=9)})


def test_the_simulators_deltas_are_the_models():
    from tcp_muscle_control.params.muscle_sim import simulated_continuous
    values = {'ring.model.a_c': -0.1837, 'ring.model.b_c': 0.004313,
              'ring.dc_gain_factor': 1.25, 'ring.pole_factor': 0.75}
    sim = MuscleModel.from_continuous(*simulated_continuous(values, 'ring'), 1.0, 0.0, 0.2)
    ref = MODEL.perturbed(dc_gain_factor=1.25, pole_factor=0.75)
    assert sim.a == pytest.approx(ref.a) and sim.b == pytest.approx(ref.b)


def test_the_held_input_is_the_exact_zoh_over_any_span():
    # The delay paths' ZOH, made once: a first-order model bit for bit as zoh_discretize,
    # a higher order from its eigendecomposition within rounding; a defective A_C (a double
    # pole without two eigenvectors) takes zoh_discretize itself.
    a1, b1 = MODEL.continuous()
    a2 = np.array([[-0.1837, 0.0], [1.5, -1.5]])
    b2 = np.array([[0.004313], [0.0]])
    defective = np.array([[-1.0, 1.0], [0.0, -1.0]])
    for a_c, b_c, exact in ((a1, b1, True), (a2, b2, False), (defective, b2, False)):
        held = HeldInput(a_c, b_c)
        for span in (0.001, 0.04, 0.2, 0.24, 0.6, 0.04):
            a_d, b_d = held(span)
            want_a, want_b = zoh_discretize(a_c, b_c, span)
            if exact:
                assert np.array_equal(a_d, want_a) and np.array_equal(b_d, want_b)
            else:
                np.testing.assert_allclose(a_d, want_a, rtol=1e-12, atol=1e-15)
                np.testing.assert_allclose(b_d, want_b, rtol=1e-12, atol=1e-18)


def test_a_late_command_is_predicted_as_held_in_two_parts():
    # B_late = B_D(T) - B_D(T - delay) is the early command's share, e^(A (T - delay))
    # B_D(delay): the filter's prediction over a period with a 40 ms delay, both ways.
    for model in (MODEL, second_order_model()):
        ctrl = MpcController(MpcParams(v_max_v=5.0), model)
        a_c, b_c = model.continuous()
        ctrl.sample_interval(0.2, 0.04)
        _, b, b_late = ctrl._transition()
        a_rest, _ = zoh_discretize(a_c, b_c, 0.16)
        _, b_early = zoh_discretize(a_c, b_c, 0.04)
        np.testing.assert_allclose(b, model.b[:, 0], rtol=1e-12)
        np.testing.assert_allclose(b_late, a_rest @ b_early[:, 0], rtol=1e-9, atol=1e-18)


def test_the_doubling_dare_is_scipys_solution(monkeypatch):
    from scipy.linalg import solve_discrete_are
    rng = np.random.default_rng(7)
    cases = []
    # The filter's own equations, as the MPCs of the shipped file build them.
    monkeypatch.setattr(mpc_module, 'solve_dare',
                        lambda *args: cases.append(args) or solve_dare(*args))
    for finger in ('thumb', 'index', 'little'):
        load_finger_config(CONFIG, finger).make_controller()
    monkeypatch.undo()
    for n in (1, 2, 3, 5):
        a = rng.normal(size=(n, n))
        a *= 0.95 / max(abs(np.linalg.eigvals(a)))
        cases.append((a, rng.normal(size=(n, 1)), np.eye(n) * 1e-6, np.array([[1e-4]])))
    assert len(cases) >= 7
    for a, b, q, r in cases:
        expected = solve_discrete_are(a, b, q, r)
        got = solve_dare(a, b, q, r)
        assert np.max(np.abs(got - expected)) <= 1e-9 * np.max(np.abs(expected))
