"""
``<ns>/muscle_sim``: the five simulated muscles between the emulated DAC and load cells.

Every ``step_period_s`` it reads the eight DAC channel voltages the TLV5628 emulator wrote to
the sim bus (or, with ``muscle_driver`` ``pwm``, the sixteen duties of the PCA9685 emulator)
and the time of each update, advances :class:`~tcp_muscle_control.sim.muscle_plant.HandPlant`
(amplifier, supply rail, Table 2 muscle, the paper's noise and disturbance when enabled;
with ``plant`` ``thermal``, :class:`~tcp_muscle_control.sim.thermal_plant.ThermalHandPlant`)
exactly to now, each update applied from the moment it was written, writes each finger's
force for the HX711 emulator, and beats the bus heartbeat. It talks to the drivers only
through the bus, so they run unchanged.

In the composed ``hand`` (``on_demand``) it has no step timer: the hand's control loop
calls :meth:`MuscleSim.advance` when the load cells are read and before each DAC word of the
direct path, and the plant is advanced exactly over the interval since the last call
(:meth:`~tcp_muscle_control.sim.muscle_plant.HandPlant.advance`), so the simulator costs
nothing between samples; writes from elsewhere (an e-stop, the watchdog's zero, commands of
other publishers) take effect in the simulation from the moment they were written.

Optionally publishes the noise-free force on ``<ns>/<finger>/true_force``
(std_msgs/Float64, N, reliable KEEP_LAST 10) every ``true_force_period_s``. See
``doc/simulation.md``.
"""

import threading
import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.nodes.common import resolve_sim_bus, run, sim_bus_default
from tcp_muscle_control.nodes.parameters import declare_parameters, ParameterBinding
from tcp_muscle_control.params.muscle_sim import (check_muscle_sim_values, finger_specs,
                                                  MUSCLE_SIM_PARAMS, simulated_continuous)
from tcp_muscle_control.sim.muscle_plant import FingerPlant, HandPlant
from tcp_muscle_control.sim.sim_bus import N_CHANNELS, SimBus
from tcp_muscle_control.sim.thermal_plant import thermal_air, thermal_muscles, ThermalHandPlant

# Steps the simulator will replay at most in one tick after a stall, so a suspended
# process does not spend seconds catching up; the rest of the gap is dropped.
MAX_CATCH_UP_STEPS = 200


class MuscleSim(Node):
    """The muscle simulator node."""

    def __init__(self, on_demand=False, **kwargs):
        """
        Build the simulator.

        :param on_demand: no timers: the owner calls :meth:`advance` (and
            :meth:`publish_true_force` every ``true_force_period_s``).
        :param kwargs: passed to ``rclpy.node.Node``.
        """
        kwargs.setdefault('namespace', '/hand')
        super().__init__('muscle_sim', **kwargs)
        # advance() comes from the control loop and from parameter changes.
        self._lock = threading.Lock()
        values = resolve_sim_bus(self, declare_parameters(self, MUSCLE_SIM_PARAMS,
                                                          sim_bus_default(self)))
        specs = list(MUSCLE_SIM_PARAMS)
        for finger in FINGERS:
            fspecs = finger_specs(finger, values)
            values.update(declare_parameters(self, fspecs))
            specs.extend(fspecs)
        check_muscle_sim_values(values, self.get_fully_qualified_name())
        self.values = values
        fingers = {f: self._finger_plant(values, f) for f in FINGERS}
        kwargs = dict(rng=np.random.default_rng(values['seed']), drive=values['muscle_driver'])
        if values['plant'] == 'thermal':
            self.plant = ThermalHandPlant(fingers, values['step_period_s'],
                                          thermal=thermal_muscles(values, FINGERS),
                                          air=thermal_air(values), **kwargs)
        else:
            self.plant = HandPlant(fingers, values['step_period_s'], **kwargs)
        self._apply(values)
        self.bus = SimBus(values['sim_bus'])
        for finger in FINGERS:
            self.bus.set_force(finger, 0.0)
        self.parameters = ParameterBinding(
            self, specs, values, check=lambda candidate, _: check_muscle_sim_values(candidate),
            apply=lambda changes, candidate, _: self._on_change(set(changes), candidate))
        self._advanced_s = time.monotonic()
        # The outputs the plant holds since _advanced_s (see _advance_to).
        self._held = self._outputs()[0]
        self._no_volts = [0.0] * N_CHANNELS
        self._forces_due = False
        self.on_demand = bool(on_demand)
        self._pubs = {}
        if values['publish_true_force']:
            self._pubs = {f: self.create_publisher(Float64, f'{f}/true_force', 10)
                          for f in FINGERS}
            if not self.on_demand:
                self.create_timer(values['true_force_period_s'], self._publish_true_force)
        if not self.on_demand:
            self.create_timer(values['step_period_s'], self._tick)
        self.get_logger().info(
            f'simulating 5 muscles at {values["step_period_s"]:g} s steps on sim bus '
            f'{values["sim_bus"]!r} ({values["plant"]} plant, '
            f'noise {"on" if values["noise_enabled"] else "off"}, '
            f'disturbance {"on" if values["disturbance_enabled"] else "off"})')

    @staticmethod
    def _finger_plant(values, f):
        return FingerPlant(values[f'{f}.channel'],
                           AmplifierCalibration(values[f'{f}.amplifier_gain'],
                                                values[f'{f}.amplifier_offset_v']),
                           *simulated_continuous(values, f), values[f'{f}.pwm_channel'])

    def _apply(self, values):
        plant = self.plant
        plant.external_force_n = {f: values[f'{f}.external_force_n'] for f in FINGERS}
        plant.noise_n = values['noise_n'] if values['noise_enabled'] else 0.0
        plant.disturbance_n = values['disturbance_n'] if values['disturbance_enabled'] else 0.0
        if plant.disturbance_n == 0.0:
            plant.disturbance = {f: 0.0 for f in FINGERS}
        plant.hold_steps = max(1, int(round(values['sample_period_s'] / plant.step_s)))
        plant.supply_v = values['supply_v']
        rebuilt = {}
        for finger in FINGERS:
            rebuilt[finger] = self._finger_plant(values, finger)
        # A model change keeps the state (the force), as a muscle swapped mid-run would not,
        # but it is the least surprising choice for tuning a running simulation.
        if any((rebuilt[f].a_c, rebuilt[f].b_c) != (plant.fingers[f].a_c, plant.fingers[f].b_c)
               for f in FINGERS):
            fresh = HandPlant(rebuilt, plant.step_s)
            plant.models = fresh.models
            if isinstance(plant, ThermalHandPlant):
                plant.set_thermal(thermal_muscles(values, FINGERS))
        plant.fingers = rebuilt
        if isinstance(plant, ThermalHandPlant):
            plant.air = thermal_air(values)

    def _on_change(self, changed, values):
        if self.on_demand:
            # The old values hold up to now.
            self.advance()
        with self._lock:
            self.values = values
            self._apply(values)
        self.get_logger().info('parameters changed: ' + ', '.join(sorted(changed)))

    def _tick(self):
        with self._lock:
            now = time.monotonic()
            behind = now - self._advanced_s - MAX_CATCH_UP_STEPS * self.plant.step_s
            if behind > 0.0:
                # Drop the part of the gap we will not replay: sim time slips, the loop
                # stays live.
                self._advanced_s += behind
            self._advance_to(now)
            self._write_forces(now)
            self.bus.beat(now)

    def _write_forces(self, now):
        """
        Write the forces at ``now`` and where the held inputs take them over one step.

        On demand the load cells are read right after the advance, so no slope is written.
        """
        span = 0.0 if self.on_demand else self.plant.step_s
        slopes = dict.fromkeys(FINGERS, 0.0)
        if span and self.plant.drive == 'pwm':
            slopes = self.plant.force_slopes(span, self._no_volts, self._held)
        elif span:
            slopes = self.plant.force_slopes(span, self._held)
        for finger in FINGERS:
            self.bus.set_force(finger, self.plant.measured_force(finger),
                               self.plant.true_force(finger), slopes[finger], span, now)
        self._forces_due = False

    def _outputs(self):
        """Return the chip outputs on the bus and the times they were written."""
        if self.plant.drive == 'pwm':
            return self.bus.pwm_duties(), self.bus.pwm_write_times()
        return self.bus.dac_voltages(), self.bus.dac_write_times()

    def _hold(self, dt_s, outputs):
        if self.plant.drive == 'pwm':
            self.plant.advance(dt_s, self._no_volts, outputs)
        else:
            self.plant.advance(dt_s, outputs)

    def _advance_to(self, now):
        """
        Advance the plant to ``now``, each output update applied from the time it was written.

        Between two calls an output is taken as held at the value the last call left, up to
        the ``written_s`` the chip's emulator stamped on its update (two updates of one
        output between calls: the last one, from its time). Called with the lock held.
        """
        values, times = self._outputs()
        held = self._held
        since = self._advanced_s
        for t in sorted({t for t in times if since < t < now}):
            self._hold(t - since, held)
            since = t
            held = [v if w <= t else h for v, w, h in zip(values, times, held)]
        self._hold(now - since, values)
        self._held = list(values)
        self._advanced_s = now

    def advance(self, now_s=None, forces=True):
        """
        Advance the plant exactly to ``now_s`` (default: now) and write the forces (on demand).

        The DAC voltages (or PWM duties) on the bus are taken as held since the last call.

        :param forces: write the load cells' forces to the bus (False: just before a DAC
            word, when the next read writes them).
        """
        with self._lock:
            now = time.monotonic() if now_s is None else float(now_s)
            bus = self.bus
            if bus is None:
                return
            if now > self._advanced_s:
                self._advance_to(now)
                self._forces_due = True
                bus.beat(now)
            if forces and self._forces_due:
                self._write_forces(self._advanced_s)

    def publish_true_force(self):
        """Publish ``<finger>/true_force`` now (advanced to now first when on demand)."""
        if self.on_demand:
            self.advance()
        self._publish_true_force()

    @property
    def true_force_period_s(self):
        """The period of the ``true_force`` publishes, s, or None when they are off."""
        return self.values['true_force_period_s'] if self._pubs else None

    def _publish_true_force(self):
        for finger, pub in self._pubs.items():
            pub.publish(Float64(data=self.plant.true_force(finger)))

    def destroy_node(self):
        if getattr(self, 'bus', None) is not None:
            with self._lock:
                self.bus.close()
                self.bus = None
        return super().destroy_node()


def main(args=None):
    """Run the muscle simulator."""
    return run(MuscleSim, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
