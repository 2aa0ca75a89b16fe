"""
The dac_driver node as a separate process over real DDS (localhost), on the sim backend.

Every check reads the voltage the emulated TLV5628 put on the sim bus, so the driver's real
framing and the emulator's decoding are in the loop. Expected values are computed from the
same params file through the pure quantiser.
"""

import math
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool

from conftest import CONFIG, REPO, spin_until, wait_until
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.nodes.dac_driver_entry import ZEROED_TEXT
from tcp_muscle_control.params.dac import load_dac_config
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.system

# The dac_driver executable: its chip at 0 V before rclpy, then the node.
MODULE = 'tcp_muscle_control.nodes.dac_driver_entry'
COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STALE_V = 1.0
OWN_NODES = ('dac_driver_test', 'dac_driver', 'v2_publisher')

# A stand-in controller: publishes a fixed V**2 at 10 Hz until it is killed.
PUBLISHER = (
    'import sys\n'
    'import rclpy\n'
    'from std_msgs.msg import Float64\n'
    'rclpy.init()\n'
    "node = rclpy.create_node('v2_publisher')\n"
    'pub = node.create_publisher(Float64, sys.argv[1], 10)\n'
    'value = float(sys.argv[2])\n'
    'node.create_timer(0.1, lambda: pub.publish(Float64(data=value)))\n'
    'rclpy.spin(node)\n'
)


@pytest.fixture
def bus(domain_id):
    with SimBus.for_test(f'dac{domain_id}') as handle:
        # As if an earlier run had left every channel driven: the driver must zero them.
        for channel in range(CHANNELS):
            handle.set_dac_voltage(channel, STALE_V)
        yield handle


@pytest.fixture
def ros(rclpy_context):
    node = rclpy.create_node('dac_driver_test', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


@pytest.fixture(scope='module')
def config():
    return load_dac_config(CONFIG)


def start_driver(processes, bus, *params, env=None):
    """Start the driver with the hand's params file plus a second one with ``params``."""
    # A node's own section beats `-p`, so test settings go in a later file of their own.
    lines = ['/hand/dac_driver:', '  ros__parameters:', f'    sim_bus: {bus.name}']
    for p in params:
        name, value = p.split(':=')
        parts = name.split('.')
        lines += [f'    {"  " * i}{part}:' for i, part in enumerate(parts[:-1])]
        lines.append(f'    {"  " * (len(parts) - 1)}{parts[-1]}: {value}')
    extra = processes.log_dir / 'dac_test_params.yaml'
    extra.write_text('\n'.join(lines) + '\n')
    return processes.start(MODULE, '--params-file', str(CONFIG), '--params-file', str(extra),
                           name='dac_driver', env=env)


def muscle_v(config, bus, finger):
    return config.muscle_volts(finger, bus.dac_voltage(config.fingers[finger].channel))


def wait_for(predicate, timeout_s=15.0, executor=None):
    if executor is not None:
        return spin_until(executor, predicate, timeout_s)
    return wait_until(predicate, timeout_s, 0.02)


def all_zero(bus):
    return all(v == 0.0 for v in bus.dac_voltages())


class Probe:
    """Publishers for commands, subscribers for applied V**2 and diagnostics."""

    def __init__(self, node, fingers=('index',)):
        self.node = node
        self.cmd = {f: node.create_publisher(Float64, f'/hand/{f}/voltage_squared',
                                             COMMAND_QOS) for f in fingers}
        self.applied = {f: [] for f in fingers}
        for f in fingers:
            node.create_subscription(Float64, f'/hand/{f}/applied_voltage_squared',
                                     lambda m, f=f: self.applied[f].append(m.data),
                                     COMMAND_QOS)
        self.diagnostics = []
        node.create_subscription(DiagnosticArray, '/diagnostics',
                                 self.diagnostics.append, 10)

    def saw(self, finger, voltage_squared):
        return any(abs(v - voltage_squared) < 1e-9 for v in self.applied[finger])

    def connected(self):
        # Both directions: the driver hears the commands and the probe hears what it applied.
        return (all(p.get_subscription_count() > 0 for p in self.cmd.values())
                and all(self.node.count_publishers(f'/hand/{f}/applied_voltage_squared') > 0
                        for f in self.cmd))

    def status(self, name):
        for msg in reversed(self.diagnostics):
            for st in msg.status:
                if st.name == name:
                    return st
        return None


def command_until_applied(probe, executor, finger, u_v2, expected_v2, timeout_s=15.0):
    """
    Publish ``u_v2`` until the driver reports ``expected_v2`` applied; return whether it did.

    Discovery can count the driver's publisher before it has matched the probe's reader, and
    the applied topic is volatile: a first report can be lost. The same command applied again
    gives the same code, so republishing changes nothing on the chip.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        probe.cmd[finger].publish(Float64(data=u_v2))
        if spin_until(executor, lambda: probe.saw(finger, expected_v2), 0.5):
            return True
    return False


def values_of(status):
    return {kv.key: kv.value for kv in status.values}


def start_and_connect(processes, bus, ros, fingers=('index',), *params):
    node, executor = ros
    proc = start_driver(processes, bus, *params)
    probe = Probe(node, fingers)
    assert wait_for(lambda: all_zero(bus)), processes.output(proc)
    assert wait_for(probe.connected, executor=executor), processes.output(proc)
    # Domain ids are drawn at random; another run's hand on this domain would drive this
    # driver's channels too, and no assertion below could be trusted.
    foreign = sorted(f'{ns.rstrip("/")}/{name}'
                     for name, ns in node.get_node_names_and_namespaces()
                     if name not in OWN_NODES)
    if foreign:
        pytest.skip(f'ROS domain shared with another run: {", ".join(foreign)}')
    return proc, probe


def test_first_word_before_rclpy_is_imported_then_the_node_runs(
        processes, bus, ros, config, ros_env):
    node, executor = ros
    # -X importtime: each import's line goes to stderr as it completes, in one stream with
    # the first stage's line, which it prints once the zeros are on the bus.
    env = dict(ros_env, PYTHONPROFILEIMPORTTIME='1')
    before = [bus.dac_writes(c) for c in range(CHANNELS)]
    proc = start_driver(processes, bus, env=env)
    probe = Probe(node)
    assert wait_for(probe.connected, executor=executor), processes.output(proc)
    lines = processes.output(proc).splitlines()
    zeroed = [i for i, line in enumerate(lines) if ZEROED_TEXT in line]
    rclpy_done = [i for i, line in enumerate(lines)
                  if line.startswith('import time:') and line.split('|')[-1].strip() == 'rclpy']
    assert zeroed and rclpy_done, '\n'.join(lines[-40:])
    assert zeroed[0] < rclpy_done[0]
    # The first stage's module did not pull rclpy in: no ROS import before its line.
    assert not any(line.split('|')[-1].strip().split('.')[0] in ('rclpy', 'rcl_interfaces')
                   for line in lines[:zeroed[0]] if line.startswith('import time:'))
    assert all(bus.dac_writes(c) > before[c] for c in range(CHANNELS))
    assert all_zero(bus)
    # The node then runs on the chip the first stage opened: commands reach it.
    out = config.fingers['index'].output
    expected = out.quantise(9.0, config.fingers['index'].ceiling_v)
    assert command_until_applied(probe, executor, 'index', 9.0, expected.voltage_squared)
    assert muscle_v(config, bus, 'index') == pytest.approx(expected.volts)
    text = processes.output(proc)
    assert 'output guardian armed' in text and 'other parameter values' not in text
    assert processes.stop(proc) == 0
    assert all_zero(bus)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_zero_at_start_command_applied_and_zero_at_exit(processes, bus, ros, config, sig):
    node, executor = ros
    before = [bus.dac_writes(c) for c in range(CHANNELS)]
    proc, probe = start_and_connect(processes, bus, ros, ('index', 'little'))
    # Start-up wrote code 0 to every channel, the unused three included.
    assert all(bus.dac_writes(c) > before[c] for c in range(CHANNELS))

    u = 12.3
    out = config.fingers['index'].output
    expected = out.quantise(u, config.fingers['index'].ceiling_v)
    assert command_until_applied(probe, executor, 'index', u, expected.voltage_squared)
    assert muscle_v(config, bus, 'index') == pytest.approx(expected.volts)
    # Within half a code step of the request.
    assert abs(muscle_v(config, bus, 'index') - math.sqrt(u)) <= out.muscle_volts(1) / 2

    # Far above the ceiling: capped there, whatever was asked.
    ceiling = config.fingers['little'].ceiling_v
    top = config.fingers['little'].output.quantise(1000.0, ceiling)
    assert top.clamped and top.volts <= ceiling
    assert command_until_applied(probe, executor, 'little', 1000.0, top.voltage_squared)
    assert muscle_v(config, bus, 'little') == pytest.approx(top.volts)
    assert not all_zero(bus)

    assert processes.stop(proc, sig) == 0, processes.output(proc)
    assert all_zero(bus), bus.dac_voltages()
    assert 'channels at code 0; exiting' in processes.output(proc)


def test_watchdog_zeroes_after_the_publisher_is_sigkilled(processes, bus, ros, config,
                                                          ros_env, tmp_path):
    node, executor = ros
    proc, probe = start_and_connect(processes, bus, ros, ('ring',), 'command_timeout_s:=0.5')
    log = open(tmp_path / 'v2_publisher.log', 'w+b')
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER, '/hand/ring/voltage_squared',
                            '16.0'], env=ros_env, cwd=str(REPO), stdout=log,
                           stderr=subprocess.STDOUT)
    pub.log, pub.name = log, 'v2_publisher'
    processes.procs.append(pub)
    assert wait_for(lambda: muscle_v(config, bus, 'ring') > 3.5, executor=executor), \
        processes.output(proc)
    pub.kill()
    pub.wait(10)
    assert wait_for(lambda: muscle_v(config, bus, 'ring') == 0.0, executor=executor)
    assert wait_for(lambda: probe.saw('ring', 0.0), executor=executor)

    def timeout_reported():
        st = probe.status('/hand/dac_driver: ring')
        return st is not None and st.level == b'\x02' and 'timeout' in st.message

    assert wait_for(timeout_reported, executor=executor)
    assert proc.poll() is None


def test_bad_commands_are_rejected_never_applied(processes, bus, ros, config):
    node, executor = ros
    proc, probe = start_and_connect(processes, bus, ros, ('middle',))
    first = config.fingers['middle'].output.quantise(9.0, 8.0)
    assert command_until_applied(probe, executor, 'middle', 9.0, first.voltage_squared)
    held = bus.dac_voltage(config.fingers['middle'].channel)
    assert held > 0.0
    bad = [math.nan, math.inf, -math.inf, -1.0]
    for value in bad:
        probe.cmd['middle'].publish(Float64(data=value))
    # A valid command after the bad ones proves they were all seen and dropped.
    expected = config.fingers['middle'].output.quantise(4.0, 8.0)
    assert command_until_applied(probe, executor, 'middle', 4.0, expected.voltage_squared)
    assert all(math.isfinite(v) and v >= 0.0 for v in probe.applied['middle'])
    assert muscle_v(config, bus, 'middle') == pytest.approx(expected.volts)

    def rejected_reported():
        st = probe.status('/hand/dac_driver: middle')
        return st is not None and values_of(st)['rejected'] == str(len(bad))

    assert wait_for(rejected_reported, executor=executor)
    st = probe.status('/hand/dac_driver: middle')
    assert st.level == b'\x01' and 'rejected' in st.message
    assert proc.poll() is None
    lines = [ln for ln in processes.output(proc).splitlines() if 'rejected V**2' in ln]
    # Logged, but throttled: four bad commands within the throttle window, fewer lines.
    assert 1 <= len(lines) < len(bad)


def test_estop_topic_and_service_latch_and_release(processes, bus, ros, config):
    node, executor = ros
    proc, probe = start_and_connect(processes, bus, ros, ('thumb', 'index'))
    estop_pub = node.create_publisher(Bool, '/hand/estop', LATCHED_QOS)
    heard = []
    node.create_subscription(Bool, '/hand/estop', lambda m: heard.append(m.data), LATCHED_QOS)
    client = node.create_client(SetBool, '/hand/estop')
    assert client.wait_for_service(timeout_sec=10.0)

    def drive():
        for f in ('thumb', 'index'):
            probe.cmd[f].publish(Float64(data=16.0))

    drive()
    assert wait_for(lambda: muscle_v(config, bus, 'thumb') > 0.0
                    and muscle_v(config, bus, 'index') > 0.0, executor=executor)

    estop_pub.publish(Bool(data=True))
    assert wait_for(lambda: all_zero(bus), executor=executor)
    # The zeroing is reported as applied like any other write.
    assert wait_for(lambda: probe.saw('index', 0.0) and probe.saw('thumb', 0.0),
                    executor=executor)
    n = len(probe.applied['index'])
    drive()
    spin_until(executor, lambda: False, 0.5)
    assert all_zero(bus)
    assert len(probe.applied['index']) == n  # nothing written while latched

    estop_pub.publish(Bool(data=False))

    def released():
        st = probe.status('/hand/dac_driver')
        return st is not None and values_of(st)['estop'] == 'false'

    probe.diagnostics.clear()
    assert wait_for(released, executor=executor)
    assert all_zero(bus)  # released, but nothing re-applied until commanded
    drive()
    assert wait_for(lambda: muscle_v(config, bus, 'index') > 0.0, executor=executor)

    # The service does the same, and tells the other nodes on the topic.
    future = client.call_async(SetBool.Request(data=True))
    assert wait_for(future.done, executor=executor)
    assert future.result().success
    assert all_zero(bus)
    assert wait_for(lambda: heard and heard[-1] is True, executor=executor)
    drive()
    spin_until(executor, lambda: False, 0.3)
    assert all_zero(bus)
    future = client.call_async(SetBool.Request(data=False))
    assert wait_for(future.done, executor=executor)
    assert future.result().success
    drive()
    assert wait_for(lambda: muscle_v(config, bus, 'thumb') > 0.0, executor=executor)
    assert proc.poll() is None


def test_thermal_guard_derates_a_sustained_command(processes, bus, ros, config):
    node, executor = ros
    limit_v2 = 4.0
    proc, probe = start_and_connect(processes, bus, ros, ('little',),
                                    'little.guard.time_constant_s:=0.3',
                                    f'little.guard.limit_v2:={limit_v2}')
    node.create_timer(0.05, lambda: probe.cmd['little'].publish(Float64(data=36.0)))

    def derated():
        st = probe.status('/hand/dac_driver: little')
        return (st is not None and values_of(st)['guard_state'] in ('derating', 'limited')
                and st.level == b'\x01')

    assert wait_for(derated, executor=executor)
    # Held at the sustained limit (one code step of slack), far below the 6 V asked for.
    spin_until(executor, lambda: False, 1.0)
    lsb_v = config.fingers['little'].output.muscle_volts(1)
    assert muscle_v(config, bus, 'little') <= math.sqrt(limit_v2) + lsb_v
    st = probe.status('/hand/dac_driver: little')
    assert float(values_of(st)['guard_heat_v2']) <= limit_v2 * 1.05
    assert 'thermal guard' in st.message
