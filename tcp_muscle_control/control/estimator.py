"""
An online estimate of one finger's first-order muscle model: recursive least squares.

The regression is the finger's discrete first-order model with an offset, whose pole and
gain may change with the force::

    y[k+1] = (a + q y[k]) y[k] + b (1 + s y[k]) u[k] + c

``a`` is the discrete pole at rest (``exp(-T / tau)``), ``b`` the input gain at rest (N/V**2
a sample), ``q`` and ``s`` the change of the pole (1/N) and the relative change of the gain
(1/N) with the force, and ``c`` the offset (N a sample: a constant force disturbance,
``c / (1 - a)`` at steady state). A linear muscle has ``q = s = 0``; the thermo-electric one
loses gain as it heats (its one-sample sensitivity falls from about 1.3 to 0.73 times Table
2's between rest and 100 mN) and cools relatively more slowly, which one constant ``a`` and
``b`` would average over the forces the data happened to visit. The estimate starts at, and
every reset returns to, the configured model with ``q = s = c = 0``.

**The update** is recursive least squares with exponential forgetting ``lambda``
(``forgetting``; memory about ``1 / (1 - lambda)`` excited samples), the bilinear terms
linearised at the current estimate (an extended least squares). It runs only with
excitation: a sample updates only when the estimate predicts the force to move by more than
``excitation_n``, from the regressors alone (a gate on the measured next force would pick
the samples whose noise happened to be large). A finger at rest or holding a force teaches
nothing, and forgetting there would let the covariance of the directions it does not excite
grow without bound (the classic wind-up of RLS). In closed loop the controller's input
follows the noise of the force it was computed from, so an equation-error fit on measured
forces is biased (on the design model, time constant +30 % after 30 minutes); the adaptive
MPC therefore passes its filter's force estimate as ``y[k]``, whose error is orthogonal to
what the input was computed from, and the measured force as ``y[k+1]``.

**Bounds.** The parameters are kept in ranges (``a`` from the time-constant range, ``b``
positive and within ``gain_range`` of the configured one, ``|s|`` below ``MAX_GAIN_SLOPE``,
``|q|`` below ``MAX_POLE_SLOPE``), and the covariance, in units scaled by the prior's
standard deviations, between ``min_covariance`` and 1 in each eigenvalue: it can neither
collapse (an estimate that no longer listens) nor blow up over hours.

**Plausibility.** An estimate whose time constant leaves ``tau_range_s``, whose gain turns
non-positive or pole leaves (0, 1) anywhere between 0 and the largest force of the data (a
wrong sign, an unstable muscle), whose DC gain leaves ``gain_range`` times the configured
one, or which moves in one update by more than ``jump`` (relative, in time constant or in DC
gain; after the first ``SETTLING_UPDATES``), falls back to the configured model:
:attr:`RlsEstimator.fallbacks` counts them and :attr:`RlsEstimator.last_fallback` says why,
for the controller's diagnostics.

Pure: numpy only, no rclpy.
"""

from dataclasses import dataclass
import math

import numpy as np

# Largest |s|, 1/N: the gain may change by at most this share per newton.
MAX_GAIN_SLOPE = 8.0
# Largest |q|, 1/N: the pole may move by at most this much per newton.
MAX_POLE_SLOPE = 0.2
# Prior standard deviations of (a, b / b_0, s, c / y_scale, q) and the force scale, N.
PRIOR_STD = (0.01, 0.5, 2.0, 0.1, 0.05)
# Updates before a jump counts as implausible (the first ones move from the prior).
SETTLING_UPDATES = 20
# The equation error is the noise of two samples and of the loop that fed it back: weighted
# as this many times the measurement noise.
NOISE_WEIGHT = 4.0
FORCE_SCALE_N = 0.01


@dataclass(frozen=True)
class EstimatorParams:
    """
    Settings of the online estimator (the ``mpc.adapt_*`` parameters).

    :param forgetting: lambda in (0, 1]: the weight of a sample one excited sample older.
    :param excitation_n: smallest predicted force change a sample that updates, N.
    :param noise_n: standard deviation of the force measurement, N (> 0).
    :param tau_range_s: plausible time constants, s: ``(lo, hi)``.
    :param gain_range: plausible DC gains relative to the configured model: ``(lo, hi)``.
    :param jump: largest plausible relative change of tau or DC gain in one update.
    :param min_covariance: smallest eigenvalue of the scaled covariance, (0, 1).
    :param force_dependent: estimate ``q`` and ``s`` too (else they stay 0).
    """

    forgetting: float = 0.998
    excitation_n: float = 0.001
    noise_n: float = 0.0012
    tau_range_s: tuple = (0.5, 60.0)
    gain_range: tuple = (0.25, 4.0)
    jump: float = 0.5
    min_covariance: float = 1e-4
    force_dependent: bool = True

    def __post_init__(self):
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f'forgetting must be in (0, 1], got {self.forgetting!r}')
        for name in ('excitation_n', 'noise_n', 'jump', 'min_covariance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        for name in ('tau_range_s', 'gain_range'):
            lo, hi = getattr(self, name)
            if not 0.0 < lo < hi < math.inf:
                raise ValueError(f'{name} must be 0 < lo < hi, got {(lo, hi)!r}')


@dataclass(frozen=True)
class Estimate:
    """One estimate of the first-order model: ``y+ = (a + q y) y + b (1 + s y) u + c``."""

    a: float
    b: float
    s: float
    c: float
    period_s: float
    q: float = 0.0

    def pole_at(self, force_n):
        """Return the pole ``a + q y`` at ``force_n``."""
        return self.a + self.q * force_n

    def drift_at(self, force_n):
        """Return what the model's linear part leaves out at ``force_n``: ``q y**2 + c``, N."""
        return self.q * force_n * force_n + self.c

    @property
    def tau_s(self):
        """Time constant, s."""
        return -self.period_s / math.log(self.a)

    def gain_at(self, force_n):
        """Return the input gain b (1 + s y) at ``force_n``, N/V**2 a sample."""
        return self.b * (1.0 + self.s * force_n)

    def dc_gain_at(self, force_n):
        """Return the steady force per V**2 at ``force_n``, N/V**2."""
        return self.gain_at(force_n) / (1.0 - self.a)

    def predict(self, force_n, u_v2):
        """Return the force one sample after ``force_n`` under ``u_v2``, N."""
        return self.pole_at(force_n) * force_n + self.gain_at(force_n) * u_v2 + self.c

    def linearised(self, force_n):
        """
        Return ``(tau_s, dc_gain)`` of the estimate linearised at rest at ``force_n``.

        The slopes of :meth:`predict` in the force and the input at the input that holds
        ``force_n``: comparable with a muscle's small-signal model there.
        """
        gain = self.gain_at(force_n)
        u_hold = (force_n - self.pole_at(force_n) * force_n - self.c) / gain
        pole = self.a + 2.0 * self.q * force_n + self.b * self.s * u_hold
        if not 0.0 < pole < 1.0:
            return math.inf, math.inf
        return -self.period_s / math.log(pole), gain / (1.0 - pole)

    def steady_force(self, u_v2):
        """Return the force a held ``u_v2`` settles at, N (inf: the gain grows without bound)."""
        # q y**2 + (a - 1 + b s u) y + (b u + c) = 0: the smallest positive root.
        k2, k1, k0 = self.q, self.a - 1.0 + self.b * self.s * u_v2, self.b * u_v2 + self.c
        if abs(k2) < 1e-12:
            return -k0 / k1 if k1 < 0.0 else math.inf
        disc = k1 * k1 - 4.0 * k2 * k0
        if disc < 0.0:
            return math.inf
        roots = [(-k1 - sign * math.sqrt(disc)) / (2.0 * k2) for sign in (1.0, -1.0)]
        positive = [x for x in roots if x > 0.0]
        return min(positive) if positive else math.inf

    @property
    def offset_n(self):
        """The steady-state force offset ``c / (1 - a)``, N."""
        return self.c / (1.0 - self.a)

    def values(self):
        """Return the estimate as ``{name: value}`` (for diagnostics and files)."""
        return {'a': self.a, 'b': self.b, 'gain_slope_per_n': self.s, 'pole_slope_per_n': self.q,
                'offset_n': self.offset_n,
                'tau_s': self.tau_s, 'dc_gain_n_per_v2': self.dc_gain_at(0.0)}


class RlsEstimator:
    """
    Recursive least squares on one finger's first-order model (see the module text).

    :param a: the configured discrete pole, in (0, 1).
    :param b: the configured input gain, N/V**2 a sample (> 0).
    :param period_s: sample period T, s.
    :param params: :class:`EstimatorParams`.
    :param max_force_n: the largest force the gain must stay positive up to, N.
    """

    def __init__(self, a, b, period_s, params=None, max_force_n=0.2):
        self.params = params or EstimatorParams()
        if not (0.0 < a < 1.0 and b > 0.0 and period_s > 0.0):
            raise ValueError(f'need 0 < a < 1, b > 0 and period_s > 0, got {a!r}, {b!r}, '
                             f'{period_s!r}')
        self.configured = Estimate(float(a), float(b), 0.0, 0.0, float(period_s), 0.0)
        self.max_force_n = float(max_force_n)
        p = self.params
        self._scale = np.array([1.0, b, 1.0, FORCE_SCALE_N * (1.0 - a), 1.0])
        self._std = np.array(PRIOR_STD)
        if not p.force_dependent:
            self._std[2] = self._std[4] = 0.0
        self._a_range = (math.exp(-period_s / p.tau_range_s[0]),
                         math.exp(-period_s / p.tau_range_s[1]))
        self.fallbacks = 0
        self.last_fallback = 'none'
        self.updates = 0
        self.reset()

    def reset(self):
        """Return to the configured model and its prior covariance."""
        cfg = self.configured
        # Scaled parameters: theta = [a, b / b_0, s, c / (y_scale (1 - a_0)), q].
        self._theta = np.array([cfg.a, 1.0, 0.0, 0.0, 0.0])
        # The largest force the data have shown, N: the gain and pole are checked up to it.
        self.force_seen_n = 0.0
        self._cov = np.diag(self._std ** 2)

    @property
    def estimate(self):
        """The current :class:`Estimate`."""
        t = self._theta
        return Estimate(float(t[0]), float(t[1] * self._scale[1]), float(t[2]),
                        float(t[3] * self._scale[3]), self.configured.period_s, float(t[4]))

    @property
    def gain_uncertainty(self):
        """Relative standard deviation of the gain at rest ``b``, from the covariance."""
        return float(math.sqrt(max(self._cov[1, 1], 0.0)) / max(self._theta[1], 1e-9))

    @property
    def covariance_trace(self):
        """Trace of the scaled covariance (1 a parameter at the prior)."""
        return float(np.trace(self._cov))

    def _regressor(self, y, u):
        t, sc = self._theta, self._scale
        return np.array([y, sc[1] * u * (1.0 + t[2] * y), sc[1] * t[1] * u * y, sc[3], y * y])

    def update(self, y_prev_n, u_prev_v2, y_n):
        """
        Take one sample: ``y_n`` followed ``y_prev_n`` under ``u_prev_v2`` held one period.

        :return: True when the sample updated the estimate.
        """
        y0, u0, y1 = float(y_prev_n), float(u_prev_v2), float(y_n)
        if not all(math.isfinite(v) for v in (y0, u0, y1)):
            return False
        p = self.params
        pred = self._predict(y0, u0)
        # Excitation from the regressors only: a gate on the measured y1 would pick the
        # samples whose noise happened to be large, and bias the estimate with them.
        if abs(pred - y0) < p.excitation_n:
            return False
        # The model is bilinear: the regressor is its Jacobian at the current estimate.
        phi = self._regressor(y0, u0)
        self.force_seen_n = max(self.force_seen_n, y0, y1)
        cov = self._cov
        pphi = cov @ phi
        lam = p.forgetting
        r = (NOISE_WEIGHT * p.noise_n) ** 2 * (1.0 + self._theta[0] ** 2)
        gain = pphi / (lam * r + phi @ pphi)
        before = self.estimate
        theta = self._theta + gain * (y1 - pred)
        cov = (cov - np.outer(gain, pphi)) / lam
        if not p.force_dependent:
            theta[2] = theta[4] = 0.0
        self._theta = self._bounded(theta)
        self._cov = self._bounded_cov(cov)
        self.updates += 1
        reason = self._implausible(before, self.estimate)
        if reason:
            self.fallback(reason)
        return True

    def _predict(self, y, u):
        t, sc = self._theta, self._scale
        return (t[0] + t[4] * y) * y + t[1] * sc[1] * (1.0 + t[2] * y) * u + t[3] * sc[3]

    def _bounded(self, theta):
        lo_a, hi_a = self._a_range
        g_lo, g_hi = self.params.gain_range
        theta = theta.copy()
        theta[2] = min(max(theta[2], -MAX_GAIN_SLOPE), MAX_GAIN_SLOPE)
        theta[4] = min(max(theta[4], -MAX_POLE_SLOPE), MAX_POLE_SLOPE)
        theta[0] = min(max(theta[0], 0.5 * lo_a), 1.0 - 0.5 * (1.0 - hi_a))
        # b / b_0 within the gain range, measured as a DC gain at rest.
        cfg = self.configured
        rel = theta[1] * (1.0 - cfg.a) / (1.0 - theta[0])
        theta[1] *= min(max(rel, 0.5 * g_lo), 2.0 * g_hi) / rel if rel > 0.0 else 1.0
        return theta

    def _bounded_cov(self, cov):
        d = self._std.copy()
        off = d == 0.0
        d[off] = 1.0
        scaled = cov / np.outer(d, d)
        scaled = 0.5 * (scaled + scaled.T)
        w, v = np.linalg.eigh(scaled)
        w = np.clip(w, self.params.min_covariance, 1.0)
        out = (v * w) @ v.T * np.outer(d, d)
        out[off, :] = 0.0
        out[:, off] = 0.0
        return out

    def _implausible(self, before, after):
        """Return why ``after`` is not a muscle (or a jump from ``before``), else ''."""
        p = self.params
        lo, hi = self._a_range
        if not lo <= after.a <= hi:
            return (f'time constant {after.tau_s:.3g} s outside [{p.tau_range_s[0]:g}, '
                    f'{p.tau_range_s[1]:g}] s')
        top_n = self.force_seen_n
        top = after.pole_at(top_n)
        if not 0.0 < top < 1.0:
            return f'pole {top:.4g} at {top_n:.4g} N: not a stable muscle'
        if min(after.gain_at(0.0), after.gain_at(top_n)) <= 0.0:
            return f'wrong sign: the gain is not positive up to {top_n:.4g} N'
        rel = after.dc_gain_at(0.0) / self.configured.dc_gain_at(0.0)
        if not p.gain_range[0] <= rel <= p.gain_range[1]:
            return (f'DC gain {rel:.3g} x the configured one, outside [{p.gain_range[0]:g}, '
                    f'{p.gain_range[1]:g}]')
        if self.updates <= SETTLING_UPDATES:
            return ''
        for name, x0, x1 in (('time constant', before.tau_s, after.tau_s),
                             ('DC gain', before.dc_gain_at(0.0), after.dc_gain_at(0.0))):
            if abs(x1 / x0 - 1.0) > p.jump:
                return f'{name} jumped from {x0:.4g} to {x1:.4g} in one sample'
        return ''

    def fallback(self, reason):
        """Return to the configured model because of ``reason`` (counted and kept)."""
        self.fallbacks += 1
        self.last_fallback = reason
        self.reset()
