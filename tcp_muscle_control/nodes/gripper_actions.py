"""
The hand as a MoveIt gripper: control_msgs action servers over the hand's force topics.

``<ns>/gripper_actions`` serves, in the hand's namespace:

* ``<ns>/parallel_gripper_cmd`` (control_msgs/action/ParallelGripperCommand): a force per
  named finger, ``command.effort`` N (``position`` and ``velocity`` must be empty);
* ``<ns>/gripper_cmd`` (control_msgs/action/GripperCommand): ``position`` above
  ``close_position_threshold`` closes the ``gripper_fingers`` at ``max_effort`` N each
  (0: ``default_effort_n``), at or below it releases them;
* ``<ns>/follow_joint_trajectory`` (control_msgs/action/FollowJointTrajectory): a timed
  force profile, as ``<ns>/force_trajectory`` takes it, with effort tolerances.

It is a client of the hand like any planner: it publishes ``<ns>/force_setpoints`` and
``<ns>/force_trajectory``, stamped, and reads ``<ns>/force_states`` (feedback at every
sampling round) and ``<ns>/force_status`` (each finger's mode, settled flag, the stamp of
the command it follows, its ``max_force_n``). It also reads the command topics, so a
setpoint or trajectory from any other publisher on a goal's finger preempts that goal; its
own messages it knows by their stamps. What a goal means, when it is refused and how it ends
is the pure :mod:`~tcp_muscle_control.control.gripper_goals`; doc/planner_interface.md has
the semantics and doc/architecture.md why this is a node of its own.

Execute callbacks are coroutines that the executor resumes when a sample or status ends the
goal, so no thread waits; the events executor cannot run them (built with
``coroutines=False`` for one, the node refuses every goal, saying so). The composed hand
spins this node on a single-threaded executor of its own (:class:`OwnExecutor`). The state
and command subscriptions exist only while goals need them (made in the goal callback,
dropped :data:`IDLE_DROP_S` after the last goal), so an idle server costs nothing per sample.
"""

import functools
import math
import sys
import threading

from control_msgs.action import FollowJointTrajectory, GripperCommand, ParallelGripperCommand
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from tcp_muscle_control import contract
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.control import gripper_goals as goals
from tcp_muscle_control.hand_names import FINGERS

NODE_NAME = 'gripper_actions'
#: The three servers: relative name -> action type.
ACTIONS = {'parallel_gripper_cmd': ParallelGripperCommand, 'gripper_cmd': GripperCommand,
           'follow_joint_trajectory': FollowJointTrajectory}
# How often a running goal checks its deadline and the age of the last force_states, s.
CHECK_PERIOD_S = 0.05
#: The state subscriptions are dropped this long after the last goal ended, s: an idle
#: server costs the hand nothing per sample.
IDLE_DROP_S = 5.0
#: How long a goal waits for its fingers' first statuses after the state subscriptions are
#: made (a controller's latest status is latched), s; then it is refused.
STATUS_WAIT_S = 3.0


def _stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _set_stamp(stamp, ns):
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def _duration_s(duration):
    return duration.sec + duration.nanosec * 1e-9


class _Active:
    """One accepted goal: its server, handle, run and the future its execute awaits."""

    def __init__(self, kind, handle, run, detail=None):
        self.kind = kind
        self.handle = handle
        self.run = run
        self.detail = detail
        self.future = Future()
        self.forces = {}


class GripperActionsNode(Node):
    """
    The three control_msgs action servers of the hand, in its namespace.

    :param coroutines: False when the executor cannot run coroutine callbacks (the events
        executor): every goal is then refused.
    """

    def __init__(self, coroutines=True, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._coroutines = coroutines
        self._lock = threading.RLock()

        def number(name, default, text, low, high):
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, floating_point_range=[FloatingPointRange(
                    from_value=low, to_value=high)]))
        number(
            'goal_timeout_s', 20.0, 'a gripper goal not settled this long after it was sent '
            'aborts; a trajectory goal with goal_time_tolerance 0 this long after its last '
            'point, s', 0.1, 3600.0)
        number(
            'state_timeout_s', 1.0, 'a running goal aborts when no force_states arrived for '
            'this long (the load-cell driver lost), s', 0.05, 60.0)
        number(
            'default_effort_n', 0.05, 'the force per finger of a GripperCommand goal whose '
            'max_effort is 0, N', 0.0, 100.0)
        number(
            'close_position_threshold', 0.0, 'a GripperCommand position above this closes '
            'the gripper_fingers, at or below it releases them', -1e9, 1e9)
        self.gripper_fingers = list(self.declare_parameter(
            'gripper_fingers', list(FINGERS), ParameterDescriptor(
                description='the fingers a GripperCommand goal closes and releases',
                read_only=True)).value)
        problem = goals.names_problem(self.gripper_fingers) if self.gripper_fingers else \
            'no finger'
        if problem:
            raise ValueError(f'gripper_fingers {self.gripper_fingers!r}: {problem}')

        self.limits_n = {}
        self.modes = {}
        self.targets = {}
        self.forces = {}
        self.last_states_ns = None
        self._active = []
        # Accepted goals until their execute callback takes them.
        self._accepted = {}
        self._own_stamps = set()
        self._last_stamp_ns = 0
        #: Goals refused, accepted, and ended by outcome (for tests and diagnostics).
        self.counts = {'refused': 0, 'accepted': 0, goals.SUCCEEDED: 0, goals.ABORTED: 0,
                       goals.CANCELED: 0}
        self.last_refusal = ''

        latched = profile(contract.LATCHED)
        self._setpoints_pub = self.create_publisher(
            JointState, contract.endpoint('force_setpoints').name, latched)
        self._trajectory_pub = self.create_publisher(
            JointTrajectory, contract.endpoint('force_trajectory').name, latched)
        group = self._group = ReentrantCallbackGroup()
        # The state subscriptions exist only while goals need them (see _ensure_state).
        self._state_subs = []
        self._status_since = {}
        self._status_waits = []
        self._servers = [ActionServer(
            self, action_type, name, execute_callback=self._execute,
            # A partial of a coroutine function is awaited (a lambda's result would not be).
            goal_callback=functools.partial(self._on_goal, name),
            handle_accepted_callback=lambda handle, k=name: self._on_accepted(k, handle),
            cancel_callback=self._on_cancel, callback_group=group)
            for name, action_type in ACTIONS.items()]
        self._check_timer = self.create_timer(CHECK_PERIOD_S, self._check, callback_group=group)
        self._check_timer.cancel()
        self._idle_timer = self.create_timer(IDLE_DROP_S, self._drop_state_if_idle,
                                             callback_group=group)
        self._idle_timer.cancel()

    # ------------------------------------------------------------------ state on demand

    def _ensure_state(self):
        """Subscribe to the state and command topics (lock held), if not subscribed."""
        self._idle_timer.cancel()
        if self._state_subs:
            return
        self._status_since = {}
        group = self._group
        self._state_subs = [
            self.create_subscription(
                JointState, contract.endpoint('force_states').name, self._on_states,
                profile(contract.endpoint('force_states').writer), callback_group=group),
            self.create_subscription(
                DiagnosticArray, contract.endpoint('force_status').name, self._on_status,
                profile(contract.endpoint('force_status').readers[0]), callback_group=group)]
        # The command topics, for preemption by other publishers. Best effort and volatile:
        # every publisher of a command reaches this reader.
        hear_all = profile(contract.Qos(contract.BEST_EFFORT, contract.VOLATILE, 10))
        self._state_subs += [
            self.create_subscription(JointState, contract.endpoint('force_setpoints').name,
                                     self._on_foreign_setpoints, hear_all, callback_group=group),
            self.create_subscription(JointTrajectory, contract.endpoint('force_trajectory').name,
                                     self._on_foreign_trajectory, hear_all,
                                     callback_group=group)]
        self._state_subs += [self.create_subscription(
            Float64, f'{finger}/{contract.endpoint("force_setpoint").name}',
            lambda msg, f=finger: self._preempt_by_topic([f], f'{f}/force_setpoint'),
            hear_all, callback_group=group) for finger in FINGERS]

    def _drop_state_if_idle(self):
        """Unsubscribe from the state topics once no goal has needed them for a while."""
        with self._lock:
            self._idle_timer.cancel()
            if self._active or self._accepted or self._status_waits:
                return
            for sub in self._state_subs:
                self.destroy_subscription(sub)
            self._state_subs = []
            self.last_states_ns = None

    def _fresh_statuses(self, fingers):
        """
        Return a Future: True once each finger's status has arrived since subscribing.

        force_status is transient-local, so each controller's latest status arrives as soon
        as the subscription matches; False after :data:`STATUS_WAIT_S` without.
        """
        future = Future()
        with self._lock:
            self._ensure_state()
            if all(f in self._status_since for f in fingers):
                future.set_result(True)
                return future
            wait = (set(fingers), future)
            self._status_waits.append(wait)

        def expire():
            timer.cancel()
            self.destroy_timer(timer)
            with self._lock:
                if wait in self._status_waits:
                    self._status_waits.remove(wait)
            if not future.done():
                future.set_result(False)
        timer = self.create_timer(STATUS_WAIT_S, expire, callback_group=self._group)
        future.add_done_callback(lambda _: timer.cancel())
        return future

    # ------------------------------------------------------------------ goals in

    def _command(self, kind, request):
        """Return what a goal commands (pure core), or raise GoalRefused."""
        if not self._coroutines:
            raise goals.GoalRefused(goals.INVALID_GOAL, 'this executor (events) cannot run '
                                    "the action servers' coroutines; run the hand with "
                                    'the single or multi executor')
        limits = dict(self.limits_n)
        if kind == 'parallel_gripper_cmd':
            cmd = request.command
            return goals.parallel_goal(cmd.name, cmd.position, cmd.velocity, cmd.effort, limits)
        if kind == 'gripper_cmd':
            return goals.gripper_goal(request.command.position, request.command.max_effort,
                                      self.close_threshold, self.gripper_fingers,
                                      self.default_effort_n, limits)
        traj = request.trajectory
        return goals.trajectory_goal(
            traj.joint_names,
            [(_duration_s(p.time_from_start), p.positions, p.velocities, p.accelerations,
              p.effort) for p in traj.points], limits,
            [(t.name, _effort_of(t)) for t in request.path_tolerance],
            [(t.name, _effort_of(t)) for t in request.goal_tolerance],
            _duration_s(request.goal_time_tolerance),
            start_s=_stamp_ns(traj.header.stamp) * 1e-9, now_s=self._now_ns() * 1e-9,
            multi_dof_names=request.multi_dof_trajectory.joint_names)

    def _fingers_problem(self, command):
        """Refuse a goal on a finger that cannot follow it now (e-stop, stale, fault)."""
        if isinstance(command, goals.TrajectoryGoal):
            fingers = command.profile.fingers
        else:
            fingers = command[1] if isinstance(command, tuple) else command
        for f in fingers:
            if self.modes.get(f) in goals.FAILING_MODES:
                raise goals.GoalRefused(goals.INVALID_GOAL, f'{f} is {self.modes[f]}')

    def _goal_fingers(self, kind, request):
        """Return the fingers a goal names (checked: known, distinct)."""
        if kind == 'parallel_gripper_cmd':
            names = list(request.command.name)
        elif kind == 'gripper_cmd':
            names = list(self.gripper_fingers)
        else:
            names = list(request.trajectory.joint_names)
        return goals.check_names(names)

    async def _on_goal(self, kind, request):
        try:
            fingers = self._goal_fingers(kind, request)
            if not await self._fresh_statuses(fingers):
                missing = [f for f in fingers if f not in self._status_since]
                raise goals.GoalRefused(goals.INVALID_GOAL, 'no force_status from '
                                        f'{", ".join(missing)} within {STATUS_WAIT_S:g} s')
            with self._lock:
                self._fingers_problem(self._command(kind, request))
        except goals.GoalRefused as exc:
            with self._lock:
                self.counts['refused'] += 1
                self.last_refusal = f'{kind}: {exc.reason}'
                self._arm_idle_drop()
            self.get_logger().warning(f'{kind} goal refused ({_code_name(exc.code)}): '
                                      f'{exc.reason}')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _arm_idle_drop(self):
        if not self._active and not self._accepted and self._state_subs:
            self._idle_timer.reset()

    def _on_accepted(self, kind, handle):
        ended = []
        with self._lock:
            try:
                command = self._command(kind, handle.request)
            except goals.GoalRefused as exc:
                # Limits changed between the goal callback and now: end it at once.
                active = _Active(kind, handle, goals.GoalRun([], 0.0, 0.0))
                active.run.abort(exc.reason, exc.code)
                ended.append(active)
            else:
                active = self._start(kind, handle, command, ended)
            self.counts['accepted'] += 1
            self._accepted[id(handle)] = active
        self._finish(ended)
        handle.execute()

    def _start(self, kind, handle, command, ended):
        """Preempt the goals holding its fingers, send its command, track it (lock held)."""
        stamp_ns = max(self._now_ns(), self._last_stamp_ns + 1)
        detail = None
        if kind == 'follow_joint_trajectory':
            fingers = command.profile.fingers
            if command.start_s is not None:
                stamp_ns = int(round(command.start_s * 1e9))
        elif kind == 'gripper_cmd':
            detail, command = command
            fingers = tuple(command)
        else:
            fingers = tuple(command)
        self._preempt(fingers, f'preempted by a new {kind} goal on {", ".join(fingers)}',
                      ended)
        self._last_stamp_ns = max(self._last_stamp_ns, stamp_ns)
        self._own_stamps.add(stamp_ns)
        if kind == 'follow_joint_trajectory':
            origin = {f: self.targets.get(f, self.forces.get(f)) for f in fingers}
            end_ns = stamp_ns + int(command.profile.duration_s * 1e9)
            grace_s = command.goal_time_tolerance_s or self.goal_timeout_s
            run = goals.GoalRun(fingers, stamp_ns * 1e-9, end_ns * 1e-9 + grace_s,
                                targets_n=origin, trajectory=command)
            msg = JointTrajectory(joint_names=list(fingers))
            _set_stamp(msg.header.stamp, stamp_ns)
            for t, point in zip(command.profile.times_s, command.profile.forces_n):
                p = JointTrajectoryPoint(effort=list(point))
                p.time_from_start.sec, p.time_from_start.nanosec = divmod(
                    int(round(t * 1e9)), 1_000_000_000)
                msg.points.append(p)
            self._trajectory_pub.publish(msg)
        else:
            run = goals.GoalRun(fingers, stamp_ns * 1e-9,
                                stamp_ns * 1e-9 + self.goal_timeout_s, targets_n=command)
            self._publish_setpoints(command, stamp_ns)
        active = _Active(kind, handle, run, detail)
        for f in fingers:
            view = self.modes.get(f)
            if view is not None and view in goals.FAILING_MODES:
                run.abort(f'{f} is {view}')
        if run.outcome is not None:
            ended.append(active)
        else:
            self._active.append(active)
            if self._check_timer.is_canceled():
                self._check_timer.reset()
        return active

    def _publish_setpoints(self, forces_n, stamp_ns):
        msg = JointState(name=list(forces_n), effort=[float(v) for v in forces_n.values()])
        _set_stamp(msg.header.stamp, stamp_ns)
        self._own_stamps.add(stamp_ns)
        self._setpoints_pub.publish(msg)

    def _preempt(self, fingers, text, ended):
        for active in list(self._active):
            if goals.fingers_of(active.run.fingers, fingers):
                active.run.abort(text)
                ended.append(active)

    def _on_cancel(self, handle):
        ended = []
        with self._lock:
            for active in list(self._active):
                if active.handle is handle:
                    if active.run.trajectory is not None:
                        # Hold the force the profile commands at this moment.
                        now_s = self._now_ns() * 1e-9
                        hold = {f: v for f, v in active.run.desired(now_s).items()
                                if v is not None}
                        if hold:
                            stamp_ns = max(self._now_ns(), self._last_stamp_ns + 1)
                            self._last_stamp_ns = stamp_ns
                            self._publish_setpoints(hold, stamp_ns)
                    active.run.cancel()
                    ended.append(active)
        self._finish(ended)
        return CancelResponse.ACCEPT

    async def _execute(self, handle):
        with self._lock:
            active = self._accepted.pop(id(handle), None)
        if active is None:
            handle.abort()
            return _empty_result(handle)
        outcome = await active.future
        if outcome.status == goals.SUCCEEDED:
            handle.succeed()
        elif outcome.status == goals.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        with self._lock:
            self.counts[outcome.status] += 1
        text = f'{active.kind} goal {outcome.status}: {outcome.text}'
        if outcome.status == goals.SUCCEEDED:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        return self._result(active, outcome)

    # ------------------------------------------------------------------ hand state in

    def _on_states(self, msg):
        ended = []
        with self._lock:
            self.forces = dict(zip(msg.name, msg.effort))
            self.last_states_ns = self._now_ns()
            t_s = _stamp_ns(msg.header.stamp) * 1e-9
            for active in list(self._active):
                desired, errors, outcome = active.run.on_sample(t_s, self.forces)
                active.forces = {f: self.forces.get(f, math.nan) for f in active.run.fingers}
                active.handle.publish_feedback(self._feedback(active, msg, desired, errors))
                if outcome is not None:
                    ended.append(active)
        self._finish(ended)

    def _on_status(self, msg):
        ended = []
        with self._lock:
            for status in msg.status:
                if status.name not in FINGERS:
                    continue
                values = {kv.key: kv.value for kv in status.values}
                finger = status.name
                self.limits_n[finger] = _number(values.get('max_force_n'))
                self.targets[finger] = _number(values.get('target_n'))
                mode = values.get('mode', status.message)
                self.modes[finger] = mode
                self._status_since[finger] = True
                for active in list(self._active):
                    outcome = active.run.on_status(
                        finger, mode, values.get('settled') == 'true',
                        _number(values.get('target_stamp')))
                    if outcome is not None and active not in ended:
                        ended.append(active)
            ready = [w for w in self._status_waits if w[0] <= set(self._status_since)]
            for wait in ready:
                self._status_waits.remove(wait)
        for _, future in ready:
            if not future.done():
                future.set_result(True)
        self._finish(ended)

    def _on_foreign_setpoints(self, msg):
        if _stamp_ns(msg.header.stamp) not in self._own_stamps:
            self._preempt_by_topic(msg.name, contract.endpoint('force_setpoints').name)

    def _on_foreign_trajectory(self, msg):
        if _stamp_ns(msg.header.stamp) not in self._own_stamps:
            self._preempt_by_topic(msg.joint_names, contract.endpoint('force_trajectory').name)

    def _preempt_by_topic(self, fingers, topic):
        ended = []
        with self._lock:
            self._preempt(list(fingers), f'preempted by a command on {topic}', ended)
        self._finish(ended)

    def _check(self):
        """Deadlines without samples, and a lost force_states (the load-cell driver)."""
        ended = []
        with self._lock:
            now_s = self._now_ns() * 1e-9
            for active in list(self._active):
                since_s = active.run.stamp_s if self.last_states_ns is None else \
                    max(self.last_states_ns * 1e-9, min(active.run.stamp_s, now_s))
                if now_s - since_s > self.state_timeout_s:
                    active.run.abort(f'no force_states for {now_s - since_s:.2f} s: the '
                                     'load-cell driver is lost')
                if active.run.expire_if_due(now_s) is not None:
                    ended.append(active)
        self._finish(ended)

    def _finish(self, ended):
        """Complete the futures of ended goals (outside the lock)."""
        for active in ended:
            with self._lock:
                if active in self._active:
                    self._active.remove(active)
                if not self._active:
                    self._check_timer.cancel()
                    self._arm_idle_drop()
            if not active.future.done():
                active.future.set_result(active.run.outcome)

    # ------------------------------------------------------------------ messages out

    def _feedback(self, active, states, desired, errors):
        fingers = list(active.run.fingers)
        forces = [active.forces[f] for f in fingers]
        action = ACTIONS[active.kind]
        fb = action.Feedback()
        if active.kind == 'parallel_gripper_cmd':
            fb.state = JointState(header=states.header, name=fingers, effort=forces)
        elif active.kind == 'gripper_cmd':
            fb.position = float(active.handle.request.command.position)
            fb.effort = float(math.fsum(forces))
        else:
            fb.header = states.header
            fb.joint_names = fingers
            fb.desired.effort = [_nan(desired.get(f)) for f in fingers]
            fb.actual.effort = forces
            fb.error.effort = [_nan(errors.get(f)) for f in fingers]
        return fb

    def _result(self, active, outcome):
        fingers = list(active.run.fingers)
        forces = [active.forces.get(f, self.forces.get(f, math.nan)) for f in fingers]
        action = ACTIONS[active.kind]
        result = action.Result()
        reached = outcome.status == goals.SUCCEEDED
        if active.kind == 'parallel_gripper_cmd':
            result.state = JointState(name=fingers, effort=forces)
            _set_stamp(result.state.header.stamp, self._now_ns())
            result.reached_goal = reached
            result.stalled = outcome.stalled
        elif active.kind == 'gripper_cmd':
            result.position = float(active.handle.request.command.position)
            result.effort = float(math.fsum(forces))
            result.reached_goal = reached
            result.stalled = outcome.stalled
        else:
            result.error_code = outcome.code
            result.error_string = outcome.text
        return result

    # The dynamic parameters, read when a goal needs them.
    goal_timeout_s = property(lambda self: self.get_parameter('goal_timeout_s').value)
    state_timeout_s = property(lambda self: self.get_parameter('state_timeout_s').value)
    default_effort_n = property(lambda self: self.get_parameter('default_effort_n').value)
    close_threshold = property(
        lambda self: self.get_parameter('close_position_threshold').value)

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def active_goals(self):
        """Return ``[(server, fingers)]`` of the goals running now."""
        with self._lock:
            return [(a.kind, a.run.fingers) for a in self._active]


class OwnExecutor:
    """
    Spin one node in a thread of its own, on an executor of its own.

    The composed hand spins the action servers so: its own executor then never wakes for
    their state subscriptions (every ``force_states`` and ``force_status``), and the
    coroutine execute callbacks run whatever executor the hand uses.

    :param node: the node (its context is the executor's).
    :param period_s: the longest a spin waits, s (how soon :meth:`stop` is seen).
    """

    def __init__(self, node, period_s=1.0):
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self._running = True
        self._period_s = period_s
        self.thread = threading.Thread(target=self._spin, name=f'{node.get_name()}_spin',
                                       daemon=True)
        self.thread.start()

    def _spin(self):
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=self._period_s)
            except (ExternalShutdownException, rclpy.executors.ShutdownException):
                return
            except Exception:  # noqa: B902 - a shut-down context ends the thread
                if not self.executor.context.ok():
                    return
                raise

    def stop(self, timeout_s=5.0):
        """Stop the thread and release the executor (the node stays)."""
        self._running = False
        self.executor.wake()
        self.thread.join(timeout_s)
        self.executor.shutdown(timeout_sec=timeout_s)


def _effort_of(tolerance):
    """Return the force band of a JointTolerance, N (the hand's tolerances are forces)."""
    # control_msgs/JointTolerance has position, velocity and acceleration only; a force
    # hand reads the tolerance's ``position`` field as its effort band, N (documented).
    return tolerance.position


def _number(text):
    try:
        return None if text in (None, 'none') else float(text)
    except ValueError:
        return None


def _nan(value):
    return math.nan if value is None else float(value)


def _code_name(code):
    names = {v: k for k, v in vars(goals).items() if k.isupper() and isinstance(v, int)
             and k in ('SUCCESSFUL', 'INVALID_GOAL', 'INVALID_JOINTS', 'OLD_HEADER_TIMESTAMP',
                       'PATH_TOLERANCE_VIOLATED', 'GOAL_TOLERANCE_VIOLATED')}
    return names.get(code, str(code))


def _empty_result(handle):
    for action in ACTIONS.values():
        if isinstance(handle.request, action.Goal):
            return action.Result()
    return None


def main(args=None):
    """Run the action servers alone (the launch file's process)."""
    rclpy.init(args=args)
    node = GripperActionsNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
