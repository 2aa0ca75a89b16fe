"""
record and replay over DDS, as separate processes.

replay plays a recorded bag of test/data into the graph; record (another process) records
it next to a running force_controller, whose parameters it must snapshot; the test process
subscribes to what replay publishes.
"""

import importlib.util
from pathlib import Path
import resource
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
from robot_bags import write_split_bag
from std_msgs.msg import Float64

from conftest import spin_until, wait_until
from tcp_muscle_control.bag.convert import event_changes, SNAPSHOT_KEY
from tcp_muscle_control.bag.storage import BagError, BagReader, read_metadata
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.system

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
PAPER_CONFIG = REPO / 'config' / 'paper_table6.yaml'
SOURCE = DATA / 'pi'
FORCE = '/hand/index/force'
SETPOINT = '/hand/index/force_setpoint'


def _wait_exit(proc, timeout_s):
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    return proc.poll()


def _checkpoint_count(bag, topic):
    """The count of ``topic`` in the metadata a running recorder checkpoints (0: none yet)."""
    try:
        return {t['topic_metadata']['name']: t['message_count']
                for t in read_metadata(bag)['topics_with_message_count']}.get(topic, 0)
    except (BagError, KeyError, TypeError):
        return 0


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


def _spawn(processes, module, *args, name, max_file_bytes=None):
    """
    Run ``python -m module args``; the process group shows its log and stops it.

    :param max_file_bytes: a file size limit for the process (``ulimit -f``): a full disk.
    """
    log = open(processes.log_dir / f'{name}.log', 'w+b')

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_file_bytes, max_file_bytes))

    proc = subprocess.Popen([sys.executable, '-m', module, *map(str, args)],
                            env=processes.env, cwd=str(REPO), stdout=log,
                            stderr=subprocess.STDOUT,
                            preexec_fn=limit if max_file_bytes else None)
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


def _cli(processes, tool, *args, name, max_file_bytes=None):
    return _spawn(processes, f'tcp_muscle_control.tools.{tool}', *args, name=name,
                  max_file_bytes=max_file_bytes)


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
    # Every setpoint (reliable) is in the recorder's last checkpoint before it is stopped.
    setpoints = len(_recorded(SOURCE, SETPOINT))
    assert wait_until(lambda: _checkpoint_count(bag, SETPOINT) >= setpoints, 20.0, 0.1), \
        processes.output(recorder)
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


def test_replay_remaps_selects_and_loops(rclpy_context, processes, tmp_path):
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
    # The fixture split into 2 s files, as record --max-bag-duration writes: played as one.
    split = tmp_path / 'split'
    assert len(write_split_bag(SOURCE, split, 2.0)) >= 4
    replay = _cli(processes, 'replay', split, '--rate', '8', '--loop', '--topics', FORCE,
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
    # The paper's controllers: the MPC's moves also depend on when the driver's reports
    # arrived (the actuation delay), which a bag does not carry to the sample (doc/bags.md).
    hand = _spawn(processes, 'tcp_muscle_control.nodes.hand', '--params-file', CONFIG,
                  '--sim-bus', bus, '--ros-args', '--params-file', PAPER_CONFIG, name='hand')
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
        # Split into 3 s files, as a long run on the robot is: regress reads them as one.
        recorder = _cli(processes, 'record', '-o', bag, '--param-timeout', '10',
                        '--max-bag-duration', '3', name='record')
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
        assert not reader.not_closed and len(reader.files) >= 2
        assert [f.name for f in reader.files] == read_metadata(bag)['relative_file_paths']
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


def _kill_after_a_checkpoint(recorder, bag, timeout_s=30.0):
    """
    SIGKILL ``recorder`` just after a checkpoint that shows it current; return (ns, metadata).

    Current: the checkpoint's last message was received less than 0.3 s before it was seen,
    so the recorder is not held up by the machine at the kill and what the bag lacks after
    it is what the recorder lost.
    """
    meta_path = bag / 'metadata.yaml'
    seen = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and recorder.poll() is None:
        try:
            mtime = meta_path.stat().st_mtime_ns
        except FileNotFoundError:
            mtime = None
        if mtime is not None and mtime != seen:
            seen = mtime
            meta = read_metadata(bag)
            end_ns = meta['starting_time']['nanoseconds_since_epoch'] + \
                meta['duration']['nanoseconds']
            if meta['message_count'] > 20 and time.time_ns() - end_ns < 0.3e9:
                kill_ns = time.time_ns()
                recorder.send_signal(signal.SIGKILL)
                recorder.wait(10)
                return kill_ns, meta
        time.sleep(0.02)
    raise AssertionError('the recorder showed no current checkpoint')


def _count_stream_messages(path):
    """Count the messages mcap's own stream reader decodes, up to a torn end."""
    from mcap.exceptions import McapError
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    import struct
    seen = 0
    for file in sorted(Path(path).glob('*.mcap')):
        with open(file, 'rb') as stream:
            try:
                for record in StreamReader(stream).records:
                    seen += isinstance(record, Message)
            except (McapError, struct.error, EOFError):
                pass
    return seen


#: A file size limit each storage reaches within seconds of the looped fixture (sqlite3's
#: write-ahead log starts at its 7 schema pages).
FULL_AT = {'mcap': 6000, 'sqlite3': 120000}


def test_killed_and_full_disk_recorders_lose_at_most_a_second_and_every_tool_opens_the_bags(
        processes, tmp_path, capsys):
    """
    Four recorders of one replayed stream: SIGKILLed, and stopped by a full disk, each storage.

    The killed ones lose at most a second (the checkpoint period is 0.5 s); a full disk
    stops ``record`` with exit 1. Every bag opens with every tool, a line says it was not
    closed, an independent reader decodes it (mcap's stream reader, plain sqlite3), and
    ``reindex`` makes it whole for seeking readers.
    """
    from rosbags.rosbag2 import Reader
    _cli(processes, 'replay', SOURCE, '--rate', '4', '--loop', '--delay', '1.0', name='replay')
    common = ['--fingers', 'index', '--no-diagnostics', '--param-timeout', '0.5']
    bags, recorders = {}, {}
    for storage in ('mcap', 'sqlite3'):
        for kind in ('killed', 'full'):
            bags[kind, storage] = tmp_path / f'{kind}_{storage}'
            recorders[kind, storage] = _cli(
                processes, 'record', '-o', bags[kind, storage], '-s', storage, *common,
                name=f'record_{kind}_{storage}',
                max_file_bytes=FULL_AT[storage] if kind == 'full' else None)
    held = {}
    for storage in ('mcap', 'sqlite3'):
        bag = bags['killed', storage]
        assert _wait_for_text(processes, recorders['killed', storage], 'recording')
        kill_ns, checkpoint = _kill_after_a_checkpoint(recorders['killed', storage], bag)
        with BagReader(bag, warn=False) as reader:
            assert reader.not_closed
            held[storage], last_ns = reader.message_count, reader.end_ns - 1
            counts = {name: t.count for name, t in reader.topics.items() if t.count}
        lost_s = (kill_ns - last_ns) * 1e-9
        print(f'{storage}: {held[storage]} messages held, the last {lost_s:.3f} s before the '
              'kill lost')
        assert held[storage] >= checkpoint['message_count'] and lost_s <= 1.0
        # An independent reader of the bag as it was left.
        if storage == 'mcap':
            assert _count_stream_messages(bag) == held[storage]
        else:
            assert read_bag(bag, storage)[0] == counts
    for storage in ('mcap', 'sqlite3'):
        proc = recorders['full', storage]
        assert _wait_exit(proc, 60) == 1
        output = processes.output(proc)
        assert 'Traceback' not in output, output
        assert 'record: ' in output and 'cannot write' in output and 'recording stopped' in \
            output
        with BagReader(bags['full', storage], warn=False) as reader:
            assert reader.not_closed and reader.message_count > 0
            decoded = list(reader.decoded())
            forces = [m.wrench.force.z for item, m in decoded if item.topic == FORCE]
        assert len(decoded) == reader.message_count
        assert set(forces) <= {m.wrench.force.z for m in _recorded(SOURCE, FORCE)}
    # Every tool opens them, with what they hold and a line that says so: regress all four
    # (one process; against a params file, as the replayed stream's parameter events came
    # before the recorders), the other tools one (they read bags the same way).
    killed = bags['killed', 'mcap']
    runs = {'regress': _cli(processes, 'regress', *bags.values(), '--params-file', CONFIG,
                            name='regress_all'),
            'replay': _cli(processes, 'replay', killed, '--rate', '20', '--topics', FORCE,
                           '--delay', '0', name='replay_killed')}
    from tcp_muscle_control.tools import bag_info, identify
    capsys.readouterr()
    assert identify.main([str(killed), '--finger', 'index']) in (0, 1, 3)
    assert bag_info.main(['bag_info', str(killed)]) == bag_info.EXIT_NOT_CLOSED
    captured = capsys.readouterr()
    assert 'was not closed' in captured.err and f'reindex {killed}' in captured.err
    assert 'Closed:            no' in captured.out and f'reindex {killed}' in captured.out
    for tool, proc in runs.items():
        code = _wait_exit(proc, 60)
        output = processes.output(proc)
        assert code in {'replay': (0,), 'regress': (0, 1)}[tool], output
        assert 'Traceback' not in output, output
        for bag in bags.values() if tool == 'regress' else [killed]:
            assert f'{bag} was not closed' in output and f'reindex {bag}' in output
    from tcp_muscle_control.tools import reindex
    for (kind, storage), bag in bags.items():
        assert reindex.main(['reindex', str(bag)]) == 0
        with Reader(bag) as raw:     # rosbags seeks through the MCAP summary now
            if kind == 'killed':
                assert raw.message_count == held[storage]
        with BagReader(bag) as reader:
            assert not reader.not_closed
        stated = {t['topic_metadata']['name']: t['message_count']
                  for t in read_metadata(bag)['topics_with_message_count']
                  if t['message_count']}
        assert read_bag(bag, storage)[0] == stated
