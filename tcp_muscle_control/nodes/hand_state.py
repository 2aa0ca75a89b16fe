"""
The hand's joint states, and with ``description`` its robot description and TF.

``<ns>/hand_state`` reads ``<ns>/force_states`` (the measured forces) and
``<ns>/force_status`` (each finger's target, mode and settled flag), turns them into the
position of the description's synergy joint ``<prefix>hand_grip`` by the grip rule
(:mod:`~tcp_muscle_control.control.grip`), and publishes, every ``1 / publish_rate_hz`` s:

* ``<ns>/joint_states`` (sensor_msgs/JointState; reliable, volatile, depth 10, so
  robot_state_publisher and MoveIt, reliable, and pymoveit2, best effort, all hear it):
  ``<prefix>hand_grip`` and every finger joint of the description, stamped with the node's
  clock at the publish; positions by the ``<mimic>`` rule from the grip, or, while
  ``<ns>/simulated_joint_states`` comes (``muscle_sim``'s ``plant: mujoco``, doc/mujoco.md),
  the simulated joints; effort = the measured force, N (the grip's: the fingers' sum).

With ``description`` true (``hand --description``, the pip path, where robot_state_publisher
does not exist) it also does what robot_state_publisher does: ``<ns>/robot_description``
(std_msgs/String, transient local) with the expanded URDF, ``/tf_static`` with every fixed
joint once, and ``/tf`` with every moving joint at each joint_states message. The
transforms come from :class:`~tcp_muscle_control.description.model.HandModel`. Without
``description`` the joints come from the dimensions file the xacro reads
(:func:`~tcp_muscle_control.description.joints.from_dimensions`), so neither xacro nor
urdf_parser_py is imported and nothing is expanded. See doc/description.md.
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from tcp_muscle_control import contract
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.control.grip import GripRule, HOLD_BAND_N
from tcp_muscle_control.description import joints
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE, FINGERS
from tcp_muscle_control.nodes.common import run

NODE_NAME = 'hand_state'
# Simulated joints older than this are no longer the hand's (the simulator stopped), s.
SIMULATED_FRESH_S = 0.5


def _number(text):
    try:
        return None if text in (None, 'none') else float(text)
    except ValueError:
        return None


def _transform_msg(transform, stamp):
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = transform.parent
    msg.child_frame_id = transform.child
    t, q = msg.transform.translation, msg.transform.rotation
    t.x, t.y, t.z = (float(v) for v in transform.translation)
    q.x, q.y, q.z, q.w = (float(v) for v in transform.rotation)
    return msg


class HandStateNode(Node):
    """``<ns>/hand_state``: joint states from forces and targets; optionally TF."""

    def __init__(self, **kwargs):
        # The hand's namespace unless given, as the drivers' (``-r __ns:=`` moves it).
        kwargs.setdefault('namespace', DEFAULT_NAMESPACE)
        super().__init__(NODE_NAME, **kwargs)

        def number(name, default, text, low, high):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True, floating_point_range=[FloatingPointRange(
                    from_value=low, to_value=high)])).value
        self.frame_prefix = self.declare_parameter('frame_prefix', '', ParameterDescriptor(
            description='prefix of every joint and link name of the description (the '
                        "load-cell driver's frame_prefix)", read_only=True)).value
        self.description = self.declare_parameter('description', False, ParameterDescriptor(
            description='also publish robot_description, /tf_static and /tf, as '
                        'robot_state_publisher does', read_only=True)).value
        rate_hz = number('publish_rate_hz', 10.0, 'joint_states (and /tf) per second',
                         10.0, 200.0)
        band = number('hold_band_n', HOLD_BAND_N, 'a finger within this of its target holds '
                      'it (grip fraction 1 while the target stands), N', 0.0, 10.0)
        self.rule = GripRule(FINGERS, band)

        self._states_pub = self.create_publisher(
            JointState, contract.endpoint('joint_states').name,
            profile(contract.endpoint('joint_states').writer))
        self.create_subscription(
            JointState, contract.endpoint('force_states').name, self._on_forces,
            profile(contract.endpoint('force_states').writer))
        self.create_subscription(
            DiagnosticArray, contract.endpoint('force_status').name, self._on_status,
            profile(contract.endpoint('force_status').readers[0]))
        # (positions by name, monotonic time of arrival) of the MuJoCo plant's joints.
        self._simulated = None
        self.create_subscription(
            JointState, contract.endpoint('simulated_joint_states').name, self._on_simulated,
            profile(contract.endpoint('simulated_joint_states').writer))
        self._tf_pub = None
        if not self.description:
            # The names and mimics from the dimensions file the xacro reads: nothing expanded.
            self.model = joints.from_dimensions(self.frame_prefix)
        else:
            # Only here: xacro, urdf_parser_py and the expansion are no part of the hand's
            # start without the description (doc/performance.md, section 8).
            from tcp_muscle_control.description.files import expand
            from tcp_muscle_control.description.model import HandModel
            urdf_text = expand(self.frame_prefix)
            self.model = HandModel(urdf_text, self.frame_prefix)
            description_pub = self.create_publisher(
                String, contract.endpoint('robot_description').name,
                profile(contract.endpoint('robot_description').writer))
            description_pub.publish(String(data=urdf_text))
            static_pub = self.create_publisher(
                TFMessage, '/tf_static', profile(contract.endpoint('/tf_static').writer))
            stamp = self.get_clock().now().to_msg()
            static_pub.publish(TFMessage(transforms=[
                _transform_msg(t, stamp) for t in self.model.fixed_transforms()]))
            self._tf_pub = self.create_publisher(
                TFMessage, '/tf', profile(contract.endpoint('/tf').writer))
            # Kept: a transient-local publisher serves late joiners while it exists.
            self._latched = (description_pub, static_pub)
        self.timer = self.create_timer(1.0 / rate_hz, self.publish)

    def _on_simulated(self, msg):
        self._simulated = (dict(zip(msg.name, msg.position)), time.monotonic())

    def _on_forces(self, msg):
        self.rule.on_forces(dict(zip(msg.name, msg.effort)))

    def _on_status(self, msg):
        for status in msg.status:
            if status.name in FINGERS:
                values = {kv.key: kv.value for kv in status.values}
                self.rule.on_status(status.name, _number(values.get('target_n')),
                                    values.get('mode', status.message),
                                    values.get('settled') == 'true')

    def publish(self):
        """Publish one joint_states message (and /tf) stamped now."""
        stamp = self.get_clock().now().to_msg()
        positions = self.model.positions(self.rule.position())
        simulated = self._simulated
        if simulated is not None and time.monotonic() - simulated[1] < SIMULATED_FRESH_S:
            positions.update((n, p) for n, p in simulated[0].items() if n in positions)
        efforts = self.model.efforts(self.rule.forces_n())
        names = list(self.model.joint_names)
        msg = JointState(name=names, position=[positions[n] for n in names],
                         effort=[efforts[n] for n in names])
        msg.header.stamp = stamp
        self._states_pub.publish(msg)
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=[
                _transform_msg(t, stamp) for t in self.model.moving_transforms(positions)]))


def main(args=None):
    """Run ``hand_state`` (``--ros-args -p description:=true`` for TF)."""
    return run(HandStateNode, args=args)


if __name__ == '__main__':
    sys.exit(main())
