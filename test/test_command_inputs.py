"""
A command input's readers pass each message on once: with MessageInfo, and without it.

The rules of :class:`~tcp_muscle_control.contract_ros.CommandInput` on a real node (its three
subscriptions exist), fed the sample identities and the copies its readers would see.
"""

import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from std_msgs.msg import Bool, Float64

from conftest import wait_until
from tcp_muscle_control import contract
from tcp_muscle_control.contract_ros import (CommandInput, profile, QosWatch, RECHECK_S,
                                             use_message_info)
from tcp_muscle_control.input_order import COPY_WINDOW_S

pytestmark = pytest.mark.dds


def test_a_message_is_passed_on_once_and_never_after_a_newer_one(rclpy_context):
    node = Node('accept_check', context=rclpy_context)
    try:
        passed = []
        ci = CommandInput(node, Bool, '/accept_check/estop', passed.append,
                          contract.any_writer(), always=lambda msg: msg.data)
        assert len(ci.subscriptions) == 3

        def info(stamp, seq, received=None):
            return {'source_timestamp': stamp, 'publication_sequence_number': seq,
                    'received_timestamp': stamp + 1000 if received is None else received}
        # One sample through three readers: once.
        assert [ci.accept(Bool(data=False), info(100, 1)) for _ in range(3)] == \
            [True, False, False]
        # Another writer's sample at the same instant is another message.
        assert ci.accept(Bool(data=False), info(100, 7))
        # A release the readers reordered behind a later sample of its writer is dropped;
        # an e-stop never is; another writer's sample (its own sequence) is not compared.
        assert ci.accept(Bool(data=False), info(200, 9))
        assert not ci.accept(Bool(data=False), info(150, 8))
        assert ci.accept(Bool(data=True), info(150, 7))
        # (its clock 30 s behind the hand's: never ordered against the first writer's)
        assert ci.accept(Bool(data=False), info(150, 3, received=150 + 30 * 10 ** 9))
        assert (ci.duplicates, ci.superseded) == (2, 1)
        assert ci.dropped == {'copy': 2, 'older': 1}
        # Without the sample's identity (another rmw), every copy is passed on.
        assert ci.accept(Bool(data=False), info(0, 0))
        keep_all = CommandInput(node, Bool, '/accept_check/estop', passed.append,
                                contract.any_writer(), newest_only=False)
        assert keep_all.accept(Bool(data=False), info(200, 2))
        assert keep_all.accept(Bool(data=False), info(150, 8))
        assert not keep_all.accept(Bool(data=False), info(150, 8))
    finally:
        node.destroy_node()


def test_without_message_info_a_copy_is_an_equal_message_from_another_reader(rclpy_context):
    # The events executor cannot call a callback that takes MessageInfo.
    node = Node('copy_check', context=rclpy_context)
    use_message_info(False)
    try:
        ci = CommandInput(node, Float64, '/copy_check/force_setpoint', lambda m: None,
                          contract.any_writer())
        assert not ci.message_info
        one, two = Float64(data=0.05), Float64(data=0.06)
        # One message through three readers, then a repeat and another value.
        assert [ci.accept_copy(one, r, 10.0) for r in range(3)] == [True, False, False]
        assert ci.accept_copy(one, 0, 10.1) and not ci.accept_copy(one, 1, 10.1)
        assert ci.accept_copy(two, 1, 10.2)
        # Long after, an equal message is a new one.
        assert ci.accept_copy(one, 2, 10.1 + COPY_WINDOW_S + 0.01)
    finally:
        use_message_info(True)
        node.destroy_node()


def test_a_publisher_swapped_between_two_checks_is_found_at_the_recheck(rclpy_context):
    # A heard publisher leaves and an unheard one comes between two polls: the number of
    # publishers is the same, so only the periodic recheck can find it. (A reader that
    # wants transient-local data cannot hear a volatile writer.)
    node = Node('swap_check', context=rclpy_context)
    try:
        watch = QosWatch(node)
        topic = '/swap_check/force_setpoint'
        latched = contract.Qos(contract.RELIABLE, contract.TRANSIENT_LOCAL, 1)
        watch.add(CommandInput(node, Float64, topic, lambda m: None, (latched,)),
                  'std_msgs/msg/Float64')
        heard = node.create_publisher(Float64, topic, profile(latched))

        def volatile_writer():
            return [i.qos_profile.durability for i in node.get_publishers_info_by_topic(topic)]

        assert wait_until(lambda: node.count_publishers(topic) == 1)
        assert watch.poll(now_s=0.0) == 0
        node.destroy_publisher(heard)
        node.create_publisher(Float64, topic, 10)
        assert wait_until(lambda: volatile_writer() == [DurabilityPolicy.VOLATILE])
        assert watch.poll(now_s=1.0) == 0
        assert watch.poll(now_s=RECHECK_S) == 1
    finally:
        node.destroy_node()
