"""
A Python client for grasp planners: send forces and profiles, know when a grasp holds.

:class:`HandClient` lives on the planner's own node and uses rclpy's public API only: it
creates two publishers, two subscriptions and (while waiting) one timer on that node, and
never a thread or an executor of its own. Everything it learns arrives in the callbacks the
planner's executor runs::

    from tcp_muscle_control.client import HandClient
    from tcp_muscle_control.control.trajectory import ramp_profile

    hand = HandClient(node, namespace='/hand')          # node: the planner's rclpy Node
    hand.wait_ready(['thumb', 'index'], timeout_s=10.0)
    hand.follow(ramp_profile({'thumb': 0.05, 'index': 0.08}, ramp_s=1.0))
    result = hand.wait_settled(['thumb', 'index'], timeout_s=10.0)
    if all(r.settled for r in result.values()):
        ...                                             # the grasp holds
    hand.release()

Waiting, three ways:

* :meth:`HandClient.wait_settled_async` returns an ``rclpy.task.Future`` that the planner's
  executor completes (``executor.spin_until_future_complete(future)``, or ``await future``
  in a coroutine callback);
* :meth:`HandClient.wait_settled` blocks and spins the node's executor meanwhile (the node's
  own, or a temporary one when it has none): for scripts, never inside a callback;
* ``wait_settled(..., spin=False)`` blocks without spinning, for a planner whose executor
  already spins in other threads (a MultiThreadedExecutor), e.g. from a callback of a
  reentrant group.

Topics (``<ns>`` = ``namespace``; see doc/planner_interface.md): it publishes
``<ns>/force_setpoints`` (sensor_msgs/JointState), ``<ns>/force_trajectory``
(trajectory_msgs/JointTrajectory) and ``<ns>/estop`` (std_msgs/Bool), and subscribes to
``<ns>/force_status`` (diagnostic_msgs/DiagnosticArray) and ``<ns>/force_states``
(sensor_msgs/JointState). Its goal methods (:meth:`HandClient.grip`,
:meth:`HandClient.gripper_command`, :meth:`HandClient.follow_joint_trajectory`) create, on
first use, the action client of ``<ns>/parallel_gripper_cmd``, ``<ns>/gripper_cmd`` or
``<ns>/follow_joint_trajectory`` (control_msgs).
"""

from dataclasses import dataclass
import math
import threading
import time
from typing import Dict, Optional

from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory, GripperCommand, ParallelGripperCommand
from control_msgs.msg import JointTolerance
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from tcp_muscle_control import contract
from tcp_muscle_control import hand_names as names
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.control.trajectory import ForceProfile, names_problem, parse_profile
from tcp_muscle_control.hand_names import FINGERS

# Two stamps closer than this are the same command, s (the status prints 9 decimals).
SAME_STAMP_S = 1e-6


@dataclass
class FingerStatus:
    """One finger's latest ``<ns>/force_status`` entry, decoded."""

    finger: str
    mode: str
    level: int
    target_n: Optional[float]
    force_n: Optional[float]
    error_n: Optional[float]
    settled: bool
    settled_for_s: float
    target_stamp_s: Optional[float]
    stamp_s: Optional[float]
    values: Dict[str, str]

    @classmethod
    def from_msg(cls, status):
        values = {kv.key: kv.value for kv in status.values}

        def num(key):
            text = values.get(key, 'none')
            try:
                return None if text == 'none' else float(text)
            except ValueError:
                return None
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        return cls(status.name, values.get('mode', status.message), level, num('target_n'),
                   num('force_n'), num('error_n'), values.get('settled') == 'true',
                   num('settled_for_s') or 0.0, num('target_stamp'), num('stamp'), values)


@dataclass
class SettleResult:
    """
    The outcome of waiting for one finger.

    :param settled: it reported settled (for the client's last command to it) in time.
    :param error_n: its last reported error, target - force, N (NaN when none was heard).
    :param time_s: from the wait's start until it was reported settled, or until the timeout.
    :param mode: its last reported mode ('unknown' when none was heard).
    """

    settled: bool
    error_n: float
    time_s: float
    mode: str


#: The hand's action servers (``<ns>/<name>``) and their types.
ACTIONS = {'parallel_gripper_cmd': ParallelGripperCommand, 'gripper_cmd': GripperCommand,
           'follow_joint_trajectory': FollowJointTrajectory}
#: A goal sent again when its acceptance has not come back in this long, s (a response the
#: server sent before DDS matched this client's reader is lost).
GOAL_RESEND_S = 3.0


@dataclass
class GoalResult:
    """
    The outcome of one action goal.

    :param accepted: the server accepted it (a refused goal's reason is in the hand's log).
    :param status: ``action_msgs/GoalStatus`` status (``STATUS_SUCCEEDED`` = 4, ``_CANCELED``
        = 5, ``_ABORTED`` = 6); ``STATUS_UNKNOWN`` (0) when refused or not answered in time.
    :param result: the action's Result message, or None.
    :param feedback: how many feedback messages arrived.
    """

    accepted: bool
    status: int
    result: object
    feedback: int

    @property
    def succeeded(self):
        """Say whether the goal succeeded."""
        return self.status == GoalStatus.STATUS_SUCCEEDED


class _Wait:
    def __init__(self, fingers, future, start_s):
        self.fingers = list(fingers)
        self.future = future
        self.start_s = start_s
        self.done = {}
        self.timer = None


def _to_stamp(seconds, msg_stamp):
    ns = int(round(seconds * 1e9))
    msg_stamp.sec, msg_stamp.nanosec = divmod(ns, 1_000_000_000)


def _stamp_s(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class HandClient:
    """
    The planner side of the hand's force interface, on the planner's node.

    :param node: the planner's ``rclpy.node.Node``; every entity is created on it.
    :param namespace: the hand namespace (default ``/hand``).
    :param callback_group: for the client's subscriptions and timers (default: the node's).
    :raises NamespaceError: for an invalid namespace.
    """

    def __init__(self, node, namespace=names.DEFAULT_NAMESPACE, callback_group=None):
        self.node = node
        self.namespace = names.check_namespace(namespace)
        self._group = callback_group
        self._lock = threading.Lock()
        self.status: Dict[str, FingerStatus] = {}
        self.forces: Dict[str, float] = {}
        self.forces_stamp_s: Optional[float] = None
        #: The fingers whose ``<ns>/<finger>/force`` has delivered a sample here.
        self.sampled = set()
        # The stamp of the last command this client sent each finger.
        self._sent: Dict[str, float] = {}
        self._waits = []
        self._actions = {}

        def topic(name):
            return names.hand_topic(self.namespace, contract.endpoint(name).name)
        # Latched: a controller that starts later still gets the last command.
        latched = profile(contract.LATCHED)
        self._setpoints_pub = node.create_publisher(JointState, topic('force_setpoints'),
                                                    latched)
        self._trajectory_pub = node.create_publisher(JointTrajectory, topic('force_trajectory'),
                                                     latched)
        self._estop_pub = node.create_publisher(Bool, topic('estop'), latched)
        self._subs = [
            node.create_subscription(DiagnosticArray, topic('force_status'), self._on_status,
                                     profile(contract.endpoint('force_status').readers[0]),
                                     callback_group=callback_group),
            node.create_subscription(JointState, topic('force_states'), self._on_states,
                                     profile(contract.endpoint('force_states').writer),
                                     callback_group=callback_group)]
        # The managed nodes' lifecycle states, from their /diagnostics statuses.
        self.lifecycle = {}
        self._subs.append(node.create_subscription(
            DiagnosticArray, contract.endpoint('/diagnostics').name, self._on_diagnostics,
            profile(contract.endpoint('/diagnostics').writer), callback_group=callback_group))
        # The first sample of each finger's force is what "ready" waits for.
        force = contract.endpoint('force')
        self._subs += [node.create_subscription(
            WrenchStamped, names.finger_topic(self.namespace, f, force.name),
            lambda msg, f=f: self._on_force(f), profile(force.readers[0]),
            callback_group=callback_group) for f in FINGERS]

    # ------------------------------------------------------------------ commands

    def now_s(self):
        """Return the node's clock, s (the time stamped into commands)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def set_forces(self, forces_n):
        """
        Command a force per finger (``<ns>/force_setpoints``); other fingers keep theirs.

        :param forces_n: ``{finger: force}``, N.
        :return: the command's stamp, s (its ``target_stamp`` in the status).
        :raises ValueError: for an unknown or repeated finger or a non-finite force (the
            controllers also refuse forces above their ``max_force_n``).
        """
        fingers = list(forces_n)
        problem = names_problem(fingers)
        values = [float(forces_n[f]) for f in fingers]
        if problem or not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(problem or f'forces {forces_n!r}: expected finite forces >= 0')
        msg = JointState(name=fingers, effort=values)
        stamp = self.now_s()
        _to_stamp(stamp, msg.header.stamp)
        self._remember(fingers, _stamp_s(msg.header.stamp))
        self._setpoints_pub.publish(msg)
        return _stamp_s(msg.header.stamp)

    def follow(self, profile, start_s=None):
        """
        Send a timed force profile (``<ns>/force_trajectory``) for its fingers.

        :param profile: a :class:`~tcp_muscle_control.control.trajectory.ForceProfile`, or a
            sequence of ``(time_from_start_s, {finger: force_n})`` with the same fingers.
        :param start_s: absolute start time on the node's clock, s (default: now). The stamp
            is always set, so the hand and a replay of its bag agree on the start.
        :return: the start stamp, s (the fingers' ``target_stamp``).
        :raises TrajectoryError: for a profile the controllers would refuse (limits aside).
        """
        msg = self._trajectory_msg(profile, self.now_s() if start_s is None else start_s)
        self._remember(msg.joint_names, _stamp_s(msg.header.stamp))
        self._trajectory_pub.publish(msg)
        return _stamp_s(msg.header.stamp)

    @staticmethod
    def _trajectory_msg(profile, start_s):
        """Return a profile as a JointTrajectory stamped ``start_s`` (None: a zero stamp)."""
        if not isinstance(profile, ForceProfile):
            points = list(profile)
            fingers = list(points[0][1]) if points else []
            profile = parse_profile(fingers, [t for t, _ in points],
                                    [[force[f] for f in fingers] for _, force in points])
        msg = JointTrajectory(joint_names=list(profile.fingers))
        for t, forces in zip(profile.times_s, profile.forces_n):
            ns = int(round(t * 1e9))
            sec, nanosec = divmod(ns, 1_000_000_000)
            msg.points.append(JointTrajectoryPoint(
                effort=list(forces), time_from_start=Duration(sec=sec, nanosec=nanosec)))
        if start_s is not None:
            _to_stamp(start_s, msg.header.stamp)
        return msg

    def release(self, fingers=None):
        """Command 0 N to ``fingers`` (default: every finger this client commanded, or all)."""
        fingers = list(fingers or self._sent or FINGERS)
        return self.set_forces({f: 0.0 for f in fingers})

    def estop(self, engaged=True):
        """Latch (True) or release (False) the hand's e-stop (``<ns>/estop``)."""
        self._estop_pub.publish(Bool(data=bool(engaged)))

    def _remember(self, fingers, stamp_s):
        with self._lock:
            for f in fingers:
                self._sent[f] = stamp_s

    # ------------------------------------------------------------------ action goals

    def action_client(self, name):
        """Return the ``rclpy.action.ActionClient`` of ``<ns>/<name>`` (made on first use)."""
        if name not in self._actions:
            self._actions[name] = ActionClient(
                self.node, ACTIONS[name], names.hand_topic(self.namespace, name),
                callback_group=self._group)
        return self._actions[name]

    def send_goal(self, name, goal, timeout_s=30.0, feedback_callback=None, cancel_after_s=None):
        """
        Send ``goal`` to ``<ns>/<name>`` and block until its result (spinning the executor).

        :param timeout_s: how long to wait for the server, the acceptance and the result, s.
        :param feedback_callback: called with each Feedback message.
        :param cancel_after_s: cancel the goal this long after its acceptance, s.
        :return: a :class:`GoalResult`.
        """
        client = self.action_client(name)
        executor = self.spin_executor()
        deadline = time.monotonic() + timeout_s
        count = [0]

        def on_feedback(msg):
            count[0] += 1
            if feedback_callback is not None:
                feedback_callback(msg.feedback)
        if not client.wait_for_server(timeout_sec=timeout_s):
            return GoalResult(False, GoalStatus.STATUS_UNKNOWN, None, 0)
        sent = None
        while time.monotonic() < deadline and (sent is None or not sent.done()):
            sent = client.send_goal_async(goal, feedback_callback=on_feedback)
            executor.spin_until_future_complete(
                sent, timeout_sec=min(GOAL_RESEND_S, max(deadline - time.monotonic(), 0.0)))
        if sent is None or not sent.done() or not sent.result().accepted:
            return GoalResult(False, GoalStatus.STATUS_UNKNOWN, None, count[0])
        handle = sent.result()
        result = handle.get_result_async()
        if cancel_after_s is not None:
            executor.spin_until_future_complete(result, timeout_sec=cancel_after_s)
            if not result.done():
                executor.spin_until_future_complete(handle.cancel_goal_async(),
                                                    timeout_sec=timeout_s)
        executor.spin_until_future_complete(
            result, timeout_sec=max(deadline - time.monotonic(), 0.0))
        if not result.done():
            return GoalResult(True, GoalStatus.STATUS_UNKNOWN, None, count[0])
        return GoalResult(True, result.result().status, result.result().result, count[0])

    def grip(self, forces_n, **kwargs):
        """
        Send a ParallelGripperCommand goal: ``{finger: N}``; return its :class:`GoalResult`.

        It succeeds when every finger settled at its force (result ``state.effort`` = the
        measured forces). Keyword arguments go to :meth:`send_goal`.
        """
        fingers = list(forces_n)
        goal = ParallelGripperCommand.Goal()
        goal.command = JointState(name=fingers, effort=[float(forces_n[f]) for f in fingers])
        return self.send_goal('parallel_gripper_cmd', goal, **kwargs)

    def gripper_command(self, position, max_effort_n=0.0, **kwargs):
        """
        Send a GripperCommand goal (MoveIt's): close above the threshold, release at or below.

        :param max_effort_n: the force per closed finger, N (0: the server's default).
        :return: a :class:`GoalResult`; its result's ``effort`` is the fingers' total force.
        """
        goal = GripperCommand.Goal()
        goal.command.position = float(position)
        goal.command.max_effort = float(max_effort_n)
        return self.send_goal('gripper_cmd', goal, **kwargs)

    def follow_joint_trajectory(self, profile, goal_tolerance_n=None, path_tolerance_n=None,
                                goal_time_tolerance_s=0.0, start_s=None, **kwargs):
        """
        Send a force profile as a FollowJointTrajectory goal; return its :class:`GoalResult`.

        :param profile: as for :meth:`follow`.
        :param goal_tolerance_n: ``{finger: N}``: the band that ends the goal after the last
            point (else the finger's settled flag), carried in ``JointTolerance.position``.
        :param path_tolerance_n: ``{finger: N}``: aborts (PATH_TOLERANCE_VIOLATED) when a
            force leaves it before the last point.
        :param goal_time_tolerance_s: how long after the last point it may still succeed.
        :param start_s: absolute start, s (default: now, when the server gets it).
        """
        msg = self._trajectory_msg(profile, start_s)
        goal = FollowJointTrajectory.Goal(trajectory=msg)
        goal.goal_tolerance = [JointTolerance(name=f, position=float(v))
                               for f, v in (goal_tolerance_n or {}).items()]
        goal.path_tolerance = [JointTolerance(name=f, position=float(v))
                               for f, v in (path_tolerance_n or {}).items()]
        sec, nanosec = divmod(int(round(goal_time_tolerance_s * 1e9)), 1_000_000_000)
        goal.goal_time_tolerance = Duration(sec=sec, nanosec=nanosec)
        return self.send_goal('follow_joint_trajectory', goal, **kwargs)

    # ------------------------------------------------------------------ state

    def _on_force(self, finger):
        with self._lock:
            self.sampled.add(finger)

    def _on_diagnostics(self, msg):
        prefix = self.namespace.rstrip('/') + '/'
        with self._lock:
            for status in msg.status:
                if not status.name.startswith(prefix) or ': ' in status.name:
                    continue
                for item in status.values:
                    if item.key == 'lifecycle_state':
                        self.lifecycle[status.name] = item.value

    def _on_states(self, msg):
        with self._lock:
            self.forces = dict(zip(msg.name, msg.effort))
            self.forces_stamp_s = _stamp_s(msg.header.stamp)

    def _on_status(self, msg):
        finished = []
        with self._lock:
            for status in msg.status:
                if status.name in FINGERS:
                    self.status[status.name] = FingerStatus.from_msg(status)
            for wait in list(self._waits):
                if self._check(wait):
                    finished.append(wait)
        for wait in finished:
            self._finish(wait)

    def not_ready(self, fingers=FINGERS, samples=True):
        """
        Return what :meth:`ready` still waits for, as text ('' when ready).

        Ready: a first ``<ns>/<finger>/force`` sample of every finger in ``fingers`` has
        arrived here (unless ``samples`` is False: a controller the caller feeds itself),
        every such finger has reported on ``<ns>/force_status`` and its controller is active,
        ``<ns>/force_setpoints`` and ``<ns>/force_trajectory`` have readers (the controllers),
        and no managed node of the hand says on ``/diagnostics`` that it is not active (the
        text names it and its lifecycle state). The start-up figures in doc/performance.md
        time the same first sample.
        """
        with self._lock:
            unsampled = [f for f in fingers if samples and f not in self.sampled]
            silent = [f for f in fingers if f not in self.status]
            idle = sorted({**{n: s for n, s in self.lifecycle.items() if s != 'active'},
                           **{names.controller_node(self.namespace, f): 'inactive'
                              for f in fingers if f in self.status
                              and self.status[f].mode == 'inactive'}}.items())
        parts = []
        if idle:
            states = ', '.join(f'{n} is {state}' for n, state in idle)
            parts.append(f'active nodes (lifecycle): {states}')
        if unsampled:
            parts.append('a first sample of ' + ', '.join(
                names.finger_topic(self.namespace, f, 'force') for f in unsampled))
        if silent:
            parts.append(f'a status of {", ".join(silent)} on '
                         + names.hand_topic(self.namespace, 'force_status'))
        for pub in (self._setpoints_pub, self._trajectory_pub):
            if pub.get_subscription_count() == 0:
                parts.append(f'a reader of {pub.topic_name}')
        return '; '.join(parts)

    def ready(self, fingers=FINGERS, samples=True):
        """Say whether every finger has sampled and reported and the commands have readers."""
        return not self.not_ready(fingers, samples)

    def wait_ready(self, fingers=FINGERS, timeout_s=10.0, spin=True, samples=True):
        """
        Block until :meth:`ready` (spinning the node's executor unless ``spin`` is False).

        :return: True when ready in time; else :meth:`not_ready` says what is missing.
        """
        deadline = time.monotonic() + timeout_s
        executor = self.spin_executor() if spin else None
        while time.monotonic() < deadline:
            if self.ready(fingers, samples):
                return True
            if executor is not None:
                executor.spin_once(timeout_sec=0.05)
            else:
                time.sleep(0.02)
        return self.ready(fingers, samples)

    def _settled_for_us(self, finger):
        st = self.status.get(finger)
        if st is None or not st.settled:
            return False
        sent = self._sent.get(finger)
        return sent is None or (st.target_stamp_s is not None
                                and abs(st.target_stamp_s - sent) < SAME_STAMP_S)

    # ------------------------------------------------------------------ waiting

    def wait_settled_async(self, fingers=None, timeout_s=10.0):
        """
        Return a Future of ``{finger: SettleResult}``, completed by the node's callbacks.

        It completes when every finger has reported settled for this client's last command
        to it (any settled report for a finger this client never commanded), or when
        ``timeout_s`` of the node's clock has passed (a one-shot timer on the node).

        :param fingers: the fingers to wait for (default: those this client commanded).
        """
        fingers = list(fingers or self._sent or FINGERS)
        future = Future()
        wait = _Wait(fingers, future, self.now_s())
        with self._lock:
            done = self._check(wait)
            if not done:
                self._waits.append(wait)
        if done:
            self._finish(wait)
            return future
        wait.timer = self.node.create_timer(max(float(timeout_s), 0.0),
                                            lambda: self._finish(wait),
                                            callback_group=self._group)
        return future

    def wait_settled(self, fingers=None, timeout_s=10.0, spin=True):
        """
        Block until the fingers are settled or ``timeout_s`` passed; return the results.

        :param spin: True: spin the node's executor meanwhile (its own, else a temporary
            one); never call it so from a callback of that executor. False: only wait, for a
            planner whose executor spins in other threads.
        :return: ``{finger: SettleResult}``.
        """
        future = self.wait_settled_async(fingers, timeout_s)
        # A margin over the node-clock timer, so a stalled clock cannot block for ever.
        limit_s = float(timeout_s) + 5.0
        if spin:
            executor = self.spin_executor()
            executor.spin_until_future_complete(future, timeout_sec=limit_s)
        else:
            event = threading.Event()
            future.add_done_callback(lambda _: event.set())
            event.wait(limit_s)
        if not future.done():
            wait = next((w for w in self._waits if w.future is future), None)
            if wait is not None:
                self._finish(wait)
        return future.result()

    def spin_executor(self):
        """Return the node's executor, or a temporary single-threaded one when it has none."""
        executor = self.node.executor
        if executor is None:
            executor = SingleThreadedExecutor(context=self.node.context)
            executor.add_node(self.node)
        return executor

    def _check(self, wait):
        """Record fingers that are settled now; True when all are (lock held)."""
        now = self.now_s()
        for finger in wait.fingers:
            if finger not in wait.done and self._settled_for_us(finger):
                wait.done[finger] = now - wait.start_s
        return len(wait.done) == len(wait.fingers)

    def _finish(self, wait):
        with self._lock:
            if wait.future.done():
                return
            if wait in self._waits:
                self._waits.remove(wait)
            self._check(wait)
            elapsed = self.now_s() - wait.start_s
            result = {}
            for finger in wait.fingers:
                st = self.status.get(finger)
                error = math.nan if st is None or st.error_n is None else st.error_n
                mode = 'unknown' if st is None else st.mode
                settled = finger in wait.done
                result[finger] = SettleResult(settled, error,
                                              wait.done.get(finger, elapsed), mode)
        if wait.timer is not None:
            wait.timer.cancel()
            self.node.destroy_timer(wait.timer)
            wait.timer = None
        wait.future.set_result(result)

    def destroy(self):
        """Destroy the client's publishers and subscriptions (the node stays)."""
        for wait in list(self._waits):
            self._finish(wait)
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        for pub in (self._setpoints_pub, self._trajectory_pub, self._estop_pub):
            self.node.destroy_publisher(pub)
        for client in self._actions.values():
            client.destroy()
        self._subs = []
        self._actions = {}


def spin_for(node, seconds):
    """Spin ``node``'s executor (or a temporary one) for ``seconds`` of wall time."""
    executor = node.executor
    if executor is None:
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and rclpy.ok(context=node.context):
        executor.spin_once(timeout_sec=min(0.05, max(deadline - time.monotonic(), 0.0)))
