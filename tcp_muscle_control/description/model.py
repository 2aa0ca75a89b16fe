"""
The hand's expanded URDF as read by urdf_parser_py: its joints, mimics and transforms.

:class:`HandModel` takes the URDF text (:func:`~.files.expand`), parses it with
urdf_parser_py (no parser of its own) and answers what the joint-state and TF publishers
need: the joint names of ``<ns>/joint_states`` (the grip first, then every mimic joint in
the description's order), each finger joint's position from the grip by its ``<mimic>``,
and each joint's transform from its parent link to its child link, as robot_state_publisher
computes it: the joint's origin, then its motion (a turn about its axis by the position for
a revolute joint, a shift along it for a prismatic one).
"""

from dataclasses import dataclass
import math
from typing import Tuple

from urdf_parser_py.urdf import URDF

from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT

MOVING = ('revolute', 'continuous', 'prismatic')


@dataclass(frozen=True)
class Transform:
    """A joint's transform: ``parent`` -> ``child`` link, translation (m), quaternion xyzw."""

    parent: str
    child: str
    translation: Tuple[float, float, float]
    rotation: Tuple[float, float, float, float]


def quaternion_from_rpy(roll, pitch, yaw):
    """Return the quaternion (x, y, z, w) of URDF's fixed-axis roll, pitch, yaw."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quaternion_multiply(a, b):
    """Return the quaternion product ``a * b`` (x, y, z, w): ``b`` applied first."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q, v):
    """Return the vector ``v`` turned by the unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, _ = quaternion_multiply(quaternion_multiply(q, (*v, 0.0)),
                                     (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def _axis_angle(axis, angle):
    norm = math.sqrt(sum(a * a for a in axis))
    s = math.sin(angle / 2) / norm
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


class HandModel:
    """
    One hand's description: what its joint states and frames are.

    :param urdf_text: the expanded URDF (one hand, or a robot holding hands).
    :param prefix: the hand's prefix, so the model finds ``<prefix>hand_grip``.
    :raises ValueError: when the description has no grip joint of that prefix.
    """

    def __init__(self, urdf_text, prefix=''):
        self.robot = URDF.from_xml_string(urdf_text)
        self.prefix = prefix
        self.grip_joint = f'{prefix}{GRIP_JOINT}'
        joints = self.robot.joint_map
        if self.grip_joint not in joints:
            raise ValueError(f'the description has no joint {self.grip_joint}')
        self._mimics = {j.name: (j.mimic.multiplier if j.mimic.multiplier is not None else 1.0,
                                 j.mimic.offset or 0.0)
                        for j in self.robot.joints
                        if j.mimic is not None and j.mimic.joint == self.grip_joint}
        #: The names of ``joint_states``: the grip, then its mimic joints.
        self.joint_names = (self.grip_joint, *self._mimics)
        #: finger -> its joints (by the ``<prefix><finger>_`` start of their names).
        self.finger_joints = {f: tuple(n for n in self._mimics if n.startswith(f'{prefix}{f}_'))
                              for f in FINGERS}
        self.links = tuple(link.name for link in self.robot.links)

    def positions(self, grip):
        """Return ``{joint: position}`` of every joint of :attr:`joint_names` at ``grip``."""
        out = {self.grip_joint: float(grip)}
        for name, (multiplier, offset) in self._mimics.items():
            out[name] = multiplier * grip + offset
        return out

    def efforts(self, forces_n):
        """
        Return ``{joint: effort}``, N.

        The grip's effort is the fingers' summed force, a finger joint's its finger's force.
        """
        out = {self.grip_joint: float(sum(forces_n.get(f, 0.0) for f in FINGERS))}
        for finger, names in self.finger_joints.items():
            for name in names:
                out[name] = float(forces_n.get(finger, 0.0))
        return out

    def _joint_transform(self, joint, position):
        origin = joint.origin
        xyz = tuple(origin.xyz) if origin is not None and origin.xyz else (0.0, 0.0, 0.0)
        rpy = tuple(origin.rpy) if origin is not None and origin.rpy else (0.0, 0.0, 0.0)
        rotation = quaternion_from_rpy(*rpy)
        axis = tuple(joint.axis) if joint.axis else (1.0, 0.0, 0.0)
        if joint.type in ('revolute', 'continuous'):
            rotation = quaternion_multiply(rotation, _axis_angle(axis, position))
        elif joint.type == 'prismatic':
            shift = rotate(rotation, tuple(a * position for a in axis))
            xyz = tuple(p + s for p, s in zip(xyz, shift))
        return Transform(joint.parent, joint.child, xyz, rotation)

    def fixed_transforms(self):
        """Return the transform of every fixed joint (robot_state_publisher's /tf_static)."""
        return [self._joint_transform(j, 0.0) for j in self.robot.joints if j.type == 'fixed']

    def moving_transforms(self, positions):
        """
        Return the transform of every moving joint at ``positions`` (``{joint: position}``).

        The joints of :attr:`joint_names` that move: robot_state_publisher's /tf.
        """
        joints = self.robot.joint_map
        return [self._joint_transform(joints[name], positions[name])
                for name in self.joint_names if joints[name].type in MOVING]


def link_poses(transforms):
    """
    Return ``{link: (position, rotation)}`` in the root link's frame.

    :param transforms: every joint's :class:`Transform` (fixed and moving) of one tree.
    """
    by_child = {t.child: t for t in transforms}
    poses = {}

    def pose(link):
        if link not in poses:
            joint = by_child.get(link)
            if joint is None:
                poses[link] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            else:
                position, rotation = pose(joint.parent)
                shift = rotate(rotation, joint.translation)
                poses[link] = (tuple(p + s for p, s in zip(position, shift)),
                               quaternion_multiply(rotation, joint.rotation))
        return poses[link]
    for t in transforms:
        pose(t.child)
    return poses
