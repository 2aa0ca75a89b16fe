"""
Muscle thermal guard: a first-order heat estimate driven by v**2 that derates the voltage.

A TCP muscle is Joule heated, so the heat it holds follows the electrical power, which is
proportional to v**2 at a fixed resistance. The guard keeps a first-order estimate of it in
the units of its input::

    d(heat_v2)/dt = (u - heat_v2) / time_constant_s

with ``u`` the v**2 actually applied (V**2, held between updates, as the DAC holds it). In
steady state ``heat_v2`` equals the sustained v**2, so the limit reads as "the largest v**2
the muscle may hold indefinitely". Short bursts above it (TSK's Rule 3 at V_max during a
rise) pass untouched; only a sustained excess is cut.

Derating, with ``start = derate_start * limit_v2``:

* ``heat_v2 <= start``: the full ceiling, ``ceiling_v**2``, is allowed (state ``ok``).
* ``start < heat_v2 < limit_v2``: the allowance falls linearly from ``ceiling_v**2`` to
  ``limit_v2`` (state ``derating``), so the cut is gradual and does not chatter.
* ``heat_v2 >= limit_v2``: only ``limit_v2`` is allowed (state ``limited``). Then
  ``u <= heat_v2``, the estimate cannot rise, and it settles at the limit while the demand
  stays high; it falls again as soon as the demand does.
* **Hold horizon**: the allowance is also never more than holding it for ``hold`` seconds
  can take the estimate to, from where it is now, up to the limit::

      cap = heat_v2 + (limit_v2 - heat_v2) / (1 - exp(-hold / time_constant_s))

  because the guard cannot lower an output before it looks again. ``hold`` is the longer of
  ``hold_s`` (the drivers give twice their watchdog period, so a look one period late is
  covered) and the longest interval between two looks of the last ``HOLD_WINDOW_S`` during
  which the output was driven: a process held up by its machine makes the guard more careful
  for a while. The estimate itself is exact for any timing of the looks (the held input is
  integrated in closed form); with this cap, whether it passes the limit does not depend on
  the looks' timing either, as long as no interval is longer than ``hold``. With the
  defaults' long time constant the cap lies above the derating line everywhere below the
  limit; with a short one it is what bounds the approach, and the estimate settles at the
  limit from below instead of passing it. A quantised output cannot hold the estimate closer to the
  limit than the highest output at or below it (``output_gap_v2`` under the limit), so an
  estimate within that gap counts as having reached it (``limited``).
* **Hysteresis**: once the estimate has reached the limit, the guard stays ``limited`` until
  the estimate falls back to ``start``. Without it the output chattered around the limit: a
  code a little below ``limit_v2`` lets the estimate sag just below it, where the steep
  derating line (``ceiling_v**2`` down to ``limit_v2`` over the band) allowed several volts
  squared more; updated every 50-100 ms against a short time constant, that feedback is
  unstable, and the output cycled above the limit (2.07 V held against a 2 V limit).

Time is injected (``now_s`` arguments, any monotonic clock), so the guard is pure and is
tested without ROS.
"""

import collections
from dataclasses import dataclass
import math

# Derived from the thermo-electric muscle model (tcp_muscle_control.sim.thermal_plant, the
# seed's 110 mm muscle; doc/thermal_plant.md): the cold thermal time constant C / H_0, and
# H_0 R_0 theta_max, the limit that keeps the muscle at or below theta_max = 100 K above the
# ambient whatever the demand (R(theta) >= R_0 makes the muscle heat no faster than this
# estimate). test_thermal_guard checks both against the model.
GUARD_TIME_CONSTANT_S = 5.93
GUARD_LIMIT_V2 = 8.87

#: How long an interval between two looks of the guard keeps it careful, s.
HOLD_WINDOW_S = 10.0

GUARD_OK = 'ok'
GUARD_DERATING = 'derating'
GUARD_LIMITED = 'limited'
GUARD_DISABLED = 'disabled'


@dataclass(frozen=True)
class ThermalGuardParams:
    """
    Settings of one muscle's guard.

    :param time_constant_s: thermal time constant of the estimate, s (> 0).
    :param limit_v2: largest sustained v**2, V**2 (> 0).
    :param derate_start: fraction of ``limit_v2`` at which derating starts, in (0, 1].
    :param ceiling_v: hardware voltage ceiling, V; the allowance never exceeds its square.
    :param enabled: when false the guard only tracks the estimate and never derates.
    :param hold_s: the shortest time an output is assumed held before the guard looks
        again, s (> 0).
    :param output_gap_v2: how far below ``limit_v2`` the highest output at or under it lies,
        V**2 (>= 0; 0 for an output that is not quantised).
    """

    time_constant_s: float = GUARD_TIME_CONSTANT_S
    limit_v2: float = GUARD_LIMIT_V2
    derate_start: float = 0.8
    ceiling_v: float = 8.0
    enabled: bool = True
    hold_s: float = 0.1
    output_gap_v2: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.time_constant_s) and self.time_constant_s > 0.0):
            raise ValueError(f'time_constant_s must be > 0, got {self.time_constant_s!r}')
        if not (math.isfinite(self.limit_v2) and self.limit_v2 > 0.0):
            raise ValueError(f'limit_v2 must be > 0, got {self.limit_v2!r}')
        if not 0.0 < self.derate_start <= 1.0:
            raise ValueError(f'derate_start must be in (0, 1], got {self.derate_start!r}')
        if not (math.isfinite(self.ceiling_v) and self.ceiling_v >= 0.0):
            raise ValueError(f'ceiling_v must be >= 0, got {self.ceiling_v!r}')
        if not (math.isfinite(self.hold_s) and self.hold_s > 0.0):
            raise ValueError(f'hold_s must be > 0, got {self.hold_s!r}')
        if not (math.isfinite(self.output_gap_v2) and self.output_gap_v2 >= 0.0):
            raise ValueError(f'output_gap_v2 must be >= 0, got {self.output_gap_v2!r}')


class ThermalGuard:
    """
    The guard of one muscle; feed it the applied v**2 and ask it what is allowed.

    :param params: a :class:`ThermalGuardParams`.
    :param now_s: the time of creation, s; the muscle is assumed cold then.
    """

    def __init__(self, params, now_s):
        self.params = params
        self.heat_v2 = 0.0
        self._applied_v2 = 0.0
        self._limited = False
        self._last_s = float(now_s)
        # (end time, length) of driven intervals between looks, lengths decreasing: the
        # first is the longest of the last HOLD_WINDOW_S.
        self._gaps = collections.deque()

    def reconfigure(self, params):
        """Take new settings, keeping the heat estimate (the muscle does not cool on it)."""
        self.params = params
        self._update_limited()

    def _update_limited(self):
        p = self.params
        if self.heat_v2 >= p.limit_v2 - p.output_gap_v2:
            self._limited = True
        elif self.heat_v2 <= p.derate_start * p.limit_v2:
            self._limited = False

    def advance(self, now_s):
        """
        Integrate the held v**2 from the last update to ``now_s`` (exactly, for a held input).

        A clock that steps back is ignored rather than heating or cooling the estimate.
        """
        dt = float(now_s) - self._last_s
        if dt <= 0.0:
            return
        self._last_s = float(now_s)
        if self._applied_v2 > 0.0:
            gaps = self._gaps
            while gaps and gaps[-1][1] <= dt:
                gaps.pop()
            gaps.append((self._last_s, dt))
        decay = math.exp(-dt / self.params.time_constant_s)
        self.heat_v2 = self._applied_v2 + (self.heat_v2 - self._applied_v2) * decay
        self._update_limited()

    def set_applied(self, voltage_squared, now_s):
        """
        Record that ``voltage_squared`` (V**2) is applied from ``now_s`` on.

        :raises ValueError: on a negative or non-finite value.
        """
        u = float(voltage_squared)
        if not (math.isfinite(u) and u >= 0.0):
            raise ValueError(f'voltage_squared must be finite and >= 0, got {voltage_squared!r}')
        self.advance(now_s)
        self._applied_v2 = u

    @property
    def applied_v2(self):
        """The v**2 currently held, V**2."""
        return self._applied_v2

    @property
    def hold_s(self):
        """How long the guard assumes an output is held before it looks again, s."""
        gaps = self._gaps
        while gaps and gaps[0][0] < self._last_s - HOLD_WINDOW_S:
            gaps.popleft()
        return max(self.params.hold_s, gaps[0][1]) if gaps else self.params.hold_s

    def _hold_cap_v2(self):
        """Return the largest v**2 that, held for ``hold_s``, keeps the heat within the limit."""
        p = self.params
        if self.heat_v2 >= p.limit_v2:
            return p.limit_v2
        rise = -math.expm1(-self.hold_s / p.time_constant_s)
        return self.heat_v2 + (p.limit_v2 - self.heat_v2) / rise

    @property
    def heat_fraction(self):
        """The heat estimate as a fraction of the limit (1.0 = at the limit)."""
        return self.heat_v2 / self.params.limit_v2

    def allowed_v2(self):
        """Return the largest v**2 allowed now, V**2 (never above ``ceiling_v**2``)."""
        p = self.params
        ceiling_v2 = p.ceiling_v * p.ceiling_v
        if not p.enabled:
            return ceiling_v2
        start = p.derate_start * p.limit_v2
        if self._limited or self.heat_v2 >= p.limit_v2:
            allowed = p.limit_v2
        elif self.heat_v2 <= start:
            allowed = ceiling_v2
        else:
            frac = (self.heat_v2 - start) / (p.limit_v2 - start)
            allowed = ceiling_v2 + (p.limit_v2 - ceiling_v2) * frac
        if not self._limited:
            allowed = min(allowed, self._hold_cap_v2())
        # A limit above the ceiling never lifts the ceiling.
        return min(allowed, ceiling_v2)

    def allowed_v(self):
        """Return the largest voltage allowed now, V."""
        return math.sqrt(self.allowed_v2())

    @property
    def state(self):
        """``ok``, ``derating``, ``limited`` or ``disabled`` (see the module docstring)."""
        p = self.params
        if not p.enabled:
            return GUARD_DISABLED
        if self._limited or self.heat_v2 >= p.limit_v2:
            return GUARD_LIMITED
        if (self.heat_v2 > p.derate_start * p.limit_v2
                or self._hold_cap_v2() < p.ceiling_v * p.ceiling_v):
            return GUARD_DERATING
        return GUARD_OK
