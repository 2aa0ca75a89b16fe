"""
The hand's names: its five fingers, and its ROS names (one namespace, the rest relative to it).

A leaf module: every layer may import it, and it imports nothing of the package.

The nodes never write the hand's prefix: the drivers and the muscle simulator run in the hand
namespace ``<ns>`` (default ``/hand``) and use relative names (``<finger>/force``,
``estop``); each controller runs in ``<ns>/<finger>`` and reaches the hand-level topics
(``<ns>/force_setpoints``, ``<ns>/estop``) through :func:`parent_namespace` of its own
namespace. Only the true globals are absolute (``/diagnostics``, ``/parameter_events``).

Tools that talk to a running hand from outside it (demo, record, replay, regress, identify,
tune, bench) take ``--namespace`` and build fully qualified names with :func:`hand_topic`
and :func:`finger_topic`. This module is pure: it never imports rclpy.
"""

import re

#: The five fingers, thumb first: the order of every per-finger array and table.
FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')

DEFAULT_NAMESPACE = '/hand'
# One token of a ROS 2 name (design article "Topic and Service name mapping"): letters,
# digits and underscores, not starting with a digit; no '__' (reserved), no '~' or '{}' in a
# namespace.
_TOKEN = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
# The sim bus of the default namespace keeps its historical name.
DEFAULT_SIM_BUS = 'tcp_muscle_sim'


class NamespaceError(ValueError):
    """A namespace that ROS would refuse; the message names it and says why."""


def check_namespace(namespace, relative_ok=True):
    """
    Return ``namespace`` as a fully qualified namespace (``/a/b``), or raise.

    :param namespace: ``/left_hand``, ``left_hand`` (taken as ``/left_hand``) or ``/robot/hand``.
    :param relative_ok: accept a name without the leading ``/`` (tools and CLI flags); False
        for a node's resolved namespace, which rcl always makes absolute.
    :raises NamespaceError: on an empty name, a space or other character ROS refuses, an
        empty token (``a//b``), a trailing ``/`` or ``__`` in a token.
    """
    if not isinstance(namespace, str):
        raise NamespaceError(f'namespace {namespace!r}: expected a string')
    text = namespace
    if text == '':
        raise NamespaceError("namespace '': empty (use '/' for the root namespace)")
    if text == '/':
        return '/'
    if not text.startswith('/'):
        if not relative_ok:
            raise NamespaceError(f'namespace {namespace!r}: expected a fully qualified name')
        text = '/' + text
    if text.endswith('/'):
        raise NamespaceError(f'namespace {namespace!r}: must not end with /')
    for token in text[1:].split('/'):
        if token == '':
            raise NamespaceError(f'namespace {namespace!r}: empty token (//)')
        if not _TOKEN.match(token):
            raise NamespaceError(
                f'namespace {namespace!r}: token {token!r} is not a valid ROS name (letters, '
                'digits and _ only, not starting with a digit)')
        if '__' in token:
            raise NamespaceError(f'namespace {namespace!r}: token {token!r} contains __, '
                                 'which ROS reserves')
    return text


def join(namespace, *relative):
    """Fully qualified name of ``relative`` parts under ``namespace`` (``/`` handled)."""
    base = '' if namespace == '/' else namespace
    return '/'.join([base, *relative])


def hand_topic(namespace, name):
    """``<ns>/<name>``: a hand-level topic or service (``force_setpoints``, ``estop``)."""
    return join(check_namespace(namespace), name)


def finger_topic(namespace, finger, name):
    """``<ns>/<finger>/<name>``: a per-finger topic or service (``force``, ``tare``)."""
    return join(check_namespace(namespace), finger, name)


def controller_node(namespace, finger):
    """Fully qualified name of a finger's controller node: ``<ns>/<finger>/force_controller``."""
    return join(check_namespace(namespace), finger, 'force_controller')


def node_name(namespace, name):
    """Fully qualified name of a hand-level node (``dac_driver``, ``load_cell_driver``)."""
    return join(check_namespace(namespace), name)


def parent_namespace(namespace):
    """
    Return the namespace one level up: ``/hand/thumb`` -> ``/hand``, ``/thumb`` -> ``/``.

    A controller runs in ``<ns>/<finger>``; its hand-level topics live in ``<ns>``.
    """
    ns = check_namespace(namespace, relative_ok=False)
    if ns == '/':
        return '/'
    head = ns.rsplit('/', 1)[0]
    return head or '/'


def last_token(namespace):
    """Return the last token of a namespace (``/hand/thumb`` -> ``thumb``), '' for the root."""
    return namespace.rstrip('/').rsplit('/', 1)[-1]


def default_sim_bus(namespace):
    """
    Return the shared-memory sim bus name of the hand in ``namespace``.

    ``/hand`` keeps ``tcp_muscle_sim``; any other namespace gets its own bus
    (``/left_hand`` -> ``tcp_muscle_sim_left_hand``, ``/robot/hand`` ->
    ``tcp_muscle_sim_robot_hand``), so two simulated hands need no extra flag.
    """
    ns = check_namespace(namespace)
    if ns == DEFAULT_NAMESPACE:
        return DEFAULT_SIM_BUS
    suffix = ns.strip('/').replace('/', '_') or 'root'
    return f'{DEFAULT_SIM_BUS}_{suffix}'


#: The hand's one actuated joint in its description (urdf/), after the frame prefix.
GRIP_JOINT = 'hand_grip'


def load_cell_frame(frame_prefix, finger):
    """
    Return a load cell's frame, ``<frame_prefix><finger>_load_cell``.

    The load-cell driver stamps it as ``header.frame_id``; the description (urdf/) has a link
    of this name per finger when its ``prefix`` is the same ``frame_prefix``.
    """
    return f'{frame_prefix}{finger}_load_cell'
