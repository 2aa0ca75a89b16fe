"""
Automatic TSK tuning for one finger: Eq. 11 by Monte Carlo, robust PI, CEM, then CMA-ES.

Route of the paper's section 5.2 (end of section 5): ``k_p``, ``k_i`` from a robust PI design
(:mod:`tcp_muscle_control.offline.robust_pi`) or given; the five membership parameters by the
cross-entropy method with the gains fixed; then CMA-ES (the ``cma`` package) refines all
seven. The anti-windup mode is a categorical variable of the CEM stage.

Cost (Eq. 11): the mean squared tracking error ``(r[n+1] - y[n+1])**2`` of the true force over
M Monte-Carlo trajectories of N samples, with the paper's measurement noise (4 mN uniform)
and force disturbance (uniform on [-50 mN, 0]). Trajectories are of the physically possible
kind (:func:`random_references`): random plateaus joined by steps or ramps, rate-limited so
that the nominal noise-free muscle could follow them exactly with some input in
``[0, V_max**2]``. Noise, disturbance and references are drawn once per tune (common random
numbers), so candidates are compared on the same trajectories; the reported cost is
re-evaluated on a fresh, held-out draw.

Constraints, as penalties added to the cost in units of the reference (Table 6) cost:

* nominal plain steps from rest to 40, 55, 70, 85 and 100 mN, noise-free: overshoot
  ``<= 2 mN``; settling (+-2 mN) within 1.3x the minimum-time bound
  (:func:`~tcp_muscle_control.offline.simulation.minimum_settling_time_s`, plain step, timed from
  the step); zero steady-state error;
* the same steps on the Delta family (DC gain and pole, Delta in {0.75, 1, 1.25}): settled
  (stable) and settling at most 2x the nominal settling of the same step;
* the voltage ceiling holds by construction: V_max is the finger's and not a decision
  variable, and the output is clamped to ``[0, V_max**2]``.

The simulation is a dedicated vectorised TSK loop (:func:`simulate_tsk_batch`) over rows =
candidates x trajectories, tested to agree with :class:`TskController` sample by sample.
"""

from dataclasses import dataclass, field, replace
import math
import time

import numpy as np

from tcp_muscle_control.control.laws import ANTI_WINDUP_MODES, TskParams
from tcp_muscle_control.control.model import PAPER_DISTURBANCE_N, PAPER_NOISE_N
from tcp_muscle_control.offline.robust_pi import design_robust_pi, family
from tcp_muscle_control.offline.simulation import (minimum_settling_time_s, PAPER_STEPS_N,
                                                   SETTLING_BAND_N)
from tcp_muscle_control.params.yaml_text import scalar

OVERSHOOT_LIMIT_N = 0.002
SETTLING_RATIO_TARGET = 1.3
ROBUST_SETTLING_RATIO = 2.0
STEADY_STATE_TOL_N = 0.0005
STEP_HORIZON_S = 30.0
PROGRESS_PERIOD_S = 2.0
CEM_MIN_STD = 0.01
CMA_SIGMA0 = 0.25
CMA_MAX_RESTARTS = 6
# Order of the decision vector (log scale for every positive quantity).
VARIABLES = ('m_nb_n', 'sigma_nb_n', 'sigma_s_n', 'm_pb_n', 'sigma_pb_n', 'kp', 'ki',
             'tracking_time_s')


@dataclass
class BatchParams:
    """
    Per-row TSK parameters, each an array of shape (R,), plus per-row anti-windup codes.

    ``aw`` holds indices into ``ANTI_WINDUP_MODES``.
    """

    m_nb: np.ndarray
    s_nb: np.ndarray
    s_s: np.ndarray
    m_pb: np.ndarray
    s_pb: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    tt: np.ndarray
    aw: np.ndarray

    @classmethod
    def from_sets(cls, sets, repeats=1):
        """Build from a list of ``(TskParams, anti_windup, tracking_time_s)``."""
        cols = np.array([[p.m_nb_n, p.sigma_nb_n, p.sigma_s_n, p.m_pb_n, p.sigma_pb_n, p.kp,
                          p.ki, tt] for p, _, tt in sets], dtype=float)
        aw = np.array([ANTI_WINDUP_MODES.index(a) for _, a, _ in sets])
        cols = np.repeat(cols, repeats, axis=0)
        return cls(*cols.T, np.repeat(aw, repeats))


def simulate_tsk_batch(model, params, u_max_v2, reference_n, noise_n=None, disturbance_n=None,
                       initial_force_n=0.0):
    """
    Run R TSK loops at once against ``model``, one row per (candidate, trajectory).

    Same conventions as :func:`tcp_muscle_control.offline.simulation.simulate` and
    :class:`TskController`: the controller sees ``y[n] + noise[n]``, its command is held for
    one period, the disturbance enters through the input path scaled by the DC gain, and the
    integral advances after the output is computed, with the row's anti-windup mode.

    :param model: MuscleModel (any order), or a list of R models of one order (the Delta
        family in one batch).
    :param params: :class:`BatchParams` with arrays of shape (R,).
    :param u_max_v2: ``V_max**2``, scalar or shape (R,).
    :param reference_n: setpoints, shape (R, N).
    :param noise_n: measurement noise, shape (R, N), or None.
    :param disturbance_n: force disturbance, shape (R, N), N, or None.
    :return: ``(force_n, u_v2)``, true force and command, each of shape (R, N).
    """
    ref = np.asarray(reference_n, dtype=float)
    rows, steps = ref.shape
    models = model if isinstance(model, (list, tuple)) else None
    if models is None:
        a = np.broadcast_to(model.a, (rows,) + model.a.shape)
        b = np.broadcast_to(model.b[:, 0], (rows, model.order))
        c = np.broadcast_to(model.c[0], (rows, model.order))
        gain = np.full(rows, model.dc_gain)
        x = np.tile(model.state_for_force(initial_force_n), (rows, 1))
        order = model.order
    else:
        a = np.stack([m.a for m in models])
        b = np.stack([m.b[:, 0] for m in models])
        c = np.stack([m.c[0] for m in models])
        gain = np.array([m.dc_gain for m in models])
        x = np.stack([m.state_for_force(initial_force_n) for m in models])
        order = models[0].order
    first_order = order == 1
    if first_order:
        a1, b1, c1 = a[:, 0, 0].copy(), b[:, 0].copy(), c[:, 0].copy()
        x1 = x[:, 0].copy()
    umax = np.broadcast_to(np.asarray(u_max_v2, dtype=float), (rows,))
    p = params
    inv_nb = 1.0 / (2.0 * p.s_nb ** 2)
    inv_s = 1.0 / (2.0 * p.s_s ** 2)
    inv_pb = 1.0 / (2.0 * p.s_pb ** 2)
    aw_cond = p.aw == 1
    aw_back = p.aw == 2
    ki_pos = p.ki > 0.0
    back_gain = np.where(aw_back & ki_pos, 1.0 / (np.maximum(p.ki, 1e-300) * p.tt), 0.0)
    period = model.period_s if models is None else models[0].period_s
    h = np.zeros(rows)
    force = np.empty((rows, steps))
    u_out = np.empty((rows, steps))
    for k in range(steps):
        y = c1 * x1 if first_order else np.einsum('ri,ri->r', c, x)
        meas = y if noise_n is None else y + noise_n[:, k]
        e = ref[:, k] - meas
        mu_nl = np.where(e <= p.m_nb, 1.0, np.exp(-np.square(e - p.m_nb) * inv_nb))
        mu_s = np.exp(-np.square(e) * inv_s)
        mu_pl = np.where(e >= p.m_pb, 1.0, np.exp(-np.square(e - p.m_pb) * inv_pb))
        rule2 = p.kp * e + p.ki * h
        u_bar = (mu_s * rule2 + mu_pl * umax) / (mu_nl + mu_s + mu_pl)
        # Anti-windup on Rule 2's consequent, as _IntegratingController._integrate does.
        winding = aw_cond & ki_pos & (((rule2 > umax) & (e > 0.0)) | ((rule2 < 0.0) & (e < 0.0)))
        excess = (np.clip(rule2, 0.0, umax) - rule2) * back_gain
        h = h + np.where(winding, 0.0, (e + excess) * period)
        u = np.clip(u_bar, 0.0, umax)
        force[:, k] = y
        u_out[:, k] = u
        u_eff = u if disturbance_n is None else u + disturbance_n[:, k] / gain
        if first_order:
            x1 = a1 * x1 + b1 * u_eff
        else:
            x = np.einsum('rij,rj->ri', a, x) + b * u_eff[:, None]
    return force, u_out


def random_references(model, v_max_v, trajectories, duration_s, rng, force_range_n=(0.02, 0.12),
                      hold_range_s=(3.0, 12.0), ramp_range_s=(0.0, 3.0)):
    """
    Draw physically possible force references: plateaus joined by steps or ramps.

    Each trajectory starts at rest at 0 N and visits plateaus uniform in ``force_range_n``
    held for ``hold_range_s``; each transition is a ramp of a duration uniform in
    ``ramp_range_s`` (0 is a step). The shape is then rate-limited sample by sample to what
    the nominal noise-free muscle can follow exactly with an input in ``[0, V_max**2]``,
    computed on its dominant first-order equivalent (pole and DC gain), so an unfollowable
    step becomes the fastest possible rise or fall.

    :return: shape (trajectories, N).
    """
    period = model.period_s
    steps = int(round(duration_s / period))
    pole = float(np.max(np.real(model.poles)))
    b_eq = model.dc_gain * (1.0 - pole)
    u_max = v_max_v ** 2
    out = np.empty((trajectories, steps))
    for m in range(trajectories):
        shape = np.empty(steps)
        k, level = 0, 0.0
        while k < steps:
            target = rng.uniform(*force_range_n)
            ramp = int(round(rng.uniform(*ramp_range_s) / period))
            hold = int(round(rng.uniform(*hold_range_s) / period))
            seg = np.concatenate((level + (target - level) * np.arange(1, ramp + 1) / max(
                ramp, 1), np.full(hold, target)))
            shape[k:k + seg.size] = seg[:steps - k]
            k += seg.size
            level = target
        ref = np.empty(steps)
        ref[0] = 0.0
        for n in range(1, steps):
            lo = pole * ref[n - 1]
            ref[n] = min(max(shape[n], lo), lo + b_eq * u_max)
        out[m] = ref
    return out


@dataclass
class Scenario:
    """
    Everything a candidate is scored on: Monte-Carlo set, step tests and the Delta family.

    Built once per tune by :func:`make_scenario` from a seed.
    """

    model: object
    v_max_v: float
    refs: np.ndarray
    noise: np.ndarray
    disturbance: np.ndarray
    steps_n: tuple
    bounds_s: np.ndarray
    family: list
    step_samples: int
    seed: int


def make_scenario(model, v_max_v, seed, trajectories=24, duration_s=60.0,
                  noise_n=PAPER_NOISE_N, disturbance_n=PAPER_DISTURBANCE_N,
                  steps_n=PAPER_STEPS_N, step_horizon_s=STEP_HORIZON_S):
    """Draw the Monte-Carlo set for ``seed`` and precompute bounds and the Delta family."""
    rng = np.random.default_rng(seed)
    refs = random_references(model, v_max_v, trajectories, duration_s, rng)
    shape = refs.shape
    noise = rng.uniform(-0.5 * noise_n, 0.5 * noise_n, shape)
    dist = rng.uniform(-disturbance_n, 0.0, shape)
    bounds = np.array([minimum_settling_time_s(model, r, v_max_v) for r in steps_n])
    fam = family(model)
    return Scenario(model, float(v_max_v), refs, noise, dist, tuple(steps_n), bounds,
                    [m for _, _, m in fam], int(round(step_horizon_s / model.period_s)), seed)


def settling_times(force, final, period_s, band_n=SETTLING_BAND_N):
    """Vectorised settling time from t = 0 (``inf`` if outside at the end), shape (R,)."""
    outside = np.abs(force - final[:, None]) > band_n
    n = force.shape[1]
    last = n - 1 - np.argmax(outside[:, ::-1], axis=1)
    settled = np.where(outside.any(axis=1), (last + 1) * period_s, 0.0)
    return np.where(outside[:, -1], np.inf, settled)


@dataclass
class Evaluation:
    """Scores of P candidates (arrays of shape (P,)) and their parts."""

    cost: np.ndarray
    eq11: np.ndarray
    penalty: np.ndarray
    overshoot_n: np.ndarray
    settling_ratio: np.ndarray
    robust_ratio: np.ndarray
    steady_state_n: np.ndarray


class Objective:
    """
    Penalised Eq. 11 over a :class:`Scenario`, for many candidates at once.

    :param scenario: the scenario.
    :param cost_scale: the Eq. 11 cost that penalties are expressed in (Table 6's).
    """

    def __init__(self, scenario, cost_scale):
        self.sc = scenario
        self.cost_scale = float(cost_scale)
        self.evaluations = 0

    def eq11(self, sets, refs=None, noise=None, dist=None):
        """Eq. 11 of each ``(TskParams, anti_windup, tracking_time_s)`` on the MC set."""
        sc = self.sc
        refs = sc.refs if refs is None else refs
        noise = sc.noise if noise is None else noise
        dist = sc.disturbance if dist is None else dist
        m = refs.shape[0]
        p = len(sets)
        params = BatchParams.from_sets(sets, m)
        force, _ = simulate_tsk_batch(sc.model, params, sc.v_max_v ** 2, np.tile(refs, (p, 1)),
                                      np.tile(noise, (p, 1)), np.tile(dist, (p, 1)))
        err = np.tile(refs, (p, 1))[:, 1:] - force[:, 1:]
        return np.mean(np.square(err).reshape(p, -1), axis=1)

    def step_tests(self, sets):
        """Noise-free plain steps on every family model: overshoot, ratios, steady state."""
        sc = self.sc
        p, s, f = len(sets), len(sc.steps_n), len(sc.family)
        rows = p * f * s
        params = BatchParams.from_sets(sets, f * s)
        models = [mod for _ in range(p) for mod in sc.family for _ in range(s)]
        finals = np.tile(np.asarray(sc.steps_n), p * f)
        refs = np.repeat(finals[:, None], sc.step_samples, axis=1)
        force, _ = simulate_tsk_batch(models, params, sc.v_max_v ** 2, refs)
        period = sc.model.period_s
        settle = settling_times(force, finals, period).reshape(p, f, s)
        overshoot = np.maximum(np.max(force, axis=1) - finals, 0.0).reshape(p, f, s)
        tail = max(1, int(round(5.0 / period)))
        sse = np.abs(np.mean(force[:, -tail:], axis=1) - finals).reshape(p, f, s)
        assert rows == force.shape[0]
        nominal = settle[:, 0, :]
        ratio = nominal / np.maximum(sc.bounds_s, period)
        with np.errstate(invalid='ignore'):
            robust = settle[:, 1:, :] / np.maximum(nominal[:, None, :], period)
        robust = np.where(np.isfinite(nominal)[:, None, :], robust, np.inf)
        return overshoot[:, 0, :], ratio, robust, sse[:, 0, :], settle

    def evaluate(self, sets):
        """Penalised cost of each candidate; see the module docstring."""
        self.evaluations += len(sets)
        eq11 = self.eq11(sets)
        overshoot, ratio, robust, sse, _ = self.step_tests(sets)
        finite_ratio = np.where(np.isfinite(ratio), ratio, 50.0)
        finite_robust = np.where(np.isfinite(robust), robust, 50.0)
        pen = (np.sum(np.maximum(overshoot - OVERSHOOT_LIMIT_N, 0.0), axis=1) / 0.001 * 2.0
               + np.sum(np.maximum(finite_ratio - SETTLING_RATIO_TARGET, 0.0), axis=1) * 5.0
               + np.sum(np.maximum(finite_robust - ROBUST_SETTLING_RATIO, 0.0), axis=(1, 2))
               * 5.0
               + np.sum(~np.isfinite(robust), axis=(1, 2)) * 2.0
               + np.sum(np.maximum(sse - STEADY_STATE_TOL_N, 0.0), axis=1) / 0.001)
        cost = eq11 + self.cost_scale * pen
        return Evaluation(cost, eq11, pen, np.max(overshoot, axis=1), np.max(ratio, axis=1),
                          np.max(robust, axis=(1, 2)), np.max(sse, axis=1))


def encode(params, tracking_time_s=1.0):
    """Decision vector (logs) of a TskParams; see ``VARIABLES``."""
    return np.log([-params.m_nb_n, params.sigma_nb_n, params.sigma_s_n, params.m_pb_n,
                   params.sigma_pb_n, max(params.kp, 1e-3), max(params.ki, 1e-3),
                   tracking_time_s])


def decode(vector, v_max_v):
    """Return ``(TskParams, tracking_time_s)`` for a decision vector."""
    v = np.exp(np.clip(np.asarray(vector, dtype=float), -20.0, 20.0))
    params = TskParams(float(v_max_v), -float(v[0]), float(v[1]), float(v[2]), float(v[3]),
                       float(v[4]), float(v[5]), float(v[6]))
    return params, float(v[7])


# Search box of the decision vector (natural units), wide around Table 6.
LOWER = np.log([0.002, 0.0005, 0.002, 0.002, 0.0005, 20.0, 1.0, 0.05])
UPPER = np.log([0.5, 0.2, 0.2, 0.3, 0.1, 3000.0, 2000.0, 20.0])


@dataclass
class TuneResult:
    """The tuned set and its scores, the reference (Table 6) set and provenance."""

    params: TskParams
    anti_windup: str
    tracking_time_s: float
    seed: int
    robust_pi: object
    tuned: dict
    reference: dict
    start: dict
    history: list = field(default_factory=list)
    elapsed_s: float = 0.0
    evaluations: int = 0


def _clip(vec):
    return np.clip(vec, LOWER, UPPER)


def score_set(objective, params, anti_windup, tracking_time_s, validation):
    """Scores of one set on the tuning draw and Eq. 11 on the held-out ``validation`` draw."""
    ev = objective.evaluate([(params, anti_windup, tracking_time_s)])
    overshoot, ratio, robust, sse, settle = objective.step_tests(
        [(params, anti_windup, tracking_time_s)])
    held = objective.eq11([(params, anti_windup, tracking_time_s)], *validation)
    return {'cost': float(ev.cost[0]), 'eq11': float(ev.eq11[0]),
            'eq11_validation': float(held[0]), 'penalty': float(ev.penalty[0]),
            'max_overshoot_n': float(ev.overshoot_n[0]),
            'max_settling_ratio': float(ev.settling_ratio[0]),
            'settling_ratios': [float(r) for r in ratio[0]],
            'settling_s': [float(s) for s in settle[0, 0]],
            'max_robust_ratio': float(ev.robust_ratio[0]),
            'max_steady_state_error_n': float(ev.steady_state_n[0])}


def tune(model, v_max_v, reference, seed=1, budget_s=100.0, gains=None, trajectories=24,
         duration_s=60.0, cem_fraction=0.4, cem_population=40, progress=None, clock=None):
    """
    Tune a TSK set for one finger: robust PI, CEM on the memberships, CMA-ES on all.

    :param model: nominal MuscleModel of the finger.
    :param v_max_v: the finger's V_max, V (fixed, the voltage ceiling).
    :param reference: the Table 6 TskParams for this V_max: the starting point of the
        membership search and the cost the result is compared with.
    :param seed: seeds the Monte-Carlo draw and both optimisers.
    :param budget_s: wall-clock budget of the two searches, s.
    :param gains: ``(k_p, k_i)`` to use instead of the robust PI design, or None.
    :param progress: callable taking one line of text, or None.
    :param clock: callable returning seconds (injected for tests), default monotonic.
    :return: :class:`TuneResult`.
    """
    import cma

    clock = clock or time.monotonic
    say = progress or (lambda line: None)
    t0 = clock()
    reference = replace(reference, v_max_v=float(v_max_v))
    scenario = make_scenario(model, v_max_v, seed, trajectories, duration_s)
    vrng = np.random.default_rng(seed + 1_000_003)
    vrefs = random_references(model, v_max_v, trajectories, duration_s, vrng)
    validation = (vrefs, vrng.uniform(-0.5 * PAPER_NOISE_N, 0.5 * PAPER_NOISE_N, vrefs.shape),
                  vrng.uniform(-PAPER_DISTURBANCE_N, 0.0, vrefs.shape))
    ref_cost = float(Objective(scenario, 1.0).eq11([(reference, 'none', 1.0)])[0])
    objective = Objective(scenario, ref_cost)
    ref_scores = score_set(objective, reference, 'none', 1.0, validation)
    if gains is None:
        rpi = design_robust_pi(model)
        kp, ki = rpi.kp, rpi.ki
        say(f'robust PI (MIGO, |S| <= {rpi.ms_max}, |T| <= {rpi.mt_max} over Delta family): '
            f'kp={kp:.1f} ki={ki:.1f} (Ms={rpi.margins.ms:.3f}, Mt={rpi.margins.mt:.3f})')
    else:
        rpi = None
        kp, ki = (float(g) for g in gains)
        say(f'given gains: kp={kp:.1f} ki={ki:.1f}')
    start_params = replace(reference, kp=kp, ki=ki)
    start_scores = score_set(objective, start_params, 'none', 1.0, validation)
    say(f'V_max={v_max_v:g} V  Table 6 cost={ref_scores["cost"]:.4g}  '
        f'start cost={start_scores["cost"]:.4g}')
    rng = np.random.default_rng(seed)
    history = []

    # Cross-entropy method on the memberships (+ anti-windup mode, tracking time).
    mean = encode(start_params)
    std = np.full(mean.size, 0.6)
    std[5:7] = 0.0
    probs = np.full(len(ANTI_WINDUP_MODES), 1.0 / len(ANTI_WINDUP_MODES))
    n_elite = max(4, cem_population // 8)
    best = (start_scores['cost'], mean.copy(), 'none')
    gen = 0
    cem_end = t0 + budget_s * cem_fraction
    last_say = -math.inf
    # One generation of each stage always runs, so a tiny budget still yields a result.
    while gen == 0 or (clock() < cem_end and np.max(std) > CEM_MIN_STD):
        gen += 1
        samples = _clip(mean + std * rng.standard_normal((cem_population, mean.size)))
        modes = rng.choice(len(ANTI_WINDUP_MODES), cem_population, p=probs)
        sets = [decode(s, v_max_v) for s in samples]
        ev = objective.evaluate([(p, ANTI_WINDUP_MODES[m], tt)
                                 for (p, tt), m in zip(sets, modes)])
        order = np.argsort(ev.cost)[:n_elite]
        elite = samples[order]
        mean = 0.3 * mean + 0.7 * elite.mean(axis=0)
        std = 0.3 * std + 0.7 * elite.std(axis=0)
        std[5:7] = 0.0
        counts = np.bincount(modes[order], minlength=len(ANTI_WINDUP_MODES))
        probs = 0.3 * probs + 0.7 * counts / counts.sum()
        probs = np.maximum(probs, 0.02)
        probs /= probs.sum()
        if ev.cost[order[0]] < best[0]:
            best = (float(ev.cost[order[0]]), samples[order[0]].copy(),
                    ANTI_WINDUP_MODES[modes[order[0]]])
        history.append(('cem', gen, best[0]))
        if clock() - last_say >= PROGRESS_PERIOD_S:
            last_say = clock()
            say(f'[{clock() - t0:6.1f} s] CEM gen {gen:3d}  best {best[0]:.4g}  (Table 6 '
                f'{ref_scores["cost"]:.4g})  anti_windup p={np.round(probs, 2).tolist()}')

    # CMA-ES on all variables, anti-windup fixed at CEM's best; restarted from the best
    # point with a smaller step when it stops, until the budget is spent.
    mode = best[2]
    gen, restart, sigma0 = 0, 0, CMA_SIGMA0
    end = t0 + budget_s
    while restart == 0 or (clock() < end and restart < CMA_MAX_RESTARTS):
        es = cma.CMAEvolutionStrategy(best[1].tolist(), sigma0, {
            'bounds': [LOWER.tolist(), UPPER.tolist()], 'verbose': -9, 'popsize': 16,
            'seed': (int(seed) * 7919 + restart) % (2 ** 31 - 1) + 1, 'tolfun': 1e-9,
            'tolstagnation': 60})
        while (gen == 0 or clock() < end) and not es.stop():
            gen += 1
            xs = es.ask()
            sets = [decode(x, v_max_v) for x in xs]
            ev = objective.evaluate([(p, mode, tt) for p, tt in sets])
            es.tell(xs, ev.cost.tolist())
            i = int(np.argmin(ev.cost))
            if ev.cost[i] < best[0]:
                best = (float(ev.cost[i]), np.asarray(xs[i]).copy(), mode)
            history.append(('cma', gen, best[0]))
            if clock() - last_say >= PROGRESS_PERIOD_S:
                last_say = clock()
                say(f'[{clock() - t0:6.1f} s] CMA-ES run {restart + 1} gen {gen:4d}  best '
                    f'{best[0]:.4g}  sigma {es.sigma:.3g}')
        restart += 1
        sigma0 *= 0.5
    params, tt = decode(best[1], v_max_v)
    tuned = score_set(objective, params, best[2], tt, validation)
    return TuneResult(params, best[2], tt, seed, rpi, tuned, ref_scores, start_scores,
                      history, clock() - t0, objective.evaluations)


def fragment(result, finger, model_source, command=''):
    """
    Return the rcl ``--params-file`` YAML of a tuned set for ``/hand/<finger>/force_controller``.

    The header comment carries the provenance: model and its source, seed, costs and the
    command that reproduces it.
    """
    p = result.params
    t, r = result.tuned, result.reference
    lines = [
        f'# Tuned TSK set of the {finger} finger (Eq. 11 by Monte Carlo; robust PI, CEM, '
        'CMA-ES).',
        f'# data: model {model_source}; paper noise 4 mN, disturbance 50 mN; seed {result.seed}',
        f'# cost (Eq. 11, N^2): tuning draw {t["eq11"]:.6g} (Table 6: {r["eq11"]:.6g}); '
        f'held-out draw {t["eq11_validation"]:.6g} (Table 6: {r["eq11_validation"]:.6g})',
        f'# nominal steps: max settling/bound {t["max_settling_ratio"]:.3g}, max overshoot '
        f'{1000 * t["max_overshoot_n"]:.3g} mN; Delta family: max settling/nominal '
        f'{t["max_robust_ratio"]:.3g}']
    if command:
        lines.append(f'# reproduce: {command}')
    lines += fragment_lines(finger, p, result.anti_windup, result.tracking_time_s)
    return '\n'.join(lines) + '\n'


def fragment_lines(finger, p, anti_windup, tracking_time_s):
    """Return the ``/**/<finger>/force_controller`` section of a TSK set as YAML lines."""
    def six(value):
        return scalar(value, 6)
    return [f'/**/{finger}/force_controller:', '  ros__parameters:', f'    finger: {finger}',
            '    controller: tsk', f'    anti_windup: {scalar(anti_windup)}',
            f'    tracking_time_s: {six(tracking_time_s)}', '    tsk:',
            f'      v_max_v: {six(p.v_max_v)}', f'      m_nb_n: {six(p.m_nb_n)}',
            f'      sigma_nb_n: {six(p.sigma_nb_n)}', f'      sigma_s_n: {six(p.sigma_s_n)}',
            f'      m_pb_n: {six(p.m_pb_n)}', f'      sigma_pb_n: {six(p.sigma_pb_n)}',
            f'      kp: {six(p.kp)}', f'      ki: {six(p.ki)}']
