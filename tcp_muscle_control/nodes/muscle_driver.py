"""
The node shell both muscle drivers share: ``dac_driver`` (TLV5628) and ``pwm_driver`` (PCA9685).

:class:`MuscleDriverNode` is a thin shell over :class:`~tcp_muscle_control.control.
output_supervisor.DacSupervisor` (checks, ceiling, thermal guard, watchdog, e-stop). A driver
subclass names its node, its parameter tables and its chip (:meth:`open_backend`,
:meth:`start_chip`, :meth:`write_codes`, :meth:`zero_chip`, the diagnostics labels); the
shell opens the chip, puts it in its safe state before anything else, and again in
``destroy_node()``, which ``main()`` reaches on SIGINT and SIGTERM alike.

Topics and services, all relative to the node's namespace ``<ns>`` (the hand's, ``/hand`` by
default; ``<finger>`` in thumb, index, middle, ring, little); the sim backend's bus defaults
to the namespace's own (``hand_names.default_sim_bus``):

* subscribes ``<finger>/voltage_squared`` (std_msgs/Float64, V**2; any publisher QoS, see
  ``doc/qos.md``);
* publishes ``<finger>/applied_voltage_squared`` (std_msgs/Float64, V**2) once per write to
  that finger's output: the v**2 actually applied after ceiling, guard and quantisation
  (commands, watchdog and e-stop zeroing alike);
* subscribes (any publisher QoS) and publishes ``estop`` (std_msgs/Bool, reliable,
  transient-local); serves
  ``estop`` (std_srvs/SetBool): true latches every output at 0 V until false;
* publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every
  ``diagnostics_period_s`` (1 s).

In the composed ``hand`` (``--wiring direct``) a controller hands its command to
:meth:`MuscleDriverNode.direct_command` before publishing it; the copy that then arrives on
the topic is recognised and dropped, so a command is applied once, while commands from any
other publisher on the topic are still applied. So that the copies do not wake the executor
at every sample, the hand keeps such a finger's ``voltage_squared`` subscription only while
another publisher is on the topic (:meth:`MuscleDriverNode.listen_for_others`, checked
every diagnostics period).
"""

import collections
from dataclasses import dataclass
import sys
import threading
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.lifecycle import LifecycleNode
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool

from tcp_muscle_control import contract
from tcp_muscle_control.backends import guardian as output_guardian
from tcp_muscle_control.contract_ros import CommandInput, drop_values, profile, QosWatch
from tcp_muscle_control.control.output_supervisor import DacSupervisor
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import (locked, publish_statuses, QuietEvents,
                                             resolve_sim_bus, sim_bus_default)
from tcp_muscle_control.nodes.lifecycle import declare_autostart, Managed
from tcp_muscle_control.nodes.parameters import declare_parameters, ParameterBinding


@dataclass(frozen=True)
class Chip:
    """
    What a muscle driver is made of, besides the shell.

    :param node_name: the node's name (``dac_driver``, ``pwm_driver``).
    :param hardware_id: the diagnostics' hardware id.
    :param safe_text: the safe state, for log lines ('all 8 channels at code 0').
    :param params: the parameter module: ``all_specs()``, ``check_values(values, context)``
        (raises ParameterError) and ``build_config(values)`` (the supervisor's config).
    :param open_backend: ``open_backend(values)`` returns ``(device, emulator, bus)`` and
        writes nothing.
    :param guardian: the chip kind of its output guardian (``backends.guardian.CHIPS``).
    """

    node_name: str
    hardware_id: str
    safe_text: str
    params: object
    open_backend: object
    guardian: str


class MuscleDriverNode(Managed, QuietEvents, LifecycleNode):
    """
    V**2 commands in, chip outputs out, safely: the shell of a muscle driver.

    Subclasses set :attr:`CHIP` (a :class:`Chip`) and implement the hooks below.

    :param kwargs: passed to ``Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    :raises ParameterError: on a bad parameter, naming it and its range (nothing written).
    :raises OSError: when the hardware cannot be opened or made safe.
    :raises SimBusError: when the sim bus cannot be opened.
    :raises GuardianError: when the output guardian cannot be armed (nothing written by the
        driver; see :mod:`~tcp_muscle_control.backends.guardian`).
    """

    CHIP = None

    # -- hooks of the chip ------------------------------------------------------------

    def start_chip(self, values):
        """Bring the chip up in its safe state (every output at 0)."""
        self.zero_chip()

    def write_codes(self, codes):
        """Write ``{channel: code}`` to the chip."""
        raise NotImplementedError

    def zero_chip(self):
        """Set every output of the chip to 0 at once."""
        raise NotImplementedError

    def channel_label(self, channel):
        """Return the chip's name of an output (for logs and hardware ids)."""
        return str(channel)

    def summary_values(self, values):
        """Return ``[(key, value)]`` of the chip settings for the driver's diagnostics."""
        return [('backend', values['backend'])]

    # -- construction -----------------------------------------------------------------

    def __init__(self, **kwargs):
        kwargs.setdefault('namespace', '/hand')
        chip = self.CHIP
        super().__init__(chip.node_name, **kwargs)
        self.device = None
        self.bus = None
        self.emulator = None
        self._closed = False
        self.guardian = None
        self.supervisor = None
        self._guard = None
        self.qos_watch = QosWatch(self)
        #: Why the output guardian was lost while the driver ran (None: it was not).
        self.guardian_lost = None
        #: Called (from any thread) to end the process when the guardian is lost; ``run()``
        #: and the hand set it. The exit status is then :attr:`exit_code`.
        self.stop_request = None
        self.exit_code = 0
        # The hand's direct path calls direct_command from the controllers' callbacks.
        self._lock = threading.RLock()
        self.init_managed()
        self._specs = chip.params.all_specs()
        values = declare_parameters(self, self._specs, sim_bus_default(self))
        ep = contract.endpoint
        # From construction on, so that /diagnostics says the state in every state.
        self._diag_pub = self.create_publisher(DiagnosticArray, ep('/diagnostics').name,
                                               profile(ep('/diagnostics').writer))
        self.diagnostics_timer = self.create_timer(values['diagnostics_period_s'],
                                                   self.publish_diagnostics)
        self.autostart(declare_autostart(self))

    # -- lifecycle (nodes/lifecycle.py) -------------------------------------------------

    def configure_node(self):
        """Check the parameters, open the chip at 0 V under an armed guardian, make the I/O."""
        chip = self.CHIP
        values = resolve_sim_bus(self, {s.name: self.get_parameter(s.name).value
                                        for s in self._specs})
        chip.params.check_values(values, self.get_fully_qualified_name())
        self.config = chip.params.build_config(values)
        # The guardian (prestarted by run() or the hand, else started now) arms while the port
        # is opened; it holds the chip and has zeroed it once before the driver writes.
        self.guardian = output_guardian.take(chip.guardian, values)
        self.guardian_lost = None
        self.device, self.emulator, self.bus = chip.open_backend(values)
        self.guardian.wait_ready()
        self._setup(self._specs, values)
        self.guardian.watch(self._on_guardian_lost)
        self.get_logger().info(f'output guardian armed (pid {self.guardian.pid}): '
                               f'{self.guardian.label}')

    @locked
    def deactivate_node(self):
        """Every output to 0 V now; commands are counted and ignored until activated."""
        if self.supervisor is not None:
            self._publish_applied(self.supervisor.zero_all(time.monotonic(), 'inactive'))
            # Commands are dropped from now on: no command timeout until one is applied.
            self.supervisor.restart_watch()

    @locked
    def cleanup_node(self):
        """Zero every output, disarm the guardian after the zero, release the chip."""
        zeroed = self.make_safe()
        if self.guardian is not None:
            # Zeroed: the guardian goes without writing; else it writes the zeros itself.
            self.guardian.release(zeroed=zeroed)
            self.guardian = None
        self._close_hardware()
        if self._guard is not None:
            self._guard.close()
            self._guard = None
        self.supervisor = None
        self._command_inputs = {}
        self.qos_watch = QosWatch(self)
        return zeroed

    def _setup(self, specs, values):
        # Safe state before anything else: no subscription exists yet.
        self.start_chip(values)
        self.get_logger().info(
            f'backend {values["backend"]}: {self.CHIP.safe_text}; channels '
            + ', '.join(f'{f}={self.channel_label(self.config.fingers[f].channel)}'
                        for f in FINGERS))
        self.supervisor = DacSupervisor(self.config, self.write_codes, time.monotonic(),
                                        zero=self.zero_chip)
        self._guard = ParameterBinding(self, specs, values, check=self._check_candidate,
                                       apply=self._on_params)
        self._last_log = {}
        self._suppressed = collections.Counter()
        self._own_estop = collections.deque(maxlen=16)
        # Per finger wired directly: values handed over directly whose topic copy is due.
        self._echoes = {}
        # Per finger wired directly: who hears what was applied without the topic.
        self._applied_sinks = {}
        self.direct_commands = 0
        self.dropped_echoes = 0

        ep = contract.endpoint
        applied, estop = ep('applied_voltage_squared'), ep('estop')
        self._applied_pubs = {
            f: self.create_publisher(Float64, f'{f}/{applied.name}', profile(applied.writer))
            for f in FINGERS}
        self._estop_pub = self.create_publisher(Bool, estop.name, profile(estop.writer))
        # The command inputs: any publisher's QoS reaches them (doc/qos.md).
        self._command_inputs = {}
        for finger in FINGERS:
            self._listen(finger, True)
        self.qos_watch.add(CommandInput(self, Bool, estop.name, self._on_estop, estop.readers,
                                        always=lambda msg: msg.data), estop.type)
        self._estop_srv = self.create_service(SetBool, ep('estop', 'service').name,
                                              self._on_estop_service)
        # The composed hand's control loop runs the watchdog, and its diagnostics timer the
        # diagnostics, instead of these two (nodes/control_loop.py).
        self.watchdog_timer = self.create_timer(values['watchdog_period_s'],
                                                self.watchdog_tick)

    # -- hardware -----------------------------------------------------------------------

    def _close_hardware(self):
        for item in (self.device, self.bus):
            if item is not None:
                try:
                    item.close()
                except (OSError, BufferError, ValueError):
                    pass
        self.device = None
        self.bus = None

    @locked
    def make_safe(self):
        """Set every output to 0; return True when the write succeeded."""
        if self.device is None:
            return False
        try:
            self.zero_chip()
            return True
        except OSError as exc:
            self.get_logger().error(f'could not write code 0 to the channels: {exc}')
            return False

    def destroy_node(self):
        """Zero every output, release the hardware and the guardian, destroy the node."""
        if not self._closed:
            self._closed = True
            configured = self.supervisor is not None
            zeroed = self.cleanup_node()
            if zeroed and configured:
                text = f'{self.CHIP.safe_text}; exiting'
                if self.context.ok():
                    self.get_logger().info(text)
                else:
                    # After a signal the context is gone and /rosout with it.
                    print(f'[{self.get_fully_qualified_name()}] {text}', file=sys.stderr)
        return super().destroy_node()

    # -- parameters ---------------------------------------------------------------------

    def _check_candidate(self, candidate, _changes):
        self.CHIP.params.check_values(candidate, self.get_fully_qualified_name())
        return self.CHIP.params.build_config(candidate)

    @locked
    def _on_params(self, changed, values, config):
        self.config = config
        writes = self.supervisor.reconfigure(self.config, time.monotonic())
        self._publish_applied(writes)
        self.get_logger().info('parameters changed: ' + ', '.join(sorted(changed)))

    # -- inputs -------------------------------------------------------------------------

    def _publish_applied(self, writes):
        for finger, q in writes:
            sink = self._applied_sinks.get(finger)
            if sink is not None:
                sink(q.voltage_squared)
            self._applied_pubs[finger].publish(Float64(data=q.voltage_squared))

    def wire_applied_sink(self, finger, sink):
        """
        Call ``sink(voltage_squared)`` with each value applied to ``finger`` (direct path).

        The composed hand's controllers hear what was applied this way, in the thread that
        wrote it, instead of through the executor; ``applied_voltage_squared`` is published
        as before. ``sink`` must not block or take a lock.
        """
        self._applied_sinks[finger] = sink

    def _log_throttled(self, key, text):
        now = time.monotonic()
        last = self._last_log.get(key)
        if last is not None and now - last < self._guard.values['log_throttle_s']:
            self._suppressed[key] += 1
            return
        more = self._suppressed.pop(key, 0)
        self._last_log[key] = now
        self.get_logger().warning(text + (f' ({more} more since the last report)'
                                          if more else ''))

    @locked
    def _listen(self, finger, listen):
        current = self._command_inputs.get(finger)
        if listen and current is None:
            # Copies of direct commands published while nobody listened never arrive.
            self._echoes.pop(finger, None)
            command = contract.endpoint('voltage_squared')
            self._command_inputs[finger] = self.qos_watch.add(CommandInput(
                self, Float64, f'{finger}/{command.name}',
                lambda msg, f=finger: self._on_topic_command(f, msg), command.readers),
                command.type)
        elif not listen and current is not None:
            del self._command_inputs[finger]
            current.destroy()

    def listen_for_others(self, fingers):
        """
        Subscribe to ``<finger>/voltage_squared`` only while another publisher is on it.

        For the fingers whose commands come by :meth:`direct_command` from one publisher
        in this process: their own copies need no subscription. The owner calls this again
        whenever publishers may have come or gone (the hand: every diagnostics period), so
        commands of another publisher are applied from then on.

        :param fingers: the fingers wired directly.
        """
        for finger in fingers:
            topic = self.resolve_topic_name(f'{finger}/voltage_squared')
            self._listen(finger, self.count_publishers(topic) > 1)

    @locked
    def direct_command(self, finger, msg):
        """
        Apply a command handed over in-process; its copy on the topic will be dropped.

        :param finger: the finger.
        :param msg: the std_msgs/Float64 the controller is about to publish.
        """
        echoes = self._echoes.get(finger)
        if echoes is None:
            # Bounded: a copy lost on the way (KEEP_LAST 10) must not be waited for forever.
            echoes = self._echoes[finger] = collections.deque(maxlen=32)
        echoes.append(msg.data)
        self.direct_commands += 1
        self._on_command(finger, msg)

    @locked
    def _on_topic_command(self, finger, msg):
        echoes = self._echoes.get(finger)
        if echoes and msg.data in echoes:
            # One publisher's messages arrive in order: the copies before this one were lost.
            while echoes.popleft() != msg.data:
                pass
            self.dropped_echoes += 1
            return
        self._on_command(finger, msg)

    def _on_command(self, finger, msg):
        if not self.active:
            # Deactivated: every output stays at 0 V until activated (doc: lifecycle).
            self.ignore_inactive('voltage_squared')
            return
        result = self.supervisor.command(finger, msg.data, time.monotonic())
        if result.rejected:
            self._log_throttled(('reject', finger), f'{finger}: {result.rejected}')
        elif result.applied is not None:
            self._publish_applied([(finger, result.applied)])
        elif result.ignored and result.ignored != 'e-stop latched':
            self._log_throttled(('write', finger), f'{finger}: not applied: {result.ignored}')

    @locked
    def watchdog_tick(self):
        """Run the command watchdog and the thermal guard once (every watchdog_period_s)."""
        if self.supervisor is None:
            return
        channels = self.supervisor.channels
        before = {f for f, ch in channels.items() if ch.timed_out}
        writes = self.supervisor.tick(time.monotonic())
        self._publish_applied(writes)
        for finger, ch in channels.items():
            # Once per timeout, not once per tick while it lasts.
            if ch.timed_out and finger not in before:
                self._log_throttled(('timeout', finger), f'{finger}: {ch.last_fault}')

    def _on_guardian_lost(self, reason):
        """Zero, report and exit: the guardian died while the driver ran (watcher thread)."""
        with self._lock:
            if self._closed:
                return
            self.guardian_lost = reason
            self.exit_code = 1
            self.get_logger().error(f'{reason}: every output to 0; the driver stops, it never '
                                    'runs unguarded')
            self.set_estop(True, 'output guardian lost')
            self.publish_diagnostics()
        try:
            self._diag_pub.wait_for_all_acked(Duration(sec=1))
        except Exception:  # noqa: B902 - the context may already be going down
            pass
        if self.stop_request is not None:
            self.stop_request()

    @locked
    def set_estop(self, latched, source):
        """Latch or release the e-stop; publish the new state on ``estop``."""
        if self.guardian_lost:
            # Without a guardian the outputs stay at 0 until the process exits.
            latched = True
        was = self.supervisor.estop
        writes = self.supervisor.set_estop(latched, time.monotonic(), source)
        self._publish_applied(writes)
        if was != self.supervisor.estop:
            # rclpy fixes one severity per call site, hence two calls.
            if latched:
                self.get_logger().warning(f'e-stop latched: every channel at 0 V ({source})')
            else:
                self.get_logger().info(f'e-stop released ({source})')
        return writes

    def _on_estop(self, msg):
        if self._own_estop and self._own_estop[0] == bool(msg.data):
            # The echo of what this node published after a service call.
            self._own_estop.popleft()
            return
        self.set_estop(bool(msg.data), f'topic {self._estop_pub.topic_name}')

    def _on_estop_service(self, request, response):
        latched = bool(request.data)
        self.set_estop(latched, f'service {self._estop_srv.service_name}')
        # Tell every other node (the controllers) too, and late joiners.
        self._own_estop.append(latched)
        self._estop_pub.publish(Bool(data=latched))
        response.success = self.supervisor.estop == latched and (
            not latched or not any(ch.write_error for ch in self.supervisor.channels.values()))
        response.message = ('e-stop latched: every channel at 0 V' if latched
                            else 'e-stop released: channels stay at 0 V until new commands')
        if not response.success:
            response.message += '; a write failed, see /diagnostics'
        return response

    # -- diagnostics --------------------------------------------------------------------

    @locked
    def diagnostic_statuses(self):
        """Return the driver's and every finger's ``DiagnosticStatus`` now."""
        now = time.monotonic()
        sup = self.supervisor
        if sup is None:
            # Unconfigured: nothing is open and nothing is driven.
            message = (f'unconfigured (configure failed: {self.configure_failure})'
                       if self.configure_failure else 'unconfigured: no output is driven')
            return [DiagnosticStatus(
                level=DiagnosticStatus.WARN, name=self.get_fully_qualified_name(),
                message=message, hardware_id=self.CHIP.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in self.lifecycle_values().items()])]
        statuses = []
        for st in sup.status(now):
            statuses.append(DiagnosticStatus(
                level=bytes([st.level]), name=f'{self.get_fully_qualified_name()}: {st.finger}',
                message=st.message,
                hardware_id=f'{self.CHIP.hardware_id}/{self.channel_label(st.channel)}',
                values=[KeyValue(key=k, value=v) for k, v in st.values.items()]))
        worst = max((s.level[0] for s in statuses), default=0)
        v = self._guard.values
        if self.guardian_lost:
            worst, message = DiagnosticStatus.ERROR[0], (
                f'output guardian lost: every output at 0, exiting ({self.guardian_lost})')
        elif not self.active:
            worst, message = max(worst, DiagnosticStatus.WARN[0]), (
                'inactive: every output at 0 V until activated')
        else:
            message = 'e-stop latched' if sup.estop else ('ok' if worst == 0 else
                                                          'see the finger entries')
        statuses.insert(0, DiagnosticStatus(
            level=bytes([worst]), name=self.get_fully_qualified_name(), message=message,
            hardware_id=self.CHIP.hardware_id,
            values=[KeyValue(key=k, value=str(x)) for k, x in self.summary_values(v) + [
                ('guardian_pid', self.guardian.pid),
                ('writes', sup.writes), ('write_failures', sup.write_failures),
                ('estop', 'true' if sup.estop else 'false'),
                ('estop_source', sup.estop_source),
                ('command_timeout_s', v['command_timeout_s']),
                ('unheard_publishers', self.qos_watch.count)]
                + list(drop_values(self.qos_watch.inputs).items())
                + list(self.lifecycle_values().items())]))
        return statuses

    def collect_diagnostics(self):
        """Check the graph for unheard publishers; return :meth:`diagnostic_statuses`."""
        self.qos_watch.poll()
        return self.diagnostic_statuses()

    def publish_diagnostics(self):
        """Publish the driver's and every finger's status on ``/diagnostics``."""
        publish_statuses(self, self._diag_pub, self.collect_diagnostics())
