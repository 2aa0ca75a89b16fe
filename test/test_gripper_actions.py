"""
The hand's control_msgs action servers over real DDS, against the composed simulated hand.

One ``hand`` process (sim backend) runs for the module, with ``gripper_fingers`` set to thumb
and index; the test process is the action client, built from the control_msgs types whose
hashes test_control_msgs_interfaces checks against upstream's. The goals of the first test
run at once on disjoint fingers, so the module's wall time is about one settling time per
test. The last test runs the launch file's separate processes (one finger) instead; it is
marked slow (about 20 s) and runs in ``make test-gripper-processes``.
"""

import math
import subprocess
import sys
import time
import uuid

from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory, GripperCommand, ParallelGripperCommand
from control_msgs.msg import JointTolerance
from diagnostic_msgs.msg import DiagnosticArray
from module_hand import composed_hand, domain_context, hand_environment
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectoryPoint
import yaml

from conftest import call_service, CONFIG, spin_until
from tcp_muscle_control.client import FingerStatus, HandClient
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS, STATUS_SUB_QOS
from tcp_muscle_control.sim.sim_bus import SimBus

pytestmark = pytest.mark.system

# The settled band is 2 mN; the result carries the last sample, which noise moves too.
RESULT_BAND_N = 0.004
# A muscle this far below its first target counts as starting at rest, N.
REST_N = 0.005
SUCCEEDED = GoalStatus.STATUS_SUCCEEDED
ABORTED = GoalStatus.STATUS_ABORTED
CANCELED = GoalStatus.STATUS_CANCELED


def actions_params(directory, **values):
    path = directory / 'gripper_actions.yaml'
    path.write_text(yaml.safe_dump({'/**/gripper_actions': {'ros__parameters': values}}))
    return path


@pytest.fixture(scope='module')
def hand_env():
    with hand_environment() as env:
        yield env


@pytest.fixture(scope='module')
def hand(hand_env, tmp_path_factory):
    """The composed simulated hand; its GripperCommand closes thumb and index."""
    directory = tmp_path_factory.mktemp('gripper_hand')
    params = actions_params(directory, gripper_fingers=['thumb', 'index'])
    with composed_hand(hand_env, directory, 'test_grip', ['--params-file', str(params)]) as proc:
        yield proc


@pytest.fixture(scope='module')
def context(hand_env):
    with domain_context(hand_env) as ctx:
        yield ctx


class Goal:
    """One goal in flight: its handle, feedback and result."""

    def __init__(self, name):
        self.name = name
        self.feedback = []
        self.sent = None
        self.result = None
        self.accepted_at = self.ended_at = None

    @property
    def handle(self):
        return self.sent.result()

    def done(self):
        """Say whether the result came (the first call that sees it notes the time)."""
        finished = self.result is not None and self.result.done()
        if finished and self.ended_at is None:
            self.ended_at = time.monotonic()
        return finished

    @property
    def status(self):
        return self.result.result().status

    @property
    def value(self):
        return self.result.result().result


class Planner:
    """An action client of all three servers on its own node and executor."""

    TYPES = {'parallel_gripper_cmd': ParallelGripperCommand, 'gripper_cmd': GripperCommand,
             'follow_joint_trajectory': FollowJointTrajectory}

    def __init__(self, context, name='grip_planner'):
        self.node = Node(name, context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.hand = HandClient(self.node, namespace='/hand')
        self.clients = {n: ActionClient(self.node, t, f'/hand/{n}')
                        for n, t in self.TYPES.items()}
        self.states = []
        self.statuses = []
        self.node.create_subscription(JointState, '/hand/force_states',
                                      lambda m: self.states.append(time.monotonic()),
                                      COMMAND_QOS)
        self.node.create_subscription(
            DiagnosticArray, '/hand/force_status',
            lambda m: self.statuses.extend(FingerStatus.from_msg(s) for s in m.status),
            STATUS_SUB_QOS)

    def spin_until(self, predicate, timeout_s=10.0):
        return spin_until(self.exe, predicate, timeout_s, 0.02)

    def ready(self):
        assert self.hand.wait_ready(timeout_s=60.0), self.hand.not_ready()
        for name, client in self.clients.items():
            assert client.wait_for_server(timeout_sec=30.0), name
        # The servers' answers reach this client: a refused goal is answered (sent again
        # until then, as a response sent before DDS matched its reader is lost).
        for name in self.clients:
            assert self.send(name, self.bad_goal(name), timeout_s=3.0, resend=5).sent.done()

    @staticmethod
    def bad_goal(name):
        if name == 'parallel_gripper_cmd':
            return ParallelGripperCommand.Goal(command=JointState(name=['wrist'], effort=[0.0]))
        if name == 'gripper_cmd':
            goal = GripperCommand.Goal()
            goal.command.position = math.nan
            return goal
        goal = FollowJointTrajectory.Goal()
        goal.trajectory.joint_names = ['wrist']
        return goal

    def send(self, name, goal, timeout_s=10.0, resend=1):
        record = Goal(name)
        for _ in range(resend):
            record.sent = self.clients[name].send_goal_async(
                goal, feedback_callback=lambda m: record.feedback.append(m.feedback))
            if self.spin_until(record.sent.done, timeout_s):
                break
        assert record.sent.done(), f'{name}: no answer to the goal'
        if record.handle.accepted:
            record.accepted_at = time.monotonic()
            record.result = record.handle.get_result_async()
        return record

    def rounds(self, goal):
        """The force_states rounds this planner heard while ``goal`` ran."""
        return sum(goal.accepted_at <= t <= goal.ended_at for t in self.states)

    def wait(self, *goals, timeout_s=30.0):
        # Every goal is asked each time, so each notes when its result came.
        assert self.spin_until(lambda: all([g.done() for g in goals]), timeout_s), \
            [g.name for g in goals if not g.done()]

    def latest(self, finger):
        return next((s for s in reversed(self.statuses) if s.finger == finger), None)

    def rest(self, fingers=FINGERS, below_n=REST_N):
        """
        Release ``fingers`` and wait until their muscles have cooled below ``below_n``.

        Each must have taken the release first: one still on its way would preempt a goal
        sent after this returns.
        """
        stamp = self.hand.release(list(fingers))

        def cooled(finger):
            s = self.latest(finger)
            return (s is not None and s.target_stamp_s is not None
                    and abs(s.target_stamp_s - stamp) < 1e-6
                    and s.force_n is not None and s.force_n < below_n)

        assert self.spin_until(lambda: all(cooled(f) for f in fingers), 40.0), \
            {f: self.latest(f) for f in fingers}


@pytest.fixture(scope='module')
def planner(hand, context):
    p = Planner(context)
    p.ready()
    yield p
    p.node.destroy_node()


def parallel(forces):
    return ParallelGripperCommand.Goal(command=JointState(name=list(forces),
                                                          effort=list(forces.values())))


def gripper(position, max_effort):
    goal = GripperCommand.Goal()
    goal.command.position, goal.command.max_effort = position, max_effort
    return goal


def trajectory(finger, points, goal_tol=None, path_tol=None, goal_time_s=0.0):
    goal = FollowJointTrajectory.Goal()
    goal.trajectory.joint_names = [finger]
    for t, force in points:
        p = JointTrajectoryPoint(effort=[force])
        p.time_from_start.sec, p.time_from_start.nanosec = divmod(int(t * 1e9), 10 ** 9)
        goal.trajectory.points.append(p)
    if goal_tol is not None:
        goal.goal_tolerance = [JointTolerance(name=finger, position=goal_tol)]
    if path_tol is not None:
        goal.path_tolerance = [JointTolerance(name=finger, position=path_tol)]
    sec, nanosec = divmod(int(goal_time_s * 1e9), 10 ** 9)
    goal.goal_time_tolerance.sec, goal.goal_time_tolerance.nanosec = sec, nanosec
    return goal


def hand_log(hand):
    return hand.log_path.read_text(errors='replace')


def test_three_servers_reach_their_goals_with_feedback_every_round(planner, hand_env):
    # From muscles at rest, in any order of the tests: another test may have left one
    # loaded (at 0.1 N), and the paper's law, without anti-windup, undershoots a step down
    # (a 90 -> 30 mN step to 13 mN, doc/force_controller.md).
    planner.rest()
    # Meanwhile a client in a process of its own: grasp sends its ramp as a goal.
    grasp = subprocess.Popen([sys.executable, '-m', 'tcp_muscle_control.tools.grasp',
                              '--forces', 'ring=0.03', '--ramp-s', '0.5', '--action'],
                             env=hand_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    grip = planner.send('parallel_gripper_cmd', parallel({'middle': 0.05}))
    close = planner.send('gripper_cmd', gripper(1.0, 0.04))
    follow = planner.send('follow_joint_trajectory',
                          trajectory('little', [(0.0, 0.02), (1.0, 0.05)], goal_tol=0.004))
    assert grip.handle.accepted and close.handle.accepted and follow.handle.accepted
    planner.wait(grip, close, follow)

    assert grip.status == SUCCEEDED and grip.value.reached_goal and not grip.value.stalled, \
        (grip.status, grip.value)
    assert list(grip.value.state.name) == ['middle']
    assert abs(grip.value.state.effort[0] - 0.05) <= RESULT_BAND_N, grip.value.state
    assert close.status == SUCCEEDED and close.value.reached_goal, (close.status, close.value)
    assert abs(close.value.effort - 0.08) <= 2 * RESULT_BAND_N, close.value
    assert follow.status == SUCCEEDED and follow.value.error_code == 0, follow.value
    # Feedback at every sampling round of the goal: as many as the rounds this planner heard
    # while the goal ran (a round at either end may fall outside the window).
    counts = {g.name: (len(g.feedback), planner.rounds(g)) for g in (grip, close, follow)}
    for name, (feedback, rounds) in counts.items():
        assert feedback >= 3 and abs(feedback - rounds) <= 2, (name, feedback, rounds)
    last = grip.feedback[-1].state
    assert list(last.name) == ['middle'] and len(last.effort) == 1
    desired = [fb.desired.effort[0] for fb in follow.feedback]
    assert desired == sorted(desired) and desired[-1] == pytest.approx(0.05)
    assert all(list(fb.joint_names) == ['little'] for fb in follow.feedback)
    print(f'feedback messages against force_states rounds heard: {counts}')

    out, _ = grasp.communicate(timeout=60.0)
    assert grasp.returncode == 0, out
    assert 'goal ended with status 4' in out and 'all fingers settled' in out, out

    # Release: GripperCommand at or below the threshold, 0 N for the others.
    release = planner.send('gripper_cmd', gripper(0.0, 0.0))
    zero = planner.send('parallel_gripper_cmd', parallel({'middle': 0.0, 'little': 0.0,
                                                          'ring': 0.0}))
    planner.wait(release, zero)
    # A release is reached once the controllers take 0 N: the muscles are unpowered then
    # (their passive force stays, so the result's effort is the force at that moment).
    assert release.status == SUCCEEDED and release.value.reached_goal
    assert release.value.position == 0.0
    assert zero.status == SUCCEEDED


REFUSED = [
    ('parallel_gripper_cmd', parallel({'thumb': 0.05, 'wrist': 0.05}), 'unknown finger'),
    ('parallel_gripper_cmd', ParallelGripperCommand.Goal(command=JointState(
        name=['thumb', 'thumb'], effort=[0.05, 0.05])), 'repeated'),
    ('parallel_gripper_cmd', parallel({'index': 5.0}), 'above its max_force_n'),
    ('parallel_gripper_cmd', parallel({'index': math.nan}), 'not a finite force'),
    ('parallel_gripper_cmd', ParallelGripperCommand.Goal(command=JointState(
        name=['index'], position=[0.01], effort=[0.05])), 'must be empty'),
    ('gripper_cmd', gripper(1.0, 5.0), 'above its max_force_n'),
    ('gripper_cmd', gripper(math.nan, 0.05), 'not finite'),
    ('follow_joint_trajectory', trajectory('wrist', [(1.0, 0.05)]), 'unknown finger'),
    ('follow_joint_trajectory', trajectory('index', [(1.0, math.nan)]), 'not a finite'),
    ('follow_joint_trajectory', trajectory('index', [(1.0, 0.5)]), 'above its max_force_n'),
]


def test_bad_goals_are_refused_saying_why(planner, hand):
    # A point with positions: refused like the joint_trajectory_controller does.
    bad_goal = trajectory('index', [(1.0, 0.05)])
    bad_goal.trajectory.points[0].positions = [0.1]
    for name, goal, why in REFUSED + [('follow_joint_trajectory', bad_goal, 'must be empty')]:
        record = planner.send(name, goal)
        assert not record.handle.accepted, (name, why)
        assert planner.spin_until(lambda: why in hand_log(hand), 5.0), why


def test_a_goal_or_a_topic_command_preempts_the_goal_holding_a_finger(planner, hand):
    ramp = planner.send('follow_joint_trajectory', trajectory('thumb', [(0.0, 0.0),
                                                                        (6.0, 0.05)]))
    assert planner.spin_until(lambda: len(ramp.feedback) >= 2, 10.0)
    step = planner.send('parallel_gripper_cmd', parallel({'thumb': 0.03}))
    planner.wait(ramp)
    assert ramp.status == ABORTED
    assert 'preempted by a new parallel_gripper_cmd goal' in ramp.value.error_string
    assert planner.spin_until(lambda: len(step.feedback) >= 2, 10.0)
    assert not step.done()
    pub = planner.node.create_publisher(Float64, '/hand/thumb/force_setpoint', 10)
    # Sent again until the goal ends: the server's reader may match after the controller's.
    deadline = time.monotonic() + 10.0
    while not step.done() and time.monotonic() < deadline:
        pub.publish(Float64(data=0.02))
        planner.spin_until(step.done, 0.2)
    planner.wait(step)
    assert step.status == ABORTED and not step.value.reached_goal
    assert planner.spin_until(
        lambda: 'preempted by a command on thumb/force_setpoint' in hand_log(hand), 5.0)
    planner.node.destroy_publisher(pub)


def test_cancel_holds_the_force_commanded_at_that_moment(planner):
    ramp = planner.send('follow_joint_trajectory', trajectory('index', [(0.0, 0.0),
                                                                        (4.0, 0.08)]))
    assert planner.spin_until(lambda: len(ramp.feedback) >= 5, 10.0)
    cancel = ramp.handle.cancel_goal_async()
    planner.wait(ramp)
    assert cancel.done() and ramp.status == CANCELED
    held = ramp.feedback[-1].desired.effort[0]
    assert 0.0 < held < 0.08
    # The controller holds a setpoint near the profile's value at the cancel, not its end.
    assert planner.spin_until(lambda: (planner.latest('index') is not None
                                       and planner.latest('index').values.get('source')
                                       == 'setpoint'), 5.0)
    final = float(planner.latest('index').values['final_target_n'])
    assert abs(final - held) < 0.01 and final < 0.07, (final, held)


def test_estop_aborts_and_a_timeout_ends_a_goal_stalled(planner, hand):
    goal = planner.send('parallel_gripper_cmd', parallel({'middle': 0.05}))
    assert planner.spin_until(lambda: len(goal.feedback) >= 1, 10.0)
    try:
        assert call_service(planner.node, planner.spin_until, SetBool, '/hand/estop',
                            SetBool.Request(data=True)).success
        planner.wait(goal, timeout_s=5.0)
        assert goal.status == ABORTED
        assert planner.spin_until(lambda: 'middle is estop' in hand_log(hand), 5.0)
        # While it is latched, goals on its fingers are refused.
        assert planner.spin_until(lambda: all(planner.latest(f).mode == 'estop'
                                              for f in ('middle', 'ring')), 5.0)
        # (or, when the server takes the goal before the status that says so, it ends it)
        held = planner.send('parallel_gripper_cmd', parallel({'ring': 0.05}))
        if held.handle.accepted:
            planner.wait(held, timeout_s=5.0)
            assert held.status == ABORTED
        assert planner.spin_until(lambda: 'ring is estop' in hand_log(hand), 5.0)
    finally:
        call_service(planner.node, planner.spin_until, SetBool, '/hand/estop',
                     SetBool.Request(data=False))
    assert planner.spin_until(lambda: all(planner.latest(f).mode == 'idle'
                                          for f in ('middle', 'ring')), 10.0)

    set_timeout(planner, 0.4)
    try:
        # The server may hear the release after this planner: until then it refuses.
        slow = planner.send('parallel_gripper_cmd', parallel({'ring': 0.1}))
        deadline = time.monotonic() + 10.0
        while not slow.handle.accepted and time.monotonic() < deadline:
            planner.spin_until(lambda: False, 0.1)
            slow = planner.send('parallel_gripper_cmd', parallel({'ring': 0.1}))
        planner.wait(slow, timeout_s=10.0)
    finally:
        set_timeout(planner, 20.0)
    assert slow.status == ABORTED and slow.value.stalled and not slow.value.reached_goal
    assert planner.spin_until(lambda: 'timeout: ring not settled' in hand_log(hand), 5.0)
    planner.hand.release(['ring'])  # a timed-out goal leaves its force held


def set_timeout(planner, seconds):
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=seconds)
    result = call_service(planner.node, planner.spin_until, SetParameters,
                          '/hand/gripper_actions/set_parameters',
                          SetParameters.Request(parameters=[Parameter(name='goal_timeout_s',
                                                                      value=value)]))
    assert result.results[0].successful


def test_trajectory_tolerances_abort_with_the_trajectory_controllers_codes(planner):
    path = planner.send('follow_joint_trajectory',
                        trajectory('little', [(0.0, 0.0), (2.0, 0.06)], path_tol=0.0005))
    late = planner.send('follow_joint_trajectory',
                        trajectory('ring', [(0.2, 0.03)], goal_tol=1e-6, goal_time_s=0.2))
    planner.wait(path, late)
    assert path.status == ABORTED
    assert path.value.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED
    assert 'path_tolerance' in path.value.error_string
    assert late.status == ABORTED
    assert late.value.error_code == FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED
    zero = planner.send('parallel_gripper_cmd', parallel({'ring': 0.0, 'little': 0.0}))
    planner.wait(zero)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_hand_client_goals_on_the_launch_files_processes(processes, rclpy_context, tmp_path):
    """The separate processes of the launch file (one finger), a client in this process."""
    bus = f'test_grip_sep_{uuid.uuid4().hex[:6]}'
    try:
        for module in ('dac_driver', 'muscle_sim', 'load_cell_driver'):
            # The node's own section: it beats the YAML's sim_bus.
            own_bus = tmp_path / f'bus_{module}.yaml'
            own_bus.write_text(yaml.safe_dump(
                {f'/hand/{module}': {'ros__parameters': {'sim_bus': bus}}}))
            processes.start(f'tcp_muscle_control.nodes.{module}', '--params-file',
                            str(CONFIG), '--params-file', str(own_bus), name=module)
        processes.start('tcp_muscle_control.nodes.force_controller', '-r',
                        '__ns:=/hand/index', '--params-file', str(CONFIG), name='fc_index')
        processes.start('tcp_muscle_control.nodes.gripper_actions', '-r', '__ns:=/hand',
                        '--params-file', str(CONFIG), name='gripper_actions')
        node = Node('grip_client', context=rclpy_context)
        try:
            hand = HandClient(node, namespace='/hand')
            assert hand.wait_ready(['index'], timeout_s=60.0), hand.not_ready(['index'])
            result = hand.grip({'index': 0.06}, timeout_s=60.0)
            assert result.accepted and result.succeeded, result
            assert abs(result.result.state.effort[0] - 0.06) <= RESULT_BAND_N
            assert result.feedback >= 3
            assert not hand.grip({'thumb': 0.05}, timeout_s=10.0).accepted  # no controller
        finally:
            node.destroy_node()
    finally:
        processes.stop_all()
        SimBus.unlink(bus)
