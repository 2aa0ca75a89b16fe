"""
The hand's recordable topics: names, types and the QoS of the public topic API.

One table, a function of the hand's namespace (default ``/hand``), for the recorder (what
to subscribe to and how), the player (what to offer when a bag carries no QoS) and the
regression (which topic means what for a finger). Names are built with
:mod:`tcp_muscle_control.hand_names`.
"""

from dataclasses import dataclass
from typing import Optional

from tcp_muscle_control.bag.storage import QosSpec
from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, finger_topic,
                                           FINGERS, hand_topic, join, NamespaceError)

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'

SENSOR_DATA = QosSpec('best_effort', 'volatile', 5)
LATCHED_SETPOINT = QosSpec('reliable', 'transient_local', 1)
COMMAND = QosSpec('reliable', 'volatile', 10)
# rclpy's qos_profile_parameter_events.
PARAMETER_EVENTS = QosSpec('reliable', 'volatile', 1000)

DIAGNOSTICS_TOPIC = '/diagnostics'
PARAMETER_EVENTS_TOPIC = '/parameter_events'


@dataclass(frozen=True)
class TopicSpec:
    """
    A topic the recorder subscribes to: name, ROS 2 type and subscription QoS.

    ``msgdef`` is the ``.msg`` definition of a type outside the Jazzy typestore (None: the
    typestore's, or the one its installed package provides).
    """

    name: str
    msgtype: str
    qos: QosSpec
    msgdef: Optional[str] = None


def setpoints_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/force_setpoints`` (sensor_msgs/JointState)."""
    return hand_topic(namespace, 'force_setpoints')


def estop_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/estop`` (std_msgs/Bool)."""
    return hand_topic(namespace, 'estop')


def trajectory_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/force_trajectory`` (trajectory_msgs/JointTrajectory)."""
    return hand_topic(namespace, 'force_trajectory')


def force_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/force`` (geometry_msgs/WrenchStamped)."""
    return finger_topic(namespace, finger, 'force')


def setpoint_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/force_setpoint`` (std_msgs/Float64)."""
    return finger_topic(namespace, finger, 'force_setpoint')


def command_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/voltage_squared`` (std_msgs/Float64)."""
    return finger_topic(namespace, finger, 'voltage_squared')


def applied_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/applied_voltage_squared`` (std_msgs/Float64)."""
    return finger_topic(namespace, finger, 'applied_voltage_squared')


# The historical names of the default namespace.
SETPOINTS_TOPIC = setpoints_topic()
ESTOP_TOPIC = estop_topic()
TRAJECTORY_TOPIC = trajectory_topic()


def finger_topics(finger, namespace=DEFAULT_NAMESPACE):
    """Return the four per-finger topics of ``finger``."""
    return (TopicSpec(setpoint_topic(finger, namespace), FLOAT64, LATCHED_SETPOINT),
            TopicSpec(force_topic(finger, namespace), WRENCH_STAMPED, SENSOR_DATA),
            TopicSpec(command_topic(finger, namespace), FLOAT64, COMMAND),
            TopicSpec(applied_topic(finger, namespace), FLOAT64, COMMAND))


def hand_topics(fingers=FINGERS, diagnostics=True, parameter_events=True,
                namespace=DEFAULT_NAMESPACE):
    """
    Every topic ``record`` subscribes to by default, in a stable order.

    :param fingers: fingers whose per-finger topics to include.
    :param diagnostics: include ``/diagnostics`` (1 Hz, the largest messages).
    :param parameter_events: include ``/parameter_events``.
    :param namespace: the hand's namespace.
    """
    out = [TopicSpec(setpoints_topic(namespace), JOINT_STATE, LATCHED_SETPOINT),
           TopicSpec(trajectory_topic(namespace), JOINT_TRAJECTORY, LATCHED_SETPOINT),
           TopicSpec(estop_topic(namespace), BOOL, LATCHED_SETPOINT)]
    for finger in fingers:
        out.extend(finger_topics(finger, namespace))
    if diagnostics:
        out.append(TopicSpec(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY, COMMAND))
    if parameter_events:
        out.append(TopicSpec(PARAMETER_EVENTS_TOPIC, PARAMETER_EVENT, PARAMETER_EVENTS))
    return tuple(out)


def spec_for(topic, namespace=DEFAULT_NAMESPACE):
    """Return the :class:`TopicSpec` of a known hand topic, or None."""
    for spec in hand_topics(namespace=namespace):
        if spec.name == topic:
            return spec
    return None


def move_topic(topic, old, new):
    """Rename ``topic`` from namespace ``old`` into ``new``; names outside ``old`` stay."""
    prefix = join(old, '')
    if old == new or not topic.startswith(prefix):
        return topic
    return join(new, topic[len(prefix):])


def hand_namespaces(topic_types, inputs=('voltage_squared', 'applied_voltage_squared')):
    """
    Return the namespaces of the hands whose topics a bag holds, sorted.

    A hand is in ``<ns>`` when, for some finger, ``<ns>/<finger>/force`` is a WrenchStamped
    and one of ``<ns>/<finger>/<input>`` a Float64 (a robot bag's other topics, whatever
    their names and types, are not taken for one).

    :param topic_types: ``{topic: msgtype}`` of the bag.
    :param inputs: the per-finger Float64 topic names that count.
    """
    found = set()
    for topic, msgtype in topic_types.items():
        head, _, tail = topic.rpartition('/')
        namespace, _, finger = head.rpartition('/')
        if tail != 'force' or msgtype != WRENCH_STAMPED or finger not in FINGERS:
            continue
        namespace = namespace or '/'
        try:
            check_namespace(namespace, relative_ok=False)
        except NamespaceError:
            continue
        if any(topic_types.get(finger_topic(namespace, finger, name)) == FLOAT64
               for name in inputs):
            found.add(namespace)
    return sorted(found)


def resolve_namespace(topic_types, namespace=None, source='the bag', inputs=None):
    """
    Choose the hand's namespace in a bag: the one given, else the only one it holds.

    :param topic_types: ``{topic: msgtype}`` of the bag.
    :param namespace: the namespace asked for (``--namespace``), or None to detect it.
    :param inputs: as :func:`hand_namespaces` (default: the V**2 command and applied V**2).
    :return: ``(namespace, note)``: the fully qualified namespace and one line saying which
        was used and why.
    :raises NamespaceError: for an invalid namespace, one the bag holds no hand in, or,
        when detecting, a bag with several hands.
    """
    kwargs = {} if inputs is None else {'inputs': inputs}
    present = hand_namespaces(topic_types, **kwargs)
    listed = ', '.join(present) or 'none'
    if namespace is not None:
        namespace = check_namespace(namespace)
        if present and namespace not in present:
            raise NamespaceError(f'namespace {namespace!r}: no hand topics under it in '
                                 f'{source} (hands found: {listed})')
        return namespace, f'namespace {namespace} (--namespace)'
    if len(present) > 1:
        raise NamespaceError(f'{source} holds several hands ({listed}); choose one with '
                             '--namespace')
    if present:
        return present[0], f'namespace {present[0]} (detected from {source})'
    return DEFAULT_NAMESPACE, f'namespace {DEFAULT_NAMESPACE} (default; no hand found in ' \
        f'{source})'
