"""
The hand's recordable topics: names, types and the QoS of the public topic API.

One table for the recorder (what to subscribe to and how), the player (what to offer when a
bag carries no QoS) and the regression (which topic means what for a finger).
"""

from dataclasses import dataclass

from tcp_muscle_control.bag.storage import QosSpec
from tcp_muscle_control.core.params import FINGERS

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

SETPOINTS_TOPIC = '/hand/force_setpoints'
ESTOP_TOPIC = '/hand/estop'
TRAJECTORY_TOPIC = '/hand/force_trajectory'
DIAGNOSTICS_TOPIC = '/diagnostics'
PARAMETER_EVENTS_TOPIC = '/parameter_events'


@dataclass(frozen=True)
class TopicSpec:
    """A topic the recorder subscribes to: name, ROS 2 type and subscription QoS."""

    name: str
    msgtype: str
    qos: QosSpec


def force_topic(finger):
    return f'/hand/{finger}/force'


def setpoint_topic(finger):
    return f'/hand/{finger}/force_setpoint'


def command_topic(finger):
    return f'/hand/{finger}/voltage_squared'


def applied_topic(finger):
    return f'/hand/{finger}/applied_voltage_squared'


def finger_topics(finger):
    """Return the four per-finger topics of ``finger``."""
    return (TopicSpec(setpoint_topic(finger), FLOAT64, LATCHED_SETPOINT),
            TopicSpec(force_topic(finger), WRENCH_STAMPED, SENSOR_DATA),
            TopicSpec(command_topic(finger), FLOAT64, COMMAND),
            TopicSpec(applied_topic(finger), FLOAT64, COMMAND))


def hand_topics(fingers=FINGERS, diagnostics=True, parameter_events=True):
    """
    Every topic ``record`` subscribes to by default, in a stable order.

    :param fingers: fingers whose per-finger topics to include.
    :param diagnostics: include ``/diagnostics`` (1 Hz, the largest messages).
    :param parameter_events: include ``/parameter_events``.
    """
    out = [TopicSpec(SETPOINTS_TOPIC, JOINT_STATE, LATCHED_SETPOINT),
           TopicSpec(TRAJECTORY_TOPIC, JOINT_TRAJECTORY, LATCHED_SETPOINT),
           TopicSpec(ESTOP_TOPIC, BOOL, LATCHED_SETPOINT)]
    for finger in fingers:
        out.extend(finger_topics(finger))
    if diagnostics:
        out.append(TopicSpec(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY, COMMAND))
    if parameter_events:
        out.append(TopicSpec(PARAMETER_EVENTS_TOPIC, PARAMETER_EVENT, PARAMETER_EVENTS))
    return tuple(out)


def spec_for(topic):
    """Return the :class:`TopicSpec` of a known hand topic, or None."""
    for spec in hand_topics():
        if spec.name == topic:
            return spec
    return None
