"""
The hand's recordable topics: names, types and QoS, from :mod:`tcp_muscle_control.contract`.

One table, a function of the hand's namespace (default ``/hand``), for the recorder (what
to subscribe to and how), the player (what to offer when a bag carries no QoS) and the
regression (which topic means what for a finger). Names are built with
:mod:`tcp_muscle_control.hand_names`.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

from tcp_muscle_control import contract
from tcp_muscle_control.bag.storage import QosSpec
from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, finger_topic,
                                           FINGERS, join, NamespaceError)

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'


def bag_qos(qos):
    """Return the :class:`QosSpec` (as bags store QoS) of a contract profile."""
    return QosSpec(qos.reliability, qos.durability, qos.depth)


SENSOR_DATA = bag_qos(contract.SENSOR_DATA)
LATCHED_SETPOINT = bag_qos(contract.LATCHED)
COMMAND = bag_qos(contract.COMMAND)
PARAMETER_EVENTS = bag_qos(contract.PARAMETER_EVENTS)

DIAGNOSTICS_TOPIC = '/diagnostics'
PARAMETER_EVENTS_TOPIC = '/parameter_events'


@dataclass(frozen=True)
class TopicSpec:
    """
    A topic the recorder subscribes to: name, ROS 2 type and QoS.

    ``qos`` is what a replaying publisher offers when the bag stores none (the hand's own
    writers', or HandClient's for a command); ``readers`` the recorder's subscriptions (a
    command input's :func:`~tcp_muscle_control.contract.any_writer`, else ``(qos,)``).
    ``msgdef`` is the ``.msg`` definition of a type outside the Jazzy typestore (None: the
    typestore's, or the one its installed package provides).
    """

    name: str
    msgtype: str
    qos: QosSpec
    msgdef: Optional[str] = None
    readers: Tuple[QosSpec, ...] = ()

    @property
    def subscriptions(self):
        """The QoS of each subscription the recorder creates for this topic."""
        return self.readers or (self.qos,)


def topic_spec(endpoint, namespace=DEFAULT_NAMESPACE, finger=None):
    """Return the :class:`TopicSpec` of a contract topic in ``namespace``."""
    if endpoint.command:
        readers = endpoint.readers
    elif endpoint.readers:
        readers = endpoint.readers[:1]
    else:
        readers = (endpoint.writer,)
    return TopicSpec(endpoint.full_name(namespace, finger), endpoint.type,
                     bag_qos(endpoint.writer or contract.LATCHED),
                     readers=tuple(bag_qos(q) for q in readers))


def _named(name, namespace, finger=None):
    return topic_spec(contract.endpoint(name), namespace, finger)


def setpoints_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/force_setpoints`` (sensor_msgs/JointState)."""
    return _named('force_setpoints', namespace).name


def estop_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/estop`` (std_msgs/Bool)."""
    return _named('estop', namespace).name


def trajectory_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/force_trajectory`` (trajectory_msgs/JointTrajectory)."""
    return _named('force_trajectory', namespace).name


def status_topic(namespace=DEFAULT_NAMESPACE):
    """``<ns>/force_status`` (diagnostic_msgs/DiagnosticArray)."""
    return _named('force_status', namespace).name


def force_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/force`` (geometry_msgs/WrenchStamped)."""
    return _named('force', namespace, finger).name


def setpoint_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/force_setpoint`` (std_msgs/Float64)."""
    return _named('force_setpoint', namespace, finger).name


def command_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/voltage_squared`` (std_msgs/Float64)."""
    return _named('voltage_squared', namespace, finger).name


def applied_topic(finger, namespace=DEFAULT_NAMESPACE):
    """``<ns>/<finger>/applied_voltage_squared`` (std_msgs/Float64)."""
    return _named('applied_voltage_squared', namespace, finger).name


# The historical names of the default namespace.
SETPOINTS_TOPIC = setpoints_topic()
ESTOP_TOPIC = estop_topic()
TRAJECTORY_TOPIC = trajectory_topic()

# The contract's topics that record leaves out by default: rcl's log, and the TF topics, which
# carry every frame of a robot besides the hand's (robot_description and joint_states have
# the hand's).
NOT_RECORDED = ('/rosout', '/tf', '/tf_static')
# In the order of the bags recorded before the contract.
_FINGER_ORDER = ('force_setpoint', 'force', 'voltage_squared', 'applied_voltage_squared')
_HAND_ORDER = ('force_setpoints', 'force_trajectory', 'estop')


def _order(ep):
    for rank, names in enumerate((_HAND_ORDER, _FINGER_ORDER)):
        if ep.name in names:
            return rank, names.index(ep.name)
    return 2 + (ep.level == 'global'), 0


def finger_topics(finger, namespace=DEFAULT_NAMESPACE):
    """Return the per-finger topics of ``finger`` (the contract's, in a stable order)."""
    eps = sorted((ep for ep in contract.ENDPOINTS if ep.kind == 'topic'
                  and ep.level == 'finger'), key=_order)
    return tuple(topic_spec(ep, namespace, finger) for ep in eps)


def hand_topics(fingers=FINGERS, diagnostics=True, parameter_events=True,
                namespace=DEFAULT_NAMESPACE):
    """
    Every topic ``record`` subscribes to by default, in a stable order.

    Every topic of the contract that the hand writes or reads, but ``/rosout``.

    :param fingers: fingers whose per-finger topics to include.
    :param diagnostics: include ``/diagnostics`` (1 Hz, the largest messages).
    :param parameter_events: include ``/parameter_events``.
    :param namespace: the hand's namespace.
    """
    skip = set(NOT_RECORDED)
    if not diagnostics:
        skip.add(DIAGNOSTICS_TOPIC)
    if not parameter_events:
        skip.add(PARAMETER_EVENTS_TOPIC)
    eps = sorted((ep for ep in contract.ENDPOINTS if ep.kind == 'topic'
                  and ep.level != 'finger' and ep.name not in skip), key=_order)
    out = [topic_spec(ep, namespace) for ep in eps if ep.level == 'hand']
    for finger in fingers:
        out.extend(finger_topics(finger, namespace))
    out.extend(topic_spec(ep, namespace) for ep in eps if ep.level == 'global')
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
