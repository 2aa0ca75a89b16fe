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

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

from tcp_muscle_control.contract import endpoint
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.nodes.common import (publish_statuses, resolve_sim_bus, run,
                                             sim_bus_default)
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
        self._mujoco = values['plant'] == 'mujoco'
        if values['plant'] == 'thermal':
            self.plant = ThermalHandPlant(fingers, values['step_period_s'],
                                          thermal=thermal_muscles(values, FINGERS),
                                          air=thermal_air(values), **kwargs)
        elif self._mujoco:
            # Imported for this plant only: mujoco and xacro cost every other plant's start
            # about 0.1 s of CPU (doc/performance.md, start-up at a quarter of a core).
            from tcp_muscle_control.sim.mujoco_plant import (MujocoHandPlant, muscle_spring,
                                                             object_spec)
            self.plant = MujocoHandPlant(
                fingers, values['mujoco.timestep_s'], thermal=thermal_muscles(values, FINGERS),
                air=thermal_air(values), obj=object_spec(values), spring=muscle_spring(values),
                slip_speed_m_s=values['mujoco.slip_speed_m_s'], **kwargs)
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
        self.grasp = None
        if self._mujoco:
            self.grasp = GraspOutputs(self, values['frame_prefix'])
            if not self.on_demand:
                self.create_timer(values['mujoco.state_period_s'], self.publish_state)
            self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
            self.diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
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
        if self._mujoco:
            plant.slip_speed_m_s = values['mujoco.slip_speed_m_s']
            plant.set_support_drop(values['mujoco.support_drop_m'])
            if values['mujoco.pull_n'] != plant.pull_n:
                plant.set_pull(values['mujoco.pull_n'])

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

    @property
    def state_period_s(self):
        """The period of the grasp state's publishes, s, or None without the MuJoCo plant."""
        return self.values['mujoco.state_period_s'] if self.grasp is not None else None

    def publish_state(self):
        """Publish the joints, object_pose, contacts and slips (advanced first on demand)."""
        if self.on_demand:
            self.advance()
        with self._lock:
            if self.bus is None:
                return
            positions = self.plant.joint_positions()
            velocities = self.plant.joint_velocities()
            grip = self.plant.grip(positions)
            state = self.plant.grasp_state()
            forces = {f: self.plant.true_force(f) for f in FINGERS}
        self.grasp.publish(positions, velocities, grip, state, forces)

    def collect_diagnostics(self):
        """Return the grasp's status as ``/diagnostics`` carries it (MuJoCo plant only)."""
        if self.grasp is None:
            return []
        with self._lock:
            state = self.plant.grasp_state()
            values = self.grasp.diagnostic_values(state)
        touching = [f for f in FINGERS if state.fingers[f].touching]
        slipping = [f for f in FINGERS if state.fingers[f].slipping]
        message = (f'touching: {", ".join(touching) or "none"}; '
                   f'slipping: {", ".join(slipping) or "none"}')
        level = DiagnosticStatus.WARN if slipping else DiagnosticStatus.OK
        return [DiagnosticStatus(level=level, name=self.get_fully_qualified_name() + ': grasp',
                                 message=message, hardware_id='mujoco',
                                 values=[KeyValue(key=k, value=v) for k, v in values])]

    def _publish_diagnostics(self):
        publish_statuses(self, self._diag_pub, self.collect_diagnostics())

    def _publish_true_force(self):
        for finger, pub in self._pubs.items():
            pub.publish(Float64(data=self.plant.true_force(finger)))

    def destroy_node(self):
        if getattr(self, 'bus', None) is not None:
            with self._lock:
                self.bus.close()
                self.bus = None
        return super().destroy_node()


class GraspOutputs:
    """
    The MuJoCo plant's state for planners: simulated joints, object_pose, contacts and slips.

    ``simulated_joint_states`` (sensor_msgs/JointState, reliable, volatile, 10): every finger
    joint under the URDF's name and the ``hand_grip`` derived from them, angle and velocity
    (``<ns>/hand_state`` publishes these positions on ``joint_states``);
    ``<finger>/contact`` (std_msgs/Bool, reliable, transient local, 1): true while the finger
    touches the object, published on each change; ``<finger>/slip`` (std_msgs/Bool, reliable,
    volatile, 10): true when a slip starts (a slip event), false when it ends;
    ``object_pose`` (geometry_msgs/PoseStamped, reliable, volatile, 10): the object in the
    palm frame ``<frame_prefix>palm``.
    """

    def __init__(self, node, frame_prefix):
        self.node = node
        self.prefix = frame_prefix

        def qos(name):
            return profile(endpoint(name).writer)

        self.joint_pub = node.create_publisher(JointState, 'simulated_joint_states',
                                               qos('simulated_joint_states'))
        self.pose_pub = node.create_publisher(PoseStamped, 'object_pose', qos('object_pose'))
        self.contact_pubs = {f: node.create_publisher(Bool, f'{f}/contact', qos('contact'))
                             for f in FINGERS}
        self.slip_pubs = {f: node.create_publisher(Bool, f'{f}/slip', qos('slip'))
                          for f in FINGERS}
        self._touching = dict.fromkeys(FINGERS)
        self._slips = dict.fromkeys(FINGERS, 0)
        self._slipping = dict.fromkeys(FINGERS, False)

    def publish(self, positions, velocities, grip, state, forces):
        """Publish one round of the grasp state."""
        stamp = self.node.get_clock().now().to_msg()
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = [self.prefix + name for name in positions] + [self.prefix + GRIP_JOINT]
        msg.position = list(positions.values()) + [grip]
        msg.velocity = list(velocities.values()) + [0.0]
        self.joint_pub.publish(msg)
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self.prefix + 'palm'
        p, q = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = state.object_xyz_m
        q.w, q.x, q.y, q.z = state.object_quat
        self.pose_pub.publish(pose)
        for finger in FINGERS:
            contact = state.fingers[finger]
            if contact.touching != self._touching[finger]:
                self._touching[finger] = contact.touching
                self.contact_pubs[finger].publish(Bool(data=contact.touching))
            if contact.slips > self._slips[finger]:
                self._slips[finger] = contact.slips
                self._slipping[finger] = True
                self.slip_pubs[finger].publish(Bool(data=True))
            elif self._slipping[finger] and not contact.slipping:
                self._slipping[finger] = False
                self.slip_pubs[finger].publish(Bool(data=False))

    @staticmethod
    def diagnostic_values(state):
        """Return ``[(key, text)]``: per finger contact, normal force, slips; the object."""
        out = []
        for finger, c in state.fingers.items():
            out += [(f'{finger}.touching', str(c.touching).lower()),
                    (f'{finger}.normal_force_n', f'{c.normal_force_n:.4f}'),
                    (f'{finger}.slip_speed_m_s', f'{c.slip_speed_m_s:.4f}'),
                    (f'{finger}.slip_events', str(c.slips))]
        out.append(('object_xyz_m', ' '.join(f'{v:.4f}' for v in state.object_xyz_m)))
        return out


def main(args=None):
    """Run the muscle simulator."""
    return run(MuscleSim, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
