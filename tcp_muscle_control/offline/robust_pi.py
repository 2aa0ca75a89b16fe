"""
Robust PI design over the Delta family of muscle models, and the family itself.

The family (section 5.1, Fig. 9) perturbs the nominal muscle as Fig. 9's Delta is defined by
``MuscleModel.perturbed`` in control.model, each factor in ``[0.75, 1.25]``:

* DC gain: ``K_DC = Delta K_0`` (B scaled, poles kept);
* pole: the time constant times Delta (``A_C -> A_C / Delta``, ``B_C`` kept), so Delta > 1 is a
  slower muscle whose DC gain grows with it, Delta < 1 a faster one.

The PI design is the MIGO rule (maximise the integral gain subject to a bound on the peak
of the sensitivity function), an H-infinity-constrained design: among all ``(k_p, k_i)``
that keep the closed loop stable and ``max_Delta ||S||_inf <= ms_max`` for every member of
the family, take the one with the largest ``k_i`` (the best rejection of the slow force
disturbance; ``1 / k_i`` is the integrated error per unit step disturbance). The controller
is the paper's: ``u = k_p e[n] + k_i h[n]`` with ``h[n] = sum_{m<n} e[m] T``, i.e.
``C(z) = k_p + k_i T / (z - 1)``.
"""

from dataclasses import dataclass
import itertools
import math

import numpy as np

DELTA_RANGE = (0.75, 1.25)
DEFAULT_MS_MAX = 1.6
# A bound on the complementary sensitivity keeps the linear loop free of resonance, hence
# of overshoot in the small-error (Rule 2) regime.
DEFAULT_MT_MAX = 1.1


def family(model, deltas=(DELTA_RANGE[0], 1.0, DELTA_RANGE[1])):
    """
    Return ``[(dc_gain_factor, pole_factor, model)]`` over the grid ``deltas x deltas``.

    The nominal model (1, 1) comes first when 1 is in ``deltas``.
    """
    pairs = sorted(itertools.product(deltas, deltas),
                   key=lambda p: (abs(p[0] - 1.0) + abs(p[1] - 1.0), p))
    return [(g, p, model.perturbed(g, p)) for g, p in pairs]


def closed_loop_matrix(model, kp, ki):
    """
    State matrix of the linear PI loop, state ``[x; h]``.

    ``x+ = A x + B (k_p (r - C x) + k_i h)``, ``h+ = h + T (r - C x)``.
    """
    n = model.order
    a, b, c, t = model.a, model.b, model.c, model.period_s
    top = np.hstack((a - kp * (b @ c), ki * b))
    bottom = np.hstack((-t * c, np.ones((1, 1))))
    return np.vstack((top, bottom)).reshape(n + 1, n + 1)


def spectral_radius(model, kp, ki):
    """Largest closed-loop pole magnitude of the linear PI loop."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(model, kp, ki)))))


def _frequency_grid(period_s, points=400):
    w = np.concatenate((np.logspace(-4, 0, points // 2) * math.pi / period_s * 0.5,
                        np.linspace(0.5, 1.0, points // 2) * math.pi / period_s))
    return np.exp(1j * w * period_s)


def plant_response(model, z):
    """``G(z) = C (zI - A)^-1 B + D`` on an array of points ``z``."""
    n = model.order
    eye = np.eye(n)
    out = np.empty(z.shape, dtype=complex)
    for i, zi in enumerate(z):
        out[i] = (model.c @ np.linalg.solve(zi * eye - model.a, model.b))[0, 0] + model.d[0, 0]
    return out


@dataclass(frozen=True)
class PiMargins:
    """Worst case over the family: peak sensitivity, peak complementary sensitivity, radius."""

    ms: float
    mt: float
    spectral_radius: float

    @property
    def stable(self):
        return self.spectral_radius < 1.0


class RobustPiProblem:
    """
    Precomputed frequency responses of a model family, for fast margin evaluation.

    :param models: the family (list of MuscleModel).
    """

    def __init__(self, models, points=400):
        self.models = list(models)
        self.period_s = self.models[0].period_s
        self.z = _frequency_grid(self.period_s, points)
        self.g = [plant_response(m, self.z) for m in self.models]

    def margins(self, kp, ki):
        """Worst-case :class:`PiMargins` of ``C(z) = k_p + k_i T / (z - 1)`` on the family."""
        c = kp + ki * self.period_s / (self.z - 1.0)
        ms = mt = rho = 0.0
        for model, g in zip(self.models, self.g):
            loop = c * g
            ms = max(ms, float(np.max(np.abs(1.0 / (1.0 + loop)))))
            mt = max(mt, float(np.max(np.abs(loop / (1.0 + loop)))))
            rho = max(rho, spectral_radius(model, kp, ki))
        return PiMargins(ms, mt, rho)

    def feasible(self, kp, ki, ms_max, mt_max=math.inf):
        m = self.margins(kp, ki)
        return m.stable and m.ms <= ms_max and m.mt <= mt_max


@dataclass(frozen=True)
class RobustPi:
    """Result of :func:`design_robust_pi`: gains (V**2/N, V**2/(N s)) and worst-case margins."""

    kp: float
    ki: float
    margins: PiMargins
    ms_max: float
    mt_max: float


def design_robust_pi(model, ms_max=DEFAULT_MS_MAX, mt_max=DEFAULT_MT_MAX,
                     deltas=(DELTA_RANGE[0], 1.0, DELTA_RANGE[1]), kp_grid=None):
    """
    MIGO design: the PI gains with the largest ``k_i`` keeping ``||S||_inf <= ms_max``.

    Stability, the sensitivity bound and ``||T||_inf <= mt_max`` are required of every
    model of :func:`family`. For each ``k_p`` of the grid the largest feasible ``k_i`` is
    found by bisection (the feasible set in ``k_i`` is an interval from 0 for these loops);
    the best pair wins.

    :param ms_max: bound on the peak sensitivity (1.4 to 2 are usual; 1.6 is 4.1 dB, a
        gain margin of at least 2.67 and a phase margin of at least 36 degrees).
    :param mt_max: bound on the peak complementary sensitivity.
    :raises ValueError: when no PI gain meets the bound.
    """
    problem = RobustPiProblem([m for _, _, m in family(model, deltas)])
    if kp_grid is None:
        # Up to the gain that puts the nominal loop pole at the origin (deadbeat P).
        kp_top = float(abs(model.a[0, 0] / (model.c @ model.b)[0, 0])) if model.order == 1 \
            else 10.0 / abs(model.dc_gain)
        kp_grid = np.linspace(0.0, 1.5 * kp_top, 61)[1:]
    best = None
    for kp in kp_grid:
        if not problem.feasible(kp, 1e-6, ms_max, mt_max):
            continue
        lo, hi = 0.0, 1.0
        while problem.feasible(kp, hi, ms_max, mt_max) and hi < 1e6:
            lo, hi = hi, hi * 2.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if problem.feasible(kp, mid, ms_max, mt_max):
                lo = mid
            else:
                hi = mid
        if lo > 0.0 and (best is None or lo > best[1]):
            best = (float(kp), lo)
    if best is None:
        raise ValueError(f'no PI gain keeps ||S|| <= {ms_max} and ||T|| <= {mt_max}')
    return RobustPi(best[0], best[1], problem.margins(*best), ms_max, mt_max)
