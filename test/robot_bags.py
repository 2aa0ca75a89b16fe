"""
Robot-like bags for the tests, made from a fixture of test/data without ROS.

A bag recorded on a robot holds the hand's topics among others of any type: here a topic of
a custom message type (``acme_msgs/msg/GripperState``, stored with its own definition, as
``ros2 bag record`` stores every type) and ``/tf``. The hand's topics and its controllers'
``/parameter_events`` can also be moved to another namespace, as a namespaced hand records.
"""

import dataclasses
from pathlib import Path
import sqlite3

from tcp_muscle_control.bag.storage import BagReader, BagWriter
from tcp_muscle_control.bag.topics import COMMAND, move_topic, SENSOR_DATA

HAND = '/hand'

GRIPPER_TYPE = 'acme_msgs/msg/GripperState'
GRIPPER_TOPIC = '/acme/gripper/state'
GRIPPER_MSG = '''\
# The state of an ACME parallel gripper.
std_msgs/Header header
float64 position_m
float64 effort_n
bool grasped
string mode
'''
TF_TYPE = 'tf2_msgs/msg/TFMessage'


def _gripper(types, stamp_ns, k):
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id='gripper')
    return types[GRIPPER_TYPE](header=header, position_m=0.001 * k, effort_n=0.5 * k,
                               grasped=k % 2 == 1, mode='hold')


def _tf(types, stamp_ns, k):
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id='base_link')
    transform = types['geometry_msgs/msg/Transform'](
        translation=types['geometry_msgs/msg/Vector3'](x=0.01 * k, y=0.0, z=0.3),
        rotation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    return types[TF_TYPE](transforms=[types['geometry_msgs/msg/TransformStamped'](
        header=header, child_frame_id='hand_base', transform=transform)])


def write_robot_bag(source, target, storage='mcap', namespaces=(HAND,), extra=True):
    """
    Rewrite ``source`` as a robot's bag at ``target``.

    :param namespaces: the hands: a copy of ``source``'s ``/hand/...`` topics and controller
        parameters is moved into each (``('/left_hand', '/right_hand')`` for two hands).
    :param extra: add the custom-type topic and ``/tf`` (one message per force sample).
    :return: the number of custom-type messages written (as many ``/tf`` ones).
    """
    count = 0
    with BagReader(source) as bag, BagWriter(target, storage) as writer:
        for name, info in bag.topics.items():
            for namespace in namespaces:
                writer.add_topic(move_topic(name, HAND, namespace), info.msgtype,
                                 info.offered_qos)
        if extra:
            writer.add_topic(GRIPPER_TOPIC, GRIPPER_TYPE, [SENSOR_DATA], msgdef=GRIPPER_MSG)
            writer.add_topic('/tf', TF_TYPE, [COMMAND])
        types = writer.types()
        for item, msg in bag.decoded():
            for namespace in namespaces:
                topic = move_topic(item.topic, HAND, namespace)
                if item.topic == '/parameter_events' and namespace != HAND:
                    moved = dataclasses.replace(msg, node=move_topic(msg.node, HAND, namespace))
                    writer.write_message(topic, item.timestamp_ns, moved, item.msgtype)
                else:
                    writer.write(topic, item.timestamp_ns, item.data)
            if extra and item.topic.endswith('/force'):
                writer.write_message(GRIPPER_TOPIC, item.timestamp_ns + 1000,
                                     _gripper(types, item.timestamp_ns, count), GRIPPER_TYPE)
                writer.write_message('/tf', item.timestamp_ns + 2000,
                                     _tf(types, item.timestamp_ns, count), TF_TYPE)
                count += 1
    return count


def drop_definition(bag_dir, msgtype):
    """Remove ``msgtype``'s stored definition from a sqlite3 bag (an older recorder's)."""
    db = next(Path(bag_dir).glob('*.db3'))
    with sqlite3.connect(db) as conn:
        conn.execute('DELETE FROM message_definitions WHERE topic_type = ?', (msgtype,))


def write_split_bag(source, target, max_bag_duration_s, storage='mcap'):
    """
    Copy ``source`` into a bag split every ``max_bag_duration_s``, as ``record`` splits.

    Topics, QoS, custom data (the parameter snapshot) and messages are the same.

    :return: the storage files written.
    """
    with BagReader(source) as bag:
        with BagWriter(target, storage, max_bag_duration_s=max_bag_duration_s) as writer:
            for name, info in bag.topics.items():
                writer.add_topic(name, info.msgtype, info.offered_qos)
            for key, value in bag.custom_data.items():
                writer.set_custom_data(key, value)
            for item in bag.messages():
                writer.write(item.topic, item.timestamp_ns, item.data)
            return writer.files
