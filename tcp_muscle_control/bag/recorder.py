"""
Record the hand's topics into a rosbag2 bag: the :class:`Recorder` node.

Messages are taken serialised (``raw=True``) and written as received, stamped with the
node clock's receive time, like ``ros2 bag record``. At start the recorder asks every
``<ns>/<finger>/force_controller`` for its parameters (ListParameters + GetParameters)
and stores them twice: as one synthetic ``/parameter_events`` message per controller at
the bag's first instant (all parameters as ``new_parameters``), which is what regress
replays, and as an rcl params-file YAML in the metadata's ``custom_data``
(key ``tcp_muscle_control.parameters``). The snapshot is stamped with the recorder's start
time, before any received message, so it comes first in the bag's (time) order although it
is written when the answers are in; received messages are written as they come.

Crash safety: every ``flush_period_s`` (0.5 s) the writer puts what it holds on disk (an
MCAP chunk, flushed and synced; a sqlite3 commit) and then ``metadata.yaml`` so far, marked
as not closed, so a recorder that is killed loses at most that long. A write that fails (no
space, a file size limit) stops the recorder: :attr:`Recorder.error` says why, :attr:`done`
is set, and the bag up to its last checkpoint stays readable.

Other topics (a robot's) can be recorded too, of any installed type: a type outside the
Jazzy typestore is stored with the definition its package installs
(``share/<pkg>/msg/<Name>.msg``). A topic that cannot be recorded (type not installed, no
definition, invalid name) is refused on its own, with one line in :attr:`Recorder.refused`
(also logged); the others are recorded.
"""

from dataclasses import astuple, replace
import threading
import time

from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.exceptions import NameValidationException
from rclpy.node import Node

from tcp_muscle_control.bag.convert import (import_message, installed_definition, parameter_event,
                                            python_value, SNAPSHOT_KEY, snapshot_yaml)
from tcp_muscle_control.bag.storage import (BagError, BagWriteError, BagWriter, QosSpec,
                                            typestore)
from tcp_muscle_control.bag.topics import (hand_topics, PARAMETER_EVENT, PARAMETER_EVENTS,
                                           PARAMETER_EVENTS_TOPIC)
from tcp_muscle_control.contract_ros import CommandInput, profile, qos_of
from tcp_muscle_control.hand_names import controller_node, DEFAULT_NAMESPACE, FINGERS


#: A contract :class:`~tcp_muscle_control.contract.Qos` as an rclpy ``QoSProfile``.
rclpy_qos = profile
#: The history each of the recorder's readers keeps, at least: a recorder that is held up
#: (its start-up parameter snapshot, a loaded machine) must not drop what DDS delivered to it.
#: With the sensor-data depth of 5 it lost force samples but no (reliable) commands, and the
#: offline regress then paired each later command with the wrong sample.
READER_DEPTH = 1000


def reader_qos(qos):
    """Return ``qos`` with a history of at least :data:`READER_DEPTH` (matching unchanged)."""
    return replace(qos, depth=max(qos.depth, READER_DEPTH))


def spec_of_rclpy(qos):
    """Convert an rclpy ``QoSProfile`` to a :class:`QosSpec`."""
    return QosSpec(*astuple(qos_of(qos)))


class _ParamCapture:
    """ListParameters then GetParameters on one node, driven by the recorder's timer."""

    def __init__(self, node, target):
        self.target = target
        self.list_client = node.create_client(ListParameters, f'{target}/list_parameters')
        self.get_client = node.create_client(GetParameters, f'{target}/get_parameters')
        self.future = None
        self.names = None
        self.values = None

    def poll(self):
        """Advance one step; return True when done (values or not)."""
        if self.values is not None:
            return True
        if self.future is None:
            if self.names is None and self.list_client.service_is_ready():
                self.future = self.list_client.call_async(ListParameters.Request())
            elif self.names is not None and self.get_client.service_is_ready():
                self.future = self.get_client.call_async(
                    GetParameters.Request(names=self.names))
            return False
        if not self.future.done():
            return False
        result, self.future = self.future.result(), None
        if result is None:
            return False
        if self.names is None:
            self.names = sorted(result.result.names)
            if not self.names:
                self.values = {}
        else:
            self.values = {n: python_value(v) for n, v in zip(self.names, result.values)}
        return self.values is not None

    def destroy(self, node):
        node.destroy_client(self.list_client)
        node.destroy_client(self.get_client)


class Recorder(Node):
    """
    A node that writes the hand's topics to a bag until :meth:`close` (or a duration).

    :param path: bag directory to create.
    :param storage: ``'mcap'`` (default) or ``'sqlite3'``.
    :param topics: :class:`~tcp_muscle_control.bag.topics.TopicSpec` list; default
        :func:`~tcp_muscle_control.bag.topics.hand_topics` of ``fingers``.
    :param fingers: fingers whose topics and controller parameters to record.
    :param duration_s: stop after this long (then :attr:`done` is set); None records until
        closed.
    :param capture_parameters: store the controllers' parameters at start.
    :param param_timeout_s: give up waiting for controllers that do not answer after this.
    :param flush_period_s: how often the data so far and the metadata are put on disk.
    :param max_bag_duration_s: split the bag into a new file after this long (rosbag2's
        ``--max-bag-duration``); None: one file.
    :param max_bag_size: split when a file reaches this many bytes (``--max-bag-size``).
    :param node_name: the recorder's node name.
    :param hand_namespace: the hand's namespace: where the default topics and the
        controllers whose parameters are captured are.
    """

    def __init__(self, path, storage='mcap', topics=None, fingers=FINGERS, duration_s=None,
                 capture_parameters=True, param_timeout_s=3.0, flush_period_s=0.5,
                 node_name='bag_recorder', hand_namespace=DEFAULT_NAMESPACE,
                 max_bag_duration_s=None, max_bag_size=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.writer = BagWriter(path, storage, max_bag_duration_s=max_bag_duration_s,
                                max_bag_size=max_bag_size)
        self.path = self.writer.path
        topics = tuple(topics) if topics is not None else hand_topics(
            fingers, namespace=hand_namespace)
        self.duration_s = duration_s
        self.param_timeout_s = float(param_timeout_s)
        self.flush_period_s = float(flush_period_s)
        self.done = threading.Event()
        #: Why writing stopped (a failed write), or None.
        self.error = None
        self.parameters = {}
        self._lock = threading.Lock()
        self._start_ns = self.get_clock().now().nanoseconds
        self._start_mono = time.monotonic()
        self._last_flush = self._start_mono
        self._captures = [_ParamCapture(self, controller_node(hand_namespace, f))
                          for f in fingers] if capture_parameters else []
        self._holding = bool(self._captures)
        # A split waits for the snapshot, which belongs at the front of the first file.
        self.writer.hold_split = self._holding
        self._subs = []
        self.refused = []
        recorded = []
        for spec in topics:
            try:
                spec, msg_class = self._recordable(spec)
                if len(spec.subscriptions) > 1:
                    # A command input: every publisher's messages, each once.
                    self._subs.extend(CommandInput(
                        self, msg_class, spec.name, self._make_callback(spec),
                        tuple(reader_qos(q) for q in spec.subscriptions), newest_only=False,
                        raw=True).subscriptions)
                else:
                    self._subs.append(self.create_subscription(
                        msg_class, spec.name, self._make_callback(spec),
                        rclpy_qos(reader_qos(spec.subscriptions[0])), raw=True))
            except (ValueError, BagError, NameValidationException) as exc:
                self.refused.append(f'not recording {spec.name} ({spec.msgtype}): '
                                    + str(exc).splitlines()[0])
                self.get_logger().warning(self.refused[-1])
                continue
            recorded.append(spec)
        self.topics = tuple(recorded)
        self._timer = self.create_timer(0.05, self._on_timer)
        self.get_logger().info(f'recording {len(self.topics)} topics to {self.path}')

    def _recordable(self, spec):
        """
        Return ``(spec, message class)``, ``spec`` with the definition the bag needs.

        :raises ValueError: for a type that is not installed or has no definition.
        :raises BagError: for a definition that does not describe the type.
        """
        msg_class = import_message(spec.msgtype)
        if spec.msgtype not in typestore().types:
            if spec.msgdef is None:
                spec = replace(spec, msgdef=installed_definition(spec.msgtype))
            self.writer.check_type(spec.name, spec.msgtype, spec.msgdef)
        return spec, msg_class

    def _make_callback(self, spec):
        def callback(data):
            self._on_message(spec, data)
        return callback

    def _offered(self, spec):
        try:
            infos = self.get_publishers_info_by_topic(spec.name)
        except Exception:  # noqa: B902 - graph queries fail during shutdown; fall back
            infos = []
        return [spec_of_rclpy(i.qos_profile) for i in infos] or [spec.qos]

    def _on_message(self, spec, data):
        stamp = self.get_clock().now().nanoseconds
        with self._lock:
            if self.writer.closed:
                return
            offered = None if self.writer.has_topic(spec.name) else self._offered(spec)
            self._write(self.writer.write, spec.name, stamp, data, spec.msgtype,
                        offered or (), spec.msgdef)

    def _write(self, action, *args):
        """Run a writer action under the lock; a failed write stops the recording."""
        try:
            action(*args)
        except BagWriteError as exc:
            self.error = str(exc)
            self.done.set()
            self.get_logger().error(f'{self.error}; recording stopped')

    def _on_timer(self):
        now = time.monotonic()
        if self._holding:
            finished = [c.poll() for c in self._captures]
            if all(finished) or now - self._start_mono > self.param_timeout_s:
                self._release()
        if now - self._last_flush >= self.flush_period_s:
            with self._lock:
                if not self.writer.closed:
                    self._write(self.writer.checkpoint)
            self._last_flush = now
        if self.duration_s is not None and now - self._start_mono >= self.duration_s:
            self.done.set()

    def _release(self):
        """Write the parameter snapshot (stamped at the start, so first in the bag)."""
        with self._lock:
            if not self._holding or self.writer.closed:
                return
            self._holding = False
            self.writer.hold_split = False
            missing = []
            for capture in self._captures:
                if capture.values is None:
                    missing.append(capture.target)
                    continue
                self.parameters[capture.target] = capture.values
                self._write_snapshot(capture.target, capture.values)
            if self.parameters:
                self.writer.set_custom_data(SNAPSHOT_KEY, snapshot_yaml(self.parameters))
        for capture in self._captures:
            capture.destroy(self)
        self._captures = []
        if missing:
            self.get_logger().warning(
                'no parameters from ' + ', '.join(missing) + ' (not running?); regress '
                'will need --params-file for those fingers')

    def _write_snapshot(self, target, values):
        self._write(self.writer.write_message, PARAMETER_EVENTS_TOPIC, self._start_ns,
                    parameter_event(target, values, self._start_ns), PARAMETER_EVENT,
                    [PARAMETER_EVENTS])

    @property
    def message_count(self):
        return self.writer.message_count

    def close(self):
        """Write the snapshot if still due, close the bag (indexes, metadata.yaml); idempotent."""
        if self._holding:
            self._release()
        with self._lock:
            if not self.writer.closed:
                self._write(self.writer.close)
                if self.error is None and self.context.ok():
                    # After a signal the context is gone, and with it /rosout.
                    self.get_logger().info(
                        f'closed {self.path}: {self.writer.message_count} messages')

    def destroy_node(self):
        self.close()
        return super().destroy_node()
