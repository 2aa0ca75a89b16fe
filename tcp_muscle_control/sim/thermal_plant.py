"""
A thermo-electric TCP muscle: Joule heating, a thermal mass, convective loss, force from heat.

The linear plant (:mod:`tcp_muscle_control.sim.muscle_plant`) runs the paper's Table 2 model
itself, so every controller is judged on the model it was designed from. This plant is the
physics the paper's first-order model approximates (sections 2-3), with the effects the paper
names and the linear model leaves out:

* input power ``P = V**2 / R(theta)``, with a resistance that rises with the muscle's
  temperature rise ``theta`` (K above the reference ambient at which the load cell was tared):
  ``R(theta) = R_0 (1 + alpha theta)`` (section 3: "the resistance of the muscle changes
  during the actuation, due to the change in the temperature");
* one thermal mass ``C`` with convective loss to the ambient, ``C dtheta/dt = P - H(v) (theta
  - theta_amb)``, where the air speed ``v`` across the muscle raises the loss ``H`` (section
  5.1: the disturbance "from environments such as air flow");
* force from ``theta`` through a mildly saturating curve, ``F = g_0 theta (1 - theta / (2
  theta_peak))``: it rises with heat, ever less steeply, and would peak at ``theta_peak``,
  which lies above the operating range (a muscle whose force fell with heat there is refused);
* disturbances: an ambient temperature offset ``theta_amb`` and the air speed ``v`` (a fan
  switching on is a step of ``v``; random gusts, drawn and held like the paper's disturbance,
  are the air-flow disturbance);
* the load cell's noise, as the linear plant adds it.

Constants and their sources (the seed is the paper in ``doc/``'s references, Jafarzadeh,
Gans, Tadesse, *Mechatronics*; "Table n" and "section n" refer to it):

==================================  ===========  =============================================
constant                            value        source
==================================  ===========  =============================================
``R_0``, resistance at rest          11.0 Ohm     Table 2.
precursor length                    22 cm        ``R_0`` / 0.50 Ohm/cm (section 2, Shieldex
                                                 thread resistance per length).
muscle mass                         28.6 mg      22 cm x 1.3 mg/cm (section 2, linear density).
specific heat of nylon 6,6          1670 J/kg/K  handbook value for polyamide 6,6 (the thread
                                                 is silver-plated nylon 6,6, section 2).
``C``, heat capacity                 47.8 mJ/K    mass x specific heat.
``alpha``, resistance tempco         0.0038 /K    the temperature coefficient of silver, the
                                                 conducting layer (handbook value); Yip and
                                                 Niemeyer (ICRA 2015, IEEE T-RO 33:689, 2017)
                                                 model the same silver-coated nylon thread as a
                                                 Joule-heated first-order thermal system.
``H_0``, still-air loss              8.06 mW/K    calibrated: the linearisation at 70 mN has
                                                 Table 2's time constant, 1/0.1837 s.
``g_0``, force per K at rest         3.00 mN/K    calibrated: the linearisation at 70 mN has
                                                 Table 2's DC gain, 0.02348 N/V**2.
``theta_peak``                       150 K        chosen so that the steady-state power ->
                                                 force curve is linear to about 4 % over 0-110
                                                 mN and V**2 -> force to about 8 % (section 3:
                                                 "about 5 %" and "10 %").
``theta_max``, operating ceiling     100 K        125 degC in a 25 degC room: below the
                                                 temperatures at which nylon 6,6 coiled
                                                 muscles are thermally annealed in fabrication
                                                 (Haines et al., Science 343:868, 2014; the
                                                 seed anneals electro-thermally, Table 3), far
                                                 below nylon 6,6's melting point (about
                                                 265 degC). The thermal guard's limit is
                                                 derived from it.
coil diameter, length               0.8 mm,      section 3 (the 1-ply muscle of Table 2); the
                                    110 mm       surface the air flows across.
air at 300 K: k, nu, Pr             0.0263 W/m/K, handbook (Incropera & DeWitt, Table A.4).
                                    15.9e-6
                                    m**2/s, 0.707
forced convection                   Hilpert      cross-flow over a cylinder, ``Nu = C Re**m
                                                 Pr**(1/3)`` (Incropera & DeWitt, Table 7.2),
                                                 combined with the still-air loss as ``H =
                                                 (H_0**3 + H_F**3)**(1/3)`` (the usual
                                                 exponent-3 rule for mixed convection).
==================================  ===========  =============================================

The force is the change from the tare (the 1 N pretension of the 52.5 N/m spring, section 3),
so the muscle at rest reads 0 N. :meth:`ThermalMuscleParams.calibrated` solves ``H_0`` and
``g_0`` for any first-order model (``A_C``, ``B_C``) at an operating force, so the simulator
gives every finger a thermal muscle whose linearisation is that finger's model, Deltas
included.

Integration is exact for the step's frozen resistance and loss (an exponential step), so it
is stable at any step. This module never imports rclpy.
"""

from dataclasses import dataclass, field, fields, replace
import math

import numpy as np

from tcp_muscle_control.control.model import TABLE2_A_C, TABLE2_B_C
from tcp_muscle_control.params.muscle_sim import simulated_continuous, thermal_physical
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.muscle_plant import HandPlant

# --- the seed's numbers (section 2, section 3, Table 2) and handbook values -----------------
SEED_RESISTANCE_OHM = 11.0
SEED_THREAD_OHM_PER_M = 50.0            # 0.50 Ohm/cm
SEED_THREAD_KG_PER_M = 1.3e-4           # 1.3 mg/cm
NYLON66_SPECIFIC_HEAT_J_PER_KG_K = 1670.0
SILVER_TEMPCO_PER_K = 0.0038
SEED_COIL_DIAMETER_M = 0.8e-3
SEED_MUSCLE_LENGTH_M = 0.110
SEED_SPRING_N_PER_M = 52.5
AIR_CONDUCTIVITY_W_PER_M_K = 0.0263
AIR_KINEMATIC_VISCOSITY_M2_PER_S = 15.9e-6
AIR_PRANDTL = 0.707
# Hilpert's correlation for a cylinder in cross-flow: (Re upper bound, C, m).
HILPERT = ((4.0, 0.989, 0.330), (40.0, 0.911, 0.385), (4000.0, 0.683, 0.466),
           (40000.0, 0.193, 0.618), (math.inf, 0.027, 0.805))
# The force at which the thermal muscle's linearisation equals the linear model.
OPERATING_FORCE_N = 0.070
SEED_HEAT_CAPACITY_J_PER_K = (SEED_RESISTANCE_OHM / SEED_THREAD_OHM_PER_M
                              * SEED_THREAD_KG_PER_M * NYLON66_SPECIFIC_HEAT_J_PER_KG_K)
FORCE_PEAK_K = 150.0
MAX_TEMPERATURE_RISE_K = 100.0


class ThermalParameterError(ParameterError):
    """A physically impossible thermal-plant parameter; the message names it and its range."""

    def __init__(self, name, value, expected):
        super().__init__(f"parameter '{name}': got {value!r}, expected {expected}")
        self.name = name


def forced_convection_w_per_m2_k(air_speed_m_s, diameter_m):
    """Return Hilpert's cross-flow heat-transfer coefficient over a cylinder, W/(m**2 K)."""
    v = np.maximum(np.asarray(air_speed_m_s, dtype=float), 0.0)
    re = v * diameter_m / AIR_KINEMATIC_VISCOSITY_M2_PER_S
    c = np.select([re < hi for hi, _, _ in HILPERT], [row[1] for row in HILPERT])
    m = np.select([re < hi for hi, _, _ in HILPERT], [row[2] for row in HILPERT])
    nu = c * np.power(re, m) * AIR_PRANDTL ** (1.0 / 3.0)
    return nu * AIR_CONDUCTIVITY_W_PER_M_K / diameter_m


@dataclass(frozen=True)
class ThermalMuscleParams:
    """
    One thermal muscle's constants (see the module docstring for their sources).

    :param resistance_ohm: ``R_0``, the resistance at the reference ambient, Ohm (> 0).
    :param resistance_tempco_per_k: ``alpha``, 1/K; ``R_0 (1 + alpha theta)`` must stay > 0
        over the operating range.
    :param heat_capacity_j_per_k: ``C``, J/K (> 0).
    :param loss_w_per_k: ``H_0``, the still-air convective loss, W/K (> 0).
    :param force_n_per_k: ``g_0``, the force per K at rest, N/K (> 0).
    :param force_peak_k: ``theta_peak``, K: must lie above ``max_temperature_rise_k`` so the
        force rises with heat over the whole operating range.
    :param max_temperature_rise_k: ``theta_max``, the operating ceiling, K (> 0).
    :param coil_diameter_m: the coil's outer diameter, m (> 0).
    :param length_m: the muscle's length, m (> 0).
    """

    resistance_ohm: float = SEED_RESISTANCE_OHM
    resistance_tempco_per_k: float = SILVER_TEMPCO_PER_K
    heat_capacity_j_per_k: float = SEED_HEAT_CAPACITY_J_PER_K
    loss_w_per_k: float = 0.0
    force_n_per_k: float = 0.0
    force_peak_k: float = FORCE_PEAK_K
    max_temperature_rise_k: float = MAX_TEMPERATURE_RISE_K
    coil_diameter_m: float = SEED_COIL_DIAMETER_M
    length_m: float = SEED_MUSCLE_LENGTH_M
    names: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        self.check()

    def _name(self, attr):
        return self.names.get(attr, attr)

    def check(self):
        """
        Refuse a physically impossible muscle.

        :raises ThermalParameterError: naming the parameter and its range.
        """
        positive = ('resistance_ohm', 'heat_capacity_j_per_k', 'loss_w_per_k',
                    'force_n_per_k', 'max_temperature_rise_k', 'coil_diameter_m', 'length_m')
        for attr in positive:
            value = getattr(self, attr)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ThermalParameterError(self._name(attr), value, '> 0 (finite)')
        alpha = self.resistance_tempco_per_k
        lo = -1.0 / self.max_temperature_rise_k
        if not (math.isfinite(alpha) and alpha > lo):
            raise ThermalParameterError(
                self._name('resistance_tempco_per_k'), alpha,
                f'> {lo:.6g} /K (the resistance must stay positive up to '
                f'{self._name("max_temperature_rise_k")} = {self.max_temperature_rise_k:g} K)')
        peak = self.force_peak_k
        if not (math.isfinite(peak) and peak > self.max_temperature_rise_k):
            raise ThermalParameterError(
                self._name('force_peak_k'), self.force_peak_k,
                f'> {self._name("max_temperature_rise_k")} = {self.max_temperature_rise_k:g} K '
                '(above it the force would fall with heat inside the operating range)')

    # --- physics -----------------------------------------------------------------------------
    @property
    def surface_m2(self):
        """The coil's outer surface the air flows across, m**2."""
        return math.pi * self.coil_diameter_m * self.length_m

    def resistance(self, theta_k):
        """``R(theta)``, Ohm."""
        return self.resistance_ohm * (1.0 + self.resistance_tempco_per_k * theta_k)

    def loss(self, air_speed_m_s=0.0):
        """Return the convective loss ``H(v)`` at air speed ``v``, W/K."""
        if np.all(np.asarray(air_speed_m_s) <= 0.0):
            return self.loss_w_per_k
        forced = self.surface_m2 * forced_convection_w_per_m2_k(
            air_speed_m_s, self.coil_diameter_m)
        return np.cbrt(self.loss_w_per_k ** 3 + forced ** 3)

    def force(self, theta_k):
        """Return the force above the tare at temperature rise ``theta``, N."""
        theta = np.asarray(theta_k, dtype=float)
        return self.force_n_per_k * theta * (1.0 - theta / (2.0 * self.force_peak_k))

    def force_slope(self, theta_k):
        """``dF/dtheta``, N/K."""
        return self.force_n_per_k * (1.0 - np.asarray(theta_k, dtype=float) / self.force_peak_k)

    def theta_for_force(self, force_n):
        """Return the temperature rise holding ``force_n`` (on the rising branch), K."""
        f = np.asarray(force_n, dtype=float)
        tp, g = self.force_peak_k, self.force_n_per_k
        disc = np.maximum(1.0 - 2.0 * f / (g * tp), 0.0)
        return tp * (1.0 - np.sqrt(disc))

    def steady_theta(self, u_v2, air_speed_m_s=0.0, ambient_k=0.0):
        """Return the steady temperature rise under a held ``V**2``, K (the heat balance)."""
        u = np.asarray(u_v2, dtype=float)
        h = self.loss(air_speed_m_s)
        r0, alpha = self.resistance_ohm, self.resistance_tempco_per_k
        # u / (R0 (1 + alpha theta)) = h (theta - amb): alpha h theta^2 + h (1 - alpha amb)
        # theta - h amb - u / R0 = 0.
        a = alpha * h
        b = h * (1.0 - alpha * ambient_k)
        c = -h * ambient_k - u / r0
        if abs(alpha) < 1e-12:
            return -c / b
        return (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)

    def steady_force(self, u_v2, air_speed_m_s=0.0, ambient_k=0.0):
        """Return the steady force under a held ``V**2``, N."""
        return self.force(self.steady_theta(u_v2, air_speed_m_s, ambient_k))

    def steady_v2_for_force(self, force_n, air_speed_m_s=0.0, ambient_k=0.0):
        """Return the held ``V**2`` at which the muscle settles at ``force_n``, V**2."""
        theta = self.theta_for_force(force_n)
        return self.loss(air_speed_m_s) * (theta - ambient_k) * self.resistance(theta)

    def linearised(self, force_n=OPERATING_FORCE_N):
        """
        Return ``(A_C, B_C)`` of the first-order model ``V**2 -> force`` about ``force_n``.

        The small-signal model in still air at the reference ambient: pole
        ``-(H_0 + P alpha R_0 / R) / C`` and input gain ``g(theta) / (C R(theta))``.
        """
        theta = float(self.theta_for_force(force_n))
        h = float(self.loss(0.0))
        r = float(self.resistance(theta))
        power = h * theta
        a_c = -(h + power * self.resistance_tempco_per_k * self.resistance_ohm / r) \
            / self.heat_capacity_j_per_k
        b_c = float(self.force_slope(theta)) / (self.heat_capacity_j_per_k * r)
        return a_c, b_c

    @property
    def time_constant_s(self):
        """The cold muscle's thermal time constant ``C / H_0``, s (the slowest it gets)."""
        return self.heat_capacity_j_per_k / self.loss_w_per_k

    def guard_limit_v2(self):
        """
        Return the thermal guard's sustained ``V**2`` limit derived from ``theta_max``, V**2.

        ``H_0 R_0 theta_max``: a first-order estimate of ``V**2`` with time constant ``C / H_0``
        held at or below it keeps the muscle at or below ``theta_max`` at all times, because
        ``R(theta) >= R_0`` makes the muscle heat no faster than a muscle of constant ``R_0``
        whose temperature is exactly that estimate over ``H_0 R_0`` (a comparison of the two
        first-order equations). See ``doc/safety.md``.
        """
        return self.loss_w_per_k * self.resistance_ohm * self.max_temperature_rise_k

    @classmethod
    def calibrated(cls, a_c=TABLE2_A_C, b_c=TABLE2_B_C, force_n=OPERATING_FORCE_N, **physical):
        """
        Return the muscle whose linearisation about ``force_n`` is ``(a_c, b_c)``.

        ``H_0`` and ``g_0`` are solved; the other constants are ``physical`` (defaults: the
        seed's). The linearisation's time constant ``-1/a_c`` and DC gain ``-b_c/a_c`` are
        matched exactly.

        :raises ThermalParameterError: when no physical muscle has that linearisation (an
            unstable or non-positive model) or ``physical`` is impossible.
        """
        names = physical.get('names', {})
        if not (math.isfinite(a_c) and a_c < 0.0):
            raise ThermalParameterError(names.get('a_c', 'model.a_c'), a_c,
                                        '< 0 (a stable muscle)')
        if not (math.isfinite(b_c) and b_c > 0.0):
            raise ThermalParameterError(names.get('b_c', 'model.b_c'), b_c,
                                        '> 0 (force rises with heat)')
        base = cls(loss_w_per_k=1.0, force_n_per_k=1.0, **physical)
        tau = -1.0 / a_c
        gain = -b_c / a_c
        c, r0, alpha, tp = (base.heat_capacity_j_per_k, base.resistance_ohm,
                            base.resistance_tempco_per_k, base.force_peak_k)

        def solve(theta):
            # H_0 from the time constant, g_0 from the force, then the DC-gain mismatch.
            h = c / (tau * (1.0 + alpha * theta / (1.0 + alpha * theta)))
            g = force_n / (theta * (1.0 - theta / (2.0 * tp)))
            dc = g * (1.0 - theta / tp) / (r0 * h * (1.0 + 2.0 * alpha * theta))
            return h, g, dc - gain

        # The mismatch falls monotonically from +inf (theta -> 0) to -gain (theta -> tp).
        lo, hi = 1e-9 * tp, tp * (1.0 - 1e-12)
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if solve(mid)[2] > 0.0:
                lo = mid
            else:
                hi = mid
        h, g, _ = solve(0.5 * (lo + hi))
        return replace(base, loss_w_per_k=h, force_n_per_k=g)

    def values(self):
        """Return the constants as a ``{name: value}`` dict (for docs and reports)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != 'names'}


class ThermalMuscle:
    """
    The state of one or many (vectorised) thermal muscles: temperature rise ``theta``, K.

    :param params: :class:`ThermalMuscleParams`.
    :param shape: ``()`` for one muscle, ``(M,)`` for M muscles stepped at once (the bench).
    """

    def __init__(self, params, shape=()):
        self.params = params
        self.theta = np.zeros(shape)
        # (params, air speed, loss) of the last scalar air speed: the air changes only at a
        # gust's draw or the fan's switch, while the loss is asked for at every step.
        self._loss_memo = None

    def reset(self, force_n=0.0, air_speed_m_s=0.0, ambient_k=0.0):
        """Put the muscle(s) at the steady state that holds ``force_n`` (0: at rest)."""
        p = self.params
        if np.all(np.asarray(force_n) == 0.0):
            self.theta = np.zeros_like(self.theta) + ambient_k
        else:
            self.theta = np.zeros_like(self.theta) + p.theta_for_force(force_n)

    def step(self, u_v2, dt_s, air_speed_m_s=0.0, ambient_k=0.0):
        """
        Hold ``V**2`` (V**2; scalar or one per muscle) for ``dt_s`` and advance.

        Exact for the resistance and loss frozen at the step's start: ``theta`` relaxes to
        ``theta_amb + P / H`` with time constant ``C / H``.
        """
        self.theta = self.theta_after(u_v2, dt_s, air_speed_m_s, ambient_k)
        return self.theta

    def theta_after(self, u_v2, dt_s, air_speed_m_s=0.0, ambient_k=0.0):
        """Return the temperature rise :meth:`step` would reach, K; the state is unchanged."""
        p = self.params
        u = np.maximum(np.asarray(u_v2, dtype=float), 0.0)
        h = self._loss(air_speed_m_s)
        power = u / p.resistance(self.theta)
        target = ambient_k + power / h
        return target + (self.theta - target) * np.exp(-h * dt_s / p.heat_capacity_j_per_k)

    def _loss(self, air_speed_m_s):
        if not isinstance(air_speed_m_s, float):
            return self.params.loss(air_speed_m_s)
        memo = self._loss_memo
        if memo is None or memo[0] is not self.params or memo[1] != air_speed_m_s:
            memo = self._loss_memo = (self.params, air_speed_m_s,
                                      self.params.loss(air_speed_m_s))
        return memo[2]

    @property
    def force_n(self):
        """The force above the tare now, N."""
        return self.params.force(self.theta)

    @property
    def resistance_ohm(self):
        """The resistance now, Ohm."""
        return self.params.resistance(self.theta)


@dataclass
class ThermalDisturbance:
    """
    The air and the room around the hand's muscles: what the thermal plant is disturbed by.

    :param fan_air_speed_m_s: the steady air speed across the muscles, m/s (a fan switched on).
    :param gust_air_speed_m_s: the largest random gust, m/s: each draw is uniform on
        ``[0, gust]`` and held ``disturbance_hold_s`` (the air-flow disturbance; 0: off).
    :param ambient_k: the ambient's offset from the reference ambient of the tare, K.
    """

    fan_air_speed_m_s: float = 0.0
    gust_air_speed_m_s: float = 0.0
    ambient_k: float = 0.0


# The gust that makes the thermal plant's mean force loss at 70 mN about the paper's mean
# disturbance (-25 mN of 50 mN uniform): see test_thermal_plant.
PAPER_GUST_AIR_SPEED_M_S = 0.15


class ThermalHandPlant(HandPlant):
    """
    :class:`~tcp_muscle_control.sim.muscle_plant.HandPlant` with thermal muscles.

    Same stepping interface (``step``, ``true_force``, ``measured_force``, ``reset``), same
    amplifier, supply rail, PWM drive and load-cell noise. The disturbance is the air: with
    ``disturbance_n > 0`` a random gust up to ``air.gust_air_speed_m_s`` is drawn per finger
    every ``disturbance_hold_s`` (``disturbance_n`` itself only switches it on); a fan and the
    ambient are ``air``'s other fields, changeable at any time.

    :param thermal: ``{finger: ThermalMuscleParams}``; default: each finger's muscle
        calibrated to its ``(a_c, b_c)`` at 70 mN.
    :param air: :class:`ThermalDisturbance`.
    """

    def __init__(self, fingers, step_s, thermal=None, air=None, **kwargs):
        super().__init__(fingers, step_s, **kwargs)
        if thermal is None:
            thermal = {f: ThermalMuscleParams.calibrated(p.a_c, p.b_c)
                       for f, p in self.fingers.items()}
        self.air = air if air is not None else ThermalDisturbance()
        self.muscles = {f: ThermalMuscle(thermal[f]) for f in self.fingers}
        self.gust = {f: 0.0 for f in self.fingers}

    def set_thermal(self, thermal):
        """Swap the muscles' constants, keeping their temperatures."""
        for finger, params in thermal.items():
            self.muscles[finger].params = params

    def reset(self):
        """Put every muscle at rest at the ambient."""
        super().reset()
        for muscle in self.muscles.values():
            muscle.reset(ambient_k=self.air.ambient_k)

    def step(self, dac_volts, pwm_duties=None):
        """Hold the DAC voltages (or PWM duties) for one step and advance every muscle."""
        self._step(dac_volts, pwm_duties, self.step_s)

    def advance(self, dt_s, dac_volts, pwm_duties=None):
        """
        Hold the DAC voltages (or PWM duties) for ``dt_s`` and advance every muscle.

        The thermal muscle is not linear, so there is no exact step over a long interval: the
        interval is cut into equal sub-steps no longer than ``step_s`` (a call every sample
        of the composed hand's control loop is a few sub-steps).

        :param dt_s: the interval, s (nothing happens for ``dt_s <= 0``).
        """
        if not dt_s > 0.0:
            return
        count = max(1, math.ceil(dt_s / self.step_s - 1e-9))
        for _ in range(count):
            self._step(dac_volts, pwm_duties, dt_s / count)
        self.time_s += dt_s

    def _gusting(self):
        return self.disturbance_n > 0.0 and self.air.gust_air_speed_m_s > 0.0

    def _air_speed_m_s(self, finger):
        """Return the air speed at ``finger``'s muscle now: the fan's, and its gust if gusting."""
        return self.air.fan_air_speed_m_s + (self.gust[finger] if self._gusting() else 0.0)

    def _step(self, dac_volts, pwm_duties, h_s):
        if self._gusting() and self.steps % self.hold_steps == 0:
            for finger in self.fingers:
                self.gust[finger] = self.rng.uniform(0.0, self.air.gust_air_speed_m_s)
        for finger, plant in self.fingers.items():
            v = self._input_volts(finger, plant, dac_volts, pwm_duties)
            self.muscles[finger].step(v * v, h_s, self._air_speed_m_s(finger),
                                      self.air.ambient_k)
        self.steps += 1

    def true_force(self, finger):
        """Return the noise-free force of ``finger`` (with its external force), N."""
        return float(self.muscles[finger].force_n) + self.external_force_n.get(finger, 0.0)

    def force_slopes(self, dt_s, dac_volts, pwm_duties=None):
        """Return ``{finger: N/s}`` over the next ``dt_s``, inputs held (state unchanged)."""
        slopes = {}
        for finger, plant in self.fingers.items():
            muscle = self.muscles[finger]
            v = self._input_volts(finger, plant, dac_volts, pwm_duties)
            # The muscle's own step, without a muscle object to step: only its temperature.
            theta = muscle.theta_after(v * v, dt_s, self._air_speed_m_s(finger),
                                       self.air.ambient_k)
            force = muscle.params.force
            slopes[finger] = float(force(theta) - force(muscle.theta)) / dt_s
        return slopes

    def temperature_rise_k(self, finger):
        """Return ``finger``'s muscle temperature above the reference ambient, K."""
        return float(self.muscles[finger].theta)


def thermal_muscles(values, fingers):
    """
    Return ``{finger: ThermalMuscleParams}`` from ``muscle_sim``'s parameter values.

    Each finger's muscle is calibrated to its model with its Deltas
    (:func:`~tcp_muscle_control.params.muscle_sim.simulated_continuous`).

    :raises ThermalParameterError: naming the ``thermal.*`` parameter and its range.
    """
    physical = thermal_physical(values)
    names = {key: f'thermal.{key}' for key in physical}
    out = {}
    for finger in fingers:
        a_c, b_c = simulated_continuous(values, finger)
        out[finger] = ThermalMuscleParams.calibrated(
            a_c, b_c, names={**names, 'a_c': f'{finger}.model.a_c',
                             'b_c': f'{finger}.model.b_c'}, **physical)
    return out


def thermal_air(values):
    """Return the :class:`ThermalDisturbance` of ``muscle_sim``'s ``thermal.*`` values."""
    return ThermalDisturbance(values['thermal.fan_air_speed_m_s'],
                              values['thermal.gust_air_speed_m_s'],
                              values['thermal.ambient_offset_k'])
