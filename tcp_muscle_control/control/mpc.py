"""
Constrained model-predictive force control with an offset-free disturbance observer.

At each sample the controller solves, over the finger's discrete model (any order; Table 2
by default), the finite-horizon problem

    minimise   sum_{k=1..N_p} (y_k - r)**2 + w (C B)**2 sum_j (u_j - u_{j-1})**2
    subject to 0 <= u_j <= V_max**2   (and |u_j - u_{j-1}| <= delta T, optional)

with the setpoint r held over the horizon, the input moved ``control_moves`` times (the
last move held to the end of the horizon: move blocking) and ``u_{-1}`` the last command.
Only the first move is applied (receding horizon).

**Solver.** The problem is a box-constrained QP in the ``N_c = control_moves`` block values,
``min 1/2 U'HU - f'U``, ``lo <= U <= hi``, whose Hessian is fixed and whose linear term and
bounds are affine in the state estimate, the setpoint and the last command. Every one of the
``3**N_c`` active sets (each block free, at its lower or at its upper bound) has a solution
affine in ``(f, lo, hi)``; these maps are precomputed, so a step evaluates all candidates
with two matrix products and keeps the one that satisfies the KKT conditions (the least
violation, zero up to rounding): the exact QP optimum, in a fixed number of operations and
vectorised over Monte-Carlo rows. The optional V**2 rate limit is exact for the applied
move; for the predicted moves it enters as the box ``|u_j - u_{-1}| <= delta T (j + 1)``
(implied by the per-sample limit), which keeps the problem a box QP.

**Observer.** A steady-state Kalman filter on the model augmented with an input disturbance
``d`` (V**2, a random walk): ``x+ = A x + B (u + d)``, ``d+ = d``, ``y = C x``. Its noise
covariances come from the parameters: the measurement noise (std, N), the white force
disturbance entering through the input path as in :mod:`tcp_muscle_control.control.model`
(std, N) and the drift of the slow disturbance (std per sample, N). The disturbance state
gives offset-free tracking: a constant force disturbance (the paper's mean of -25 mN) or a
gain error is estimated as ``d`` and the input compensates it, so the steady-state error is
zero. Beside these, the effect of each sample's input is uncertain by a white
``INPUT_NOISE_SHARE`` of it (5 %: the seed's power -> force relation is linear to about
that): large moves then leave the force estimate closer to the measurement, so a muscle
whose response to a large move differs from the model's (the thermo-electric plant's gain
falls from 1.3 to 0.73 times the model's between rest and 100 mN) is not regulated from a
lagging estimate, and small moves, at a hold, filter the noise as before.

**A cautious first move.** The first move of a rise from no drive (last command 0) comes
before the muscle's gain has been measured: a muscle more sensitive than the model (a DC gain
25 % high in the Delta family; the thermo-electric plant at rest, about 30 % more sensitive
than Table 2 linearised at 70 mN) would overshoot on it when it is sized to land on the
setpoint. So that move is capped: with the gain at the upper end of what the observer
believes possible, ``1 + g + CAUTION_SIGMAS sigma_g``, the force predicted one sample ahead
passes the setpoint by at most ``CAUTION_TOLERANCE_N``. A move at V_max**2 far from the
setpoint is not touched, and once a move has been applied the QP's moves are used
unchanged. The price is one more sample on a step whose minimum-time bound is one sample.

**The gain's prior.** After a reset the gain error g starts at 0 with the standard deviation
``gain_uncertainty`` (0.25 by default: the muscles met so far are within about 25 % of their
model in their first-sample sensitivity, the Delta family by construction and the
thermo-electric plant between 0.73 and 1.32 times Table 2). The cap above then sits at
``1 + 1.2 * 0.25 = 1.3`` times the model's gain at the start. A prior narrower than the
muscles (0.15 with 2 sigmas gave the same cap) makes the first measured move a weak update of
g: after a V_max sample on a muscle 25 % more sensitive the estimate had found only about
0.2 of the 0.25, so the move that lands on the setpoint was sized for too weak a muscle and
passed it (1.9 mN in the Delta family). With the prior as wide as the muscles the first
sample finds nearly all of the gain error and that landing stays within 1 mN.

**Late and early samples.** A sampled loop on a loaded machine does not read its samples
exactly one period apart, and the last command is held until the next one: a sample read
40 ms late follows 0.24 s of that command, not 0.2 s. When the loop passes the time since the
last sample (:meth:`MpcController.sample_interval`, the finger loop does from the sample
stamps), the filter predicts over that interval (the model's continuous equivalent, held
input), so a long or short interval is not taken for a gain error. A sample 40 ms late
after a V_max**2 move, read as one period, means a gain of 1.18. Worse, a loop that wakes
late keeps its schedule, so a late round is followed by one only a few tens of ms later:
read as one period, the small rise since the first move meant a muscle with almost no gain,
and the next move went to V_max**2 for a whole period (the live-tuning smoke test under
load: 47 -> 78 mN on a 70 mN step). The interval still to come is not known: a move held
longer than planned passes the setpoint by what it adds, which no law that lands in one move
avoids. Intervals within ``INTERVAL_TOLERANCE`` of the period, or longer than
``INTERVAL_MAX_PERIODS`` periods, use the model as sampled.

**Actuation delay.** A command reaches the muscle some tens of ms after its sample (the
sample's transport, the step, the command's transport and the DAC write; about 40 ms between
processes on the benchmark machine), and until then the command before it is held. When the
finger loop passes that delay for the last command (``sample_interval(interval_s, delay_s)``,
measured from the actuator's reports), the filter predicts the two inputs each for its part
of the interval, and each move is planned from the state the muscle will have when it lands
(:meth:`MpcController._ahead`: the estimate moved on by ``expected_delay_s``, the median of
the last ``EXPECTED_DELAY_SAMPLES`` delays, at most ``EXPECTED_DELAY_MAX_PERIODS`` periods).
A law that lands in one move but does not know the delay keeps driving after the landing
sample: in simulation with 40 ms it overshot a plain step by 5.2 mN, live by 2 to 9 mN and
after an outage by up to 33 mN; with the delay planned for, the simulated step overshoots by
0.03 mN (``test/test_actuation_delay.py``).
A replay without reports passes no delay and runs as before.

**Adaptation** (``adapt``, the ``mpc.adapt`` parameter; a first-order model, one row). An
online estimate of the muscle (:mod:`tcp_muscle_control.control.estimator`: pole, gain,
their change with the force, offset) learns from each sample, with the filter's force
estimate as the regressor (in closed loop the command follows the measurement's noise, which
biases a fit on measured forces). When the estimate's time constant or gain at rest moves by
more than ``adapt_threshold`` from the model predicted with, the problem is rebuilt from it
(:meth:`MpcController._move_model`, a few ms: the filter's start covariance is kept, not
solved again), the force estimate, g and the offset carried over. At each sample the
estimate at the current force enters as the linear model takes it
(:meth:`MpcController._schedule`): its gain there folded into g, what its pole and offset
add into d; g then drifts with ``adapt_gain_drift``. The setpoint is capped at the force
V_max**2 reaches through the estimate (:attr:`MpcController.force_ceiling_n`). A reset of
the law keeps the estimate (it is the muscle's); :meth:`MpcController.reset_estimate`
returns to the configured model.

**Reset and switching.** After :meth:`MpcController.reset` the first sample initialises
the estimate at rest at the measured force with ``d = 0``. :meth:`bumpless_transfer` sets
the estimate at rest at the measured force, takes the given command as the last one and
chooses ``d`` so that the next output for these inputs equals that command.
"""

import collections
from dataclasses import dataclass
import itertools
import math
from typing import Optional

import numpy as np

from tcp_muscle_control.control.estimator import EstimatorParams, RlsEstimator
from tcp_muscle_control.control.laws import ForceController, scalar_or_array
from tcp_muscle_control.control.model import (MuscleModel, PAPER_DISTURBANCE_N, PAPER_NOISE_N,
                                              zoh_discretize)

MAX_CONTROL_MOVES = 6
MAX_MODEL_ORDER = 5
# The gain estimate 1 + g is kept in this range.
GAIN_RANGE = (0.25, 4.0)
# A first move lands as if the gain were this many standard deviations above its estimate,
# and may then pass the setpoint by at most this much, N.
CAUTION_SIGMAS = 1.2
CAUTION_TOLERANCE_N = 0.0005
# A sample interval within this fraction of the period is taken as one period; one longer
# than this many periods is a gap the finger loop handles, and is taken as one period too.
INTERVAL_TOLERANCE = 0.02
INTERVAL_MAX_PERIODS = 3.0
# A measured actuation delay is planned for up to this share of the period, as the median of
# this many measurements.
EXPECTED_DELAY_MAX_PERIODS = 0.5
EXPECTED_DELAY_SAMPLES = 5
# The share of a sample's input whose effect on the force the model does not know, beyond the
# slowly drifting gain: white, standard deviation this share of the effective input (the
# seed: power -> force is linear to about 5 %).
INPUT_NOISE_SHARE = 0.05
# The online estimate's gain at a force, relative to its gain at rest, is kept in this range.
SCHEDULE_RANGE = (0.25, 4.0)
# The smallest prior of the gain error after a reset with an online estimate.
ADAPT_MIN_GAIN_UNCERTAINTY = 0.05
# A first move from rest that the estimate predicts to raise the force by at least this much,
# N, updates the mean square of its relative prediction error with this weight.
FIRST_MOVE_MIN_RISE_N = 0.005
FIRST_MOVE_WEIGHT = 0.2


@dataclass(frozen=True)
class MpcParams:
    """
    Settings of one MPC controller (the ``mpc.*`` parameters).

    :param v_max_v: voltage ceiling V_max, V (u <= V_max**2).
    :param horizon: prediction horizon N_p, samples.
    :param control_moves: free moves N_c; the last one is held to the end of the horizon.
    :param move_weight: weight w of a V**2 move, relative to the squared force it makes in
        one sample (``(C B du)**2``); 0 for none.
    :param rate_limit_v2_per_s: largest change of V**2 per second, V**2/s; 0 for no limit.
    :param measurement_noise_n: standard deviation of the measurement noise, N.
    :param process_noise_n: standard deviation of the white force disturbance, N.
    :param disturbance_drift_n: standard deviation of the per-sample change of the slow
        disturbance, N (> 0; larger is a faster but noisier disturbance estimate).
    :param gain_uncertainty: prior standard deviation of the relative gain error g at the
        start (after a reset), dimensionless; 0 trusts the model's gain.
    :param gain_drift: standard deviation of the per-sample change of g; 0 for a constant.
    :param adapt: estimate the muscle's model online and predict with it (a first-order
        model only; see :mod:`tcp_muscle_control.control.estimator`).
    :param adapt_forgetting: the estimator's forgetting factor lambda, (0, 1].
    :param adapt_threshold: the relative change of the estimate's time constant or gain
        that moves the prediction model (a rebuild of the problem), > 0.
    :param adapt_gain_drift: ``gain_drift`` while adapting: the estimate's gain is a fit
        over the forces and moves of its data, which the gain error g follows within a rise.
    """

    v_max_v: float = 5.5
    horizon: int = 20
    control_moves: int = 3
    move_weight: float = 0.0
    rate_limit_v2_per_s: float = 0.0
    measurement_noise_n: float = PAPER_NOISE_N / math.sqrt(12.0)
    process_noise_n: float = PAPER_DISTURBANCE_N / math.sqrt(12.0)
    disturbance_drift_n: float = 0.0003
    gain_uncertainty: float = 0.25
    gain_drift: float = 0.03
    adapt: bool = False
    adapt_forgetting: float = 0.998
    adapt_threshold: float = 0.03
    adapt_gain_drift: float = 0.1

    def __post_init__(self):
        if not (math.isfinite(self.v_max_v) and self.v_max_v > 0.0):
            raise ValueError(f'v_max_v must be finite and > 0, got {self.v_max_v!r}')
        if not 1 <= self.control_moves <= MAX_CONTROL_MOVES:
            raise ValueError(f'control_moves must be in [1, {MAX_CONTROL_MOVES}], '
                             f'got {self.control_moves!r}')
        if not self.horizon >= self.control_moves:
            raise ValueError(f'horizon ({self.horizon!r}) must be >= control_moves '
                             f'({self.control_moves!r})')
        for name in ('move_weight', 'rate_limit_v2_per_s', 'process_noise_n',
                     'gain_uncertainty', 'gain_drift', 'adapt_gain_drift'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        for name in ('measurement_noise_n', 'disturbance_drift_n', 'adapt_threshold'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        if not 0.0 < self.adapt_forgetting <= 1.0:
            raise ValueError('adapt_forgetting must be in (0, 1], got '
                             f'{self.adapt_forgetting!r}')


class HeldInput:
    """
    The continuous model's exact ZOH over any span, from parts made once.

    :func:`~tcp_muscle_control.control.model.zoh_discretize`'s maths, without its checks and
    conversions at every call: a first-order model in the same closed form (the same
    floating-point operations, so the same bits), a higher order from one eigendecomposition
    ``A_C = V diag(l) V^-1``: ``A_D = V diag(exp(l T)) V^-1``, ``B_D = V diag(expm1(l T) / l)
    V^-1 B_C``. A model whose eigenvectors are ill-conditioned (near a defective A_C), or
    with an eigenvalue near 0, takes ``zoh_discretize`` itself. The last span's matrices are
    kept: the expected delay changes only when its median does.

    :param a_c: continuous state matrix, (n, n).
    :param b_c: continuous input matrix, (n, 1).
    """

    #: Largest condition number of the eigenvectors for the modal form.
    MAX_CONDITION = 1e8

    def __init__(self, a_c, b_c):
        self._a_c = np.atleast_2d(np.asarray(a_c, dtype=float))
        self._b_c = np.asarray(b_c, dtype=float).reshape(self._a_c.shape[0], 1)
        self._scalar = None
        self._modes = None
        if self._a_c.shape == (1, 1):
            self._scalar = (float(self._a_c[0, 0]), float(self._b_c[0, 0]))
        else:
            lam, vec = np.linalg.eig(self._a_c)
            if (np.linalg.cond(vec) < self.MAX_CONDITION
                    and np.min(np.abs(lam)) > 1e-9 * max(1.0, float(np.max(np.abs(lam))))):
                vinv = np.linalg.inv(vec)
                self._modes = (lam, vec, vinv, vinv @ self._b_c[:, 0])
        self._last = (None, None)

    def __call__(self, span_s):
        """Return ``(A_D, B_D)`` (2-D arrays) of an input held ``span_s`` > 0 s."""
        if span_s == self._last[0]:
            return self._last[1]
        if self._scalar is not None:
            a, b = self._scalar
            a_t = a * span_s
            b_d = b * (span_s if a_t == 0.0 else math.expm1(a_t) / a)
            out = np.array([[math.exp(a_t)]]), np.array([[b_d]])
        elif self._modes is not None:
            lam, vec, vinv, vinv_b = self._modes
            lt = lam * span_s
            a_d = ((vec * np.exp(lt)) @ vinv).real
            b_d = (vec @ (np.expm1(lt) / lam * vinv_b)).real[:, None]
            out = a_d, b_d
        else:
            out = zoh_discretize(self._a_c, self._b_c, span_s)
        self._last = (span_s, out)
        return out


#: Largest number of doublings :func:`solve_dare` makes (each squares the convergence).
DARE_DOUBLINGS = 64


def solve_dare(a, b, q, r):
    """
    Return the stabilising ``X`` of ``X = A' X A - A' X B (R + B' X B)^-1 B' X A + Q``.

    ``scipy.linalg.solve_discrete_are``'s equation, solved by the structure-preserving
    doubling algorithm (Chu, Fan and Lin, 2005), which converges quadratically and needs
    numpy alone: importing scipy.linalg cost a controller's process about 0.18 CPU s at
    every start, more than this whole solve. Where the doubling does not converge, scipy
    solves it.

    :param a: (n, n); :param b: (n, m); :param q: (n, n) symmetric; :param r: (m, m) > 0.
    """
    a_k = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    h = np.asarray(q, dtype=float)
    eye = np.eye(a_k.shape[0])
    g = b @ np.linalg.solve(np.asarray(r, dtype=float), b.T)
    for _ in range(DARE_DOUBLINGS):
        w = eye + g @ h
        w_a = np.linalg.solve(w, a_k)
        h_next = h + a_k.T @ h @ w_a
        g = g + a_k @ np.linalg.solve(w, g) @ a_k.T
        a_k = a_k @ w_a
        if not np.all(np.isfinite(h_next)):
            break
        done = np.max(np.abs(h_next - h)) <= 1e-14 * np.max(np.abs(h_next))
        h = h_next
        if done:
            return (h + h.T) / 2.0
    from scipy.linalg import solve_discrete_are  # a case the doubling cannot solve
    return solve_discrete_are(a, b, q, r)


def make_estimator(model, params, max_force_n=0.2):
    """
    Return the online estimator of a first-order ``model`` (``mpc.adapt``).

    :raises ValueError: for a model of higher order.
    """
    if model.order != 1:
        raise ValueError(f'mpc.adapt needs a first-order model, got order {model.order}')
    return RlsEstimator(float(model.a[0, 0]), float(model.c[0, 0] * model.b[0, 0]),
                        model.period_s, EstimatorParams(forgetting=params.adapt_forgetting,
                                                        noise_n=params.measurement_noise_n),
                        max_force_n)


def resample(model, period_s):
    """
    Return ``model`` sampled at ``period_s`` (through its continuous equivalent if needed).

    :raises ValueError: when the model has no continuous equivalent to resample.
    """
    if math.isclose(model.period_s, period_s, rel_tol=1e-9):
        return model
    a_c, b_c = model.continuous()
    return MuscleModel.from_continuous(a_c, b_c, model.c, model.d, period_s)


def prediction_matrices(model, horizon, control_moves):
    """
    Return ``(psi_x, psi_d, g)``: ``Y = psi_x x + psi_d d + g U`` over the horizon.

    ``Y`` holds ``y_1 .. y_{N_p}``; ``U`` the ``N_c`` block values (the last held).
    """
    a, b, c = model.a, model.b[:, 0], model.c[0]
    n_p, n_c = int(horizon), int(control_moves)
    psi_x = np.empty((n_p, model.order))
    markov = np.empty(n_p)            # C A^k B, k = 0 .. N_p - 1
    power = np.eye(model.order)
    for k in range(n_p):
        markov[k] = c @ power @ b
        power = a @ power
        psi_x[k] = c @ power
    gamma = np.zeros((n_p, n_p))
    for k in range(n_p):
        gamma[k, :k + 1] = markov[k::-1]
    blocks = np.zeros((n_p, n_c))
    for j in range(n_p):
        blocks[j, min(j, n_c - 1)] = 1.0
    return psi_x, gamma.sum(axis=1), gamma @ blocks


def active_set_maps(h):
    """
    Precompute the affine solution of every active set of ``min 1/2 U'HU - f'U``, box.

    :return: ``(sol, grad, lower, upper)``: ``sol`` and ``grad`` of shape
        ``(K * N_c, 3 N_c)`` map ``theta = [f, lo, hi]`` to the stacked candidate solutions
        and their gradients ``H U - f``; ``lower``, ``upper`` (K, N_c) mark the blocks held
        at their lower or upper bound in each of the ``K = 3**N_c`` sets.
    """
    n = h.shape[0]
    sets = list(itertools.product((0, 1, 2), repeat=n))
    sol = np.zeros((len(sets), n, 3 * n))
    for s, pattern in enumerate(sets):
        pattern = np.array(pattern)
        free = np.nonzero(pattern == 0)[0]
        for i in np.nonzero(pattern == 1)[0]:
            sol[s, i, n + i] = 1.0
        for i in np.nonzero(pattern == 2)[0]:
            sol[s, i, 2 * n + i] = 1.0
        if free.size:
            inv = np.linalg.inv(h[np.ix_(free, free)])
            bound = np.nonzero(pattern != 0)[0]
            # U_F = H_FF^-1 (f_F - H_FB U_B), U_B from the bounds.
            rhs = np.zeros((free.size, 3 * n))
            rhs[np.arange(free.size), free] = 1.0
            rhs -= h[np.ix_(free, bound)] @ sol[s, bound, :]
            sol[s, free, :] = inv @ rhs
    select_f = np.zeros((n, 3 * n))
    select_f[:, :n] = np.eye(n)
    grad = np.einsum('ij,sjk->sik', h, sol) - select_f[None]
    patterns = np.array(sets)
    return (sol.reshape(-1, 3 * n), grad.reshape(-1, 3 * n), patterns == 1,
            patterns == 2)


def violation_map(sol, grad, lower, upper):
    """
    Return the map from ``theta = [f, lo, hi]`` to every KKT violation of every active set.

    For each set: ``lo - U`` and ``U - hi`` of its free blocks (primal feasibility),
    ``-g`` of the blocks at their lower and ``g`` of those at their upper bound (the sign
    of the multipliers). All are linear in theta; positive parts summed per set give zero
    exactly for the optimal set. Shape ``(3 N_c, K * 4 N_c)``, set-major.
    """
    k, n_c = lower.shape
    sol = sol.reshape(k, n_c, 3 * n_c)
    grad = grad.reshape(k, n_c, 3 * n_c)
    free = ~(lower | upper)
    pick_lo = np.zeros((n_c, 3 * n_c))
    pick_lo[:, n_c:2 * n_c] = np.eye(n_c)
    pick_hi = np.zeros((n_c, 3 * n_c))
    pick_hi[:, 2 * n_c:] = np.eye(n_c)
    parts = ((pick_lo[None] - sol) * free[:, :, None], (sol - pick_hi[None]) * free[:, :, None],
             -grad * lower[:, :, None], grad * upper[:, :, None])
    return np.ascontiguousarray(np.concatenate(parts, axis=1).reshape(-1, 3 * n_c).T)


class MpcController(ForceController):
    """
    Constrained MPC over a muscle model with an augmented-state Kalman filter.

    :param params: :class:`MpcParams`.
    :param model: the muscle model it predicts with (any order, D = 0); Table 2 if None.
        Resampled to ``period_s`` when its own period differs.
    :param period_s: sample period T, s.
    """

    kind = 'mpc'
    integrates = True

    def __init__(self, params, model: Optional[MuscleModel] = None, period_s=0.2):
        super().__init__(period_s, params.v_max_v)
        self.params = params
        configured = resample(MuscleModel.table2(period_s) if model is None else model,
                              period_s)
        self._build(configured)
        self.configured_model = self.model
        self._interval_s = None
        self._delay_s = None
        # The median of the last measured actuation delays, s: the next command is planned
        # to start then (a property of the pipeline, not of the muscle: kept through a
        # reset; a median, so one slow write is not planned for).
        self.expected_delay_s = 0.0
        self._delays = collections.deque(maxlen=EXPECTED_DELAY_SAMPLES)
        self.estimator = None
        self.adaptations = 0
        # The mean square relative error of the estimate's prediction of a first move from
        # rest (the muscle's, kept through a reset); the gain prior starts there.
        self.first_move_error2 = params.gain_uncertainty ** 2
        self._from_rest = False
        self._y_last = None
        if params.adapt:
            self.estimator = make_estimator(self.model, params)
        self.reset()

    def _build(self, model, start_covariance=None):
        """
        Check ``model`` and make every matrix of the problem and the filter from it.

        :param start_covariance: the filter's covariance after a reset, to keep (a model
            moved by the estimate keeps the configured one's: its Riccati equation is most
            of a build's cost); None to solve it for ``model``.
        """
        params, period_s = self.params, self.period_s
        if abs(float(model.d[0, 0])) > 0.0:
            raise ValueError('the MPC model must have D = 0 (one sample of delay)')
        if model.order > MAX_MODEL_ORDER:
            raise ValueError(f'model order must be <= {MAX_MODEL_ORDER}, got {model.order}')
        cb = float(model.c[0] @ model.b[:, 0])
        gain = model.dc_gain
        if not (math.isfinite(gain) and gain > 0.0 and cb > 0.0):
            raise ValueError('the MPC model needs a positive DC gain and C B > 0, got '
                             f'{gain!r} and {cb!r}')
        if np.max(np.abs(model.poles)) >= 1.0:
            raise ValueError('the MPC model must be stable')
        self.model = model
        self.dc_gain = gain
        n_c = params.control_moves
        psi_x, psi_d, g = prediction_matrices(model, params.horizon, n_c)
        scale = cb * cb
        diff = np.eye(n_c) - np.eye(n_c, k=-1)
        h = g.T @ g / scale + params.move_weight * diff.T @ diff
        self._f_r = g.sum(axis=0) / scale
        self._f_x = -(g.T @ psi_x).T / scale          # (n, N_c)
        self._f_d = -(g.T @ psi_d) / scale
        self._f_u = np.zeros(n_c)
        self._f_u[0] = params.move_weight
        sol, grad, lower, upper = active_set_maps(h)
        self._n_c = n_c
        self._k = lower.shape[0]
        self._sol_t = np.ascontiguousarray(sol.T)
        self._first_t = np.ascontiguousarray(sol.reshape(self._k, n_c, -1)[:, 0, :].T)
        self._violation_t = violation_map(sol, grad, lower, upper)
        self._zeros = np.zeros((1, n_c))
        self._ones = np.ones(n_c)
        self._f_map = np.vstack((self._f_r, self._f_x, self._f_d, self._f_u))
        self._p_violation = self._f_map @ self._violation_t[:n_c]
        self._hi_violation = self.u_max_v2 * self._violation_t[2 * n_c:].sum(axis=0)
        self._p_first = self._f_map @ self._first_t[:n_c]
        self._hi_first = self.u_max_v2 * self._first_t[2 * n_c:].sum(axis=0)
        self._rate = params.rate_limit_v2_per_s * period_s * np.arange(1, n_c + 1)
        # Kalman filter on z = [x, g, d], linearised in the gain g (extended).
        n = model.order
        self._n = n
        self._b = model.b[:, 0].copy()
        self._c = model.c[0].copy()
        self._a_t = model.a.T.copy()
        q = np.zeros((n + 2, n + 2))
        q[:n, :n] = np.outer(self._b, self._b) * (params.process_noise_n / gain) ** 2
        q[n, n] = (params.adapt_gain_drift if params.adapt else params.gain_drift) ** 2
        q[n + 1, n + 1] = (params.disturbance_drift_n / gain) ** 2
        self._q = q
        self._r = params.measurement_noise_n ** 2
        # Start from the filter's steady state at rest without the gain state.
        aa = np.zeros((n + 1, n + 1))
        aa[:n, :n] = model.a
        aa[:n, n] = self._b
        aa[n, n] = 1.0
        ca = np.zeros((n + 1, 1))
        ca[:n, 0] = self._c
        qa = q[np.ix_([*range(n), n + 1], [*range(n), n + 1])]
        if start_covariance is not None:
            self._p0 = start_covariance
        else:
            steady = solve_dare(aa.T, ca, qa + 1e-18 * np.eye(n + 1), np.array([[self._r]]))
            p0 = np.zeros((n + 2, n + 2))
            idx = [*range(n), n + 1]
            p0[np.ix_(idx, idx)] = steady
            p0[n, n] = params.gain_uncertainty ** 2
            self._p0 = p0
        self._rest = np.linalg.solve(np.eye(n) - model.a, self._b) / gain
        f0 = np.eye(n + 2)
        f0[:n, :n] = model.a
        f0[:n, n + 1] = self._b
        self._f0 = f0
        # x+ = A x + B ((1 + g) u + d): f0 carries A x + B d; the Jacobian adds B u to g.
        self._jac_u = np.zeros_like(f0)
        self._jac_u[:n, n] = self._b
        self._ca = np.append(self._c, [0.0, 0.0])
        try:
            self._continuous = model.continuous()
        except ValueError:
            self._continuous = None
        # The delay paths' ZOH over a span, made once: one each for the expected delay (its
        # last span kept) and the filter's pending interval.
        self._held_ahead = self._held = None
        if self._continuous is not None:
            self._held_ahead = HeldInput(*self._continuous)
            self._held = HeldInput(*self._continuous)

    # ----------------------------------------------------------------- state

    def reset(self):
        """Forget the estimate; the next sample starts it at rest at the measured force."""
        self.z = None
        self.cov = None
        self.u_prev = None
        # The command before u_prev: held until the last one reached the muscle.
        self.u_before = None
        self._hold = False
        self._interval_s = None
        self._delay_s = None
        self._y_last = None
        self._schedule_applied, self._extra_applied = 1.0, 0.0

    def reset_estimate(self):
        """Return the online estimate (``mpc.adapt``) and the prediction to ``mpc.model``."""
        if self.estimator is not None:
            self.estimator.reset()
            self.first_move_error2 = self.params.gain_uncertainty ** 2
            self._move_model(self.configured_model, None)

    def _learn(self, y):
        """Give the estimator the sample ``y`` (one row, one period after the last)."""
        y1 = float(y[0])
        if self._y_last is not None and self.u_prev is not None and self._interval_s is None:
            u = float(self.u_prev[0])
            if self._delay_s is not None and self.u_before is not None:
                share = self._delay_s / self.period_s
                u = share * float(self.u_before[0]) + (1.0 - share) * u
            if self._from_rest:
                self._judge_first_move(self._y_last, u, y1)
            self.estimator.update(self._y_last, u, y1)
        self._from_rest = False
        self._y_last = None

    def _judge_first_move(self, y0, u, y1):
        """Keep how far off the estimate's prediction of a first move from rest was."""
        pred = self.estimator.estimate.predict(y0, u)
        rise = pred - y0
        if rise > FIRST_MOVE_MIN_RISE_N:
            rel = (y1 - pred) / rise
            self.first_move_error2 += FIRST_MOVE_WEIGHT * (rel * rel - self.first_move_error2)

    def _schedule(self, z):
        """
        Return the estimate at the force y of ``z``, as the linear model takes it.

        ``(1 + s y, (q y**2 + c) / b)``: the estimate's gain ``b (1 + s y)`` and pole
        ``a + q y`` change with the force (a thermal muscle loses gain and cools more slowly
        as it heats), while the model predicts with ``a`` and ``b`` at rest. A move from y
        acts ``1 + s y`` times as strongly as the model's (kept in ``SCHEDULE_RANGE``), and
        the force moves by ``q y**2 + c`` more than the model's, as an input ``d`` would.
        """
        est = self.estimator.estimate
        force = max(float(self._c @ z[0, :self._n]), 0.0)
        gain = min(max(1.0 + est.s * force, SCHEDULE_RANGE[0]), SCHEDULE_RANGE[1])
        return gain, est.drift_at(force) / est.b

    def _follow(self):
        """Move the prediction model to the estimate once it is ``adapt_threshold`` away."""
        est = self.estimator.estimate
        c0 = float(self.model.c[0, 0])
        a_new = est.a
        b_new = est.gain_at(0.0)
        a_old = float(self.model.a[0, 0])
        b_old = c0 * float(self.model.b[0, 0])
        moved = max(abs(math.log(a_new) / math.log(a_old) - 1.0), abs(b_new / b_old - 1.0))
        if moved > self.params.adapt_threshold:
            self._move_model(MuscleModel(a_new, b_new / c0, c0, 0.0, self.period_s), self._p0)

    def _move_model(self, model, start_covariance):
        """Predict with ``model`` from now on; the force estimate and its offset carry over."""
        old_gain = self.dc_gain
        self._build(model, start_covariance)
        self.adaptations += 1
        if self.z is not None:
            ratio = old_gain / self.dc_gain
            self.z[:, -1] *= ratio
            self.cov[:, -1, :] *= ratio
            self.cov[:, :, -1] *= ratio

    @property
    def force_ceiling_n(self):
        """The steady force V_max**2 reaches through the (estimated) gain, N."""
        if self.estimator is None:
            return self.dc_gain * self.u_max_v2
        return self.estimator.estimate.steady_force(self.u_max_v2)

    def sample_interval(self, interval_s, delay_s=None):
        """
        Take the time since the last sample, s: the last command was held that long.

        Used by the next step's prediction only; a model without a continuous equivalent,
        or an interval near one period, not positive or longer than
        ``INTERVAL_MAX_PERIODS`` periods, uses the model as sampled.

        :param delay_s: when the last command reached the muscle, s after the last sample
            (the command before it was held until then); None or outside
            ``(0, interval_s)`` for at once.
        """
        self._interval_s = None
        self._delay_s = None
        try:
            ratio = float(interval_s) / self.period_s
        except (TypeError, ValueError):
            return
        if (self._continuous is None or not math.isfinite(ratio)
                or not 0.0 < ratio <= INTERVAL_MAX_PERIODS):
            return
        if abs(ratio - 1.0) > INTERVAL_TOLERANCE:
            self._interval_s = ratio * self.period_s
        try:
            delay = float(delay_s)
        except (TypeError, ValueError):
            return
        interval = self.period_s if self._interval_s is None else self._interval_s
        if math.isfinite(delay) and 0.0 < delay < interval:
            self._delay_s = delay
            self._delays.append(min(delay, EXPECTED_DELAY_MAX_PERIODS * self.period_s))
            self.expected_delay_s = float(np.median(self._delays))

    def _transition(self):
        """
        Return ``(F, B, B_late)`` of the filter's prediction over the pending interval.

        ``B_late`` (None when the command applied at once) is the effect of the command
        before the last one, held for the delay: the prediction is ``F z + B v + B_late
        (v_before - v)`` with ``v`` the effective input. Held for the first ``delay`` of the
        span, an input moves the state by ``e^(A (span - delay)) B_D(delay)``, which is
        ``B_D(span) - B_D(span - delay)``: one ZOH, of ``span - delay``, besides ``B``.
        """
        interval, self._interval_s = self._interval_s, None
        delay, self._delay_s = self._delay_s, None
        if interval is None:
            f, b = self._f0, self._b
        else:
            a_d, b_d = self._held(interval)
            f = self._f0.copy()
            f[:self._n, :self._n] = a_d
            f[:self._n, self._n + 1] = b_d[:, 0]
            b = b_d[:, 0]
        if delay is None:
            return f, b, None
        span = self.period_s if interval is None else interval
        _, b_rest = self._held(span - delay)
        return f, b, b - b_rest[:, 0]

    def actuator_applied(self, u_v2):
        """Predict the next estimate with ``u_v2``: what the muscle really got."""
        if self.u_prev is not None:
            self.u_prev = np.full_like(self.u_prev, min(max(float(u_v2), 0.0), self.u_max_v2))
            self.u_before = None

    def resume(self, measured_n):
        """
        Restart the state estimate at rest at ``measured_n``, keeping gain and disturbance.

        After steps without samples the estimate of the force state is stale; the muscle's
        gain and disturbance estimates still hold. The last input is 0 (the loop output 0).
        """
        if self.z is None:
            return
        y = np.broadcast_to(np.asarray(measured_n, dtype=float), (self.z.shape[0],))
        z = self._at_rest(np.array(y), 0.0)
        z[:, self._n:] = self.z[:, self._n:]
        self.z = z
        self.cov = np.repeat(self._p0[None], y.size, axis=0)
        self.u_prev = np.zeros(y.size)
        self.u_before = None
        self._hold = True

    @property
    def disturbance_n(self):
        """Estimated additive disturbance as a force, N (0 before the first sample)."""
        if self.z is None:
            return 0.0
        return scalar_or_array(np.squeeze(self.z[:, -1] * self.dc_gain))

    @property
    def gain_factor(self):
        """Estimated gain of the muscle relative to the model, 1 + g (1 before a sample)."""
        if self.z is None:
            return 1.0
        return scalar_or_array(np.squeeze(1.0 + self.z[:, self._n]))

    @property
    def offset_n(self):
        """
        The whole estimated force error of the model at the last command, N.

        ``K (g u + d)``: what the gain error and the additive disturbance together take
        from (or add to) the force the model predicts; at a constant command only this sum
        is observable.
        """
        if self.z is None:
            return 0.0
        total = self.z[:, self._n] * self.u_prev + self.z[:, -1]
        return scalar_or_array(np.squeeze(total * self.dc_gain))

    @property
    def integral_n_s(self):
        """The offset estimate in the integral's place, for diagnostics (N)."""
        return self.offset_n

    def _at_rest(self, force, disturbance_v2):
        z = np.zeros((force.size, self._n + 2))
        z[:, :self._n] = force[:, None] * self._rest[None, :]
        z[:, -1] = disturbance_v2
        return z

    # ----------------------------------------------------------------- the step

    def solve(self, setpoint_n, z, u_prev, full=False):
        """
        Return the first optimal move for rows of estimates ``z`` (R, n+2), V**2, shape (R,).

        The problem is solved in effective-input units ``v = (1 + g) u``, in which the model
        is the nominal one, so the precomputed maps hold for any gain estimate.

        :param setpoint_n: r, shape (R,).
        :param u_prev: last commands, shape (R,).
        :param full: return the whole optimal block sequence in effective-input units
            ``(1 + g) u``, shape (R, N_c), instead.
        """
        scale = 1.0 + z[:, self._n]
        v_prev = u_prev * scale
        rows = scale.shape[0]
        # f, the QP's linear term, is linear in p = [r, x, d, v_prev].
        p = np.concatenate((setpoint_n[:, None], z[:, :self._n], z[:, -1:], v_prev[:, None]),
                           axis=1)
        if self._rate[0] == 0.0 and not full:
            # Bounds [0, (1 + g) V_max**2]: their part of every map folds into one vector.
            bad = np.maximum(p @ self._p_violation + scale[:, None] * self._hi_violation, 0.0)
            best = np.argmin(bad.reshape(rows, self._k, -1).sum(axis=2), axis=1)
            index = np.arange(rows)
            v = (p @ self._p_first)[index, best] + scale * self._hi_first[best]
            v = np.minimum(np.maximum(v, 0.0), self.u_max_v2 * scale)
            return np.minimum(np.maximum(v / scale, 0.0), self.u_max_v2)
        f = p @ self._f_map
        if self._rate[0] > 0.0:
            lo = np.maximum(u_prev[:, None] - self._rate, 0.0) * scale[:, None]
            hi = np.minimum(u_prev[:, None] + self._rate, self.u_max_v2) * scale[:, None]
        else:
            lo = self._zeros if rows == 1 else np.zeros((rows, self._n_c))
            hi = (self.u_max_v2 * scale)[:, None] * self._ones
        theta = np.concatenate((f, lo, hi), axis=1)
        bad = np.maximum(theta @ self._violation_t, 0.0).reshape(rows, self._k, -1)
        best = np.argmin(bad.sum(axis=2), axis=1)
        if full:
            cand = (theta @ self._sol_t).reshape(rows, self._k, self._n_c)
            return cand[np.arange(rows), best, :]
        v = np.minimum(np.maximum((theta @ self._first_t)[np.arange(rows), best], lo[:, 0]),
                       hi[:, 0])
        return np.minimum(np.maximum(v / scale, 0.0), self.u_max_v2)

    def _update(self, y):
        """Advance the extended Kalman filter: predict with the last command, correct with y."""
        n, z, u = self._n, self.z, self.u_prev * self._schedule_applied
        f0, b, b_late = self._transition()
        prior = z @ f0.T
        prior[:, :n] += ((1.0 + z[:, n]) * u + self._extra_applied)[:, None] * b
        jac_u = self._jac_u
        if b is not self._b:
            jac_u = np.zeros_like(f0)
            jac_u[:n, n] = b
        jac = f0 + u[:, None, None] * jac_u
        if b_late is not None and self.u_before is not None:
            # The command before the last one was held until the last one arrived.
            late = self.u_before * self._schedule_applied - u
            prior[:, :n] += ((1.0 + z[:, n]) * late)[:, None] * b_late
            jac[:, :n, n] += late[:, None] * b_late
        cov = jac @ self.cov @ jac.transpose(0, 2, 1) + self._q
        spread = (INPUT_NOISE_SHARE * (1.0 + z[:, n]) * u)[:, None] * b
        cov[:, :n, :n] += spread[:, :, None] * spread[:, None, :]
        pc = cov @ self._ca
        s = pc @ self._ca + self._r
        self.z = prior + ((y - prior @ self._ca) / s)[:, None] * pc
        self.z[:, n] = np.minimum(np.maximum(self.z[:, n], GAIN_RANGE[0] - 1.0),
                                  GAIN_RANGE[1] - 1.0)
        self.cov = cov - pc[:, :, None] * pc[:, None, :] / s[:, None, None]

    def step(self, setpoint_n, measured_n):
        """
        Take one control step: update the estimate with y[n], solve, apply the first move.

        :return: u[n] in V**2, in ``[0, V_max**2]`` (a float for scalar inputs).
        """
        if isinstance(setpoint_n, float) and isinstance(measured_n, float):
            shape = ()
            r = np.array([setpoint_n])
            y = np.array([measured_n])
        else:
            r = np.asarray(setpoint_n, dtype=float)
            y = np.asarray(measured_n, dtype=float)
            shape = np.broadcast(r, y).shape
            r = np.broadcast_to(r, shape).reshape(-1)
            y = np.broadcast_to(y, shape).reshape(-1)
        adapt = self.estimator is not None and y.size == 1
        if adapt:
            self._learn(y)
        started = self.z is None or self.z.shape[0] != y.size
        if started:
            self._start(y, 0.0, np.zeros(y.size))
        elif self._hold:
            self._hold = False
        else:
            self._update(y)
        self._interval_s = None
        self._delay_s = None
        if adapt:
            # The filter's force estimate is the next regression's y[k] (see the module text).
            self._y_last = float(self._c @ self.z[0, :self._n])
            self._from_rest = started
            self._follow()
            r = np.minimum(r, self.force_ceiling_n)
        z = self._ahead(self.z, self.u_prev)
        schedule, extra = self._schedule(z) if adapt else (1.0, 0.0)
        if adapt:
            # The estimate at the force the move starts from: its gain folded into g, what
            # its pole and offset add beyond the linear model into d.
            z = z.copy()
            z[:, self._n] = (1.0 + z[:, self._n]) * schedule - 1.0
            z[:, -1] += extra
        u = self._cautious(r, self.solve(r, z, self.u_prev), z)
        self._schedule_applied, self._extra_applied = schedule, extra
        self.u_before, self.u_prev = self.u_prev, u
        if not shape:
            return float(u[0])
        return u.reshape(shape)

    def _ahead(self, z, u_prev):
        """
        Return the estimates ``z`` moved on by the expected actuation delay.

        The next command reaches the muscle ``expected_delay_s`` after the sample; until then
        ``u_prev`` is held, so the move is planned from the state it will meet.
        """
        delay = self.expected_delay_s
        if not delay:
            return z
        n = self._n
        a_d, b_d = self._held_ahead(delay)
        ahead = z.copy()
        ahead[:, :n] = z[:, :n] @ a_d.T + ((1.0 + z[:, n]) * u_prev + z[:, -1])[:, None] \
            * b_d[:, 0]
        return ahead

    def _cautious(self, r, u, z):
        """Cap a first move from no drive: its one-step force under the high gain <= r."""
        n, u_prev = self._n, self.u_prev
        wary = (u > u_prev) & (u_prev <= 0.0)
        if not np.any(wary):
            return u
        g = z[:, n]
        sigma = np.sqrt(np.maximum(self.cov[:, n, n], 0.0))
        cb = float(self._c @ self._b)
        # The force one sample ahead if the last command were held (nominal gain estimate).
        y_hold = (z[:, :n] @ self._a_t) @ self._c + cb * ((1.0 + g) * u_prev + z[:, -1])
        cap = u_prev + np.maximum(r + CAUTION_TOLERANCE_N - y_hold, 0.0) \
            / (cb * (1.0 + g + CAUTION_SIGMAS * sigma))
        return np.where(wary, np.minimum(u, cap), u)

    def _start(self, y, disturbance_v2, u_prev):
        self.z = self._at_rest(y, disturbance_v2)
        self.cov = np.repeat(self._start_covariance()[None], y.size, axis=0)
        self.u_prev = u_prev
        self.u_before = None
        self._schedule_applied, self._extra_applied = 1.0, 0.0

    def _start_covariance(self):
        """
        Return the filter's covariance after a reset.

        With an online estimate (``adapt``) the gain error's prior is how far off the
        estimate has been on first moves from rest (the root mean square of their relative
        errors, :attr:`first_move_error2`; at least ``ADAPT_MIN_GAIN_UNCERTAINTY``, at most
        ``gain_uncertainty``), so a first move is as cautious as that record: a swapped or
        drifted muscle makes it cautious again until the estimate has caught up.
        """
        if self.estimator is None:
            return self._p0
        p0 = self._p0.copy()
        known = min(max(math.sqrt(self.first_move_error2), ADAPT_MIN_GAIN_UNCERTAINTY),
                    self.params.gain_uncertainty)
        p0[self._n, self._n] = known ** 2
        return p0

    def bumpless_transfer(self, u_v2, setpoint_n, measured_n):
        """
        Preset the estimate so that the next output with these inputs equals ``u_v2``.

        The state is put at rest at the measured force with the model's gain, ``u_v2``
        becomes the last command, and the disturbance is found by bisection (the first move
        falls as it grows).
        """
        u_v2 = min(max(float(u_v2), 0.0), self.u_max_v2)
        y = np.array([float(measured_n)])
        r = np.array([float(setpoint_n)])
        u_prev = np.array([u_v2])

        def first_move(d):
            return float(self.solve(r, self._ahead(self._at_rest(y, d), u_prev), u_prev)[0])

        d_best = float(y[0]) / self.dc_gain - u_v2
        if 0.0 < u_v2 < self.u_max_v2:
            span = 2.0 * self.u_max_v2 + abs(d_best)
            lo, hi = d_best - span, d_best + span
            if first_move(lo) >= u_v2 >= first_move(hi):
                for _ in range(100):
                    mid = 0.5 * (lo + hi)
                    if first_move(mid) > u_v2:
                        lo = mid
                    else:
                        hi = mid
                d_best = 0.5 * (lo + hi)
        self._start(y, d_best, u_prev)
        self._hold = True
