"""
The hand as a MuJoCo model (MJCF), generated from the description's dimensions file.

Two files in mujoco_menagerie's layout, written as text from
``urdf/hbs2_hand_dimensions.yaml`` (:func:`hand_mjcf`, :func:`scene_mjcf`), so the URDF and
the physics model read every number from one file:

* ``hbs2_hand.xml``, the hand: the palm (fixed in the world, as on an arm standing still), each
  finger's phalanges as capsules on hinge joints named as in the URDF, each phalanx's mass
  and inertia as the URDF's, return springs at the joints, one fixed tendon per finger over
  all its joints (``<finger>_tendon``), the finger's muscle as an actuator on that tendon
  (``<finger>_muscle``), and its load cell, in series with the muscle, as an
  ``actuatorfrc`` sensor (``<finger>_load_cell_force``) beside the cell's body;
* ``scene.xml``, which includes it and adds the floor, a light, a camera, a pedestal and the
  object of :class:`ObjectSpec` (a cylinder, a box or a sphere on a free joint).

No position servo: the muscle actuator is ``general`` with gain 1 and an affine bias in the
tendon's length, whose two terms the plant sets at every step from the muscle's temperature
(:mod:`tcp_muscle_control.sim.mujoco_plant`). Nothing here imports mujoco: the text is plain
MJCF, so the files can be written and checked where mujoco is not installed.
"""

from dataclasses import dataclass
import math

import numpy as np

from tcp_muscle_control.description.files import load_dimensions
from tcp_muscle_control.hand_names import FINGERS

HAND_FILE = 'hbs2_hand.xml'
SCENE_FILE = 'scene.xml'
OBJECT_SHAPES = ('cylinder', 'box', 'sphere', 'none')
#: The palm's pose in the world: the thumb side (palm +x) up, so a cylinder across the palm
#: stands upright and gravity pulls along its axis (it is held by friction alone); the
#: fingers (palm +z) point along world +x, the grasping side (palm +y) faces world -y.
MOUNT_XYAXES = (0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
MOUNT_HEIGHT_M = 0.20
# Hand geoms touch objects only: contype 2 meets the object's conaffinity, conaffinity 0
# meets nothing, so the fingers pass through each other, the palm, the floor and the
# pedestal (the model has no finger-finger contact, as the URDF has none).
HAND_CONTACT = 'contype="2" conaffinity="0"'
COLOURS = {'palm': '0.55 0.55 0.58 1', 'phalanx': '0.92 0.92 0.90 1',
           'load_cell': '0.25 0.25 0.28 1', 'tendon': '0.85 0.45 0.10 1',
           'object': '0.15 0.45 0.85 1', 'pedestal': '0.60 0.50 0.40 1'}


@dataclass(frozen=True)
class ObjectSpec:
    """
    The object of a scenario, in the palm frame.

    :param shape: ``cylinder`` (its axis along the palm's x: across the palm, upright in
        the scene), ``box``, ``sphere`` or ``none``.
    :param mass_kg: its mass, kg.
    :param radius_m: a cylinder's or sphere's radius, or half a box's side along the palm's y
        and z (towards the fingers), m.
    :param half_length_m: half a cylinder's length, or half a box's side along the palm's x, m.
    :param friction: its sliding friction (it takes over from the hand's surfaces).
    :param xyz_m: its centre in the palm frame, m.
    """

    shape: str
    mass_kg: float
    radius_m: float
    half_length_m: float
    friction: float
    xyz_m: tuple

    def __post_init__(self):
        if self.shape not in OBJECT_SHAPES:
            raise ValueError(f'object shape must be one of {", ".join(OBJECT_SHAPES)}, '
                             f'got {self.shape!r}')

    def geom_size(self):
        """Return MJCF's ``size`` of the object's geom."""
        if self.shape == 'cylinder':
            return (self.radius_m, self.half_length_m)
        if self.shape == 'box':
            return (self.half_length_m, self.radius_m, self.radius_m)
        return (self.radius_m,)

    def half_height_m(self):
        """Return half the object's extent along the palm's x (the scene's vertical), m."""
        return self.radius_m if self.shape == 'sphere' else self.half_length_m


def _v(values):
    return ' '.join(f'{float(v):.9g}' for v in values)


def rpy_matrix(rpy):
    """Return URDF's ``rpy`` (fixed axes x, y, z) as a rotation matrix: ``Rz Ry Rx``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_quat(m):
    """Return the unit quaternion ``(w, x, y, z)`` of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0,
                      m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0,
                      m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0,
                      m[1, 0] - m[0, 1])
    return (w, x, y, z)


def mount_matrix():
    """Return the palm's orientation in the scene's world (columns: palm x, y, z)."""
    x = np.array(MOUNT_XYAXES[:3])
    y = np.array(MOUNT_XYAXES[3:])
    return np.column_stack([x, y, np.cross(x, y)])


def joint_name(finger, phalanx):
    """Return the URDF's (and the MJCF's) name of a phalanx's joint (no prefix)."""
    return f'{finger}_{phalanx["name"]}_joint'


def finger_joints(dims=None):
    """Return ``{finger: [joint name, ...]}``, proximal first, from the dimensions."""
    dims = dims or load_dimensions()
    return {f: [joint_name(f, ph) for ph in dims['fingers'][f]['phalanges']] for f in FINGERS}


def joint_stiffness(dims, phalanx):
    """
    Return a joint's return spring, N m/rad: the free finger at ``close_force_n`` is closed.

    ``moment_arm * close_force_n / travel``: at that tendon force every joint of a finger that
    touches nothing stands at its travel, in the URDF's mimic shape.
    """
    tendon = dims['tendon']
    return tendon['moment_arm'] * tendon['close_force_n'] / phalanx['travel']


def _inertial(mass, radius, length):
    ixx = mass * (3 * radius ** 2 + length ** 2) / 12
    return (f'<inertial pos="0 0 {length / 2:.9g}" mass="{mass:.9g}" '
            f'diaginertia="{_v((ixx, ixx, mass * radius ** 2 / 2))}"/>')


def _box_inertial(mass, size, z):
    x, y, zz = size
    return (f'<inertial pos="0 0 {z:.9g}" mass="{mass:.9g}" diaginertia="'
            f'{_v((mass * (y * y + zz * zz) / 12, mass * (x * x + zz * zz) / 12, mass * (x * x + y * y) / 12))}"/>')  # noqa: E501


def _finger(dims, finger, indent):
    spec = dims['fingers'][finger]
    lines = []
    pad = indent
    for i, ph in enumerate(spec['phalanges']):
        if i == 0:
            place = (f'pos="{_v(spec["base_xyz"])}" '
                     f'quat="{_v(matrix_quat(rpy_matrix(spec["base_rpy"])))}"')
        else:
            place = f'pos="0 0 {spec["phalanges"][i - 1]["length"]:.9g}"'
        length, radius = ph['length'], ph['radius']
        lines += [
            f'{pad}<body name="{finger}_{ph["name"]}" {place} gravcomp="1">',
            f'{pad}  {_inertial(ph["mass"], radius, length)}',
            f'{pad}  <joint name="{joint_name(finger, ph)}" range="0 {ph["travel"]:.9g}" '
            f'stiffness="{joint_stiffness(dims, ph):.9g}"/>',
            f'{pad}  <geom name="{finger}_{ph["name"]}" class="phalanx" '
            f'fromto="0 0 0 0 0 {length:.9g}" size="{radius:.9g}"/>',
            f'{pad}  <site name="{finger}_{ph["name"]}_tendon" pos="0 {radius:.9g} '
            f'{length / 2:.9g}"/>',
        ]
        pad += '  '
    lines.append(f'{pad}<site name="{finger}_tip" '
                 f'pos="0 0 {spec["phalanges"][-1]["length"]:.9g}"/>')
    for i in range(len(spec['phalanges'])):
        pad = pad[:-2]
        lines.append(f'{pad}</body>')
    cell = dims['load_cell']
    lines += [
        f'{indent}<body name="{finger}_load_cell" pos="{_v(spec["load_cell_xyz"])}" '
        f'quat="{_v(matrix_quat(rpy_matrix(spec["load_cell_rpy"])))}">',
        f'{indent}  {_box_inertial(cell["mass"], cell["size"], 0.0)}',
        f'{indent}  <geom class="load_cell" size="{_v(np.array(cell["size"]) / 2)}"/>',
        f'{indent}  <site name="{finger}_load_cell"/>',
        f'{indent}</body>',
    ]
    return lines


def hand_mjcf(dims=None, height_m=MOUNT_HEIGHT_M):
    """
    Return ``hbs2_hand.xml``: the hand, its tendons, muscles and load cells, as MJCF text.

    :param dims: the dimensions (default: the package's file).
    :param height_m: the palm's height above the floor, m.
    """
    dims = dims or load_dimensions()
    palm, tendon = dims['palm'], dims['tendon']
    friction = dims['contact']['friction']
    size = palm['size']
    lines = [
        '<mujoco model="hbs2_hand">',
        '  <!-- Generated from urdf/hbs2_hand_dimensions.yaml by',
        '       tcp_muscle_control.sim.mujoco_model: edit that file, not this one. -->',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <default>',
        '    <default class="hbs2_hand">',
        f'      <joint type="hinge" axis="-1 0 0" damping="{tendon["joint_damping"]:.9g}" '
        'armature="1e-7"/>',
        f'      <geom {HAND_CONTACT} friction="{friction:.9g} 0.005 0.0001" density="0"/>',
        '      <site group="4"/>',
        f'      <default class="palm"><geom type="box" rgba="{COLOURS["palm"]}"/></default>',
        f'      <default class="phalanx"><geom type="capsule" rgba="{COLOURS["phalanx"]}"/>'
        '</default>',
        '      <default class="load_cell"><geom type="box" contype="0" conaffinity="0" '
        f'rgba="{COLOURS["load_cell"]}"/></default>',
        '    </default>',
        '  </default>',
        '  <worldbody>',
        f'    <body name="palm" childclass="hbs2_hand" pos="0 0 {height_m:.9g}" '
        f'xyaxes="{_v(MOUNT_XYAXES)}">',
        f'      {_box_inertial(palm["mass"], size, size[2] / 2)}',
        f'      <geom name="palm" class="palm" pos="0 0 {size[2] / 2:.9g}" '
        f'size="{_v(np.array(size) / 2)}"/>',
    ]
    for finger in FINGERS:
        lines += _finger(dims, finger, '      ')
    lines += ['    </body>', '  </worldbody>', '  <tendon>']
    for finger in FINGERS:
        lines.append(f'    <fixed name="{finger}_tendon">')
        for ph in dims['fingers'][finger]['phalanges']:
            lines.append(f'      <joint joint="{joint_name(finger, ph)}" '
                         f'coef="{tendon["moment_arm"]:.9g}"/>')
        lines.append('    </fixed>')
    lines += ['  </tendon>', '  <actuator>']
    for finger in FINGERS:
        # force = ctrl + biasprm[1] * length: the plant sets ctrl = F_iso(theta) and
        # biasprm[1] = -k(theta) at every step (a spring whose stiffness and rest length
        # change with temperature).
        lines.append(f'    <general name="{finger}_muscle" tendon="{finger}_tendon" '
                     'gainprm="1" biastype="affine" biasprm="0 0 0"/>')
    lines += ['  </actuator>', '  <sensor>']
    for finger in FINGERS:
        lines.append(f'    <actuatorfrc name="{finger}_load_cell_force" '
                     f'actuator="{finger}_muscle"/>')
    lines += ['  </sensor>', '</mujoco>', '']
    return '\n'.join(lines)


def object_world(obj, height_m=MOUNT_HEIGHT_M):
    """Return the object's centre in the scene's world, m (from its place in the palm)."""
    return np.array([0.0, 0.0, height_m]) + mount_matrix() @ np.array(obj.xyz_m, dtype=float)


def _look(camera, target):
    """Return a camera's ``xyaxes`` looking from ``camera`` at ``target``, world z up."""
    forward = np.asarray(target, float) - np.asarray(camera, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return tuple(right) + tuple(up)


def scene_mjcf(obj, timestep_s=0.002, height_m=MOUNT_HEIGHT_M):
    """
    Return ``scene.xml``: the hand included, with a floor, a light, a camera and the object.

    :param obj: :class:`ObjectSpec`.
    :param timestep_s: the physics step, s.
    """
    centre = object_world(obj, height_m)
    target = centre + np.array([0.005, 0.0, 0.0])
    cameras = {'grasp': target + np.array([0.10, -0.24, 0.14]),
               'side': target + np.array([0.0, 0.02, 0.30])}
    lines = [
        '<mujoco model="hbs2_hand scene">',
        '  <!-- Generated by tcp_muscle_control.sim.mujoco_model (doc/mujoco.md). -->',
        f'  <include file="{HAND_FILE}"/>',
        # noslip: MuJoCo's soft contacts let a held object creep under a steady load (about
        # 0.2 mm/s for the 3 g cylinder at 80 mN); the no-slip pass holds it inside the cone.
        f'  <option timestep="{timestep_s:.9g}" integrator="implicitfast" cone="elliptic" '
        'impratio="10" noslip_iterations="10"/>',
        f'  <statistic center="{_v(centre)}" extent="0.25"/>',
        '  <visual>',
        '    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>',
        '    <rgba haze="0.15 0.25 0.35 1"/>',
        '    <global azimuth="-60" elevation="-20" offwidth="960" offheight="720"/>',
        '  </visual>',
        '  <asset>',
        '    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" '
        'width="512" height="3072"/>',
        '    <texture type="2d" name="groundplane" builtin="checker" mark="edge" '
        'rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" '
        'height="300"/>',
        '    <material name="groundplane" texture="groundplane" texuniform="true" '
        'texrepeat="5 5" reflectance="0.2"/>',
        '  </asset>',
        '  <worldbody>',
        '    <light pos="0.1 -0.3 0.8" dir="-0.1 0.3 -0.8" directional="true" '
        'diffuse="0.7 0.7 0.7"/>',
        '    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" '
        'contype="1" conaffinity="1"/>',
    ]
    for name, pos in cameras.items():
        lines.append(f'    <camera name="{name}" pos="{_v(pos)}" '
                     f'xyaxes="{_v(_look(pos, target))}" fovy="40"/>')
    if obj.shape != 'none':
        bottom = centre[2] - obj.half_height_m()
        lines += [
            # The object stands on it until it is lowered away (a mocap body: the scenario
            # moves it down, and nothing is dragged along by its teleported motion).
            f'    <body name="pedestal" mocap="true" pos="{_v((centre[0], centre[1], 0.0))}">',
            f'      <geom name="pedestal" type="box" pos="0 0 {bottom / 2:.9g}" '
            f'size="{_v((obj.radius_m * 0.6, obj.radius_m * 0.6, bottom / 2))}" '
            f'rgba="{COLOURS["pedestal"]}" contype="1" conaffinity="1"/>',
            '    </body>',
            f'    <body name="object" pos="{_v(centre)}">',
            '      <freejoint name="object"/>',
            f'      <geom name="object" type="{obj.shape}" size="{_v(obj.geom_size())}" '
            f'mass="{obj.mass_kg:.9g}" friction="{obj.friction:.9g} 0.005 0.0001" '
            f'priority="1" condim="4" contype="1" conaffinity="3" '
            f'rgba="{COLOURS["object"]}"/>',
            '    </body>',
        ]
    lines += ['  </worldbody>', '</mujoco>', '']
    return '\n'.join(lines)
