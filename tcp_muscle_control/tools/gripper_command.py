"""
``gripper_command``: open and close the hand as pymoveit2's ``GripperCommand`` does.

A process of its own that judges open and closed from ``<ns>/joint_states`` alone.

It behaves as pymoveit2's ``GripperCommand`` interface documents its rule: a node in the
hand's namespace subscribes ``joint_states`` (best effort, volatile, depth 1), sends
control_msgs/GripperCommand goals to ``gripper_cmd`` with the closed or the open position of
the gripper joint (``<prefix>hand_grip``: 1 and 0), and calls the gripper open while the
joint is within 10 % of the open-closed span of its open position, closed otherwise;
``toggle`` closes an open gripper and opens a closed one. Nothing else of the hand is read.

    gripper_command state close state open state     # one line per step
    gripper_command --namespace /left_hand --prefix left_ toggle toggle

Each step prints ``<step>: <goal status>; <open|closed>``, judged from a joint_states message
published after the goal's result (the second one heard after it). Exit
status 0 when every goal succeeded, 1 when one did not or no joint state came in time, 2 on
bad arguments.
"""

import argparse
import sys
import threading
import time

from action_msgs.msg import GoalStatus
from control_msgs.action import GripperCommand
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from tcp_muscle_control.hand_names import check_namespace, DEFAULT_NAMESPACE, GRIP_JOINT

#: Open while within this share of the open-closed span from the open position.
OPEN_TOLERANCE = 0.1
STEPS = ('state', 'open', 'close', 'toggle')
#: A goal not answered within this is sent again, s.
RESEND_S = 3.0
STATUS_NAMES = {GoalStatus.STATUS_SUCCEEDED: 'succeeded', GoalStatus.STATUS_ABORTED: 'aborted',
                GoalStatus.STATUS_CANCELED: 'canceled'}


class GripperClient:
    """
    A GripperCommand client that knows the gripper's state from joint_states only.

    :param node: the client's node, in the hand's namespace.
    :param joint_names: the gripper joints; the first is the one judged.
    :param open_positions: each joint's open position.
    :param closed_positions: each joint's closed position.
    :param max_effort: the goals' ``max_effort`` (0: the server's default).
    :param action_name: the GripperCommand server, relative to the node's namespace.
    """

    def __init__(self, node, joint_names, open_positions, closed_positions, max_effort=0.0,
                 action_name='gripper_cmd'):
        self.node = node
        self.joint_names = list(joint_names)
        self.open_positions = list(open_positions)
        self.closed_positions = list(closed_positions)
        self.tolerances = [OPEN_TOLERANCE * abs(c - o)
                           for o, c in zip(self.open_positions, self.closed_positions)]
        self.max_effort = float(max_effort)
        self._lock = threading.Lock()
        self._state = None
        self._heard = 0
        self.client = ActionClient(node, GripperCommand, action_name)
        qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST, depth=1)
        node.create_subscription(JointState, 'joint_states', self._on_state, qos)

    def _on_state(self, msg):
        # Only a message naming every gripper joint is the gripper's state.
        if all(n in msg.name for n in self.joint_names):
            with self._lock:
                self._state = msg
                self._heard += 1

    @property
    def heard(self):
        """How many joint_states messages of the gripper came so far."""
        with self._lock:
            return self._heard

    @property
    def is_open(self):
        """True while every gripper joint is within its tolerance of its open position."""
        with self._lock:
            state = self._state
        if state is None:
            return True
        for name, open_position, tolerance in zip(self.joint_names, self.open_positions,
                                                  self.tolerances):
            position = state.position[state.name.index(name)]
            if abs(position - open_position) > tolerance:
                return False
        return True

    def goal(self, closing):
        """Return the GripperCommand goal that closes (or opens) the gripper."""
        goal = GripperCommand.Goal()
        goal.command.position = float(
            (self.closed_positions if closing else self.open_positions)[0])
        goal.command.max_effort = self.max_effort
        return goal

    def send(self, closing):
        """Send the goal that closes (or opens) the gripper; return its goal Future."""
        return self.client.send_goal_async(self.goal(closing))


def _spin_until(executor, predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        executor.spin_once(timeout_sec=min(0.05, remaining))
    return True


def run(steps, namespace, prefix, max_effort, timeout_s, out=sys.stdout):
    """Run ``steps`` against the hand in ``namespace``; return the exit status."""
    node = Node('gripper_command', namespace=namespace)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    gripper = GripperClient(node, [f'{prefix}{GRIP_JOINT}'], [0.0], [1.0], max_effort)
    code = 0
    try:
        if not gripper.client.wait_for_server(timeout_sec=timeout_s):
            print(f'no GripperCommand server at {namespace}/gripper_cmd', file=sys.stderr)
            return 1
        if not _spin_until(executor, lambda: gripper.heard > 0, timeout_s):
            print(f'no {namespace}/joint_states naming {prefix}{GRIP_JOINT}', file=sys.stderr)
            return 1
        for step in steps:
            text = ''
            if step != 'state':
                closing = step == 'close' or (step == 'toggle' and gripper.is_open)
                # A response sent before DDS matched this client's reader is lost: the
                # goal goes again until one is answered.
                deadline = time.monotonic() + timeout_s
                while True:
                    sent = gripper.send(closing)
                    remaining = deadline - time.monotonic()
                    if _spin_until(executor, sent.done, min(RESEND_S, remaining)) or \
                            remaining <= RESEND_S:
                        break
                if not sent.done() or not sent.result().accepted:
                    print(f'{step}: refused', file=out, flush=True)
                    code = 1
                    continue
                result = sent.result().get_result_async()
                if not _spin_until(executor, result.done, timeout_s):
                    print(f'{step}: no result in {timeout_s:g} s', file=out, flush=True)
                    code = 1
                    continue
                status = result.result().status
                code = code or (status != GoalStatus.STATUS_SUCCEEDED)
                text = f' {STATUS_NAMES.get(status, str(status))};'
            # Judge from a joint state published after the result: the second one heard
            # after it (the first may have been on its way before the status that ended
            # the goal reached the hand's joint-state node).
            heard = gripper.heard
            if not _spin_until(executor, lambda: gripper.heard > heard + 1, timeout_s):
                print(f'{step}:{text} no joint state', file=out, flush=True)
                code = 1
                continue
            print(f'{step}:{text} {"open" if gripper.is_open else "closed"}', file=out,
                  flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
    return int(code)


def main(args=None):
    """Parse the arguments, run the steps, return the exit status."""
    parser = argparse.ArgumentParser(prog='gripper_command',
                                     description=__doc__.split('\n')[1].strip())
    parser.add_argument('steps', nargs='+', choices=STEPS, help='what to do, in order')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                        help=f'the hand namespace (default {DEFAULT_NAMESPACE})')
    parser.add_argument('--prefix', default='', help="the description's prefix")
    parser.add_argument('--max-effort', type=float, default=0.0,
                        help="the goals' max_effort, N per finger (0: the server's default)")
    parser.add_argument('--timeout-s', type=float, default=30.0,
                        help='how long each goal and joint state may take, s')
    argv = sys.argv[1:] if args is None else args
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    opts = parser.parse_args(argv)
    try:
        namespace = check_namespace(opts.namespace)
    except ValueError as exc:
        parser.error(str(exc))
    rclpy.init(args=sys.argv if args is None else args)
    try:
        return run(opts.steps, namespace, opts.prefix, opts.max_effort, opts.timeout_s)
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
