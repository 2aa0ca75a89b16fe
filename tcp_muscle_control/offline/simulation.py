"""
Closed-loop simulation, reference shapes, step-response metrics and the minimum-time bound.

Everything here works on numpy arrays over Monte-Carlo trajectories: a simulation of M
trajectories of N samples returns arrays of shape (M, N). Metrics are computed on the true
(noise-free) force: noise is a property of the measurement, not of the muscle.
"""

from dataclasses import dataclass
import math

import numpy as np

PAPER_STEPS_N = (0.040, 0.055, 0.070, 0.085, 0.100)
SETTLING_BAND_N = 0.002


def ramped_step(final_n, duration_s, period_s, rise_s=1.0, start_s=0.0, initial_n=0.0):
    """
    Return a step reference shaped with a linear rise, as in Fig. 7 ("1 s rise time").

    :return: array of N = round(duration_s / period_s) samples, N.
    """
    t = np.arange(int(round(duration_s / period_s))) * period_s
    if rise_s <= 0.0:
        frac = (t >= start_s).astype(float)
    else:
        frac = np.clip((t - start_s) / rise_s, 0.0, 1.0)
    return initial_n + (final_n - initial_n) * frac


@dataclass
class SimResult:
    """Arrays of shape (M, N): time, setpoint, true force, measured force and command."""

    t_s: np.ndarray
    setpoint_n: np.ndarray
    force_n: np.ndarray
    measured_n: np.ndarray
    u_v2: np.ndarray

    @property
    def voltage_v(self):
        return np.sqrt(np.maximum(self.u_v2, 0.0))


def simulate(model, controller, reference_n, trajectories=1, noise_n=0.0, disturbance_n=0.0,
             rng=None, initial_force_n=0.0, noise_samples_n=None, disturbance_samples_n=None):
    """
    Run ``controller`` against ``model`` in closed loop, one step per sample.

    At each sample n the controller sees the measured force ``y[n] + noise`` and the setpoint
    ``r[n]``; its command ``u[n]`` is held for one period (ZOH). Noise and disturbance follow
    :mod:`tcp_muscle_control.control.model`.

    :param reference_n: setpoints, shape (N,) shared by all trajectories or (M, N).
    :param trajectories: M, the number of Monte-Carlo trajectories run at once.
    :param rng: ``numpy.random.Generator``; pass a seeded one for repeatable results.
    :param noise_samples_n: measurement noise drawn beforehand, shape (M, N), N; replaces
        ``noise_n`` (common random numbers across controllers).
    :param disturbance_samples_n: force disturbance drawn beforehand, shape (M, N), N;
        replaces ``disturbance_n``.
    :return: :class:`SimResult`.
    """
    rng = np.random.default_rng() if rng is None else rng
    ref = np.asarray(reference_n, dtype=float)
    ref = np.broadcast_to(ref, (trajectories, ref.shape[-1]))
    m, n = ref.shape
    order = model.order
    a, b, c, d = model.a, model.b[:, 0], model.c[0], model.d[0, 0]
    x = np.tile(model.state_for_force(initial_force_n), (m, 1))
    force = np.empty((m, n))
    meas = np.empty((m, n))
    u_out = np.empty((m, n))
    controller.reset()
    gain = model.dc_gain
    for k in range(n):
        y = x @ c if order > 1 else x[:, 0] * c[0]
        if noise_samples_n is not None:
            noise = noise_samples_n[:, k]
        elif noise_n > 0.0:
            noise = rng.uniform(-0.5 * noise_n, 0.5 * noise_n, m)
        else:
            noise = 0.0
        y_meas = y + noise
        u = controller.step(ref[:, k], y_meas)
        u = np.broadcast_to(u, (m,))
        force[:, k] = y + d * u
        meas[:, k] = y_meas
        u_out[:, k] = u
        u_eff = u
        if disturbance_samples_n is not None:
            u_eff = u + disturbance_samples_n[:, k] / gain
        elif disturbance_n > 0.0:
            u_eff = u + rng.uniform(-disturbance_n, 0.0, m) / gain
        x = x @ a.T + np.outer(u_eff, b)
    t = np.arange(n) * model.period_s
    return SimResult(np.broadcast_to(t, (m, n)), np.array(ref), force, meas, u_out)


def minimum_settling_time_s(model, final_n, v_max_v, band_n=SETTLING_BAND_N,
                            initial_force_n=0.0, horizon_s=120.0):
    """
    Return the physical lower bound on settling time for a step to ``final_n``.

    The fastest any controller limited to ``v_max_v`` can bring the nominal model from rest
    at ``initial_force_n`` into the band ``final_n +- band_n`` is to apply ``V_max**2`` until
    the force enters the band. Returns ``inf`` when ``V_max`` cannot reach it.
    """
    if final_n - band_n <= initial_force_n:
        return 0.0
    x = model.state_for_force(initial_force_n)
    u = v_max_v ** 2
    steps = int(horizon_s / model.period_s)
    for k in range(steps + 1):
        y = float(model.c[0] @ x + model.d[0, 0] * u)
        if y >= final_n - band_n:
            return k * model.period_s
        x = model.a @ x + model.b[:, 0] * u
    return math.inf


def step_metrics(t_s, force_n, final_n, u_v2=None, band_n=SETTLING_BAND_N, tail_s=5.0,
                 start_s=0.0):
    """
    Step-response metrics on one trajectory (the columns of Tables 4 and 5).

    * ``rise_time_s``: 10 % to 90 % of ``final_n``;
    * ``settling_time_s``: from ``start_s`` until the force stays within ``final_n +- band_n``
      to the end of the record (``inf`` if it never does);
    * ``overshoot_n``: the largest excess over ``final_n`` (0 if none);
    * ``steady_state_error_n``: mean of ``final_n - force`` over the last ``tail_s``;
    * absolute-error statistics over the record; effort ``sum u T`` (V**2 s); voltage stats.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(force_n, dtype=float)
    period = float(t[1] - t[0]) if t.size > 1 else 1.0
    out = {}
    lo = np.nonzero(y >= 0.1 * final_n)[0]
    hi = np.nonzero(y >= 0.9 * final_n)[0]
    out['rise_time_s'] = float(t[hi[0]] - t[lo[0]]) if hi.size and lo.size else math.inf
    outside = np.nonzero(np.abs(y - final_n) > band_n)[0]
    if outside.size == 0:
        out['settling_time_s'] = 0.0
    elif outside[-1] == y.size - 1:
        out['settling_time_s'] = math.inf
    else:
        out['settling_time_s'] = float(t[outside[-1] + 1] - start_s)
    out['overshoot_n'] = float(max(np.max(y) - final_n, 0.0))
    tail = t >= t[-1] - tail_s
    out['steady_state_error_n'] = float(np.mean(final_n - y[tail]))
    out.update(error_statistics(np.full_like(y, final_n), y))
    if u_v2 is not None:
        out.update(effort_statistics(u_v2, period))
    return out


def error_statistics(setpoint_n, force_n):
    """Maximum, median, mean and standard deviation of the absolute error (Table 5), N."""
    err = np.abs(np.asarray(setpoint_n) - np.asarray(force_n))
    return {'max_abs_error_n': float(np.max(err)), 'median_abs_error_n': float(np.median(err)),
            'mean_abs_error_n': float(np.mean(err)), 'std_abs_error_n': float(np.std(err))}


def effort_statistics(u_v2, period_s):
    """Effort ``sum v**2 T`` (V**2 s) and maximum, median, mean voltage (V) of a command."""
    u = np.maximum(np.asarray(u_v2, dtype=float), 0.0)
    v = np.sqrt(u)
    return {'effort_v2_s': float(np.sum(u) * period_s), 'max_voltage_v': float(np.max(v)),
            'median_voltage_v': float(np.median(v)), 'mean_voltage_v': float(np.mean(v)),
            'std_voltage_v': float(np.std(v))}
