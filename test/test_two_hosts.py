"""
The hand on one host, a planner on another: two network namespaces joined by a veth pair.

Each "host" is a network namespace with its own ``/dev/shm`` (so Fast DDS cannot take its
shared-memory path between them and every sample crosses the link), running with ROS's
default discovery: its multicast stays on the veth pair, nothing leaves the machine. The hand
(composed, simulated) runs in one, a planner (HandClient) and ``grasp`` in the other. Across
the link: setpoints, the e-stop, a trajectory and a grasp; then the link is cut for 5 s and
(``make test-two-hosts``, marked slow) for 30 s, past the participants' lease; after each heal
``force_states`` reach the planner within 3 s and a new command settles.

Needs root (``ip netns``); skips with the reason otherwise.
"""

import os
from pathlib import Path
import select
import subprocess
import sys
import time
import uuid

import pytest

from conftest import CONFIG, REPO
from tcp_muscle_control.bench.netns import default_discovery_env, Hosts, unavailable
from tcp_muscle_control.bench.procs import stop

pytestmark = pytest.mark.system

PLANNER = '''
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from tcp_muscle_control.client import HandClient
from tcp_muscle_control.control.trajectory import ramp_profile
rclpy.init()
node = rclpy.create_node('remote_planner')
hand = HandClient(node, namespace=sys.argv[1])
exe = hand.spin_executor()
states = []
# (sample stamp, arrival), both on the wall clock the two namespaces share
node.create_subscription(JointState, sys.argv[1] + '/force_states',
                         lambda m: states.append((m.header.stamp.sec
                                                  + m.header.stamp.nanosec * 1e-9,
                                                  time.time())), 10)

def spin_until(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        exe.spin_once(timeout_sec=0.05)
    return predicate()

def settled(result):
    return all(r.settled for r in result.values())

print('up', flush=True)
for line in sys.stdin:
    words = line.split()
    if words[0] == 'ready':
        ok = hand.wait_ready(['index'], timeout_s=60.0)
        print('ready', ok, hand.not_ready(['index']).replace(' ', '_') or '-', flush=True)
    elif words[0] == 'set':
        hand.set_forces({'index': float(words[1])})
        print('set', settled(hand.wait_settled(['index'], timeout_s=30.0)), flush=True)
    elif words[0] == 'follow':
        hand.follow(ramp_profile({'index': float(words[1])}, ramp_s=0.5))
        print('follow', settled(hand.wait_settled(['index'], timeout_s=30.0)), flush=True)
    elif words[0] == 'estop':
        engaged = words[1] == '1'
        hand.estop(engaged)
        ok = spin_until(lambda: 'index' in hand.status and
                        (hand.status['index'].mode == 'estop') == engaged, 10.0)
        print('estop', ok, flush=True)
    elif words[0] == 'states':
        # From the heal (wall time) until a force_states sample taken after it arrives, s.
        since = float(words[2])
        fresh = lambda: [arrived for stamp, arrived in states if stamp > since]
        ok = bool(spin_until(fresh, float(words[1])))
        print('states', ok, (fresh()[0] - since) if ok else -1.0,
              *(f'{stamp - since:.3f}@{arrived - since:.3f}' for stamp, arrived in states[-3:]),
              flush=True)
'''


@pytest.fixture(scope='module')
def hosts(tmp_path_factory):
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    h = Hosts()
    reason = h.setup()
    if reason:
        pytest.skip(f'network namespaces not available here: {reason}')
    directory = tmp_path_factory.mktemp('two_hosts')
    # Inside the namespaces: ROS's default discovery; the veth pair is all they can reach.
    env = default_discovery_env(os.environ)
    env.update({'PYTHONUNBUFFERED': '1', 'RCUTILS_LOGGING_BUFFERED_STREAM': '0'})
    h.env = env
    h.log = open(directory / 'hand.log', 'w+b')
    h.hand = subprocess.Popen(
        h.command(h.a, sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--sim-bus',
                  f'two_hosts_{uuid.uuid4().hex[:6]}', '--fingers', 'index', '--params-file',
                  str(CONFIG)), env=env, stdout=h.log, stderr=subprocess.STDOUT, cwd=str(REPO))
    h.planner = subprocess.Popen(h.command(h.b, sys.executable, '-c', PLANNER, '/hand'),
                                 env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.DEVNULL, text=True, cwd=str(REPO))
    try:
        yield h
    finally:
        for proc in (h.planner, h.hand):
            stop(proc)
        h.log.close()
        h.teardown()


def hand_log(hosts):
    return Path(hosts.log.name).read_text(errors='replace')[-3000:]


def ask(hosts, line, timeout_s=70.0):
    """Send ``line`` to the planner (None: send nothing) and return its answer's words."""
    if line is not None:
        hosts.planner.stdin.write(line + '\n')
        hosts.planner.stdin.flush()
    ready, _, _ = select.select([hosts.planner.stdout], [], [], timeout_s)
    assert ready, f'the planner did not answer {line!r}\n{hand_log(hosts)}'
    words = hosts.planner.stdout.readline().split()
    assert words, f'the planner ended at {line!r}\n{hand_log(hosts)}'
    return words


def cut_and_heal(hosts, cut_s, value):
    """Cut the link for ``cut_s``; after the heal force_states come within 3 s, commands apply."""
    hosts.link(False)
    time.sleep(cut_s)   # the cut itself: what the test is about, not a wait for a result
    hosts.link(True)
    words = ask(hosts, f'states 10 {time.time()}')
    assert words[1] == 'True', \
        f'no force_states after a {cut_s:g} s cut (last: {words[3:]})\n{hand_log(hosts)}'
    print(f'{cut_s:g} s cut: force_states again {float(words[2]):.2f} s after the heal')
    assert float(words[2]) <= 3.0
    assert ask(hosts, f'set {value}') == ['set', 'True'], hand_log(hosts)


def test_a_planner_on_another_host_commands_the_hand_through_a_link_cut(hosts):
    assert ask(hosts, None, 60.0) == ['up']
    words = ask(hosts, 'ready')
    assert words[1] == 'True', f'not ready across the link: {words}\n{hand_log(hosts)}'
    assert ask(hosts, 'set 0.05') == ['set', 'True']
    assert ask(hosts, 'estop 1') == ['estop', 'True']
    assert ask(hosts, 'estop 0') == ['estop', 'True']
    assert ask(hosts, 'follow 0.06') == ['follow', 'True']
    grasp = subprocess.run(hosts.command(
        hosts.b, sys.executable, '-m', 'tcp_muscle_control.tools.grasp', '--forces',
        'index=0.045', '--ramp-s', '0.5', '--timeout-s', '30'), env=hosts.env,
        capture_output=True, text=True, timeout=120, cwd=str(REPO))
    assert grasp.returncode == 0, grasp.stdout + grasp.stderr
    cut_and_heal(hosts, 5.0, 0.055)


@pytest.mark.slow
def test_the_hand_and_its_planner_find_each_other_after_a_30_s_cut(hosts):
    # Past the participants' 10 s lease: both sides drop the other, and rediscover it.
    # make test-two-hosts (30 s of waiting; the 5 s cut above is in make test).
    cut_and_heal(hosts, 30.0, 0.05)
