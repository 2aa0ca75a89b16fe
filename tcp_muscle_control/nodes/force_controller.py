"""
The per-finger force controller node: ``<ns>/<finger>/force_controller``.

A thin shell over :class:`tcp_muscle_control.control.finger_loop.FingerLoop`: every decision
(setpoint checks, the step, enable, e-stop, the stale watchdog, reconfiguration) is made
there, so a bag replayed through the pure loop gives the commands this node gave. The node
only moves messages in and out. See ``doc/force_controller.md`` for the full interface, and
``doc/planner_interface.md`` for ``<ns>/force_trajectory`` and ``<ns>/force_status``.

Names: the node runs in ``<ns>/<finger>`` (``<ns>`` is the hand's namespace, default
``/hand``). Its per-finger topics are relative (``force``, ``force_setpoint``,
``voltage_squared``, ``~/enable``); the hand-level ones (``force_setpoints``, ``estop``) are
resolved in ``<ns>``, the parent of its own namespace. The finger comes from the ``finger``
parameter, or else from the last token of the namespace; a namespace that names no finger
and no ``finger`` parameter is refused at start-up.

Run one finger on its own::

    force_controller --ros-args -r __ns:=/hand/index --params-file config/hbs2_hand.yaml
    force_controller --ros-args -r __ns:=/left_hand/index --params-file config/hbs2_hand.yaml
    force_controller --finger index --ros-args --params-file config/hbs2_hand.yaml
"""

import argparse
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
import rclpy
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from tcp_muscle_control import contract
from tcp_muscle_control import hand_names as names
from tcp_muscle_control.contract_ros import CommandInput, drop_values, profile, QosWatch
from tcp_muscle_control.control.finger_loop import joint_setpoints_problem, SetpointError
from tcp_muscle_control.control.trajectory import (parse_profile, start_on_this_clock,
                                                   trajectory_content, trajectory_start_s,
                                                   TrajectoryError)
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import locked, publish_statuses, QuietEvents, run
from tcp_muscle_control.nodes.lifecycle import declare_autostart, INACTIVE, Managed
from tcp_muscle_control.nodes.parameters import (declare_checked, given_value, ParameterBinding,
                                                 start_up_values)
from tcp_muscle_control.params.controller import (CONTROLLER_PARAMS, finger_config,
                                                  make_finger_loop, save_estimate)
from tcp_muscle_control.params.spec import ParameterError

DIAGNOSTICS_PERIOD_S = 1.0
# Bad input is logged at most this often per kind, s.
LOG_THROTTLE_S = 2.0
# The watchdog looks this many times per stale timeout, so a stale measurement is caught
# within (1 + 1/WATCHDOG_CHECKS) of the timeout: 1.5 timeouts at most, which the timeout's
# own resolution (whole sample periods) allows, at half the wake-ups of a finer check.
WATCHDOG_CHECKS = 2
# A controller process that is stopped waits this long at most for its last 0 V**2 command to
# be acknowledged by the muscle driver, s.
LAST_ZERO_ACK_S = 1.0


def stamp_to_s(stamp):
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + stamp.nanosec * 1e-9


def status_value(status, key, default=None):
    """Return the value of ``key`` in a DiagnosticStatus's key/values, or ``default``."""
    for item in status.values:
        if item.key == key:
            return item.value
    return default


class ForceControllerNode(Managed, QuietEvents, LifecycleNode):
    """
    Regulate one finger's muscle force: force samples in, V**2 commands out.

    :param finger: the finger, when not given by the ``finger`` parameter or the namespace;
        without a ``namespace`` argument it also sets the namespace ``/hand/<finger>``.
    :param kwargs: passed to ``rclpy.node.Node`` (``context``, ``namespace``,
        ``parameter_overrides``, ``cli_args``...).
    :raises ParameterError: on a start-up parameter that is out of range, naming it, or when
        neither the namespace nor the ``finger`` parameter names a finger.
    """

    def __init__(self, finger=None, **kwargs):
        if finger and 'namespace' not in kwargs:
            kwargs['namespace'] = names.join(names.DEFAULT_NAMESPACE, finger)
        super().__init__('force_controller', **kwargs)
        # With the hand's direct path a sample arrives in the load-cell driver's callback,
        # which a multi-threaded executor may run beside this node's own callbacks.
        self._lock = threading.RLock()
        self._watchdog_rearm = None
        self.init_managed()
        self.loop = None
        self.parameters = None
        values = self._declare_parameters(finger or self._finger_from_namespace())
        self.finger = values['finger']
        #: The hand's namespace ``<ns>``: this node runs in ``<ns>/<finger>``.
        self.hand_namespace = names.parent_namespace(self.get_namespace())
        ep = contract.endpoint
        # From construction on: /diagnostics and force_status say the state in every state.
        self._diag_pub = self.create_publisher(DiagnosticArray, ep('/diagnostics').name,
                                               profile(ep('/diagnostics').writer))
        status = ep('force_status')
        self._status_pub = self.create_publisher(
            DiagnosticArray, names.join(self.hand_namespace, status.name),
            profile(status.writer))
        self.qos_watch = QosWatch(self)
        self._command_pub = None
        self._command_sink = None
        self._force_sub = self._applied_sub = self._limits_sub = None
        # The other fingers' max_force_n, learned from their status, so that every
        # controller refuses the same hand-level messages whole.
        self._limits_n = {}
        self._limits_lookup = None
        self._watchdog_period_s = None
        self._watchdog = None
        # The composed hand runs one diagnostics timer for all its nodes instead.
        self.diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S,
                                                   self.publish_diagnostics)
        self.autostart(declare_autostart(self))

    # ------------------------------------------------------------------ lifecycle

    def configure_node(self):
        """Check the cross-field rules, build the loop, make the topics and services."""
        here = self.get_fully_qualified_name()
        values = {s.name: self.get_parameter(s.name).value for s in CONTROLLER_PARAMS}
        # Cross-field rules, before anything is built: no half-applied configuration.
        finger_config(values['finger'], values, here)
        self.loop = make_finger_loop(self.finger, values, here)
        self.parameters = ParameterBinding(self, CONTROLLER_PARAMS, values,
                                           check=self._check_parameters,
                                           apply=self._apply_parameters)
        hand = self.hand_namespace
        ep = contract.endpoint
        self._command_pub = self.create_publisher(
            Float64, ep('voltage_squared').name, profile(ep('voltage_squared').writer))
        self._force_sub = self.create_subscription(WrenchStamped, ep('force').name,
                                                   self._on_force,
                                                   profile(ep('force').readers[0]))
        # What the muscle driver applied: the loop integrates only while it applies.
        applied = ep('applied_voltage_squared')
        self._applied_sub = self.create_subscription(Float64, applied.name, self._on_applied,
                                                     profile(applied.readers[0]))
        # The command inputs: any publisher's QoS reaches them (doc/qos.md).
        self.qos_watch = QosWatch(self)

        def command_input(name, msg_type, callback, **kwargs):
            topic = ep(name)
            full = topic.name if topic.level == 'finger' else names.join(hand, topic.name)
            return self.qos_watch.add(CommandInput(self, msg_type, full, callback,
                                                   topic.readers, **kwargs), topic.type)
        command_input('force_setpoint', Float64, self._on_setpoint)
        self._joint_sub = command_input('force_setpoints', JointState,
                                        self._on_joint_setpoints)
        command_input('estop', Bool, self._on_estop, always=lambda msg: msg.data)
        self.create_service(Trigger, ep('force_controller/reset_integral', 'service').own_name,
                            self._on_reset_integral)
        self.create_service(Trigger, ep('force_controller/save_estimate', 'service').own_name,
                            self._on_save_estimate)
        # The planner interface, on the hand level (doc/planner_interface.md). Depth 10:
        # trajectories sent in a burst are each checked (and refused) in order.
        self._trajectory_sub = command_input('force_trajectory', JointTrajectory,
                                             self._on_trajectory, with_info=True)
        status = ep('force_status')
        if self._limits_lookup is None:
            self._limits_sub = self.create_subscription(
                DiagnosticArray, names.join(hand, status.name), self._on_status,
                profile(status.readers[0]))
        self.create_service(SetBool, ep('force_controller/enable', 'service').own_name,
                            self._on_enable)
        self._arm_watchdog()
        self.get_logger().info(
            f'{self.finger}: controller {self.loop.config.kind}, T = '
            f'{self.loop.config.period_s:g} s, max setpoint {self.loop.config.max_force_n:g} N')

    def activate_node(self):
        """Control runs again from the setpoint it kept, re-acquired from the fresh force."""
        with self._lock:
            now = self._now_s()
            if self.loop is not None:
                # No samples were taken while inactive: the stale timeout starts from now.
                self.loop.restart_watch(now)
            self._publish_status(now)

    def deactivate_node(self):
        """
        Command 0 V**2 once; samples, setpoints and trajectories are ignored until active.

        The loop is paused (``FingerLoop.pause``): activated again, it re-acquires control
        from the force it then measures.
        """
        with self._lock:
            if self.loop is not None:
                self.loop.pause()
            if self._command_pub is not None:
                self._publish(0.0)
            self._publish_status(self._now_s())

    def cleanup_node(self):
        """Command 0 V**2; drop the loop and the parameter binding (configure builds anew)."""
        with self._lock:
            if self._command_pub is not None and self.loop is not None:
                self._publish(0.0)
            if self.parameters is not None:
                self.parameters.close()
                self.parameters = None
            self.loop = None
            self._command_pub = None
            self._force_sub = self._applied_sub = self._limits_sub = None
            self._watchdog = None
            self._watchdog_period_s = None
            self.qos_watch = QosWatch(self)

    # ------------------------------------------------------------------ parameters

    def _finger_from_namespace(self):
        """Return the finger the namespace's last token names, or None."""
        token = names.last_token(self.get_namespace())
        return token if token in FINGERS else None

    def _declare_parameters(self, default_finger):
        """
        Check every start-up value against its spec and the cross-field rules; then declare.

        An integer given for a float parameter (``kp: 300``) is the float it means, and a bad
        value gets the message the params-file loader gives (``nodes.parameters``).
        """
        here = self.get_fully_qualified_name()
        if default_finger is None and given_value(self, 'finger', '') == '':
            raise ParameterError(
                f'{here}: the last token of the namespace {self.get_namespace()!r} is not a '
                f'finger ({", ".join(FINGERS)}) and no parameter finger is given; run '
                'the controller in <hand namespace>/<finger> or set finger')
        defaults = {'finger': default_finger} if default_finger is not None else {}
        values = start_up_values(self, CONTROLLER_PARAMS, defaults, here)
        token = names.last_token(self.get_namespace())
        if token != values['finger']:
            # The per-finger topics are relative to this namespace and the hand-level ones
            # to its parent: anything but <ns>/<finger> would split the graph.
            raise ParameterError(
                f'{here}: parameter finger is {values["finger"]!r} but the namespace '
                f'{self.get_namespace()!r} does not end in it; run the controller in '
                f'<hand namespace>/{values["finger"]}')
        # The cross-field rules are configure's (configure_node).
        return declare_checked(self, CONTROLLER_PARAMS, values)

    @locked
    def _check_parameters(self, _candidate, changes):
        # Validation only: the loop's configuration is revised in the post-set stage.
        return self.loop.config.revised(changes, self.get_fully_qualified_name(),
                                        self.loop.highest_target_n())

    def _apply_parameters(self, changes, _candidate, config):
        # The new law is built before the node lock is taken: the control loop keeps
        # sampling while an MPC is set up, and only swaps the law in at the next sample.
        controller = config.make_controller()
        with self._lock:
            self.loop.install(config, controller)
        self.get_logger().info(
            'parameters accepted, applied at the next sample: '
            + ', '.join(f'{k}={v!r}' for k, v in sorted(changes.items())))
        if 'sample_period_s' in changes or 'stale_timeout_periods' in changes:
            self._arm_watchdog()

    # ------------------------------------------------------------------ inputs

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    @locked
    def _on_force(self, msg):
        if not self.active:
            # Not regulating: the loop is not stepped, so nothing winds up meanwhile.
            return
        now = self._now_s()
        stamp = stamp_to_s(msg.header.stamp)
        if stamp <= 0.0:
            stamp = now
        u = self.loop.on_sample(msg.wrench.force.z, stamp, now)
        if u is None:
            self.get_logger().warning(f'{self.finger}: {self.loop.last_fault}',
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._publish(u)
        self._publish_status(now, stamp)

    @locked
    def _on_applied(self, msg):
        if self.loop is not None:
            self.loop.on_applied(msg.data, self._now_s())

    def _apply_setpoint(self, value, source, stamp_s=None):
        try:
            self.loop.set_setpoint(value, self._now_s() if stamp_s is None else stamp_s)
        except SetpointError as exc:
            self.get_logger().warning(f'{self.finger}: {source} refused: {exc.reason}',
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return False
        self._publish_status(self._now_s())
        return True

    @locked
    def _on_setpoint(self, msg):
        if not self.active:
            self.ignore_inactive('force_setpoint')
            return
        self._apply_setpoint(msg.data, 'force_setpoint')

    def _refuse_message(self, topic, reason, kind='rejected_setpoints'):
        self.loop.counts[kind] += 1
        self.loop.last_fault = f'{topic} refused: {reason}'
        self.get_logger().warning(f'{self.finger}: {self.loop.last_fault}',
                                  throttle_duration_sec=LOG_THROTTLE_S)

    @locked
    def _on_joint_setpoints(self, msg):
        if not self.active:
            self.ignore_inactive('force_setpoints')
            return
        reason = joint_setpoints_problem(msg.name, msg.effort, self.known_limits())
        if reason:
            self._refuse_message(self._joint_sub.topic_name, reason)
            return
        if self.finger in msg.name:
            stamp = stamp_to_s(msg.header.stamp)
            self._apply_setpoint(msg.effort[list(msg.name).index(self.finger)],
                                 self._joint_sub.topic_name, stamp if stamp > 0.0 else None)

    @locked
    def _on_trajectory(self, msg, info=None):
        if not self.active:
            self.ignore_inactive('force_trajectory')
            return
        try:
            profile = parse_profile(*trajectory_content(msg), self.known_limits())
        except TrajectoryError as exc:
            self._refuse_message(self._trajectory_sub.topic_name, exc.reason,
                                 'rejected_trajectories')
            return
        now = self._now_s()
        stamp = trajectory_start_s(msg, now)
        start = stamp
        if info and (msg.header.stamp.sec or msg.header.stamp.nanosec):
            # The stamp is on the publisher's clock: the start, on this node's.
            start, offset = start_on_this_clock(stamp, info.get('source_timestamp') or 0,
                                                info.get('received_timestamp') or 0)
            if offset:
                self.get_logger().warning(
                    f'{self.finger}: {self._trajectory_sub.topic_name}: the publisher clock is '
                    f'{offset:+.3f} s off the clock of this host; its start stamp is moved by '
                    'that much', throttle_duration_sec=LOG_THROTTLE_S)
        try:
            track = self.loop.follow(profile, start, stamp_s=stamp)
        except TrajectoryError as exc:
            self.get_logger().warning(f'{self.finger}: force_trajectory refused: {exc.reason}',
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        if track is not None:
            self._publish_status(now)

    def _on_status(self, msg):
        for status in msg.status:
            if status.name in FINGERS and status.name != self.finger:
                try:
                    self._limits_n[status.name] = float(status_value(status, 'max_force_n'))
                except (TypeError, ValueError):
                    pass

    def known_limits(self):
        """Return ``{finger: max_force_n}`` of every finger whose limit this node knows."""
        limits = dict(self._limits_lookup() if self._limits_lookup else self._limits_n)
        limits[self.finger] = self.loop.config.max_force_n
        return limits

    def share_limits(self, lookup):
        """
        Learn the other fingers' ``max_force_n`` from ``lookup()`` instead of their status.

        The composed hand's controllers know each other; the status subscription is dropped.

        :param lookup: returns ``{finger: max_force_n}``.
        """
        if self._limits_sub is not None:
            self.destroy_subscription(self._limits_sub)
            self._limits_sub = None
        self._limits_lookup = lookup

    def _on_estop(self, msg):
        self._set_estop(bool(msg.data))

    @locked
    def _set_estop(self, engaged):
        was = self.loop.estopped
        command = self.loop.set_estop(engaged)
        if command is not None:
            self._publish(command)
        self._publish_status(self._now_s())
        if was != engaged and engaged:
            self.get_logger().warning(f'{self.finger}: e-stop latched: output 0')
        elif was != engaged:
            self.get_logger().info(f'{self.finger}: e-stop released; send a new setpoint')

    @locked
    def _on_reset_integral(self, request, response):
        self.loop.reset_integral()
        response.success = True
        response.message = f'{self.finger}: integral reset'
        return response

    @locked
    def _on_save_estimate(self, request, response):
        response.success, response.message = save_estimate(
            self.loop.controller, self.finger, self.loop.config.values['estimate_dir'])
        if response.success:
            self.get_logger().info(response.message)
        return response

    @locked
    def _on_enable(self, request, response):
        command = self.loop.set_enabled(request.data)
        if command is not None:
            self._publish(command)
        self._publish_status(self._now_s())
        response.success = True
        response.message = f'{self.finger}: {"enabled" if request.data else "disabled"}'
        return response

    # ------------------------------------------------------------------ outputs

    def _publish(self, u_v2):
        msg = Float64(data=float(u_v2))
        if self._command_sink is not None:
            # The DAC first: this is the latency that counts; it knows the topic copy follows.
            self._command_sink(msg)
        self._command_pub.publish(msg)

    def wire_direct(self, load_cell_driver, dac_driver, before_command=None):
        """
        Take samples from, and give commands to, drivers in this process by direct calls.

        The ``hand``'s direct path: the load-cell driver calls :meth:`_on_force` (this
        node's own subscription callback) with each of this finger's force messages, so the
        force subscription is dropped (no sample is handled twice); each command goes to
        the DAC driver's command handler first and is then published on
        ``voltage_squared`` as before, for observers and bags (the DAC driver ignores that
        copy, see :meth:`~tcp_muscle_control.nodes.dac_driver.DacDriverNode.direct_command`),
        and what the driver applied comes back by a direct call (``wire_applied_sink``).
        Setpoints, e-stop and services are unchanged.

        :param load_cell_driver: a :class:`~tcp_muscle_control.nodes.load_cell_driver.
            LoadCellDriver`, or None to keep the force subscription.
        :param dac_driver: a :class:`~tcp_muscle_control.nodes.dac_driver.DacDriverNode`,
            or None to command over the topic only.
        :param before_command: optional callable run before each command is handed to the
            DAC driver (the in-process simulator advances its plant there).
        """
        if load_cell_driver is not None:
            if self._force_sub is not None:
                self.destroy_subscription(self._force_sub)
                self._force_sub = None
            load_cell_driver.wire_sample_sink(self.finger, self._on_force)
        if dac_driver is not None:
            finger = self.finger
            # What was applied comes back by a direct call too (FingerLoop.on_applied only
            # stores a value and its time), so no report waits for the executor.
            if self._applied_sub is not None:
                self.destroy_subscription(self._applied_sub)
                self._applied_sub = None
            loop, now_s = self.loop, self._now_s
            dac_driver.wire_applied_sink(finger, lambda v2: loop.on_applied(v2, now_s()))
            if before_command is None:
                self._command_sink = lambda msg: dac_driver.direct_command(finger, msg)
            else:
                def sink(msg):
                    before_command()
                    dac_driver.direct_command(finger, msg)
                self._command_sink = sink

    @locked
    def publish_zero(self, ack_timeout_s=0.0):
        """
        Command 0 V**2 (at shutdown, so the DAC channel is not left on).

        :param ack_timeout_s: wait up to this long for every matched subscriber (the muscle
            driver) to acknowledge it, s; a publisher destroyed right after a publish can
            take an unsent sample with it.
        """
        if self.loop is None:
            return
        self.loop.set_enabled(False)
        self._publish(0.0)
        if ack_timeout_s > 0.0:
            self._command_pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))

    @property
    def watchdog_period_s(self):
        """How often the stale watchdog must look, s (:data:`WATCHDOG_CHECKS` per timeout)."""
        if self.loop is None:
            return DIAGNOSTICS_PERIOD_S
        return max(self.loop.stale_timeout_s / WATCHDOG_CHECKS, 0.01)

    def _arm_watchdog(self):
        period = self.watchdog_period_s
        if self._watchdog_rearm is not None:
            # A shared timer checks this finger: its owner picks the new period up.
            self._watchdog_period_s = period
            self._watchdog_rearm()
            return
        if period == self._watchdog_period_s:
            return
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
        self._watchdog_period_s = period
        self._watchdog = self.create_timer(period, self.check_stale)

    def share_watchdog(self, rearm):
        """
        Let one timer of the composed hand run this finger's stale watchdog.

        This node's own watchdog timer is destroyed; the owner must call
        :meth:`check_stale` at least every :attr:`watchdog_period_s` and re-read that
        period when ``rearm()`` is called (after a parameter change).

        :param rearm: called with no argument when :attr:`watchdog_period_s` may have changed.
        """
        if self._watchdog is not None:
            self.destroy_timer(self._watchdog)
            self._watchdog = None
        self._watchdog_rearm = rearm

    @locked
    def check_stale(self):
        """Run the stale watchdog once: output 0 while no fresh sample has arrived."""
        if self.loop is None:
            return
        was = self.loop.stale
        now = self._now_s()
        if not self.active:
            # Samples are ignored while inactive: their absence is no stale load cell.
            self._publish_status(now)
            return
        reason = self.loop.check_stale(now)
        self._publish_status(now)
        if reason is None:
            if was != self.loop.stale:
                self.get_logger().info(f'{self.finger}: force samples resumed')
            return
        # Repeated while stale: a DAC driver that restarted still gets the 0.
        if self.active:
            self._publish(0.0)
        if not was:
            self.get_logger().error(f'{self.finger}: {reason}')

    @locked
    def diagnostic_status(self):
        """Return this finger's ``DiagnosticStatus`` now."""
        if self.loop is None:
            message = (f'{self.finger}: unconfigured (configure failed: '
                       f'{self.configure_failure})' if self.configure_failure
                       else f'{self.finger}: unconfigured: not regulating')
            return DiagnosticStatus(
                level=DiagnosticStatus.WARN, name=self.get_fully_qualified_name(),
                message=message, hardware_id=f'{self.finger}_muscle',
                values=[KeyValue(key=k, value=v) for k, v in self.lifecycle_values().items()])
        st = self.loop.status(self._now_s())
        values = dict(st.values, setpoints=str(self.loop.counts['setpoints']),
                      trajectories=str(self.loop.counts['trajectories']),
                      unheard_publishers=str(self.qos_watch.count),
                      **drop_values(self.qos_watch.inputs), **self.lifecycle_values())
        level, message = st.level, st.message
        if not self.active:
            level = max(level, DiagnosticStatus.WARN[0])
            message = f'{self.finger}: controller inactive (lifecycle): not regulating'
        return DiagnosticStatus(
            level=bytes([level]), name=self.get_fully_qualified_name(),
            message=message, hardware_id=f'{self.finger}_muscle',
            values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_status(self, now_s, sample_s=None):
        """Publish this finger's ``<ns>/force_status`` when it is due (see FingerLoop)."""
        if self.loop is None:
            return
        if not self.loop.status_due(now_s, sample_s) and self.active:
            return
        st = self.loop.planner_status(now_s)
        level, message, values = st.level, st.message, dict(st.values)
        if not self.active:
            # Configured but not active: the planner sees why nothing regulates.
            level, values['mode'] = DiagnosticStatus.WARN[0], INACTIVE
            message = f'{self.finger}: controller inactive (lifecycle): not regulating'
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=bytes([level]), name=self.finger, message=message,
            hardware_id=f'{self.finger}_muscle',
            values=[KeyValue(key=k, value=v) for k, v in values.items()])])
        stamp_ns = int(round((now_s if sample_s is None else sample_s) * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self._status_pub.publish(msg)

    def collect_diagnostics(self):
        """Check the graph for unheard publishers; return ``[`` this finger's status ``]``."""
        self.qos_watch.poll()
        return [self.diagnostic_status()]

    def publish_diagnostics(self):
        """Publish this finger's status on ``/diagnostics``."""
        publish_statuses(self, self._diag_pub, self.collect_diagnostics())


def parse_args(argv):
    """Split ``--finger`` from the ROS arguments."""
    parser = argparse.ArgumentParser(description='Force controller of one finger.')
    parser.add_argument('--finger', choices=FINGERS,
                        help='finger (sets the namespace /hand/<finger> unless -r __ns:= is '
                             'given); else the last token of the namespace')
    return parser.parse_args(argv)


def main(args=None):
    argv = list(sys.argv if args is None else args)
    opts = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])

    def force_controller():
        return ForceControllerNode(finger=opts.finger)

    # SIGINT and SIGTERM end the spin loop through common.StopSignals, never as an exception
    # raised inside rclpy (one raised while a message was being taken failed with exit 1);
    # the last 0 V**2 command goes out before the context is shut down.
    return run(force_controller, args=argv,
               on_stop=lambda node: node.publish_zero(ack_timeout_s=LAST_ZERO_ACK_S))


if __name__ == '__main__':
    sys.exit(main())
