"""
The hand's MoveIt configuration, computed from its description: SRDF, controllers, limits.

:func:`disabled_pairs` finds the collision pairs MoveIt need never check: links that are
adjacent in the tree (through links without collision geometry), and pairs that never come
within :data:`MARGIN_M` of each other over the grip's whole range. The hand has one degree of
freedom (every finger joint mimics ``hand_grip``), so the range is sampled densely along the
grip; each phalanx's cylinder is taken as the capsule around it and the palm as its box, so
a distance found is never larger than the true one. :func:`srdf`, :func:`controllers_yaml`
and :func:`joint_limits_yaml` write the three files of ``config/moveit/`` for a prefix;
``tools/moveit_config`` is the command that writes them.
"""

import math

from tcp_muscle_control.description.model import link_poses, rotate

#: Pairs closer than this at some grip position stay checked, m.
MARGIN_M = 0.003
#: Grip positions sampled over its range.
GRIP_SAMPLES = 201
# Points along a capsule's axis when it is measured against a box.
_AXIS_SAMPLES = 64


def _shapes(model):
    """Return ``{link: (kind, dims, offset)}`` of every link with collision geometry."""
    shapes = {}
    for link in model.robot.links:
        if link.collision is None:
            continue
        geometry = link.collision.geometry
        origin = link.collision.origin
        offset = tuple(origin.xyz) if origin is not None and origin.xyz else (0.0, 0.0, 0.0)
        kind = type(geometry).__name__
        if kind == 'Cylinder':
            shapes[link.name] = ('capsule', (geometry.radius, geometry.length), offset)
        elif kind == 'Box':
            shapes[link.name] = ('box', tuple(geometry.size), offset)
        else:
            raise ValueError(f'{link.name}: no distance for a {kind} collision geometry')
    return shapes


def _place(shape, pose):
    kind, dims, offset = shape
    position, rotation = pose
    centre = tuple(p + s for p, s in zip(position, rotate(rotation, offset)))
    if kind == 'capsule':
        radius, length = dims
        half = rotate(rotation, (0.0, 0.0, length / 2))
        return kind, (tuple(c - h for c, h in zip(centre, half)),
                      tuple(c + h for c, h in zip(centre, half)), radius)
    axes = [rotate(rotation, a) for a in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
    return kind, (centre, axes, tuple(d / 2 for d in dims))


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def _segment_distance(p1, q1, p2, q2):
    """Return the distance between segments p1q1 and p2q2 (closest points, clamped)."""
    d1, d2, r = _sub(q1, p1), _sub(q2, p2), _sub(p1, p2)
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    denom = a * e - b * b
    s = min(1.0, max(0.0, (b * f - c * e) / denom)) if denom > 1e-18 else 0.0
    t = (b * s + f) / e if e > 1e-18 else 0.0
    if t < 0.0 or t > 1.0:
        t = min(1.0, max(0.0, t))
        s = min(1.0, max(0.0, (b * t - c) / a)) if a > 1e-18 else 0.0
    c1 = tuple(p + s * d for p, d in zip(p1, d1))
    c2 = tuple(p + t * d for p, d in zip(p2, d2))
    return math.dist(c1, c2)


def _point_box_distance(point, box):
    centre, axes, half = box
    local = _sub(point, centre)
    outside = [max(0.0, abs(_dot(local, axis)) - h) for axis, h in zip(axes, half)]
    return math.sqrt(sum(o * o for o in outside))


def _distance(a, b):
    """Return a lower bound of the distance between two placed shapes, m (0: touching)."""
    if a[0] == 'box':
        a, b = b, a
    if a[0] == 'box':
        raise ValueError('two boxes: not a pair of this hand')
    p, q, radius = a[1]
    if b[0] == 'capsule':
        p2, q2, radius2 = b[1]
        return max(0.0, _segment_distance(p, q, p2, q2) - radius - radius2)
    # Against a box: the axis sampled, less half a step (no point of the axis is farther
    # than that from a sample).
    step = math.dist(p, q) / (_AXIS_SAMPLES - 1)
    nearest = min(_point_box_distance(tuple(x + (y - x) * i / (_AXIS_SAMPLES - 1)
                                            for x, y in zip(p, q)), b[1])
                  for i in range(_AXIS_SAMPLES))
    return max(0.0, nearest - step / 2 - radius)


def _adjacent(model, shapes):
    """Return the pairs of links with geometry that are adjacent in the tree."""
    parent_of = {j.child: j.parent for j in model.robot.joints}

    def geometric_parent(link):
        link = parent_of.get(link)
        while link is not None and link not in shapes:
            link = parent_of.get(link)
        return link
    return {tuple(sorted((link, geometric_parent(link)))) for link in shapes
            if geometric_parent(link) is not None}


def disabled_pairs(model, margin_m=MARGIN_M, samples=GRIP_SAMPLES):
    """
    Return ``[(link1, link2, reason)]``, sorted: ``Adjacent`` and ``Never`` pairs.

    :param model: the hand's :class:`~tcp_muscle_control.description.model.HandModel`.
    :param margin_m: a pair that comes closer than this stays checked.
    :param samples: grip positions sampled over the grip joint's limits.
    """
    shapes = _shapes(model)
    adjacent = _adjacent(model, shapes)
    grip = model.robot.joint_map[model.grip_joint].limit
    fixed = model.fixed_transforms()
    nearest = {}
    for i in range(samples):
        position = grip.lower + (grip.upper - grip.lower) * i / (samples - 1)
        poses = link_poses(fixed + model.moving_transforms(model.positions(position)))
        placed = {link: _place(shape, poses[link]) for link, shape in shapes.items()}
        links = sorted(placed)
        for k, a in enumerate(links):
            for b in links[k + 1:]:
                if (a, b) not in adjacent:
                    d = _distance(placed[a], placed[b])
                    nearest[a, b] = min(d, nearest.get((a, b), math.inf))
    pairs = [(a, b, 'Adjacent') for a, b in adjacent]
    pairs += [(a, b, 'Never') for (a, b), d in nearest.items() if d >= margin_m]
    return sorted(pairs)


def srdf(model, robot_name='hbs2_hand', parent_link=None):
    """
    Return the SRDF text: group ``hand``, states ``open`` and ``close``, the end effector.

    :param parent_link: the end effector's parent link (default: the description's root).
    """
    p = model.prefix
    grip = model.robot.joint_map[model.grip_joint].limit
    parent_link = parent_link or model.robot.get_root()
    lines = ['<?xml version="1.0"?>',
             '<!-- The HBS 2.0 hand for MoveIt, written by tools/moveit_config from the',
             '     description (doc/description.md); regenerate it, never edit it. -->',
             f'<robot name="{robot_name}">',
             f'  <!-- One active joint, {model.grip_joint}: the finger joints mimic it. -->',
             f'  <group name="{p}hand">',
             f'    <joint name="{model.grip_joint}"/>']
    lines += [f'    <joint name="{name}"/>' for name in model.joint_names[1:]]
    lines += ['  </group>',
              f'  <group_state name="open" group="{p}hand">',
              f'    <joint name="{model.grip_joint}" value="{grip.lower:g}"/>',
              '  </group_state>',
              f'  <group_state name="close" group="{p}hand">',
              f'    <joint name="{model.grip_joint}" value="{grip.upper:g}"/>',
              '  </group_state>',
              f'  <end_effector name="{p}hand_ee" parent_link="{parent_link}" '
              f'group="{p}hand"/>']
    lines += [f'  <disable_collisions link1="{a}" link2="{b}" reason="{reason}"/>'
              for a, b, reason in disabled_pairs(model)]
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


def controllers_yaml(model, namespace='hand', max_effort_n=0.05):
    """
    Return ``moveit_controllers.yaml``: one GripperCommand controller on the hand's server.

    MoveIt's simple controller manager calls ``<controller>/<action_ns>``, so a controller
    named after the hand namespace reaches ``<ns>/gripper_cmd``.
    """
    return '\n'.join([
        '# MoveIt: the hand as one GripperCommand controller (written by tools/moveit_config).',
        '# The action is <controller name>/<action_ns>: here /' + namespace + '/gripper_cmd.',
        'moveit_controller_manager: moveit_simple_controller_manager/'
        'MoveItSimpleControllerManager',
        'moveit_simple_controller_manager:',
        '  controller_names:',
        f'    - {namespace}',
        f'  {namespace}:',
        '    type: GripperCommand',
        '    action_ns: gripper_cmd',
        '    default: true',
        '    joints:',
        f'      - {model.grip_joint}',
        f'    max_effort: {float(max_effort_n)!r}   # N per finger of gripper_fingers', ''])


def joint_limits_yaml(model):
    """Return ``joint_limits.yaml``: the grip joint's limits, from the description."""
    limit = model.robot.joint_map[model.grip_joint].limit
    return '\n'.join([
        "# MoveIt's joint limits of the hand (written by tools/moveit_config from urdf/).",
        '# The grip is a fraction, 0 = open, 1 = closed; its effort is the summed force of',
        '# the fingers, N. The finger joints mimic it and need no limits of their own here.',
        'joint_limits:',
        f'  {model.grip_joint}:',
        '    has_velocity_limits: true',
        f'    max_velocity: {float(limit.velocity)!r}',
        '    has_acceleration_limits: false',
        '    max_acceleration: 0.0',
        '    has_effort_limits: true',
        f'    max_effort: {float(limit.effort)!r}', ''])
