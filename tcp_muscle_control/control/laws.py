"""
Force controllers for a TCP muscle: open-loop, P, feedforward-P, PI and TSK fuzzy (Eqs. 5-9).

Every controller takes one step per force sample: ``step(setpoint_n, measured_n)`` returns
the command ``u[n]`` in V**2. Conventions, as in the paper:

* the error is ``e[n] = r[n] - y[n]`` (desired minus measured), in N;
* the integral is ``h[n] = sum_{m<n} e[m] T`` (Rule 2): ``u[n]`` uses the sum of the errors
  before ``n``, and ``e[n]`` is added after the output is computed; T is the nominal period;
* the output is ``u[n] = u_bar[n] H(u_bar[n])``, never negative, and capped at ``V_max**2``
  where the controller has a V_max.

Steps accept floats or numpy arrays of the same shape, so one controller object can run many
Monte-Carlo trajectories at once (the tuner and the benchmarks rely on this); the integral
then has the shape of the inputs.

Anti-windup is off by default (paper-faithful). ``'conditional'`` freezes the integral while
the output is saturated and the error pushes further into saturation (conditional
integration); ``'back_calculation'`` feeds the saturation excess back into the integral with
tracking time ``tracking_time_s``. For TSK the saturation that counts is that of Rule 2's PI
consequent against ``[0, V_max**2]``.
"""

from dataclasses import asdict, dataclass
import math

import numpy as np

ANTI_WINDUP_MODES = ('none', 'conditional', 'back_calculation')


def gaussian(x, mean, sigma):
    """Eq. 5: ``exp(-(x - m)**2 / (2 sigma**2))``."""
    return np.exp(-np.square(x - mean) / (2.0 * sigma * sigma))


def mu_negative_large(e, m_nl, sigma_nl):
    """Eq. 6: 1 for ``e <= m_NL``, the Gaussian above it (a left shoulder)."""
    return np.where(e <= m_nl, 1.0, gaussian(e, m_nl, sigma_nl))


def mu_small(e, sigma_s):
    """Eq. 7: a Gaussian centred at zero error."""
    return gaussian(e, 0.0, sigma_s)


def mu_positive_large(e, m_pl, sigma_pl):
    """Eq. 8: the Gaussian below ``m_PL``, 1 for ``e >= m_PL`` (a right shoulder)."""
    return np.where(e >= m_pl, 1.0, gaussian(e, m_pl, sigma_pl))


def scalar_or_array(value):
    """Return a Python float for 0-d results so scalar callers get scalars."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return float(value)
    return value


@dataclass(frozen=True)
class TskParams:
    """
    One TSK gain set (a column of Table 6).

    Units: V for ``v_max_v``; N for the means and standard deviations of the error sets;
    V**2/N for ``kp``; V**2/(N s) for ``ki``.
    """

    v_max_v: float
    m_nb_n: float
    sigma_nb_n: float
    sigma_s_n: float
    m_pb_n: float
    sigma_pb_n: float
    kp: float
    ki: float

    def __post_init__(self):
        for name in ('v_max_v', 'sigma_nb_n', 'sigma_s_n', 'sigma_pb_n'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        if not (self.m_nb_n < 0.0 < self.m_pb_n):
            raise ValueError(
                f'need m_nb_n < 0 < m_pb_n, got m_nb_n={self.m_nb_n!r}, m_pb_n={self.m_pb_n!r}')
        for name in ('kp', 'ki'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')

    def as_dict(self):
        return asdict(self)


# Table 6, Cont. 1 ... Cont. 5.
TABLE6 = (
    TskParams(4.5, -0.1, 0.010, 0.017, 0.020, 0.002, 350.0, 60.0),
    TskParams(5.0, -0.1, 0.010, 0.017, 0.030, 0.002, 360.0, 65.0),
    TskParams(5.5, -0.1, 0.010, 0.020, 0.037, 0.002, 375.0, 75.0),
    TskParams(6.0, -0.1, 0.010, 0.025, 0.045, 0.002, 370.0, 88.0),
    TskParams(6.5, -0.1, 0.010, 0.040, 0.100, 0.010, 190.0, 80.0),
)


class ForceController:
    """
    Base of the five controllers: one step per sample, output in V**2, clipped at 0.

    :param period_s: nominal sample period T, s, used by the integral.
    :param v_max_v: output ceiling in V (the command is capped at ``v_max_v**2``), or None.
    """

    kind = 'base'
    integrates = False

    def __init__(self, period_s=0.2, v_max_v=None):
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s must be finite and > 0, got {period_s!r}')
        if v_max_v is not None and not (math.isfinite(v_max_v) and v_max_v > 0.0):
            raise ValueError(f'v_max_v must be finite and > 0, got {v_max_v!r}')
        self.period_s = float(period_s)
        self.v_max_v = None if v_max_v is None else float(v_max_v)
        self.u_max_v2 = math.inf if v_max_v is None else self.v_max_v ** 2

    def raw_output(self, error_n, setpoint_n):
        """Return ``u_bar[n]`` before the Heaviside and the ceiling."""
        raise NotImplementedError

    def step(self, setpoint_n, measured_n):
        """
        Take one control step.

        :param setpoint_n: desired force r[n], N.
        :param measured_n: measured force y[n], N.
        :return: the command u[n] in V**2, in ``[0, V_max**2]``.
        """
        error = np.subtract(setpoint_n, measured_n)
        u_bar = self.raw_output(error, setpoint_n)
        return scalar_or_array(np.clip(u_bar, 0.0, self.u_max_v2))

    def reset(self):
        """Clear any internal state (the integral)."""

    def bumpless_transfer(self, u_v2, setpoint_n, measured_n):
        """Preset internal state so the next output with these inputs equals ``u_v2``."""

    def hold_integral(self):
        """Do not advance the integral at the next step (the actuator is not applying)."""

    def actuator_applied(self, u_v2):
        """Take ``u_v2``, not the last output, as what the muscle got over the last period."""

    def resume(self, measured_n):
        """Re-anchor state after steps without samples (the muscle got 0 meanwhile)."""

    def sample_interval(self, interval_s, delay_s=None):
        """
        Take the time since the last sample, s, before the next step (a model's law).

        ``delay_s``, when known, is when the last command reached the muscle, s after the
        last sample.
        """


class OpenLoopController(ForceController):
    """``u = K r``; the gain defaults to the inverse DC gain of the muscle (about 43)."""

    kind = 'open_loop'

    def __init__(self, gain_v2_per_n, period_s=0.2, v_max_v=None):
        super().__init__(period_s, v_max_v)
        self.gain_v2_per_n = float(gain_v2_per_n)

    def raw_output(self, error_n, setpoint_n):
        return self.gain_v2_per_n * np.asarray(setpoint_n, dtype=float)


class PController(ForceController):
    """``u = K_p e``."""

    kind = 'p'

    def __init__(self, kp, period_s=0.2, v_max_v=None):
        super().__init__(period_s, v_max_v)
        self.kp = float(kp)

    def raw_output(self, error_n, setpoint_n):
        return self.kp * error_n


class FeedforwardPController(ForceController):
    """``u = K_f r + K_p e`` (Yip and Niemeyer's feedforward-proportional)."""

    kind = 'fp'

    def __init__(self, kf, kp, period_s=0.2, v_max_v=None):
        super().__init__(period_s, v_max_v)
        self.kf = float(kf)
        self.kp = float(kp)

    def raw_output(self, error_n, setpoint_n):
        return self.kf * np.asarray(setpoint_n, dtype=float) + self.kp * error_n


class _IntegratingController(ForceController):
    """Holds the Riemann integral h[n] and the anti-windup logic shared by PI and TSK."""

    integrates = True

    def __init__(self, period_s, v_max_v, anti_windup='none', tracking_time_s=1.0):
        super().__init__(period_s, v_max_v)
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f'anti_windup must be one of {ANTI_WINDUP_MODES}, '
                             f'got {anti_windup!r}')
        if not (math.isfinite(tracking_time_s) and tracking_time_s > 0.0):
            raise ValueError(f'tracking_time_s must be > 0, got {tracking_time_s!r}')
        self.anti_windup = anti_windup
        self.tracking_time_s = float(tracking_time_s)
        self.integral_n_s = 0.0
        self._held = False

    def reset(self):
        self.integral_n_s = 0.0
        self._held = False

    def hold_integral(self):
        self._held = True

    def _integrate(self, error, consequent, ki):
        """Advance h by e[n] T, with the configured anti-windup on ``consequent``."""
        if self._held:
            # The actuator is not applying the commands (see FingerLoop): h stays.
            self._held = False
            return
        if self.anti_windup == 'none' or ki <= 0.0:
            self.integral_n_s = self.integral_n_s + error * self.period_s
            return
        saturated = np.clip(consequent, 0.0, self.u_max_v2)
        if self.anti_windup == 'conditional':
            winding = ((consequent > self.u_max_v2) & (error > 0.0)) | (
                (consequent < 0.0) & (error < 0.0))
            self.integral_n_s = self.integral_n_s + np.where(
                winding, 0.0, error * self.period_s)
        else:
            excess = (saturated - consequent) / (ki * self.tracking_time_s)
            self.integral_n_s = self.integral_n_s + (error + excess) * self.period_s
        self.integral_n_s = scalar_or_array(self.integral_n_s)


class PIController(_IntegratingController):
    """``u = K_p e[n] + K_i h[n]`` with ``h[n] = sum_{m<n} e[m] T``."""

    kind = 'pi'

    def __init__(self, kp, ki, period_s=0.2, v_max_v=None, anti_windup='none',
                 tracking_time_s=1.0):
        super().__init__(period_s, v_max_v, anti_windup, tracking_time_s)
        self.kp = float(kp)
        self.ki = float(ki)

    def raw_output(self, error_n, setpoint_n):
        u_bar = self.kp * error_n + self.ki * self.integral_n_s
        self._integrate(error_n, u_bar, self.ki)
        return u_bar

    def bumpless_transfer(self, u_v2, setpoint_n, measured_n):
        if self.ki > 0.0:
            error = setpoint_n - measured_n
            self.integral_n_s = (u_v2 - self.kp * error) / self.ki


class TskController(_IntegratingController):
    """
    Takagi-Sugeno-Kang fuzzy controller of Eqs. 5-9.

    Rule 1: e negative large -> u = 0. Rule 2: e small -> u = k_p e + k_i h.
    Rule 3: e positive large -> u = V_max**2. Weighted-average defuzzification (Eq. 9), with
    mu_NL in the denominator even though Rule 1's consequent is zero.
    """

    kind = 'tsk'

    def __init__(self, params, period_s=0.2, anti_windup='none', tracking_time_s=1.0):
        super().__init__(period_s, params.v_max_v, anti_windup, tracking_time_s)
        self.params = params
        self.memberships = (0.0, 0.0, 0.0)

    def fuzzify(self, error_n):
        """Return ``(mu_NL, mu_S, mu_PL)`` for an error in N."""
        p = self.params
        return (mu_negative_large(error_n, p.m_nb_n, p.sigma_nb_n),
                mu_small(error_n, p.sigma_s_n),
                mu_positive_large(error_n, p.m_pb_n, p.sigma_pb_n))

    def raw_output(self, error_n, setpoint_n):
        p = self.params
        mu_nl, mu_s, mu_pl = self.fuzzify(error_n)
        self.memberships = (mu_nl, mu_s, mu_pl)
        rule2 = p.kp * error_n + p.ki * self.integral_n_s
        u_bar = (mu_s * rule2 + mu_pl * self.u_max_v2) / (mu_nl + mu_s + mu_pl)
        self._integrate(error_n, rule2, p.ki)
        return u_bar

    def bumpless_transfer(self, u_v2, setpoint_n, measured_n):
        p = self.params
        error = setpoint_n - measured_n
        mu_nl, mu_s, mu_pl = (float(m) for m in self.fuzzify(error))
        if p.ki > 0.0 and mu_s > 1e-9:
            total = mu_nl + mu_s + mu_pl
            self.integral_n_s = (
                (u_v2 * total - mu_pl * self.u_max_v2) / mu_s - p.kp * error) / p.ki
