"""
The hand in MuJoCo: thermal TCP muscles pulling the fingers' tendons, and an object to grasp.

:class:`MujocoHandPlant` is a :class:`~tcp_muscle_control.sim.thermal_plant.ThermalHandPlant`
(same amplifier, supply rail, PWM drive, noise, air and heat model: ``V**2 / R(theta)`` into
one thermal mass cooling to the ambient) whose muscles are no longer isometric: each pulls
its finger's tendon in the MuJoCo model of :mod:`tcp_muscle_control.sim.mujoco_model`.

The muscle is a spring whose stiffness and rest length change with its temperature rise
``theta``. Along the tendon's excursion ``s`` (how far the tendon has been pulled in from
the open hand, m), the force above the pretension is::

    F = k(theta) (s_rest(theta) - s),   k(theta) = k_0 (1 + beta theta),
    s_rest(theta) = F_iso(theta) / k(theta)

where ``F_iso`` is the thermal plant's force curve, so a finger held still at the open hand
(``s = 0``) gives exactly the thermal plant's force: one heat model, one force curve. The
pretension itself (the 1 N of the paper's rig) is balanced by the return springs' preload at
the open stop and tared away, as the load cell is. The load cell sits in series with the
muscle, so it reads ``F``: MuJoCo's ``actuatorfrc`` sensor on the muscle's actuator. No
position servo: the actuator is ``F = ctrl + bias_1 * s`` with ``ctrl = F_iso(theta)`` and
``bias_1 = -k(theta)`` set before every physics step.

Per finger, every ``check_period_s`` of simulated time, :meth:`MujocoHandPlant.grasp_state`
finds whether any of its phalanges touches the object, the normal force, and how fast the
object slides along it at the contacts; a finger whose contact slides faster than
``slip_speed_m_s`` is slipping, and each start of a slip counts one slip event.

mujoco is an optional package (setup.py's ``mujoco`` extra); without it, building the plant
raises :class:`MujocoMissing`, whose message names the extra. This module never imports
rclpy.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from tcp_muscle_control.description.files import load_dimensions
from tcp_muscle_control.params.muscle_sim import MUJOCO_PARAMS, THERMAL_PARAMS
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.mujoco_model import (finger_joints, HAND_FILE, hand_mjcf,
                                                 ObjectSpec, scene_mjcf)
from tcp_muscle_control.sim.thermal_plant import ThermalHandPlant

try:
    import mujoco
except ImportError:  # the optional extra: MujocoHandPlant says which to install
    mujoco = None

#: What ``pip install`` takes for the physics (setup.py's ``mujoco`` extra holds it).
MUJOCO_REQUIREMENT = 'mujoco-core==4.2.0'
#: How far a scripted pull takes the object below where it began before the taker holds it.
TAKE_AWAY_M = 0.10


class MujocoMissing(ParameterError):
    """``plant: mujoco`` without the mujoco package; the message names the extra."""

    def __init__(self):
        super().__init__(
            "parameter 'plant': mujoco needs the Python package mujoco, which is not "
            f'installed: pip install {MUJOCO_REQUIREMENT} (from a source checkout: '
            "pip install '.[mujoco]')")


def require_mujoco():
    """
    Return the mujoco module.

    :raises MujocoMissing: when it is not installed.
    """
    if mujoco is None:
        raise MujocoMissing()
    return mujoco


@dataclass(frozen=True)
class MuscleSpring:
    """
    The muscle's spring along its tendon (see the module docstring).

    :param stiffness_n_per_m: ``k_0``, the cold muscle's stiffness, N/m (> 0).
    :param stiffness_tempco_per_k: ``beta``, 1/K: nylon softens as it heats, so < 0; ``k``
        must stay > 0 up to the muscle's ``max_temperature_rise_k``.
    """

    stiffness_n_per_m: float
    stiffness_tempco_per_k: float

    def stiffness(self, theta_k):
        """Return ``k(theta)``, N/m."""
        return self.stiffness_n_per_m * (1.0 + self.stiffness_tempco_per_k
                                         * np.asarray(theta_k, dtype=float))


def object_spec(values):
    """Return the :class:`ObjectSpec` of ``muscle_sim``'s ``mujoco.object*`` values."""
    return ObjectSpec(values['mujoco.object'], values['mujoco.object_mass_kg'],
                      values['mujoco.object_radius_m'], values['mujoco.object_half_length_m'],
                      values['mujoco.object_friction'],
                      tuple(values[f'mujoco.object_{a}_m'] for a in 'xyz'))


def muscle_spring(values):
    """
    Return the :class:`MuscleSpring` of ``muscle_sim``'s values.

    :raises ParameterError: when the stiffness would reach 0 below the operating ceiling.
    """
    beta = values['mujoco.stiffness_tempco_per_k']
    ceiling = values['thermal.max_temperature_rise_k']
    if not 1.0 + beta * ceiling > 0.0:
        raise ParameterError(
            f"parameter 'mujoco.stiffness_tempco_per_k': got {beta!r}, expected > "
            f'{-1.0 / ceiling:.6g} (the stiffness must stay > 0 up to '
            f'thermal.max_temperature_rise_k = {ceiling:g} K)')
    return MuscleSpring(values['mujoco.muscle_stiffness_n_per_m'], beta)


#: ``muscle_sim``'s defaults of the MuJoCo plant (the plant's defaults too).
DEFAULTS = {spec.name: spec.default for spec in MUJOCO_PARAMS + THERMAL_PARAMS}


def build_model(obj, timestep_s, dims=None):
    """
    Return the ``MjModel`` of the scene with ``obj``, the hand from ``dims``.

    :raises MujocoMissing: when mujoco is not installed.
    """
    mj = require_mujoco()
    return mj.MjModel.from_xml_string(scene_mjcf(obj, timestep_s=timestep_s),
                                      {HAND_FILE: hand_mjcf(dims).encode()})


def pose_scene(model, data, positions, object_xyz_m=None, object_quat=None):
    """
    Put the scene in a pose: finger joints by name, the object in the palm frame; forward.

    What a planner saw on ``joint_states`` and ``object_pose`` is enough to draw the grasp.
    """
    mj = require_mujoco()
    for name, angle in positions.items():
        if mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, name) >= 0:
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = angle
    if object_xyz_m is not None and mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, 'object') >= 0:
        adr = model.jnt_qposadr[model.joint('object').id]
        palm = model.body('palm').id
        mj.mj_kinematics(model, data)
        rot = data.xmat[palm].reshape(3, 3)
        data.qpos[adr:adr + 3] = data.xpos[palm] + rot @ np.asarray(object_xyz_m, float)
        palm_quat = np.zeros(4)
        mj.mju_mat2Quat(palm_quat, rot.reshape(-1))
        quat = np.zeros(4)
        mj.mju_mulQuat(quat, palm_quat, np.asarray(object_quat, float))
        data.qpos[adr + 3:adr + 7] = quat
    mj.mj_forward(model, data)


@dataclass
class FingerContact:
    """One finger's contact with the object at the last check."""

    touching: bool = False
    normal_force_n: float = 0.0
    slip_speed_m_s: float = 0.0
    slipping: bool = False
    #: Slips started so far (each a slip event).
    slips: int = 0


@dataclass
class GraspState:
    """The grasp at the last check: per finger, and the object in the palm frame."""

    time_s: float = 0.0
    fingers: dict = field(default_factory=dict)
    object_xyz_m: tuple = (0.0, 0.0, 0.0)
    object_quat: tuple = (1.0, 0.0, 0.0, 0.0)


class MujocoHandPlant(ThermalHandPlant):
    """
    The thermal hand whose muscles pull the fingers of a MuJoCo model.

    Same interface as :class:`~tcp_muscle_control.sim.thermal_plant.ThermalHandPlant`;
    ``step_s`` is the physics step (MuJoCo's timestep and the heat model's), and
    :meth:`advance` over any interval takes whole physics steps, carrying the remainder.

    :param obj: :class:`~tcp_muscle_control.sim.mujoco_model.ObjectSpec`.
    :param spring: :class:`MuscleSpring`.
    :param slip_speed_m_s: a contact sliding faster is a slip, m/s.
    :param check_period_s: how often the contacts are checked, s of simulated time.
    :param dims: the description's dimensions (default: the package's file).
    :raises MujocoMissing: when mujoco is not installed.
    """

    def __init__(self, fingers, step_s, thermal=None, air=None, obj=None, spring=None,
                 slip_speed_m_s=DEFAULTS['mujoco.slip_speed_m_s'], check_period_s=0.01,
                 dims=None, **kwargs):
        mj = require_mujoco()
        super().__init__(fingers, step_s, thermal=thermal, air=air, **kwargs)
        self.obj = obj or object_spec(DEFAULTS)
        self.spring = spring or muscle_spring(DEFAULTS)
        self.slip_speed_m_s = float(slip_speed_m_s)
        self.check_steps = max(1, int(round(check_period_s / step_s)))
        self.dims = dims or load_dimensions()
        self.model = build_model(self.obj, self.step_s, self.dims)
        self.data = mj.MjData(self.model)
        m = self.model
        self.joints = finger_joints(self.dims)
        self._qadr = {name: int(m.jnt_qposadr[m.joint(name).id])
                      for names in self.joints.values() for name in names}
        self._act = np.array([m.actuator(f'{f}_muscle').id for f in self.fingers])
        self._cell = {f: int(m.sensor_adr[m.sensor(f'{f}_load_cell_force').id])
                      for f in self.fingers}
        self._palm = m.body('palm').id
        has_object = self.obj.shape != 'none'
        self._object_geom = m.geom('object').id if has_object else -1
        self._object_body = m.body('object').id if has_object else -1
        self._object_dof = int(m.jnt_dofadr[m.joint('object').id]) if has_object else -1
        self._mocap = int(m.body_mocapid[m.body('pedestal').id]) if has_object else -1
        self._home = np.array(m.body_pos[m.body('pedestal').id]) if has_object else None
        self._geom_finger = {}
        for finger, names in self.joints.items():
            for name in names:
                body = m.jnt_bodyid[m.joint(name).id]
                for g in range(m.ngeom):
                    if m.geom_bodyid[g] == body:
                        self._geom_finger[g] = finger
        self._jacp = np.zeros((2, 3, m.nv))
        self._debt_s = 0.0
        self.support_drop_m = 0.0
        self.support_speed_m_s = 0.02
        self.pull_n = 0.0
        self._pull_from_m = None
        self.taken = False
        self.state = GraspState()
        self._reset_physics()

    # --- scenario ------------------------------------------------------------------------
    def set_support_drop(self, drop_m, speed_m_s=None):
        """
        Lower the pedestal the object stands on to ``drop_m`` below its start, m.

        At ``speed_m_s`` (default 0.02 m/s). A held object stays where the hand holds it; one
        the grasp cannot hold follows the pedestal down.
        """
        self.support_drop_m = float(drop_m)
        if speed_m_s is not None:
            self.support_speed_m_s = float(speed_m_s)

    def set_pull(self, pull_n):
        """
        Pull the object down out of the hand (world -z, its axis) with ``pull_n``, N.

        A scripted taker: it pulls until the object is :data:`TAKE_AWAY_M` below where the
        pull began, then holds it still there (the object is taken away); 0 lets it go. Down,
        because the thumb of these dimensions curls over the top of the grasp; lower the
        pedestal out of the way first (:meth:`set_support_drop`).
        """
        self.pull_n = float(pull_n)
        if self.pull_n > 0.0 and self._object_body >= 0:
            self._pull_from_m = self.object_height_m()
        else:
            self._pull_from_m = None
            self.taken = False

    # --- stepping ------------------------------------------------------------------------
    def _reset_physics(self):
        mj = require_mujoco()
        mj.mj_resetData(self.model, self.data)
        mj.mj_forward(self.model, self.data)
        self._debt_s = 0.0
        self.state = GraspState(fingers={f: FingerContact() for f in self.fingers})
        self._check()

    def reset(self):
        """Every muscle at rest at the ambient, the hand open, the object in its place."""
        super().reset()
        if hasattr(self, 'model'):
            self._reset_physics()

    def advance(self, dt_s, dac_volts, pwm_duties=None):
        """
        Hold the DAC voltages (or PWM duties) for ``dt_s`` and advance heat and physics.

        Whole physics steps of ``step_s``; the remainder is carried to the next call.
        """
        if not dt_s > 0.0:
            return
        self._debt_s += dt_s
        count = int(self._debt_s / self.step_s + 1e-9)
        self._debt_s -= count * self.step_s
        for _ in range(count):
            self._step(dac_volts, pwm_duties, self.step_s)
        self.time_s += dt_s

    def _step(self, dac_volts, pwm_duties, h_s):
        super()._step(dac_volts, pwm_duties, h_s)
        m, d = self.model, self.data
        theta = np.array([self.muscles[f].theta for f in self.fingers], dtype=float)
        iso = np.array([float(self.muscles[f].params.force(self.muscles[f].theta))
                        for f in self.fingers])
        d.ctrl[self._act] = iso
        m.actuator_biasprm[self._act, 1] = -self.spring.stiffness(theta)
        if self._object_body >= 0:
            self._move_support(h_s)
            self._pull()
        require_mujoco().mj_step(m, d)
        if self.steps % self.check_steps == 0:
            self._check()

    def _move_support(self, h_s):
        pos = self.data.mocap_pos[self._mocap]
        gap = self._home[2] - self.support_drop_m - pos[2]
        pos[2] += math.copysign(min(abs(gap), self.support_speed_m_s * h_s), gap)

    def _pull(self):
        d = self.data
        if self._pull_from_m is None:
            d.xfrc_applied[self._object_body, 2] = 0.0
            return
        weight_n = -float(self.model.opt.gravity[2]) * float(
            self.model.body_subtreemass[self._object_body])
        if not self.taken and self._pull_from_m - self.object_height_m() >= TAKE_AWAY_M:
            self.taken = True
        if self.taken:
            d.xfrc_applied[self._object_body, 2] = weight_n
            d.qvel[self._object_dof:self._object_dof + 6] = 0.0
        else:
            d.xfrc_applied[self._object_body, 2] = -self.pull_n

    # --- what the sensors and the planner see --------------------------------------------
    def true_force(self, finger):
        """Return the load cell's noise-free force (in series with the muscle), N."""
        return float(self.data.sensordata[self._cell[finger]]) \
            + self.external_force_n.get(finger, 0.0)

    def force_slopes(self, dt_s, dac_volts, pwm_duties=None):
        """
        Return ``{finger: N/s}`` over the next ``dt_s``, inputs held (state unchanged).

        The heat's slope of ``F_iso`` (the thermal plant's) less ``k(theta)`` times the
        tendon's speed now: the load cell's force changes as the muscle heats and as the
        finger moves.
        """
        slopes = super().force_slopes(dt_s, dac_volts, pwm_duties)
        speed = self.data.actuator_velocity
        for i, finger in enumerate(self.fingers):
            k = float(self.spring.stiffness(self.muscles[finger].theta))
            slopes[finger] -= k * float(speed[self._act[i]])
        return slopes

    def joint_positions(self):
        """Return ``{joint name: angle, rad}`` of every finger joint (the URDF's names)."""
        q = self.data.qpos
        return {name: float(q[adr]) for name, adr in self._qadr.items()}

    def joint_velocities(self):
        """Return ``{joint name: rad/s}`` of every finger joint."""
        m, v = self.model, self.data.qvel
        return {name: float(v[m.jnt_dofadr[m.joint(name).id]]) for name in self._qadr}

    def grip(self, positions=None):
        """
        Return the ``hand_grip`` position that best explains the finger joints, 0..1.

        The URDF's mimic rule puts every joint at ``travel * grip``; this is its least
        squares inverse over all finger joints, ``sum(travel q) / sum(travel**2)``.
        """
        positions = positions or self.joint_positions()
        num = den = 0.0
        for finger, names in self.joints.items():
            for name, ph in zip(names, self.dims['fingers'][finger]['phalanges']):
                num += ph['travel'] * positions[name]
                den += ph['travel'] ** 2
        return num / den

    def muscle_excursion_m(self, finger):
        """Return how far ``finger``'s tendon is pulled in from the open hand, m."""
        return float(self.data.actuator_length[self.model.actuator(f'{finger}_muscle').id])

    def grasp_state(self):
        """Return the :class:`GraspState` of the last check."""
        return self.state

    def _check(self):
        """Find each finger's contact with the object, its normal force and sliding speed."""
        mj = require_mujoco()
        m, d = self.model, self.data
        found = {f: [False, 0.0, 0.0] for f in self.fingers}
        force = np.zeros(6)
        for i in range(d.ncon):
            contact = d.contact[i]
            g1, g2 = int(contact.geom1), int(contact.geom2)
            if self._object_geom not in (g1, g2):
                continue
            other = g2 if g1 == self._object_geom else g1
            finger = self._geom_finger.get(other)
            if finger is None:
                continue
            mj.mj_contactForce(m, d, i, force)
            normal = np.array(contact.frame[:3])
            moving = self._point_velocity(self._object_body, contact.pos)
            rel = moving - self._point_velocity(m.geom_bodyid[other], contact.pos)
            tangential = rel - np.dot(rel, normal) * normal
            entry = found[finger]
            entry[0] = True
            entry[1] += float(force[0])
            # A finger sliding over an object that stands still (closing) is no slip: the
            # object must move in the hand (the palm is fixed) and along the finger.
            speed = min(float(np.linalg.norm(tangential)), float(np.linalg.norm(moving)))
            entry[2] = max(entry[2], speed)
        for finger, (touching, normal_n, speed) in found.items():
            c = self.state.fingers.setdefault(finger, FingerContact())
            slipping = touching and speed > self.slip_speed_m_s
            if slipping and not c.slipping:
                c.slips += 1
            c.touching, c.normal_force_n, c.slip_speed_m_s, c.slipping = (
                touching, normal_n, speed, slipping)
        self.state.time_s = float(d.time)
        if self._object_body >= 0:
            self.state.object_xyz_m, self.state.object_quat = self.object_in_palm()

    def _point_velocity(self, body, point):
        jacp = self._jacp[0]
        require_mujoco().mj_jac(self.model, self.data, jacp, None, point, body)
        return jacp @ self.data.qvel

    def object_in_palm(self):
        """Return the object's position (m) and orientation (w, x, y, z) in the palm frame."""
        d = self.data
        palm_rot = d.xmat[self._palm].reshape(3, 3)
        palm_pos = d.xpos[self._palm]
        xyz = palm_rot.T @ (d.xpos[self._object_body] - palm_pos)
        rot = palm_rot.T @ d.xmat[self._object_body].reshape(3, 3)
        quat = np.zeros(4)
        require_mujoco().mju_mat2Quat(quat, rot.reshape(-1))
        return tuple(float(v) for v in xyz), tuple(float(v) for v in quat)

    def object_height_m(self):
        """Return the object's centre above the floor, m (the scene's world z)."""
        return float(self.data.xpos[self._object_body][2])

    def support_height_m(self):
        """Return how far the pedestal has been lowered so far, m."""
        return float(self._home[2] - self.data.mocap_pos[self._mocap][2])
