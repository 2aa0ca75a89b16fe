"""
The rclpy side of :mod:`tcp_muscle_control.contract`: QoS profiles, command inputs, mismatches.

* :func:`profile` turns a contract :class:`~tcp_muscle_control.contract.Qos` into an
  ``rclpy.qos.QoSProfile`` (and :func:`qos_of` back).
* :class:`CommandInput` is one command input of a node: one subscription per reader profile
  of the contract (:func:`~tcp_muscle_control.contract.any_writer`), so a publisher with the
  default, the sensor-data or a transient-local QoS reaches it; a message that arrives
  through several of them (a transient-local publisher matches all three) is passed on once,
  and one older than the newest passed on is dropped (the readers' queues may hold
  different samples of a burst, and the executor takes one message per reader per wait:
  without this an older setpoint could be applied after a newer one). A sample is known by
  its publisher's source timestamp and publication sequence number, which rclpy hands a
  callback that takes a second argument (``MessageInfo``; Jazzy's has no publisher gid);
  every reader of one sample gets the same pair. The source timestamps of publishers on
  other hosts are only comparable with synchronised clocks; a message ``always`` accepts
  (an e-stop that latches) is never dropped as older. Jazzy's ``EventsExecutor`` cannot call
  a callback that takes ``MessageInfo`` (it fails with ``SystemError``), so a process spun by
  it calls :func:`use_message_info` with False first (the ``hand`` does): a copy is then known
  as a message equal to one another reader passed on within :data:`COPY_WINDOW_S`, and the
  order is not checked.
* :class:`QosWatch` finds the publishers on a node's command topics that none of its readers
  can hear (a message type other than the contract's; a QoS no reader matches) and logs each
  one once per process, with topic, reason and publisher node, and counts them for the
  node's ``/diagnostics`` status. It reads the ROS graph when the publisher count of a topic
  changed, from the node's diagnostics timer: no QoS event handler is added to the wait set
  (they would fire for the expected mismatches of the latched reader with every volatile
  publisher, and Fast DDS raises none for a wrong message type).
"""

import collections
import threading
import time

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_check_compatible, QoSCompatibility,
                       QoSProfile, ReliabilityPolicy)

from tcp_muscle_control.contract import Qos

#: How many recent samples a :class:`CommandInput` remembers to drop their other copies.
SEEN_WINDOW = 128
#: Without ``MessageInfo``: a message equal to one another reader passed on this recently is
#: a copy of it, s.
COPY_WINDOW_S = 0.5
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
    A command input: a subscription per reader profile, each message passed on once.

    :param node: the node the subscriptions are created on.
    :param msg_type: the message class.
    :param topic: the topic name, as the node resolves it.
    :param callback: ``callback(msg)``, once per message.
    :param readers: the contract's reader profiles (:class:`~tcp_muscle_control.contract.Qos`).
    :param always: optional ``always(msg)``: True for a message never dropped as older.
    :param newest_only: drop a message older than the newest passed on (a command input);
        False passes every first copy on (a recorder keeps every message).
    :param kwargs: passed to ``create_subscription`` (``callback_group``, ``raw``).
    """

    def __init__(self, node, msg_type, topic, callback, readers, always=None, newest_only=True,
                 **kwargs):
        self.node = node
        self.msg_type = msg_type
        self.readers = tuple(readers)
        self._callback = callback
        self._always = always
        self._newest_only = newest_only
        self._newest_ns = 0
        self._lock = threading.Lock()
        self._seen = collections.deque()
        self._seen_set = set()
        #: Copies dropped because another reader had passed the same message on.
        self.duplicates = 0
        #: Messages dropped because a newer one had been passed on.
        self.superseded = 0
        self._recent = collections.deque()
        self.message_info = _MESSAGE_INFO[0]
        if self.message_info:
            callbacks = [self._on_message] * len(self.readers)
        else:
            callbacks = [lambda msg, i=i: self._on_copy(msg, i) for i in range(len(self.readers))]
        self.subscriptions = [node.create_subscription(msg_type, topic, callback, profile(q),
                                                       **kwargs)
                              for q, callback in zip(self.readers, callbacks)]

    @property
    def topic_name(self):
        """The fully qualified topic name."""
        return self.subscriptions[0].topic_name

    def accept(self, msg, info):
        """Return True to pass ``msg`` on: a first copy, not older than the newest passed."""
        seq = info.get('publication_sequence_number')
        stamp = info.get('source_timestamp')
        if len(self.readers) < 2 or not seq or seq == _SEQUENCE_UNSUPPORTED or not stamp:
            return True
        key = (stamp, seq)
        with self._lock:
            if key in self._seen_set:
                self.duplicates += 1
                return False
            if self._newest_only and stamp < self._newest_ns and not (
                    self._always and self._always(msg)):
                self.superseded += 1
                return False
            self._newest_ns = max(self._newest_ns, stamp)
            self._seen.append(key)
            self._seen_set.add(key)
            if len(self._seen) > SEEN_WINDOW:
                self._seen_set.discard(self._seen.popleft())
        return True

    def accept_copy(self, msg, reader, now_s=None):
        """Without ``MessageInfo``: True unless ``msg`` is another reader's recent copy."""
        now_s = time.monotonic() if now_s is None else now_s
        with self._lock:
            while self._recent and now_s - self._recent[0][0] > COPY_WINDOW_S:
                self._recent.popleft()
            for _, readers, seen in self._recent:
                if reader not in readers and seen == msg:
                    readers.add(reader)
                    self.duplicates += 1
                    return False
            self._recent.append((now_s, {reader}, msg))
        return True

    def _on_message(self, msg, info):
        if self.accept(msg, info):
            self._callback(msg)

    def _on_copy(self, msg, reader):
        if len(self.readers) < 2 or self.accept_copy(msg, reader):
            self._callback(msg)

    def destroy(self):
        """Destroy the subscriptions."""
        for sub in self.subscriptions:
            self.node.destroy_subscription(sub)
        self.subscriptions = []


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
        # Topics with an unheard publisher whose node the graph has not named yet.
        self._unnamed = set()

    def add(self, command_input, msg_type_name):
        """Watch ``command_input`` (a :class:`CommandInput`) of contract type ``msg_type_name``."""
        self._inputs.append((command_input, msg_type_name))
        return command_input

    @property
    def count(self):
        """How many publishers on the watched topics no reader of this node hears now."""
        return sum(self._unheard.values())

    def poll(self):
        """Check every watched topic whose publisher count changed; return :attr:`count`."""
        for command_input, type_name in self._inputs:
            if not command_input.subscriptions:
                continue
            topic = command_input.topic_name
            count = self.node.count_publishers(topic)
            if self._counts.get(topic) != count or topic in self._unnamed:
                self._counts[topic] = count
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
