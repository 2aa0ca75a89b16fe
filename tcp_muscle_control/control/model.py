"""
Discrete-time state-space model of a TCP muscle, input u = v**2 (V**2), output force (N).

The paper (Eqs. 2-4, Table 2) identifies a first-order continuous model
``dx/dt = A_C x + B_C u``, ``y = C_C x + D_C u`` and samples it with period T. This module
builds the discrete model ``x[n+1] = A_D x[n] + B_D u[n]``, ``y[n] = C_D x[n] + D_D u[n]`` by
exact zero-order-hold discretisation, for any order, and simulates it with the paper's
measurement noise and disturbance.

Noise and disturbance (section 5.1, "4 mN uniformly distributed noise and 50 mN uniformly
distributed disturbance"), as this package models them:

* Measurement noise is added to the measured force only, uniform on
  ``[-noise_n / 2, +noise_n / 2]`` (4 mN peak to peak, zero mean). It never enters the state.
* The disturbance is a force disturbance ``d[n]`` drawn each step, uniform on
  ``[-disturbance_n, 0]`` (mean ``-disturbance_n / 2`` = -25 mN). It enters the state through
  the input path scaled to force, ``x[n+1] = A x + B (u + d / K_DC)``, so that a constant
  ``d`` shifts the steady-state force by exactly ``d``. Its negative mean models heat carried
  off by air flow: a muscle only ever loses force to it. With this choice the open-loop
  controller ends 25 mN short of every setpoint (below zero force for small ones, as in
  Fig. 8), P keeps a steady-state error of ``(r + 25 mN) / (1 + K_DC K_p)`` and FP one of
  ``25 mN / (1 + K_DC K_p)``, while PI and TSK integrate it away (Fig. 7).

Fig. 9's perturbations are multiplicative, as :meth:`MuscleModel.perturbed` applies them:

* ``dc_gain_factor`` = Delta scales B, so ``K_DC = Delta K_0`` at a fixed pole;
* ``pole_factor`` = Delta scales the muscle's time constant, ``A_C -> A_C / Delta`` with ``B_C``
  kept, so for Delta > 1 the discrete pole moves towards the unit circle (a slower open-loop
  response) and the DC gain ``-B_C / A_C`` grows with it. The paper's text fixes this reading:
  multiplying the discrete pole itself makes Delta = 1.25 unstable (0.9639 x 1.25 > 1), and of
  the stable readings (time constant or pole, with B_C or the DC gain kept) only this one gives
  all three of its Fig. 9 observations: rise times fall as Delta grows, PI and TSK overshoot for
  Delta > 1, and the pole nears the unit circle.
"""

from dataclasses import dataclass, field
import functools
import math
from typing import Optional

import numpy as np

# Table 2 of the paper: the 110 mm 1-ply muscle of Fig. 3.
TABLE2_A_C = -0.1837
TABLE2_B_C = 0.004313
TABLE2_PERIOD_S = 0.2
PAPER_NOISE_N = 0.004
PAPER_DISTURBANCE_N = 0.05


def zoh_discretize(a_c, b_c, period_s):
    """
    Discretise ``dx/dt = A x + B u`` with a zero-order hold, exactly.

    Uses the block-matrix exponential ``expm([[A, B], [0, 0]] T)``, which also holds for a
    singular A; a first-order model in closed form, ``A_D = exp(a T)``,
    ``B_D = b expm1(a T) / a`` (``b T`` for ``a = 0``).

    :param a_c: continuous state matrix, shape (n, n) or a scalar for first order.
    :param b_c: continuous input matrix, shape (n, 1) or a scalar.
    :param period_s: sampling period T in seconds, > 0.
    :return: ``(A_D, B_D)`` as 2-D float arrays.
    :raises ValueError: on a non-positive period or mismatched shapes.
    """
    if not period_s > 0.0:
        raise ValueError(f'period_s must be > 0, got {period_s!r}')
    a = np.atleast_2d(np.asarray(a_c, dtype=float))
    b = np.asarray(b_c, dtype=float).reshape(a.shape[0], -1)
    n, m = a.shape[0], b.shape[1]
    if a.shape != (n, n):
        raise ValueError(f'A must be square, got shape {a.shape}')
    if n == 1 and m == 1:
        # First order (Table 2's muscle) in closed form, without scipy: importing
        # scipy.linalg is the largest single item of a simulated hand's start-up.
        a_t = float(a[0, 0]) * period_s
        b_d = float(b[0, 0]) * (period_s if a_t == 0.0 else math.expm1(a_t) / float(a[0, 0]))
        return np.array([[math.exp(a_t)]]), np.array([[b_d]])
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    from scipy.linalg import expm  # here, not at import: the nodes start faster without it
    phi = expm(block * period_s)
    return phi[:n, :n], phi[:n, n:]


@dataclass(frozen=True)
class MuscleModel:
    """
    A discrete LTI muscle model with input u = v**2 (V**2) and output force (N).

    Matrices follow Eq. 3. Build one with :meth:`from_continuous` or :meth:`table2`.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    period_s: float

    def __post_init__(self):
        a = np.atleast_2d(np.asarray(self.a, dtype=float))
        n = a.shape[0]
        object.__setattr__(self, 'a', a)
        object.__setattr__(self, 'b', np.asarray(self.b, dtype=float).reshape(n, 1))
        object.__setattr__(self, 'c', np.asarray(self.c, dtype=float).reshape(1, n))
        object.__setattr__(self, 'd', np.asarray(self.d, dtype=float).reshape(1, 1))
        if not self.period_s > 0.0:
            raise ValueError(f'period_s must be > 0, got {self.period_s!r}')

    @classmethod
    def from_continuous(cls, a_c, b_c, c_c=1.0, d_c=0.0, period_s=TABLE2_PERIOD_S):
        """Build the exact ZOH discretisation of a continuous model (Eq. 2 -> Eq. 3)."""
        a_d, b_d = zoh_discretize(a_c, b_c, period_s)
        return cls(a_d, b_d, c_c, d_c, float(period_s))

    @classmethod
    def table2(cls, period_s=TABLE2_PERIOD_S):
        """Return the paper's Table 2 first-order model sampled at ``period_s``."""
        return cls.from_continuous(TABLE2_A_C, TABLE2_B_C, 1.0, 0.0, period_s)

    @property
    def order(self):
        """Number of states."""
        return self.a.shape[0]

    @functools.cached_property
    def dc_gain(self):
        """
        Steady-state force per unit input, N/V**2: ``C (I - A)^-1 B + D``.

        Computed once: the model is frozen, and the simulator divides by it at every step.
        """
        eye = np.eye(self.order)
        return float((self.c @ np.linalg.solve(eye - self.a, self.b) + self.d)[0, 0])

    @property
    def poles(self):
        """Return the discrete poles, the eigenvalues of A."""
        return np.linalg.eigvals(self.a)

    def continuous(self):
        """
        Return ``(A_C, B_C)`` whose exact ZOH discretisation is this model.

        :raises ValueError: when A_D has no real matrix logarithm (e.g. a negative pole).
        """
        if self.order == 1:
            # First order in closed form, without scipy (as zoh_discretize): the MPC of every
            # controller asks for it at start-up.
            a_d = float(self.a[0, 0])
            if not a_d > 0.0:
                raise ValueError('A_D has no real matrix logarithm: no continuous equivalent')
            a_c = np.array([[math.log(a_d) / self.period_s]])
        else:
            from scipy.linalg import logm
            a_c = logm(self.a)
            if np.max(np.abs(np.imag(a_c))) > 1e-9 * max(1.0, float(np.max(np.abs(a_c)))):
                raise ValueError('A_D has no real matrix logarithm: no continuous equivalent')
            a_c = np.real(a_c) / self.period_s
        b_c = a_c @ np.linalg.solve(self.a - np.eye(self.order), self.b)
        return a_c, b_c

    def perturbed(self, dc_gain_factor=1.0, pole_factor=1.0):
        """
        Return the model with Fig. 9's multiplicative perturbations applied.

        :param dc_gain_factor: Delta on the DC gain, ``K_DC = Delta K``, pole unchanged
            (applied after the pole factor).
        :param pole_factor: Delta on the time constant, ``A_C -> A_C / Delta`` with B_C kept:
            Delta > 1 moves the discrete pole towards the unit circle (see the module text).
        :raises ValueError: for a non-positive factor.
        """
        if not (dc_gain_factor > 0.0 and pole_factor > 0.0):
            raise ValueError('perturbation factors must be > 0, got '
                             f'{dc_gain_factor!r} and {pole_factor!r}')
        model = self
        if pole_factor != 1.0:
            a_c, b_c = self.continuous()
            a_d, b_d = zoh_discretize(a_c / pole_factor, b_c, self.period_s)
            model = MuscleModel(a_d, b_d, self.c, self.d, self.period_s)
        return MuscleModel(model.a, model.b * dc_gain_factor, model.c, model.d, self.period_s)

    def steady_state(self, u):
        """Return the state at which a constant input ``u`` (V**2) holds the muscle."""
        return np.linalg.solve(np.eye(self.order) - self.a, self.b * u).reshape(-1)

    def state_for_force(self, force_n):
        """Return the steady state that produces ``force_n`` with no input applied."""
        if abs(self.dc_gain) < 1e-15:
            return np.zeros(self.order)
        return self.steady_state(force_n / self.dc_gain)


@dataclass
class MuscleSimulator:
    """
    Steps a :class:`MuscleModel` one sample at a time, with noise and disturbance.

    :param model: the muscle model.
    :param noise_n: peak-to-peak width of the uniform measurement noise, N (paper: 0.004).
    :param disturbance_n: magnitude of the uniform force disturbance on ``[-d, 0]``, N
        (paper: 0.05).
    :param rng: a ``numpy.random.Generator``; seeded by the caller for repeatable runs.
    :param initial_force_n: the muscle starts at rest at this force.
    """

    model: MuscleModel
    noise_n: float = 0.0
    disturbance_n: float = 0.0
    # Quoted: numpy.random is imported on first use (a controller's process needs none).
    rng: Optional['np.random.Generator'] = None
    initial_force_n: float = 0.0
    x: np.ndarray = field(init=False)

    def __post_init__(self):
        if self.noise_n < 0.0 or self.disturbance_n < 0.0:
            raise ValueError('noise_n and disturbance_n must be >= 0')
        if self.rng is None:
            self.rng = np.random.default_rng()
        self.reset(self.initial_force_n)

    def reset(self, force_n=0.0):
        """Put the muscle at rest at ``force_n``."""
        self.x = self.model.state_for_force(force_n)

    @property
    def force_n(self):
        """The true (noise-free) force with zero input, N."""
        return float((self.model.c @ self.x)[0])

    def output(self, u_v2=0.0):
        """Return ``(true_force_n, measured_force_n)`` for the current state and input."""
        true = float((self.model.c @ self.x)[0] + self.model.d[0, 0] * u_v2)
        noise = 0.0
        if self.noise_n > 0.0:
            noise = self.rng.uniform(-0.5 * self.noise_n, 0.5 * self.noise_n)
        return true, true + noise

    def step(self, u_v2):
        """Apply ``u_v2`` (V**2, clipped at 0) for one period and advance the state."""
        u = max(float(u_v2), 0.0)
        dist = 0.0
        if self.disturbance_n > 0.0:
            dist = self.rng.uniform(-self.disturbance_n, 0.0) / self.model.dc_gain
        self.x = self.model.a @ self.x + self.model.b[:, 0] * (u + dist)
