"""
The rclpy side of :mod:`tcp_muscle_control.contract`: QoS profiles, command inputs, mismatches.

* :func:`profile` turns a contract :class:`~tcp_muscle_control.contract.Qos` into an
  ``rclpy.qos.QoSProfile`` (and :func:`qos_of` back).
* :class:`CommandInput` is one command input of a node: one subscription per reader profile
  of the contract (:func:`~tcp_muscle_control.contract.any_writer`), so a publisher with the
  default, the sensor-data or a transient-local QoS reaches it. A sample that arrives through
  several of them is passed on once, and one that the readers reordered behind a later
  sample of the same publisher is dropped; :mod:`tcp_muscle_control.input_order` has the two
  rules and why they never compare the clocks of two publishers (a planner on another
  computer) nor one publisher's clock across a step. A sample is known by its publisher's
  source timestamp and publication sequence number, which rclpy hands a callback that takes
  a second argument (``MessageInfo``; Jazzy's has no publisher gid). Every dropped sample is
  counted by reason (:attr:`CommandInput.dropped`, on the node's ``/diagnostics`` status),
  and a dropped command that is not a copy logs a WARN line naming the topic, its
  publishers and the reason, at most once per :data:`DROP_LOG_PERIOD_S` per reason. Jazzy's
  ``EventsExecutor`` cannot call a callback that takes ``MessageInfo`` (it fails with
  ``SystemError``), so a process spun by it calls :func:`use_message_info` with False first
  (the ``hand`` does with ``--executor events``): a copy is then known as a message equal to
  one another reader passed on within :data:`COPY_WINDOW_S`, and the order is not checked.
* :class:`QosWatch` finds the publishers on a node's command topics that none of its readers
  can hear (a message type other than the contract's; a QoS no reader matches) and logs each
  one once per process, with topic, reason and publisher node, and counts them for the
  node's ``/diagnostics`` status. It reads the ROS graph when the publisher count of a topic
  changed, from the node's diagnostics timer: no QoS event handler is added to the wait set
  (they would fire for the expected mismatches of the latched reader with every volatile
  publisher, and Fast DDS raises none for a wrong message type).
"""

import collections
import math
import threading
import time

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_check_compatible, QoSCompatibility,
                       QoSProfile, ReliabilityPolicy)

from tcp_muscle_control.contract import Qos
from tcp_muscle_control.input_order import (COPY, CopyFilter, drop_summary, OLDER,
                                            SampleOrder)

#: At most one WARN line per input and drop reason this often, s.
DROP_LOG_PERIOD_S = 5.0
_MESSAGE_INFO = [True]


def use_message_info(enabled):
    """
    Say whether this process's executor can call callbacks that take ``MessageInfo``.

    Call before the nodes are built; False for ``rclpy.experimental.EventsExecutor``.
    """
    _MESSAGE_INFO[0] = bool(enabled)


# rmw's value for a sequence number the middleware does not provide.
_SEQUENCE_UNSUPPORTED = 2 ** 64 - 1


def profile(qos):
    """Return the ``QoSProfile`` of a contract :class:`~tcp_muscle_control.contract.Qos`."""
    return QoSProfile(depth=qos.depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if qos.reliability ==
                                   'best_effort' else ReliabilityPolicy.RELIABLE),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.durability ==
                                  'transient_local' else DurabilityPolicy.VOLATILE))


def qos_of(qos_profile):
    """Return the contract :class:`~tcp_muscle_control.contract.Qos` of a ``QoSProfile``."""
    return Qos('best_effort' if qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
               else 'reliable',
               'transient_local' if qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
               else 'volatile', qos_profile.depth if qos_profile.depth > 0 else 10)


class CommandInput:
    """
    A command input: a subscription per reader profile, each sample passed on once, in order.

    :param node: the node the subscriptions are created on.
    :param msg_type: the message class.
    :param topic: the topic name, as the node resolves it.
    :param callback: ``callback(msg)``, once per message; ``callback(msg, info)`` with
        ``with_info`` (``info``: rclpy's ``MessageInfo`` dict, or None without it).
    :param readers: the contract's reader profiles (:class:`~tcp_muscle_control.contract.Qos`).
    :param always: optional ``always(msg)``: True for a message never dropped as older.
    :param newest_only: drop a sample the readers reordered (a command input); False passes
        every first copy on (a recorder keeps every message).
    :param with_info: pass the sample's ``MessageInfo`` to the callback as well.
    :param kwargs: passed to ``create_subscription`` (``callback_group``, ``raw``).
    """

    def __init__(self, node, msg_type, topic, callback, readers, always=None, newest_only=True,
                 with_info=False, **kwargs):
        self.node = node
        self.msg_type = msg_type
        self.readers = tuple(readers)
        self._callback = callback
        self._with_info = with_info
        self._always = always
        self._lock = threading.Lock()
        self._order = SampleOrder(newest_only)
        self._copies = CopyFilter()
        #: Samples dropped, by reason (:data:`~tcp_muscle_control.input_order.REASONS`).
        self.dropped = collections.Counter()
        # reason -> (monotonic time of the last WARN line, drops since it)
        self._logged = {}
        self.message_info = _MESSAGE_INFO[0]
        if self.message_info:
            callbacks = [self._on_message] * len(self.readers)
        else:
            callbacks = [lambda msg, i=i: self._on_copy(msg, i) for i in range(len(self.readers))]
        self.subscriptions = [node.create_subscription(msg_type, topic, callback, profile(q),
                                                       **kwargs)
                              for q, callback in zip(self.readers, callbacks)]
        self._topic_name = self.subscriptions[0].topic_name

    @property
    def topic_name(self):
        """The fully qualified topic name."""
        return self._topic_name

    @property
    def duplicates(self):
        """Copies dropped because another reader had passed the same sample on."""
        return self.dropped[COPY]

    @property
    def superseded(self):
        """Samples dropped because the readers had passed a later one of theirs on."""
        return self.dropped[OLDER]

    def accept(self, msg, info, now_s=None):
        """Return True to pass ``msg`` on: a first copy that no reader reordered."""
        seq = info.get('publication_sequence_number')
        stamp = info.get('source_timestamp')
        if len(self.readers) < 2 or not seq or seq == _SEQUENCE_UNSUPPORTED or not stamp:
            return True
        now_s = time.monotonic() if now_s is None else now_s
        with self._lock:
            reason = self._order.judge(stamp, seq, info.get('received_timestamp') or 0, now_s,
                                       exempt=bool(self._always and self._always(msg)))
        return self._judged(reason, now_s)

    def accept_copy(self, msg, reader, now_s=None):
        """Without ``MessageInfo``: True unless ``msg`` is another reader's recent copy."""
        now_s = time.monotonic() if now_s is None else now_s
        with self._lock:
            reason = self._copies.judge(msg, reader, now_s)
        return self._judged(reason, now_s)

    def _judged(self, reason, now_s):
        if not reason:
            return True
        with self._lock:
            self.dropped[reason] += 1
            if reason == COPY:
                return False
            last_s, since = self._logged.get(reason, (None, 0))
            if last_s is not None and now_s - last_s < DROP_LOG_PERIOD_S:
                self._logged[reason] = (last_s, since + 1)
                return False
            self._logged[reason] = (now_s, 0)
        self._warn(reason, since)
        return False

    def _warn(self, reason, since):
        topic = self.topic_name
        try:
            publishers = sorted({'/'.join(p for p in (i.node_namespace.rstrip('/'), i.node_name))
                                 for i in self.node.get_publishers_info_by_topic(topic)})
        except Exception:  # noqa: B902 - a log line must never fail the callback
            publishers = []
        more = f' ({since} more since the last report)' if since else ''
        self.node.get_logger().warning(
            f'{topic}: dropped a sample {DROP_WORDS[reason]}{more}; publishers on the topic: '
            f'{", ".join(publishers) or "none known"}; {self.dropped[reason]} so far')

    def _on_message(self, msg, info):
        if self.accept(msg, info):
            if self._with_info:
                self._callback(msg, info)
            else:
                self._callback(msg)

    def _on_copy(self, msg, reader):
        if len(self.readers) < 2 or self.accept_copy(msg, reader):
            if self._with_info:
                self._callback(msg, None)
            else:
                self._callback(msg)

    def destroy(self):
        """Destroy the subscriptions."""
        for sub in self.subscriptions:
            self.node.destroy_subscription(sub)
        self.subscriptions = []


#: Why a sample was dropped, in a WARN line.
DROP_WORDS = {OLDER: 'that the readers delivered after a later sample of its publisher'}


def drop_values(inputs):
    """Return the ``/diagnostics`` values of the samples ``inputs`` dropped, by reason."""
    counts = {}
    for command_input in inputs:
        topic = command_input.topic_name
        counts.setdefault(topic, collections.Counter()).update(command_input.dropped)
    return drop_summary(counts)


# (topic, publisher gid) already logged in this process: the composed hand's nodes share a
# topic such as <ns>/estop, and one line per publisher is enough.
_REPORTED = set()
_REPORTED_LOCK = threading.Lock()


def unheard(info, msg_type_name, readers):
    """
    Return why no reader hears the publisher ``info``, or '' when one does.

    :param info: an ``rclpy.topic_endpoint_info.TopicEndpointInfo`` of a publisher.
    :param msg_type_name: the contract's type (``std_msgs/msg/Bool``).
    :param readers: the input's reader profiles.
    """
    if info.topic_type != msg_type_name:
        return f'message type {info.topic_type}, expected {msg_type_name}'
    reasons = []
    for qos in readers:
        compatibility, reason = qos_check_compatible(info.qos_profile, profile(qos))
        if compatibility != QoSCompatibility.ERROR:
            return ''
        reasons.append(reason.strip())
    return 'QoS: ' + ' '.join(dict.fromkeys(reasons))


#: The node name rmw gives an endpoint whose node is not known yet.
_UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'

#: A topic's publishers are read again at least this often, s, whatever their number: a
#: publisher that left and another that came between two polls leave the number as it was.
RECHECK_S = 5.0


class QosWatch:
    """
    Log and count the publishers on a node's command topics that the node cannot hear.

    :param node: the node (its logger and graph queries).
    """

    def __init__(self, node):
        self.node = node
        self._inputs = []
        self._counts = {}
        self._unheard = {}
        self._checked_s = {}
        # Topics with an unheard publisher whose node the graph has not named yet.
        self._unnamed = set()

    def add(self, command_input, msg_type_name):
        """Watch ``command_input`` (a :class:`CommandInput`) of contract type ``msg_type_name``."""
        self._inputs.append((command_input, msg_type_name))
        return command_input

    @property
    def inputs(self):
        """The watched :class:`CommandInput` objects."""
        return [command_input for command_input, _ in self._inputs]

    @property
    def count(self):
        """How many publishers on the watched topics no reader of this node hears now."""
        return sum(self._unheard.values())

    def poll(self, now_s=None):
        """
        Check every watched topic whose publisher count changed; return :attr:`count`.

        A topic is checked again after :data:`RECHECK_S` even when its count did not change.

        :param now_s: a monotonic time, s (default: ``time.monotonic()``).
        """
        now_s = time.monotonic() if now_s is None else now_s
        for command_input, type_name in self._inputs:
            if not command_input.subscriptions:
                continue
            topic = command_input.topic_name
            count = self.node.count_publishers(topic)
            if (self._counts.get(topic) != count or topic in self._unnamed
                    or now_s - self._checked_s.get(topic, -math.inf) >= RECHECK_S):
                self._counts[topic] = count
                self._checked_s[topic] = now_s
                self.check(topic, type_name, command_input.readers)
        return self.count

    def check(self, topic, type_name, readers):
        """Read the publishers of ``topic`` and report each one no reader hears."""
        found = 0
        unnamed = False
        for info in self.node.get_publishers_info_by_topic(topic):
            reason = unheard(info, type_name, readers)
            if not reason:
                continue
            found += 1
            if not info.node_name or info.node_name == _UNKNOWN_NODE_NAME:
                # The endpoint is known before its node's name: logged at a later poll, named.
                unnamed = True
                continue
            key = (topic, bytes(info.endpoint_gid))
            with _REPORTED_LOCK:
                if key in _REPORTED:
                    continue
                _REPORTED.add(key)
            publisher = '/'.join(p for p in (info.node_namespace.rstrip('/'), info.node_name))
            self.node.get_logger().error(
                f'{topic}: publisher {publisher} cannot reach '
                f'{self.node.get_fully_qualified_name()}: {reason}')
        self._unheard[topic] = found
        if unnamed:
            self._unnamed.add(topic)
        else:
            self._unnamed.discard(topic)
