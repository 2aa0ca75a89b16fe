"""
Two hosts on one machine: network namespaces joined by a veth pair, each with its own /dev/shm.

For the tests and benchmarks of the hand across machines (doc/robot.md, "Across machines"):
a process started by :meth:`Hosts.command` runs in its namespace with a ``/dev/shm`` of its
own (so Fast DDS cannot take its shared-memory path to the other "host", and every sample
crosses the link) and is meant to run with ROS's default discovery: its multicast stays on
the veth pair, and nothing leaves the machine. :meth:`Hosts.link` cuts and heals the link.

Needs root (``ip netns``); :func:`unavailable` says why not. Pure: never imports rclpy.
"""

import os
import shutil
import subprocess
import uuid

#: The variables that would keep a process's discovery on its own host.
LOCAL_DISCOVERY = ('ROS_LOCALHOST_ONLY', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')


def _ip(*args):
    return subprocess.run(('ip',) + args, capture_output=True, text=True, timeout=30)


def unavailable():
    """Return why two network namespaces cannot be made here, or ''."""
    if os.geteuid() != 0:
        return 'needs root for ip netns (network namespaces joined by a veth pair)'
    if shutil.which('ip') is None:
        return 'needs iproute2 (ip)'
    return ''


def default_discovery_env(env):
    """Return ``env`` without the variables that keep discovery on one host."""
    env = dict(env)
    for name in LOCAL_DISCOVERY:
        env.pop(name, None)
    return env


class Hosts:
    """
    Two network namespaces ``a`` (10.77.0.1) and ``b`` (10.77.0.2) joined by a veth pair.

    Use as a context manager; :meth:`setup` returns '' or why it failed (then nothing is
    left behind).
    """

    def __init__(self, tag=None):
        tag = tag or uuid.uuid4().hex[:6]
        self.a, self.b = f'tcpm_a_{tag}', f'tcpm_b_{tag}'
        self.veth_a, self.veth_b = f'va{tag}', f'vb{tag}'
        self._made = []

    def setup(self):
        """Make the namespaces and the link; return '' or the failing step and its error."""
        steps = [('netns', 'add', self.a), ('netns', 'add', self.b),
                 ('link', 'add', self.veth_a, 'type', 'veth', 'peer', 'name', self.veth_b),
                 ('link', 'set', self.veth_a, 'netns', self.a),
                 ('link', 'set', self.veth_b, 'netns', self.b)]
        for ns, dev, addr in ((self.a, self.veth_a, '10.77.0.1/24'),
                              (self.b, self.veth_b, '10.77.0.2/24')):
            steps += [('-n', ns, 'link', 'set', 'lo', 'up'),
                      ('-n', ns, 'addr', 'add', addr, 'dev', dev),
                      ('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on'),
                      ('-n', ns, 'route', 'add', 'default', 'dev', dev)]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                self.teardown()
                return f'ip {" ".join(step)}: {done.stderr.strip()}'
            if step[0] == 'netns':
                self._made.append(step[2])
        return ''

    def link(self, up):
        """Bring both ends of the link up (True) or down (False)."""
        for ns, dev in ((self.a, self.veth_a), (self.b, self.veth_b)):
            done = _ip('-n', ns, 'link', 'set', dev, 'up' if up else 'down')
            if done.returncode != 0:
                raise RuntimeError(f'ip -n {ns} link set {dev}: {done.stderr.strip()}')

    @staticmethod
    def command(ns, *argv):
        """Return the argv that runs ``argv`` in namespace ``ns`` with a /dev/shm of its own."""
        return ['ip', 'netns', 'exec', ns, 'sh', '-c',
                'mount -t tmpfs tmpfs /dev/shm && exec "$@"', 'sh', *map(str, argv)]

    def teardown(self):
        """Delete the namespaces (the veth pair goes with them)."""
        while self._made:
            _ip('netns', 'del', self._made.pop())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.teardown()
