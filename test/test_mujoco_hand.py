"""
The composed hand on the MuJoCo plant, driven by a plain rclpy planner over DDS.

One ``hand`` process (``muscle_sim`` with ``plant: mujoco``) for the module. The planner
commands five fingers to 80 mN on ``<ns>/force_setpoints``, sees every force at 80 +- 8 mN
on ``<ns>/force_states`` and every finger's joints on ``<ns>/joint_states`` move by more than
0.1 rad from open to closed, and back when it releases them (``<ns>/hand_state`` carries the
plant's ``simulated_joint_states`` there); the fingers that touch the cylinder say so on
``<ns>/<finger>/contact`` and in ``/diagnostics``.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from module_hand import composed_hand, domain_context, hand_environment
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from tcp_muscle_control.description.files import load_dimensions
from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT
from tcp_muscle_control.sim.mujoco_model import finger_joints

pytest.importorskip('mujoco')

pytestmark = pytest.mark.system

GRASP_N = 0.080
TOLERANCE_N = 0.008
MOVE_RAD = 0.1
# Bounds of the waits (each ends as soon as what it waits for is seen): the muscles heat in
# a few seconds and cool with a 5 s time constant.
CLOSE_TIMEOUT_S = 60.0
OPEN_TIMEOUT_S = 60.0
# How long every force must stay in the band to count as held, s.
HOLD_S = 2.0


@pytest.fixture(scope='module')
def hand_env():
    with hand_environment() as env:
        yield env


@pytest.fixture(scope='module')
def hand(hand_env, tmp_path_factory):
    directory = tmp_path_factory.mktemp('mujoco_hand')
    fragment = directory / 'plant.yaml'
    fragment.write_text('/**/muscle_sim:\n  ros__parameters:\n    plant: mujoco\n')
    with composed_hand(hand_env, directory, 'test_mujoco',
                       ros_args=('--params-file', str(fragment))) as proc:
        yield proc


@pytest.fixture(scope='module')
def context(hand_env):
    with domain_context(hand_env) as ctx:
        yield ctx


class Planner:
    """A plain rclpy planner: setpoints out; forces, joints, contacts, diagnostics in."""

    def __init__(self, context):
        self.node = Node('mujoco_planner', context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.forces = {}
        self.joints = {}
        self.contacts = {}
        self.grasp_status = None
        self.pose = None
        self.pub = self.node.create_publisher(JointState, '/hand/force_setpoints', 10)
        self.node.create_subscription(
            JointState, '/hand/force_states',
            lambda m: self.forces.update(zip(m.name, m.effort)), 10)
        self.node.create_subscription(
            JointState, '/hand/joint_states',
            lambda m: self.joints.update(zip(m.name, m.position)), 10)
        self.node.create_subscription(PoseStamped, '/hand/object_pose',
                                      lambda m: setattr(self, 'pose', m), 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for f in FINGERS:
            self.node.create_subscription(
                Bool, f'/hand/{f}/contact',
                lambda m, f=f: self.contacts.__setitem__(f, m.data), latched)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name.endswith('muscle_sim: grasp'):
                self.grasp_status = status

    def command(self, force_n):
        self.pub.publish(JointState(name=list(FINGERS), effort=[force_n] * len(FINGERS)))

    def wait(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.exe.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self):
        self.exe.shutdown()
        self.node.destroy_node()


def forces_at(planner, target_n):
    return (len(planner.forces) == len(FINGERS)
            and all(abs(planner.forces[f] - target_n) <= TOLERANCE_N for f in FINGERS))


class InBand:
    """True once every force has stayed in 80 +- 8 mN for ``hold_s`` (a rise passes through)."""

    def __init__(self, planner, hold_s):
        self.planner = planner
        self.hold_s = hold_s
        self.since = None

    def __call__(self):
        if not forces_at(self.planner, GRASP_N):
            self.since = None
            return False
        now = time.monotonic()
        self.since = self.since or now
        return now - self.since >= self.hold_s


def moved(planner, start, sign):
    """Every finger joint has moved by more than MOVE_RAD from ``start`` in ``sign``."""
    joints = [n for names in finger_joints().values() for n in names]
    return all(sign * (planner.joints.get(n, start[n]) - start[n]) > MOVE_RAD for n in joints)


def test_a_planner_grasps_at_80_mN_and_sees_the_joints_move(hand, context):
    planner = Planner(context)
    try:
        names = [n for joints in finger_joints().values() for n in joints] + [GRIP_JOINT]
        assert planner.wait(lambda: set(names) <= set(planner.joints)
                            and len(planner.forces) == len(FINGERS), 30.0), \
            (hand.log_path.read_text()[-2000:], planner.joints)
        open_pose = dict(planner.joints)
        assert all(abs(q) < 0.02 for q in open_pose.values()), open_pose
        # The setpoints go out until every controller has taken them (a late subscription
        # misses a volatile message; the hand's inputs take each message once).
        planner.command(GRASP_N)
        in_band = InBand(planner, HOLD_S)
        assert planner.wait(lambda: in_band() and moved(planner, open_pose, 1),
                            CLOSE_TIMEOUT_S), (planner.forces, planner.joints)
        closed = dict(planner.joints)
        assert closed[GRIP_JOINT] > 0.5
        # The simulated angles, not the grip rule's mimic positions: the fingers wrapped the
        # cylinder, each joint as far as it got (hand_state carries simulated_joint_states).
        travel = {n: ph['travel'] for f, names in finger_joints().items()
                  for n, ph in zip(names, load_dimensions()['fingers'][f]['phalanges'])}
        assert max(abs(closed[n] - travel[n] * closed[GRIP_JOINT]) for n in travel) > 0.05
        touching = {'index', 'middle', 'ring', 'little'}
        assert planner.wait(lambda: all(planner.contacts.get(f) for f in touching), 10.0), \
            planner.contacts
        assert planner.wait(lambda: planner.grasp_status is not None
                            and all(f in planner.grasp_status.message for f in touching), 5.0)
        assert planner.pose.header.frame_id == 'palm'
        planner.command(0.0)
        assert planner.wait(lambda: moved(planner, closed, -1), OPEN_TIMEOUT_S), \
            (closed, planner.joints)
        assert planner.joints[GRIP_JOINT] < closed[GRIP_JOINT] - 0.1
    finally:
        planner.command(0.0)
        planner.close()


def test_the_log_names_the_plant(hand):
    text = hand.log_path.read_text()
    assert 'mujoco plant' in text, text[-2000:]
