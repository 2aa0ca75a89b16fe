"""
Commands from publishers on other clocks take effect: every command input, the e-stop, HandClient.

A planner on another computer without NTP stamps its samples on its own clock. The publishers
here are processes whose CLOCK_REALTIME libfaketime offsets (its monotonic clock is left
alone), on rmw's default QoS, one process per clock, against the composed sim hand:

* one publisher in step with the hand commands, then one 30 s behind it commands another
  value: the second takes effect;
* a publisher 30 s ahead commands; its clock is stepped back (as NTP does) and it commands
  again: that takes effect too;
* the e-stop engaged in step is released from 30 s behind, and engaged from 30 s ahead is
  released after the step back;
* ``grasp`` (HandClient) on a clock 30 s ahead sets a force, ramps a trajectory and releases.

Nothing may be dropped as older on the way (the controllers' and the driver's
``dropped_older`` on ``/diagnostics`` stay 0), and a trajectory's start stamp is moved onto
the hand's clock, so a ramp from the clock 30 s ahead starts now, not 30 s later.
"""

import os
import select
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
from rclpy.qos import QoSProfile
from test_command_qos import Hand, NS, targets

from conftest import REPO

pytestmark = pytest.mark.system

libfaketime = pytest.importorskip('libfaketime')

PUBLISHER = '''
import sys, time
import rclpy
from rclpy.qos import QoSProfile
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
NS = sys.argv[1]
TOPICS = {'setpoint': (Float64, NS + '/index/force_setpoint'),
          'setpoints': (JointState, NS + '/force_setpoints'),
          'trajectory': (JointTrajectory, NS + '/force_trajectory'),
          'voltage_squared': (Float64, NS + '/thumb/voltage_squared'),
          'estop': (Bool, NS + '/estop')}
rclpy.init()
node = rclpy.create_node(sys.argv[2])
pubs = {}

def stamp():
    sec, nsec = divmod(time.time_ns(), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)

def message(kind, value):
    if kind == 'setpoints':
        msg = JointState(name=['index'], effort=[value])
        msg.header.stamp = stamp()
        return msg
    if kind == 'trajectory':
        msg = JointTrajectory(joint_names=['index'],
                              points=[JointTrajectoryPoint(effort=[value])])
        msg.header.stamp = stamp()
        return msg
    return Bool(data=value > 0.0) if kind == 'estop' else Float64(data=value)

print('up', flush=True)
for line in sys.stdin:
    words = line.split()
    if words[0] == 'clock':
        print('clock', time.time(), flush=True)
        continue
    kind, value, want = words[1], float(words[2]), int(words[3])
    if kind not in pubs:
        msg_type, topic = TOPICS[kind]
        pubs[kind] = node.create_publisher(msg_type, topic, QoSProfile(depth=10))
    pub = pubs[kind]
    deadline = time.monotonic() + 15.0
    while pub.get_subscription_count() < want and time.monotonic() < deadline:
        time.sleep(0.01)
    pub.publish(message(kind, value))
    print('sent', pub.get_subscription_count(), flush=True)
'''

#: The readers of each input that a default-QoS publisher matches (composed hand, index only).
TOPIC = {'setpoint': f'{NS}/index/force_setpoint', 'setpoints': f'{NS}/force_setpoints',
         'trajectory': f'{NS}/force_trajectory', 'voltage_squared': f'{NS}/thumb/voltage_squared',
         'estop': f'{NS}/estop'}
SKEW_S = 30.0


def faketime_env(env, clock_file):
    """``env`` with libfaketime preloaded, its offset read from ``clock_file`` once a second."""
    _, reload = libfaketime.get_reload_information()
    env = dict(env)
    env.update(reload, LD_LIBRARY_PATH=os.pathsep.join(
        p for p in (reload['LD_LIBRARY_PATH'], env.get('LD_LIBRARY_PATH')) if p))
    env.pop('FAKETIME_NO_CACHE', None)
    env.update({'FAKETIME_TIMESTAMP_FILE': str(clock_file), 'FAKETIME_CACHE_DURATION': '1',
                'DONT_FAKE_MONOTONIC': '1'})
    env.pop('FAKETIME', None)
    return env


class Publisher:
    """A publisher process, on the real clock or a libfaketime clock it reads from a file."""

    def __init__(self, hand, name, clock_file=None):
        env = hand.env if clock_file is None else faketime_env(hand.env, clock_file)
        self.hand = hand
        self.proc = subprocess.Popen([sys.executable, '-c', PUBLISHER, NS, name], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, cwd=str(REPO))
        self.proc.name = name
        assert self.line(60.0) == ['up']

    def line(self, timeout_s=20.0):
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        assert ready, f'{self.proc.name} did not answer'
        return self.proc.stdout.readline().split()

    def clock_offset_s(self):
        self.proc.stdin.write('clock\n')
        self.proc.stdin.flush()
        return float(self.line()[1]) - time.time()

    def send(self, kind, value):
        probe = SimpleNamespace(topic_name=TOPIC[kind], qos_profile=QoSProfile(depth=10))
        self.proc.stdin.write(f'pub {kind} {value} {self.hand.matching_readers(probe)}\n')
        self.proc.stdin.flush()
        assert self.line()[0] == 'sent'

    def close(self):
        self.proc.stdin.close()
        self.proc.terminate()
        self.proc.wait(10.0)


def set_clock(publisher, clock_file, offset_s):
    """Write the offset and wait until the publisher's clock shows it (libfaketime caches 1 s)."""
    clock_file.write_text(f'{offset_s:+.0f}\n')
    deadline = time.monotonic() + 10.0
    while abs(publisher.clock_offset_s() - offset_s) > 1.0:
        assert time.monotonic() < deadline, 'the faked clock did not change'
        time.sleep(0.2)


def shown(hand, kind, value):
    """Return a predicate: the command ``kind`` with ``value`` has taken effect."""
    if kind == 'estop':
        engaged = value > 0.0
        return lambda: ((hand.status['index'].mode == 'estop') == engaged
                        and hand.driver_diag('estop') == ('true' if engaged else 'false'))
    if kind == 'voltage_squared':
        applied = hand.applied['thumb']
        applied.clear()
        return lambda: any(abs(v - value) < 0.3 for v in applied)
    return lambda: targets(hand, 'index', value)


def command(hand, publisher, kind, value):
    check = shown(hand, kind, value)
    publisher.send(kind, value)
    assert hand.spin_until(check, 5.0), \
        f'{kind} = {value} from {publisher.proc.name} did not take effect\n{hand.logs()}'


# Each input with the values of its four commands: in step, from 30 s behind, from 30 s
# ahead, and after that clock's step back (distinct, so no case passes on its predecessor's).
CASES = {'setpoint': (0.06, 0.03, 0.07, 0.045), 'setpoints': (0.05, 0.035, 0.065, 0.04),
         'trajectory': (0.055, 0.04, 0.06, 0.05), 'voltage_squared': (2.0, 4.0, 6.0, 3.0)}


@pytest.fixture(scope='module')
def hand(tmp_path_factory):
    h = Hand('composed', tmp_path_factory.mktemp('clock_skew'))
    try:
        assert h.spin_until(lambda: 'index' in h.status and h.driver_diag('estop') is not None,
                            60.0), f'the hand did not come up\n{h.logs()}'
        yield h
    finally:
        h.close()


def test_commands_from_other_clocks_and_after_a_clock_step_take_effect(hand, tmp_path):
    clock_file = tmp_path / 'faketime'
    clock_file.write_text(f'{-SKEW_S:+.0f}\n')
    in_step = Publisher(hand, 'planner_in_step')
    skewed = Publisher(hand, 'planner_skewed', clock_file)
    try:
        assert abs(skewed.clock_offset_s() + SKEW_S) < 1.0
        for kind, (first, behind, _, _) in CASES.items():
            command(hand, in_step, kind, first)
            command(hand, skewed, kind, behind)
        command(hand, in_step, 'estop', 1.0)
        command(hand, skewed, 'estop', 0.0)
        set_clock(skewed, clock_file, +SKEW_S)
        for kind, (_, _, ahead, _) in CASES.items():
            command(hand, skewed, kind, ahead)
        command(hand, skewed, 'estop', 1.0)
        set_clock(skewed, clock_file, 0.0)
        command(hand, skewed, 'estop', 0.0)
        for kind, (_, _, _, stepped) in CASES.items():
            command(hand, skewed, kind, stepped)
    finally:
        in_step.close()
        skewed.close()
    # Every drop is on /diagnostics, and none was of a command: the copies only.
    assert hand.spin_until(lambda: int(hand.controller_diag('index', 'dropped_copy') or 0) > 0
                           and int(hand.driver_diag('dropped_copy') or 0) > 0, 5.0), \
        hand.diagnostics
    assert hand.controller_diag('index', 'dropped_older') == '0'
    assert hand.driver_diag('dropped_older') == '0'


def test_grasp_on_a_clock_30_s_ahead_settles_and_releases(hand, tmp_path):
    clock_file = tmp_path / 'faketime'
    clock_file.write_text(f'{SKEW_S:+.0f}\n')
    env = faketime_env(hand.env, clock_file)
    before = hand.status['index'].target_stamp_s
    grasp = subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.grasp', '--forces', 'index=0.05',
         '--ramp-s', '0.5', '--release', '--timeout-s', '20', '--namespace', NS],
        env=env, capture_output=True, text=True, timeout=120, cwd=str(REPO))
    assert grasp.returncode == 0, grasp.stdout + grasp.stderr
    # The release came from the skewed clock too, and the hand took it.
    assert hand.spin_until(lambda: targets(hand, 'index', 0.0), 5.0), hand.status['index']
    stamp = hand.status['index'].target_stamp_s
    assert stamp != before and stamp - time.time() > SKEW_S - 5.0
