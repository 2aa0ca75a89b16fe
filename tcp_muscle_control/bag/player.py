"""
Publish a bag's topics with their recorded timing: the :class:`Player` node.

Like ``ros2 bag play``: every selected topic gets a publisher offering the QoS it was
recorded with (the first offered profile; transient-local topics stay latched; a hand topic
recorded without QoS gets the public API's, from :mod:`.topics`), and each
message is published, still serialised, at ``start + (t_recorded - t_first) / rate``. A
background thread does the timing, so the node can be spun (or not) by its owner.

A robot's bag holds topics of any type. Messages are never decoded, but a publisher needs
the type's rclpy message class: a topic whose type is not installed (its ``<pkg>.msg``
module cannot be imported) is skipped, with one line per topic in :attr:`Player.skipped`
(also logged), and the rest of the bag is played.
"""

import threading
import time

from rclpy.node import Node

from tcp_muscle_control.bag.convert import import_message
from tcp_muscle_control.bag.recorder import rclpy_qos
from tcp_muscle_control.bag.storage import BagError, BagReader
from tcp_muscle_control.bag.topics import hand_namespaces, spec_for
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE


def playback_qos(info, hands=()):
    """
    Return the :class:`QosSpec` a replaying publisher of a bag topic offers.

    :param info: the topic's :class:`~tcp_muscle_control.bag.storage.TopicInfo`.
    :param hands: the namespaces of the hands in the bag: a hand topic recorded without QoS
        gets the QoS of the public topic API (a latched setpoint stays latched).
    """
    if not info.offered_qos:
        spec = next((s for s in (spec_for(info.name, ns) for ns in hands) if s), None)
        if spec is not None:
            return spec.qos
    return info.qos()


def parse_remaps(items):
    """
    ``['/a:=/b', ...]`` -> ``{'/a': '/b'}``.

    :raises ValueError: for an item without ``:=``.
    """
    out = {}
    for item in items or ():
        old, sep, new = item.partition(':=')
        if not sep or not old or not new:
            raise ValueError(f'remap {item!r}: expected OLD:=NEW')
        out[old] = new
    return out


class Player(Node):
    """
    Replay a bag onto the ROS graph.

    :param path: the bag.
    :param rate: playback speed factor (2.0 is twice as fast).
    :param topics: names to play (default all); ``exclude`` removes names.
    :param remap: ``{recorded name: published name}``.
    :param loop: start over at the end, until stopped.
    :param delay_s: wait this long before the first message (discovery).
    :param node_name: the player's node name.
    :raises BagError: for an unreadable bag, or no topic left to play.

    :attr:`skipped` lists one line per selected topic that cannot be published.
    """

    def __init__(self, path, rate=1.0, topics=None, exclude=(), remap=None, loop=False,
                 delay_s=0.0, node_name='bag_player', **kwargs):
        super().__init__(node_name, **kwargs)
        if not rate > 0.0:
            raise ValueError(f'rate must be > 0, got {rate!r}')
        self.path = path
        self.rate = float(rate)
        self.loop = bool(loop)
        self.delay_s = float(delay_s)
        self.remap = dict(remap or {})
        self.skipped = []
        with BagReader(path) as bag:
            infos = {n: t for n, t in bag.topics.items()
                     if (topics is None or n in topics) and n not in set(exclude)}
            if not infos:
                raise BagError(f'{path}: no topic to play (selection matched none of '
                               f'{", ".join(sorted(bag.topics)) or "no topics"})')
            classes = {}
            for name, info in sorted(infos.items()):
                try:
                    classes[name] = import_message(info.msgtype)
                except ValueError as exc:
                    self.skipped.append(f'skipped {name} ({info.msgtype}): cannot publish '
                                        f'it: {exc}')
            if not classes:
                raise BagError(f'{path}: no topic to play: ' + '; '.join(self.skipped))
            self._messages = [(m.topic, m.timestamp_ns, m.data)
                              for m in bag.messages(set(classes))]
            hands = hand_namespaces({n: t.msgtype for n, t in bag.topics.items()}) or [
                DEFAULT_NAMESPACE]
        for line in self.skipped:
            self.get_logger().warning(line)
        self._bag_publishers = {}
        for name, msg_class in classes.items():
            self._bag_publishers[name] = self.create_publisher(
                msg_class, self.remap.get(name, name),
                rclpy_qos(playback_qos(infos[name], hands)))
        self.published = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = None

    @property
    def message_count(self):
        return len(self._messages)

    def start(self):
        """Start publishing in a background thread; returns at once."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._play, name='bag_player',
                                            daemon=True)
            self._thread.start()

    def _play(self):
        try:
            if self._stop.wait(self.delay_s):
                return
            while not self._stop.is_set():
                self._play_once()
                if not self.loop or not self._messages:
                    break
        finally:
            self.done.set()

    def _play_once(self):
        if not self._messages:
            return
        first_ns = self._messages[0][1]
        start = time.monotonic()
        for topic, stamp_ns, data in self._messages:
            due = start + (stamp_ns - first_ns) * 1e-9 / self.rate
            wait = due - time.monotonic()
            if wait > 0.0 and self._stop.wait(wait):
                return
            if self._stop.is_set():
                return
            try:
                self._bag_publishers[topic].publish(data)
            except Exception:  # noqa: B902 - the context went away: stop quietly
                self._stop.set()
                return
            self.published += 1

    def stop(self, timeout_s=2.0):
        """Stop publishing and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def destroy_node(self):
        self.stop()
        return super().destroy_node()
