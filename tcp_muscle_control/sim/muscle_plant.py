"""
The simulated hand the emulated chips are wired to: DAC volts -> amplifier -> muscle -> force.

Per finger: the DAC channel's output voltage (from the sim bus) goes through the physical
amplifier, ``muscle V = min(supply_v, max(0, gain * dac V + offset_v))``, the muscle sees
``u = v**2``; or, with ``drive = 'pwm'`` (the PCA9685 and a low-side MOSFET), the muscle sees
the mean power of its PWM output, ``u = duty * supply_v**2``. In both cases its force
follows the core model (:mod:`tcp_muscle_control.control.model`) discretised exactly (ZOH) at
the simulator's own step, independent of the drivers' rates.

Noise and disturbance are the paper's, as :mod:`tcp_muscle_control.control.model` defines them:

* measurement noise, uniform on ``[-noise_n / 2, +noise_n / 2]``, drawn afresh every step
  and added to the force the load cell sees (never to the state), so a sample taken at any
  moment carries one draw of it;
* the force disturbance ``d``, uniform on ``[-disturbance_n, 0]``, entering through the input
  path scaled to force (``u + d / K_DC``); it is drawn once per ``disturbance_hold_s`` (the
  control period T by default, as the paper draws one per sample) and held in between, so
  refining the simulator's step does not average it away.

Two ways to advance it: :meth:`HandPlant.step`, one fixed step of ``step_s`` (the simulator
process's timer), and :meth:`HandPlant.advance`, exactly over any interval: each muscle is
linear and first order, and its input is constant between two writes of the chips, so
``x <- e^(A_C h) x + (e^(A_C h) - 1) / A_C * B_C * u`` is exact for any ``h`` (the composed
hand advances it when the load cells are read and before each DAC word). Both hold one
disturbance draw for ``hold_steps * step_s`` of simulated time.

This module never imports rclpy.
"""

from dataclasses import dataclass
import math

import numpy as np

from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration


@dataclass(frozen=True)
class FingerPlant:
    """One finger's simulated hardware: DAC channel, amplifier, PWM output, muscle model."""

    channel: int
    amplifier: AmplifierCalibration
    a_c: float
    b_c: float
    pwm_channel: int = 0


class HandPlant:
    """
    Five (or any number of) simulated muscles stepped together.

    :param fingers: ``{finger: FingerPlant}``.
    :param step_s: simulator step, s; each model is discretised at it.
    :param supply_v: the power supply rail, V: the muscle never sees more.
    :param noise_n: peak-to-peak uniform measurement noise, N (0: off).
    :param disturbance_n: magnitude of the uniform force disturbance on ``[-d, 0]``, N.
    :param disturbance_hold_s: how long one disturbance draw is held, s.
    :param rng: ``numpy.random.Generator`` (seeded by the caller for repeatable runs).
    :param drive: ``dac`` (the muscles see the DAC channels through the amplifiers) or
        ``pwm`` (the muscles see the mean power of their PCA9685 outputs).
    """

    def __init__(self, fingers, step_s, supply_v=12.0, noise_n=0.0, disturbance_n=0.0,
                 disturbance_hold_s=0.2, rng=None, drive='dac'):
        if drive not in ('dac', 'pwm'):
            raise ValueError(f'drive must be dac or pwm, got {drive!r}')
        self.drive = drive
        self.external_force_n = {f: 0.0 for f in fingers}
        if not step_s > 0.0:
            raise ValueError(f'step_s must be > 0, got {step_s!r}')
        self.fingers = dict(fingers)
        self.step_s = float(step_s)
        self.supply_v = float(supply_v)
        self.noise_n = float(noise_n)
        self.disturbance_n = float(disturbance_n)
        self.hold_steps = max(1, int(round(disturbance_hold_s / step_s)))
        self.rng = rng if rng is not None else np.random.default_rng()
        self.models = {f: MuscleModel.from_continuous(p.a_c, p.b_c, 1.0, 0.0, self.step_s)
                       for f, p in self.fingers.items()}
        self.steps = 0
        #: Simulated time advanced by :meth:`advance`, s.
        self.time_s = 0.0
        self._draw_s = 0.0
        self.x = {f: np.zeros(m.order) for f, m in self.models.items()}
        self.disturbance = {f: 0.0 for f in self.fingers}
        self.muscle_v = {f: 0.0 for f in self.fingers}

    def reset(self):
        """Put every muscle at rest at zero force."""
        for finger, model in self.models.items():
            self.x[finger] = np.zeros(model.order)
            self.muscle_v[finger] = 0.0
        self.steps = 0

    def muscle_volts(self, finger, dac_v):
        """Return the voltage across ``finger``'s muscle for a DAC output voltage, V."""
        v = self.fingers[finger].amplifier.muscle_volts(dac_v)
        return min(v, self.supply_v) if math.isfinite(v) else 0.0

    def step(self, dac_volts, pwm_duties=None):
        """
        Hold the DAC voltages (or PWM duties) for one step and advance every muscle.

        :param dac_volts: sequence of the eight DAC channel voltages, V (drive ``dac``).
        :param pwm_duties: sequence of the sixteen PWM duties, 0..1 (drive ``pwm``).
        """
        if self.disturbance_n > 0.0 and self.steps % self.hold_steps == 0:
            for finger in self.fingers:
                self.disturbance[finger] = self.rng.uniform(-self.disturbance_n, 0.0)
        for finger, plant in self.fingers.items():
            v = self._input_volts(finger, plant, dac_volts, pwm_duties)
            model = self.models[finger]
            u = v * v + self.disturbance[finger] / model.dc_gain
            self.x[finger] = model.a @ self.x[finger] + model.b[:, 0] * u
        self.steps += 1

    def _input_volts(self, finger, plant, dac_volts, pwm_duties):
        if self.drive == 'pwm':
            duty = min(max(float(pwm_duties[plant.pwm_channel]), 0.0), 1.0)
            v = self.supply_v * math.sqrt(duty)
        else:
            v = self.muscle_volts(finger, dac_volts[plant.channel])
        self.muscle_v[finger] = v
        return v

    def advance(self, dt_s, dac_volts, pwm_duties=None):
        """
        Hold the DAC voltages (or PWM duties) for ``dt_s`` and advance every muscle exactly.

        :param dt_s: the interval, s (nothing happens for ``dt_s <= 0``).
        :param dac_volts: sequence of the eight DAC channel voltages, V (drive ``dac``).
        :param pwm_duties: sequence of the sixteen PWM duties, 0..1 (drive ``pwm``).
        """
        if not dt_s > 0.0:
            return
        volts = {f: self._input_volts(f, p, dac_volts, pwm_duties)
                 for f, p in self.fingers.items()}
        hold_s = self.hold_steps * self.step_s
        end_s = self.time_s + dt_s
        while self.time_s < end_s:
            stop_s = end_s
            if self.disturbance_n > 0.0:
                if self.time_s >= self._draw_s:
                    for finger in self.fingers:
                        self.disturbance[finger] = self.rng.uniform(-self.disturbance_n, 0.0)
                    while self._draw_s <= self.time_s:
                        self._draw_s += hold_s
                stop_s = min(end_s, self._draw_s)
            h = stop_s - self.time_s
            for finger, plant in self.fingers.items():
                a_c, b_c = plant.a_c, plant.b_c
                phi = math.exp(a_c * h)
                # The DC gain of the muscle is -B_C / A_C: the disturbance scaled to force.
                u = volts[finger] ** 2 - self.disturbance[finger] * a_c / b_c
                x = self.x[finger]
                x[0] = phi * x[0] + (phi - 1.0) / a_c * b_c * u
            self.time_s = stop_s

    def true_force(self, finger):
        """Return the noise-free force of ``finger`` (with its external force), N."""
        return (float(self.models[finger].c[0] @ self.x[finger])
                + self.external_force_n.get(finger, 0.0))

    def force_slopes(self, dt_s, dac_volts, pwm_duties=None):
        """
        Return ``{finger: N/s}``: the mean rate of change of the force over the next ``dt_s``.

        With the inputs and the disturbance held, as :meth:`advance` would take them; the
        state is not changed.
        """
        slopes = {}
        for finger, plant in self.fingers.items():
            a_c, b_c = plant.a_c, plant.b_c
            v = self._input_volts(finger, plant, dac_volts, pwm_duties)
            u = v * v - self.disturbance[finger] * a_c / b_c
            phi = math.exp(a_c * dt_s)
            x = self.x[finger][0]
            step = (phi - 1.0) * x + (phi - 1.0) / a_c * b_c * u
            slopes[finger] = float(self.models[finger].c[0, 0]) * step / dt_s
        return slopes

    def measured_force(self, finger):
        """Return the force the load cell sees now: true force plus one noise draw, N."""
        force = self.true_force(finger)
        if self.noise_n > 0.0:
            force += self.rng.uniform(-0.5 * self.noise_n, 0.5 * self.noise_n)
        return force
