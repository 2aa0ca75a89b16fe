"""
The joints of ``<ns>/joint_states``: the grip, its mimic joints, their positions and efforts.

:class:`GripJoints` answers what a joint-state publisher needs: the names (the grip first,
then every joint that mimics it, in the description's order), each joint's position from the
grip by its ``<mimic>`` (``multiplier * grip + offset``) and each joint's effort from the
measured forces. :func:`from_dimensions` builds it from the dimensions file by the rule the
macro writes the ``<mimic>`` elements with (``multiplier = travel / (upper - lower)``,
``offset = -lower * multiplier``), without xacro or a URDF parser, so the hand's start
expands nothing; :class:`~.model.HandModel` builds the same from an expanded URDF (the test
of the description checks that both agree).
"""

from tcp_muscle_control.description.dimensions import load_dimensions
from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT


class GripJoints:
    """
    One hand's joint states: the grip joint and ``mimics``, ``{joint: (multiplier, offset)}``.

    :param mimics: every joint that mimics the grip, in the description's order.
    :param prefix: the hand's prefix; the grip joint is ``<prefix>hand_grip``.
    """

    def __init__(self, mimics, prefix=''):
        self.prefix = prefix
        self.grip_joint = f'{prefix}{GRIP_JOINT}'
        self._mimics = dict(mimics)
        #: The names of ``joint_states``: the grip, then its mimic joints.
        self.joint_names = (self.grip_joint, *self._mimics)
        #: finger -> its joints (by the ``<prefix><finger>_`` start of their names).
        self.finger_joints = {f: tuple(n for n in self._mimics if n.startswith(f'{prefix}{f}_'))
                              for f in FINGERS}

    @property
    def mimics(self):
        """``{joint: (multiplier, offset)}`` of every joint that mimics the grip."""
        return dict(self._mimics)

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


def from_dimensions(prefix='', dims=None):
    """
    Return the :class:`GripJoints` the macro's description of ``dims`` has.

    :param dims: the dimensions (:func:`~.dimensions.load_dimensions`); default, the
        package's own file.
    """
    dims = load_dimensions() if dims is None else dims
    lower, upper = dims['grip']['lower'], dims['grip']['upper']
    span = upper - lower
    mimics = {}
    # The macro instantiates the fingers thumb first, as FINGERS orders them.
    for finger in FINGERS:
        for ph in dims['fingers'][finger]['phalanges']:
            mimics[f'{prefix}{finger}_{ph["name"]}_joint'] = (
                ph['travel'] / span, -lower * ph['travel'] / span)
    return GripJoints(mimics, prefix)
