"""
``<ns>/joint_states`` and the frames of the composed simulated hand over real DDS.

One ``hand --description`` process runs for the module in ``/left_hand`` with
``frame_prefix`` ``left_`` (two hands' names in one graph). The tests read its joint states,
robot description and TF as robot_state_publisher, MoveIt and RViz would, and drive it with
``gripper_command``, a process of its own that judges open and closed from joint_states
alone, as pymoveit2's GripperCommand does, and with pymoveit2's GripperCommand itself, its
code as pymoveit2 ships it (``pymoveit2_gripper``), in this process.
"""

import statistics
import subprocess
import sys

from geometry_msgs.msg import WrenchStamped
from module_hand import composed_hand, domain_context, hand_environment
from pymoveit2_gripper import load_gripper_command
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from conftest import REPO, spin_until
from tcp_muscle_control.description.files import expand
from tcp_muscle_control.description.model import HandModel
from tcp_muscle_control.hand_names import FINGERS, load_cell_frame

pytestmark = pytest.mark.system

NAMESPACE = '/left_hand'
PREFIX = 'left_'
RELIABLE = QoSProfile(depth=10)
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SENSOR = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)


@pytest.fixture(scope='module')
def hand(tmp_path_factory):
    """The composed hand (``proc.env``: the environment of its domain)."""
    directory = tmp_path_factory.mktemp('joint_states_hand')
    with hand_environment() as env, composed_hand(
            env, directory, 'test_js', ['-p', f'frame_prefix:={PREFIX}'],
            ['--description', '--namespace', NAMESPACE]) as proc:
        proc.env = env
        yield proc


@pytest.fixture(scope='module')
def ros(hand):
    with domain_context(hand.env) as ctx:
        node = Node('joint_states_probe', context=ctx)
        exe = SingleThreadedExecutor(context=ctx)
        exe.add_node(node)
        yield node, exe
        node.destroy_node()


@pytest.fixture(scope='module')
def model():
    return HandModel(expand(PREFIX), PREFIX)


def _log(hand):
    return hand.log_path.read_text(errors='replace')[-4000:]


def test_joint_states_names_rate_and_fresh_stamps(ros, hand, model):
    node, exe = ros
    since = node.get_clock().now()
    msgs = []
    sub = node.create_subscription(JointState, f'{NAMESPACE}/joint_states', msgs.append,
                                   RELIABLE)
    try:
        assert spin_until(exe, lambda: len(msgs) >= 15, 60.0), _log(hand)
    finally:
        node.destroy_subscription(sub)
    for msg in msgs:
        assert list(msg.name) == list(model.joint_names)
        assert len(msg.position) == len(msg.effort) == len(msg.name)
        assert msg.name[0] == f'{PREFIX}hand_grip'
        # At rest: open, every finger joint at its mimic position of grip 0.
        assert list(msg.position) == [0.0] * len(msg.name)
    stamps = [Time.from_msg(m.header.stamp).nanoseconds for m in msgs]
    # Stamped at each publish, with the hand's clock: never an old stamp, always newer.
    assert stamps[0] >= since.nanoseconds - 100_000_000
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    # At least 10 Hz: the hand's own spacing of its stamps, its timer period of 0.1 s (the
    # median, so a tick a loaded machine delays or skips does not decide it; 25 ms for the
    # jitter of the callback that takes the stamp).
    assert statistics.median(b - a for a, b in zip(stamps, stamps[1:])) <= 0.125e9


def test_description_and_frames_are_the_descriptions(ros, hand, model):
    node, exe = ros
    got = {}
    subs = [
        node.create_subscription(String, f'{NAMESPACE}/robot_description',
                                 lambda m: got.setdefault('description', m.data), LATCHED),
        node.create_subscription(TFMessage, '/tf_static',
                                 lambda m: got.setdefault('static', m), LATCHED),
        node.create_subscription(TFMessage, '/tf', lambda m: got.setdefault('tf', m),
                                 RELIABLE),
        *(node.create_subscription(WrenchStamped, f'{NAMESPACE}/{f}/force',
                                   lambda m, f=f: got.setdefault(f, m), SENSOR)
          for f in FINGERS)]
    try:
        assert spin_until(exe, lambda: len(got) == 3 + len(FINGERS), 60.0), \
            (sorted(got), _log(hand))
    finally:
        for sub in subs:
            node.destroy_subscription(sub)
    assert got['description'] == expand(PREFIX)
    links = set(model.links)
    static = {(t.header.frame_id, t.child_frame_id) for t in got['static'].transforms}
    assert static == {(t.parent, t.child) for t in model.fixed_transforms()}
    moving = {(t.header.frame_id, t.child_frame_id) for t in got['tf'].transforms}
    assert moving == {(t.parent, t.child)
                      for t in model.moving_transforms(model.positions(0.0))}
    for parent, child in static | moving:
        assert {parent, child} <= links
    # The load-cell driver's frames are links of the description.
    for finger in FINGERS:
        assert got[finger].header.frame_id == load_cell_frame(PREFIX, finger)
        assert got[finger].header.frame_id in links
    assert {load_cell_frame(PREFIX, f) for f in FINGERS} <= {c for _, c in static}


def test_a_separate_client_closes_and_opens_the_hand_from_joint_states(ros, hand):
    node, exe = ros
    grips = []
    sub = node.create_subscription(JointState, f'{NAMESPACE}/joint_states',
                                   lambda m: grips.append(m.position[0]), RELIABLE)
    client = subprocess.Popen(
        [sys.executable, '-m', 'tcp_muscle_control.tools.gripper_command', '--namespace',
         NAMESPACE, '--prefix', PREFIX, '--max-effort', '0.05', 'state', 'close', 'state',
         'open', 'state', 'toggle', 'toggle'],
        env=hand.env, cwd=str(REPO), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        assert spin_until(exe, lambda: client.poll() is not None, 120.0), _log(hand)
    finally:
        node.destroy_subscription(sub)
        if client.poll() is None:
            client.kill()
    out = client.stdout.read()
    assert client.returncode == 0, out + _log(hand)
    steps = [line for line in out.splitlines()
             if line.split(':')[0] in ('state', 'open', 'close', 'toggle')]
    assert steps == [
        'state: open', 'close: succeeded; closed', 'state: closed', 'open: succeeded; open',
        'state: open', 'toggle: succeeded; closed', 'toggle: succeeded; open'], out
    # The grip went from open to exactly 1 (the close held) and back to 0, never outside
    # [0, 1]. The fractions on the way are not required here: the shipped MPC can land a
    # finger within one sample, between two joint_states messages (test_grip has the rise).
    assert grips[0] == 0.0 and 1.0 in grips and grips[-1] == 0.0
    assert all(0.0 <= g <= 1.0 for g in grips), grips


def test_pymoveit2_closes_reads_closed_opens_reads_open(ros, hand):
    """
    pymoveit2's own GripperCommand, unchanged, reading the hand from joint_states alone.

    Only the API that pymoveit2 4.2 (rosdistro Jazzy's) and 5.0 (PyPI's) share: joint
    positions as lists, open/close/toggle, is_open/is_closed. New calls are not ignored while
    a goal runs, so a step never waits for the result of the one before.
    """
    try:
        gripper_command = load_gripper_command()
    except ImportError as exc:
        pytest.skip(f"pymoveit2's gripper_command does not import here ({exc})")
    node, exe = ros
    grips = []
    probe = node.create_subscription(JointState, f'{NAMESPACE}/joint_states',
                                     lambda m: grips.append(m.position[0]), RELIABLE)
    # A node of the user's in the hand's namespace: the GripperCommand reads its relative
    # joint_states and calls its relative gripper_cmd, so <ns>/joint_states, <ns>/gripper_cmd.
    client = Node('pymoveit2_gripper', namespace=NAMESPACE, context=node.context)
    exe.add_node(client)
    gripper = gripper_command.GripperCommand(
        client, [f'{PREFIX}hand_grip'], open_gripper_joint_positions=[0.0],
        closed_gripper_joint_positions=[1.0], max_effort=0.05,
        ignore_new_calls_while_executing=False, gripper_command_action_name='gripper_cmd')
    try:
        assert spin_until(exe, lambda: gripper.joint_state is not None and grips
                          and gripper.gripper_command_action_client.server_is_ready(),
                          30.0), _log(hand)
        assert gripper.is_open and not gripper.is_closed
        for step, closed in (('close', True), ('open', False), ('toggle', True),
                             ('toggle', False)):
            getattr(gripper, step)()
            # pymoveit2's reading, and the grip as this probe hears it: exactly 1 while the
            # close holds (every finger settled), 0 once the open has released the fingers.
            assert spin_until(exe, lambda: (gripper.is_closed if closed else gripper.is_open)
                              and grips[-1] == (1.0 if closed else 0.0), 60.0), \
                (step, grips[-20:], _log(hand))
    finally:
        gripper.gripper_command_action_client.destroy()
        exe.remove_node(client)
        client.destroy_node()
        node.destroy_subscription(probe)
    # Never outside [0, 1] (the rise through the fingers' fractions is test_grip's: the
    # shipped MPC can land a finger between two joint_states messages).
    assert all(0.0 <= g <= 1.0 for g in grips), grips
