"""
record and replay over DDS, as separate processes.

replay plays a recorded bag of test/data into the graph; record (another process) records
it next to a running force_controller, whose parameters it must snapshot; the test process
subscribes to what replay publishes.
"""

import importlib.util
from pathlib import Path
import signal
import subprocess
import sys
import time

from bag_readers import read_bag
from geometry_msgs.msg import WrenchStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from std_msgs.msg import Float64

from conftest import spin_until
from tcp_muscle_control.bag.convert import event_changes, SNAPSHOT_KEY
from tcp_muscle_control.bag.storage import BagReader, read_metadata
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.system

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
SOURCE = DATA / 'pi'
FORCE = '/hand/index/force'
SETPOINT = '/hand/index/force_setpoint'


def _wait_exit(proc, timeout_s):
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    return proc.poll()


def _recorded(path, topic):
    with BagReader(path) as bag:
        return [m for _, m in bag.decoded({topic})]


def _wait_for_text(processes, proc, text, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in processes.output(proc):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _spawn(processes, module, *args, name):
    """Run ``python -m module args``; the process group shows its log and stops it."""
    log = open(processes.log_dir / f'{name}.log', 'w+b')
    proc = subprocess.Popen([sys.executable, '-m', module, *map(str, args)],
                            env=processes.env, cwd=str(REPO), stdout=log,
                            stderr=subprocess.STDOUT)
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


def _cli(processes, tool, *args, name):
    return _spawn(processes, f'tcp_muscle_control.tools.{tool}', *args, name=name)


@pytest.mark.parametrize('storage,sig', [('mcap', signal.SIGINT),
                                         ('sqlite3', signal.SIGTERM)])
def test_record_replayed_run_and_controller_parameters(processes, tmp_path, storage, sig):
    # A second params file, as users override one node's section.
    override = tmp_path / 'fp.yaml'
    override.write_text('/hand/middle/force_controller:\n  ros__parameters:\n'
                        '    controller: fp\n')
    controller = processes.start('tcp_muscle_control.nodes.force_controller', '-r',
                                 '__ns:=/hand/middle', '--params-file', str(CONFIG),
                                 '--params-file', str(override), name='controller')
    assert _wait_for_text(processes, controller, 'controller fp')
    bag = tmp_path / 'rec'
    recorder = _cli(processes, 'record', '-o', bag, '-s', storage, '--fingers', 'index',
                    'middle', '--param-timeout', '15', name='record')
    assert _wait_for_text(processes, recorder, 'recording')
    replay = _cli(processes, 'replay', SOURCE, '--rate', '4', '--topics', FORCE, SETPOINT,
                  '--delay', '3.0', name='replay')
    assert _wait_exit(replay, 30) == 0, processes.output(replay)
    time.sleep(0.5)
    recorder.send_signal(sig)
    assert _wait_exit(recorder, 15) == 0
    output = processes.output(recorder)
    assert 'Traceback' not in output, output
    meta = read_metadata(bag)
    assert meta['storage_identifier'] == storage and meta['version'] == 9
    sent = _recorded(SOURCE, FORCE)
    got = _recorded(bag, FORCE)
    # Sensor data is best effort: samples published before the recorder matched the
    # replayer (or dropped under load) are lost. What arrived are source samples, identified
    # by their stamps, unchanged and in the source's order.
    assert len(got) >= len(sent) // 2
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m.wrench.force.z for m in sent}
    order = {key: i for i, key in enumerate(by_stamp)}
    got_keys = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in got]
    assert all(key in by_stamp for key in got_keys)
    assert [m.wrench.force.z for m in got] == [by_stamp[key] for key in got_keys]
    positions = [order[key] for key in got_keys]
    assert positions == sorted(positions) and len(set(positions)) == len(positions)
    assert [m.data for m in _recorded(bag, SETPOINT)] == [
        m.data for m in _recorded(SOURCE, SETPOINT)]
    # The parameter snapshot: the running controller's values, first in the bag.
    events = [event_changes(m) for m in _recorded(bag, '/parameter_events')]
    snap = {node: values for node, values, _ in events}
    middle = snap['/hand/middle/force_controller']
    assert middle['controller'] == 'fp' and middle['finger'] == 'middle'
    assert middle['tsk.kp'] == ParamFile(CONFIG).node_params(
        '/hand/middle/force_controller')['tsk.kp']
    with BagReader(bag) as reader:
        first = next(reader.messages())
        assert first.topic == '/parameter_events'
        params_yaml = reader.custom_data[SNAPSHOT_KEY]
    path = tmp_path / 'snap.yaml'
    path.write_text(params_yaml)
    assert ParamFile(path).node_params('/hand/middle/force_controller')['controller'] == 'fp'
    # An independent reader decodes every message: the counts the bag's metadata states.
    counts, decoded = read_bag(bag, storage)
    stated = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {t: n for t, n in stated.items() if n}
    assert [m.wrench.force.z for m in decoded[FORCE]] == [m.wrench.force.z for m in got]
    assert [m.data for m in decoded[SETPOINT]] == [m.data for m in _recorded(bag, SETPOINT)]
    # force_status is recorded by default (the controller publishes it).
    assert counts.get('/hand/force_status', 0) >= 1


def test_record_for_a_duration_without_controllers(processes, tmp_path):
    bag = tmp_path / 'short'
    proc = subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.record', '-o', str(bag),
         '--duration', '1.5', '--param-timeout', '0.5'],
        env=processes.env, cwd=str(REPO), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert 'no parameters from' in proc.stderr
    assert read_metadata(bag)['message_count'] == 0
    again = subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.record', '-o', str(bag),
         '--duration', '0.5'], env=processes.env, cwd=str(REPO), capture_output=True,
        text=True, timeout=60)
    assert again.returncode == 1 and 'exists' in again.stderr


def test_replay_remaps_selects_and_loops(rclpy_context, processes):
    node = rclpy.create_node('replay_probe', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    forces, commands = [], []
    node.create_subscription(WrenchStamped, '/probe/force',
                             lambda m: forces.append(m.wrench.force.z),
                             qos_profile_sensor_data)
    node.create_subscription(Float64, '/hand/index/voltage_squared',
                             lambda m: commands.append(m.data), 10)
    sent = [m.wrench.force.z for m in _recorded(SOURCE, FORCE)]
    replay = _cli(processes, 'replay', SOURCE, '--rate', '8', '--loop', '--topics', FORCE,
                  '--remap', f'{FORCE}:=/probe/force', '--delay', '1.0', name='replay')
    try:
        # More than one pass: the loop starts over.
        assert spin_until(executor, lambda: len(forces) > len(sent) + 5, timeout_s=30.0)
    finally:
        replay.send_signal(signal.SIGINT)
        assert _wait_exit(replay, 10) is not None
        node.destroy_node()
        executor.shutdown()
    assert commands == []
    # In the recorded order, pass after pass. The topic is best effort (as recorded): a
    # sample can be lost, before the subscription is matched or in a busy moment, so the
    # samples received are checked as a subsequence of the loop, not as a copy of it.
    assert _in_order_within(forces, sent * (len(forces) // len(sent) + 2))


def _in_order_within(got, sequence):
    """Return True if ``got`` is ``sequence`` with some items left out."""
    remaining = iter(sequence)
    return all(any(item == candidate for candidate in remaining) for item in got)


def test_record_the_running_hand_then_regress_it(processes, rclpy_context, tmp_path):
    """The whole chain: the simulated hand, record (CLI), offline regress (CLI) on its bag."""
    bus = f'bagtest_{processes.env["ROS_DOMAIN_ID"]}_{tmp_path.name}'
    hand = _spawn(processes, 'tcp_muscle_control.nodes.hand', '--params-file', CONFIG,
                  '--sim-bus', bus, name='hand')
    node = rclpy.create_node('hand_driver', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    samples = {f: [] for f in ('index', 'ring')}
    commands = []
    for finger in samples:
        node.create_subscription(WrenchStamped, f'/hand/{finger}/force',
                                 lambda m, f=finger: samples[f].append(time.monotonic()),
                                 qos_profile_sensor_data)
    node.create_subscription(Float64, '/hand/index/voltage_squared',
                             lambda m: commands.append(m.data), 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {f: node.create_publisher(Float64, f'/hand/{f}/force_setpoint', latched)
            for f in samples}
    bag = tmp_path / 'hand_run'
    try:
        assert spin_until(executor, lambda: len(commands) > 5, timeout_s=40.0), \
            processes.output(hand)
        recorder = _cli(processes, 'record', '-o', bag, '--param-timeout', '10',
                        name='record')
        assert _wait_for_text(processes, recorder, 'recording')
        spin_until(executor, lambda: False, timeout_s=2.0)
        # Setpoints half a period after a sample: no recorded input races a sample.
        for finger, value in (('index', 0.06), ('ring', 0.05)):
            count = len(samples[finger])
            spin_until(executor, lambda: len(samples[finger]) > count, timeout_s=5.0)
            spin_until(executor, lambda: False, timeout_s=0.1)
            pubs[finger].publish(Float64(data=value))
        spin_until(executor, lambda: False, timeout_s=5.0)
        recorder.send_signal(signal.SIGINT)
        assert _wait_exit(recorder, 15) == 0
    finally:
        node.destroy_node()
        executor.shutdown()
        SimBus.unlink(bus)
    with BagReader(bag) as reader:
        names = set(reader.topics)
        nodes = {m.node for _, m in reader.decoded({'/parameter_events'})}
    assert {'/hand/index/applied_voltage_squared', '/diagnostics',
            '/hand/thumb/force'} <= names
    assert {f'/hand/{f}/force_controller' for f in
            ('thumb', 'index', 'middle', 'ring', 'little')} <= nodes
    proc = subprocess.run([sys.executable, '-m', 'tcp_muscle_control.tools.regress', str(bag)],
                          cwd=str(REPO), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for finger in ('thumb', 'index', 'middle', 'ring', 'little'):
        assert f'{finger:7s} ok' in proc.stdout
    changed = subprocess.run([sys.executable, '-m', 'tcp_muscle_control.tools.regress',
                              str(bag), '--set', 'ring:tsk.ki=90.0'], cwd=str(REPO),
                             capture_output=True, text=True, timeout=120)
    assert changed.returncode == 1
    assert 'ring: first divergence' in changed.stdout


def test_replay_of_a_robot_bag_publishes_the_hand_and_says_what_it_skipped(
        rclpy_context, processes, tmp_path):
    from robot_bags import GRIPPER_TOPIC, GRIPPER_TYPE, TF_TYPE, write_robot_bag
    bag = tmp_path / 'robot'
    write_robot_bag(SOURCE, bag, 'mcap')
    node = rclpy.create_node('robot_replay_probe', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    forces, old = [], []
    node.create_subscription(WrenchStamped, '/left_hand/index/force',
                             lambda m: forces.append(m.wrench.force.z),
                             qos_profile_sensor_data)
    node.create_subscription(WrenchStamped, FORCE, lambda m: old.append(m),
                             qos_profile_sensor_data)
    # Into another hand's namespace, as a second hand's controllers would take it.
    replay = _cli(processes, 'replay', bag, '--rate', '4', '--delay', '2.0', '--namespace',
                  '/left_hand', name='replay')
    try:
        assert spin_until(executor, lambda: replay.poll() is not None, timeout_s=40.0)
        spin_until(executor, lambda: False, timeout_s=0.3)
    finally:
        node.destroy_node()
        executor.shutdown()
    output = processes.output(replay)
    assert replay.returncode == 0, output
    assert 'Traceback' not in output
    assert f'skipped {GRIPPER_TOPIC} ({GRIPPER_TYPE}): cannot publish it' in output
    tf_installed = importlib.util.find_spec('tf2_msgs') is not None
    assert (f'skipped /tf ({TF_TYPE})' in output) != tf_installed
    sent = [m.wrench.force.z for m in _recorded(SOURCE, FORCE)]
    # Best effort: most samples arrive, each one a recorded value, none under /hand.
    assert len(forces) >= len(sent) // 2 and set(forces) <= set(sent)
    assert old == []


def test_record_a_namespaced_hand_and_other_topics(processes, rclpy_context, tmp_path):
    bag = tmp_path / 'left'
    recorder = _cli(processes, 'record', '-o', bag, '--namespace', 'left_hand',
                    '--fingers', 'index', '--param-timeout', '0.5', '--duration', '30',
                    '--topic', '/acme/gripper:acme_msgs/msg/GripperState',
                    '--topic', '/robot/speed:std_msgs/msg/Float64', name='record')
    node = rclpy.create_node('namespaced_source', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    setpoint = node.create_publisher(Float64, '/left_hand/index/force_setpoint', latched)
    speed = node.create_publisher(Float64, '/robot/speed', 10)
    try:
        assert _wait_for_text(processes, recorder, 'recording')
        setpoint.publish(Float64(data=0.07))
        # Volatile: once the recorder has matched, what is published reaches it.
        assert spin_until(executor, lambda: speed.get_subscription_count() > 0,
                          timeout_s=20.0)
        for k in range(20):
            speed.publish(Float64(data=float(k)))
            spin_until(executor, lambda: False, timeout_s=0.05)
        spin_until(executor, lambda: False, timeout_s=1.0)
        recorder.send_signal(signal.SIGINT)
        assert _wait_exit(recorder, 15) == 0
    finally:
        node.destroy_node()
        executor.shutdown()
    output = processes.output(recorder)
    assert 'Traceback' not in output, output
    assert ('not recording /acme/gripper (acme_msgs/msg/GripperState): message type '
            'acme_msgs/msg/GripperState is not installed') in output
    assert 'no parameters from /left_hand/index/force_controller' in output
    assert [m.data for m in _recorded(bag, '/left_hand/index/force_setpoint')] == [0.07]
    speeds = [m.data for m in _recorded(bag, '/robot/speed')]
    assert speeds and speeds == sorted(speeds) and set(speeds) <= set(map(float, range(20)))
    with BagReader(bag) as reader:
        assert '/acme/gripper' not in reader.topics
