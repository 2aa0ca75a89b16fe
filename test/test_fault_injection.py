"""
Fault injection, end to end: the simulated hand's nodes in separate processes over real DDS.

Each test starts the chain ``force_controller -> dac_driver -> TLV5628 emulator -> sim bus ->
muscle_sim -> sim bus -> HX711 emulator -> load_cell_driver -> force_controller`` as separate
processes on a sim bus of its own, makes one thing fail, and asserts both what reached the
emulated DAC (the channel voltage on the sim bus, read by this process) and what
``/diagnostics`` said about it. Expected values (limits, ranges, quantised voltages) are
computed from the same parameter files through the pure core, never written in by hand.

The composed ``hand`` executable runs the key cases in ``test_fault_injection_hand.py``;
``doc/safety.md`` maps every guard to the test that proves it.
"""

import math
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool
import yaml

from conftest import call_service, CONFIG, REPO
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.tlv5628 import CHANNELS


pytestmark = pytest.mark.system

NODES = 'tcp_muscle_control.nodes'
# T = 0.1 s keeps the five processes light on a loaded machine; the HX711s then run at
# 80 SPS so that a conversion is always ready within the data-ready wait.
PERIOD_S = 0.1
DAC_TIMEOUT_S = 0.5
SETPOINT_N = 0.07
DRIVER_DIAGNOSTICS_S = 0.5
SPIKE_N = 10.0
# What an earlier run "left" on the chip: the drivers must zero it.
PRELOAD_DAC_V = 1.0
OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'

LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

# Runs a node's (or the hand's) real main() with every write the TLV5628 emulator makes to
# the sim bus also appended to a file, in order, so a test can prove what was written
# first and last. The bus keeps only the latest value per channel.
WRITE_RECORDER = '''\
import runpy
import sys

from tcp_muscle_control.sim.sim_bus import SimBus

record, module = sys.argv[1], sys.argv[2]
sys.argv = [module] + sys.argv[3:]
stream = open(record, 'a', buffering=1)
real = SimBus.set_dac_voltage


def recording(self, channel, voltage_v):
    real(self, channel, voltage_v)
    stream.write(f'{int(channel)} {float(voltage_v)!r}\\n')


SimBus.set_dac_voltage = recording
runpy.run_module(module, run_name='__main__', alter_sys=True)
'''


# --------------------------------------------------------------------------- set-up


def deep_merge(base, extra):
    """Merge nested dict ``extra`` into ``base`` (in place); return ``base``."""
    for key, value in (extra or {}).items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            deep_merge(base[key], value)
        else:
            base[key] = value
    return base


def nested(flat):
    """``{'index.guard.limit_v2': 4.0}`` -> ``{'index': {'guard': {'limit_v2': 4.0}}}``."""
    tree = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        node = tree
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return tree


def write_overlay(path, bus_name, **sections):
    """
    Write the test's second ``--params-file``, layered over ``config/hbs2_hand.yaml``.

    A node's own section outranks ``-p`` in rcl, so overrides go in a second file, as a
    user's would. ``sections`` maps a node name (``dac_driver``, ``index``...) to flat
    ``{dotted.name: value}`` overrides.

    :return: the path as a string.
    """
    doc = {
        '/**': {'ros__parameters': {'sample_period_s': PERIOD_S}},
        '/hand/load_cell_driver': {'ros__parameters': {
            'sim_bus': bus_name, 'rate_sps': 80, 'data_ready_timeout_s': 0.04}},
        '/hand/dac_driver': {'ros__parameters': {
            'sim_bus': bus_name, 'command_timeout_s': DAC_TIMEOUT_S}},
        '/hand/muscle_sim': {'ros__parameters': {'sim_bus': bus_name, 'step_period_s': 0.02}},
    }
    for name, flat in sections.items():
        node = f'/hand/{name}/force_controller' if name in FINGERS else f'/hand/{name}'
        deep_merge(doc.setdefault(node, {'ros__parameters': {}})['ros__parameters'],
                   nested(flat))
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return str(path)


def start_recorded(processes, record, module, *args, name):
    """Start ``module``'s main() under :data:`WRITE_RECORDER`; return the Popen."""
    script = processes.log_dir / 'write_recorder.py'
    if not script.exists():
        script.write_text(WRITE_RECORDER, encoding='utf-8')
    log = open(processes.log_dir / f'{name}.log', 'w+b')
    proc = subprocess.Popen([sys.executable, str(script), str(record), module, *args],
                            env=processes.env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO))
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


def recorded_writes(record):
    """``[(channel, dac_v)]`` in the order the emulator wrote them."""
    if not record.exists():
        return []
    out = []
    for line in record.read_text(encoding='utf-8').splitlines():
        channel, volts = line.split()
        out.append((int(channel), float(volts)))
    return out


class Chain:
    """The processes of one finger's closed loop (or more), started in the launch order."""

    def __init__(self, processes, bus, overlay, fingers=('index',), record=None):
        self.processes = processes
        self.bus = bus
        self.overlay = overlay
        self.fingers = tuple(fingers)
        self.record = record
        files = ('--params-file', str(CONFIG), '--params-file', overlay)
        ros = ('--ros-args',) + files
        if record is None:
            self.dac = processes.start(f'{NODES}.dac_driver', *files, name='dac_driver')
        else:
            self.dac = start_recorded(processes, record, f'{NODES}.dac_driver', *ros,
                                      name='dac_driver')
        self.sim = processes.start(f'{NODES}.muscle_sim', *files, name='muscle_sim')
        self.load_cells = self.start_load_cells()
        self.controllers = {f: self.start_controller(f) for f in self.fingers}

    def start_load_cells(self):
        files = ('--params-file', str(CONFIG), '--params-file', self.overlay)
        self.load_cells = self.processes.start(f'{NODES}.load_cell_driver', *files,
                                               name=f'load_cell_driver_{time.monotonic_ns()}')
        return self.load_cells

    def start_controller(self, finger):
        return self.processes.start(f'{NODES}.force_controller', '-r', f'__ns:=/hand/{finger}',
                                    '--params-file', str(CONFIG), '--params-file',
                                    self.overlay, name=f'force_controller_{finger}')

    def all(self):
        return [self.dac, self.sim, self.load_cells, *self.controllers.values()]

    def alive(self):
        return all(p.poll() is None for p in self.all())

    def logs(self):
        return '\n'.join(f'--- {p.name} ---\n{self.processes.output(p)[-3000:]}'
                         for p in self.all())


# --------------------------------------------------------------------------- the probe


def values_of(status):
    return {kv.key: kv.value for kv in status.values}


def to_parameter_value(value):
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


def from_parameter_value(value):
    return {ParameterType.PARAMETER_BOOL: lambda v: v.bool_value,
            ParameterType.PARAMETER_INTEGER: lambda v: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: lambda v: v.double_value,
            ParameterType.PARAMETER_STRING: lambda v: v.string_value}.get(
                value.type, lambda v: None)(value)


class Probe(Node):
    """
    The test's side of the hand: setpoints, e-stop and raw V**2 out; forces, commands,
    applied voltages and diagnostics in.
    """

    def __init__(self, context, fingers=FINGERS):
        super().__init__('fault_probe', context=context)
        self.setpoint_pubs = {f: self.create_publisher(Float64, f'/hand/{f}/force_setpoint',
                                                       LATCHED_QOS) for f in FINGERS}
        self.v2_pubs = {f: self.create_publisher(Float64, f'/hand/{f}/voltage_squared',
                                                 COMMAND_QOS) for f in FINGERS}
        self.joint_pub = self.create_publisher(JointState, '/hand/force_setpoints',
                                               LATCHED_QOS)
        self.estop_pub = self.create_publisher(Bool, '/hand/estop', LATCHED_QOS)
        self.forces = {f: [] for f in FINGERS}
        self.commands = {f: [] for f in FINGERS}
        self.applied = {f: [] for f in FINGERS}
        for f in fingers:
            self.create_subscription(
                WrenchStamped, f'/hand/{f}/force',
                lambda m, f=f: self.forces[f].append(
                    (Time.from_msg(m.header.stamp).nanoseconds * 1e-9, m.wrench.force.z)),
                qos_profile_sensor_data)
            self.create_subscription(
                Float64, f'/hand/{f}/voltage_squared',
                lambda m, f=f: self.commands[f].append(m.data), COMMAND_QOS)
            self.create_subscription(
                Float64, f'/hand/{f}/applied_voltage_squared',
                lambda m, f=f: self.applied[f].append(m.data), COMMAND_QOS)
        self.estops = []
        self.create_subscription(Bool, '/hand/estop', lambda m: self.estops.append(m.data),
                                 LATCHED_QOS)
        self.diags = {}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self)
        self.watch = None

    def _on_diag(self, msg):
        for status in msg.status:
            self.diags[status.name] = status

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, predicate, timeout_s=10.0):
        """Spin until ``predicate()``; ``self.watch()`` runs on every turn (a bus check)."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.watch is not None:
                self.watch()
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            self.exe.spin_once(timeout_sec=0.02)

    def spin_for(self, duration_s):
        self.spin_until(lambda: False, duration_s)

    def status(self, name):
        return self.diags.get(name)

    def wait_status(self, name, predicate, timeout_s=10.0):
        """
        Wait for a *new* status called ``name`` that satisfies ``predicate(status)``.

        :return: the status, or None on timeout.
        """
        self.diags.pop(name, None)
        found = []

        def check():
            st = self.diags.get(name)
            if st is not None and predicate(st):
                found.append(st)
                return True
            return False

        self.spin_until(check, timeout_s)
        return found[0] if found else None

    def call(self, srv_type, name, request, timeout_s=10.0):
        return call_service(self, self.spin_until, srv_type, name, request, timeout_s)

    def set_parameters(self, node, values, atomic=False):
        """Set ``{name: value}`` on ``node`` through its service; return the result(s)."""
        srv = SetParametersAtomically if atomic else SetParameters
        kind = 'set_parameters_atomically' if atomic else 'set_parameters'
        req = srv.Request(parameters=[ParameterMsg(name=k, value=to_parameter_value(v))
                                      for k, v in values.items()])
        result = self.call(srv, f'{node}/{kind}', req)
        return result.result if atomic else result.results

    def get_parameters(self, node, names):
        result = self.call(GetParameters, f'{node}/get_parameters',
                           GetParameters.Request(names=list(names)))
        return {n: from_parameter_value(v) for n, v in zip(names, result.values)}

    def send_setpoint(self, finger, force_n):
        self.setpoint_pubs[finger].publish(Float64(data=float(force_n)))

    def wait_up(self, chain, timeout_s=40.0):
        """Wait until every process of ``chain`` is connected and forces are flowing."""
        fingers = chain.fingers

        def ready():
            assert chain.alive(), chain.logs()
            return (all(self.setpoint_pubs[f].get_subscription_count() > 0
                        and self.v2_pubs[f].get_subscription_count() > 0
                        and self.count_publishers(f'/hand/{f}/voltage_squared') > 1
                        and self.forces[f] for f in fingers)
                    and chain.bus.sim_seq > 0)
        assert self.spin_until(ready, timeout_s), 'the chain did not come up\n' + chain.logs()


# --------------------------------------------------------------------------- helpers


class Hand:
    """What a test reads back from the emulated hardware, in muscle volts."""

    def __init__(self, bus, dac_config):
        self.bus = bus
        self.config = dac_config

    def channel(self, finger):
        return self.config.fingers[finger].channel

    def muscle_v(self, finger):
        return self.config.muscle_volts(finger, self.bus.dac_voltage(self.channel(finger)))

    def all_zero(self):
        return all(v == 0.0 for v in self.bus.dac_voltages())

    def lsb_v(self, finger):
        return self.config.fingers[finger].output.muscle_volts(1)


def regulating(probe, hw, finger, timeout_s=20.0):
    """Wait until ``finger`` is driven (DAC > 0) and its controller says it regulates."""
    assert probe.spin_until(lambda: hw.muscle_v(finger) > 0.0, timeout_s), \
        f'{finger}: the DAC channel never rose'
    st = probe.wait_status(f'/hand/{finger}/force_controller',
                           lambda s: s.message == 'regulating', timeout_s)
    assert st is not None, f'{finger}: the controller never reported regulating'
    return st


def log_lines(processes, proc, text):
    return [ln for ln in processes.output(proc).splitlines() if text in ln]


@pytest.fixture(name='probe')
def probe_fixture(rclpy_context):
    """The fault tests' Probe node (other test modules import this fixture)."""
    node = Probe(rclpy_context)
    yield node
    node.exe.shutdown()
    node.destroy_node()


def start(processes, bus, probe, tmp_path, fingers=('index',), record=None, **sections):
    """Start the chain with the test's overlay; wait until it runs; return the pieces."""
    # The drivers report twice a second here (1 Hz in the hand YAML): faster waits, the
    # same code. The controllers' period is fixed at 1 s.
    for node in ('load_cell_driver', 'dac_driver'):
        sections[node] = dict({'diagnostics_period_s': DRIVER_DIAGNOSTICS_S},
                              **sections.get(node, {}))
    overlay = write_overlay(tmp_path / 'overlay.yaml', bus.name, **sections)
    chain = Chain(processes, bus, overlay, fingers, record)
    probe.wait_up(chain)
    dac = load_dac_config_from(overlay)
    return chain, Hand(bus, dac)


def load_dac_config_from(overlay):
    """The DAC configuration the driver builds from the hand YAML plus the overlay."""
    from tcp_muscle_control.params.files import ParamFile
    from tcp_muscle_control.params.dac import build_config, DAC_NODE_NAME, dac_values
    raw = dict(ParamFile(CONFIG).node_params(DAC_NODE_NAME))
    raw.update(ParamFile(overlay).node_params(DAC_NODE_NAME))
    return build_config(dac_values(raw))


def finger_config_from(overlay, finger):
    """The controller configuration of ``finger`` from the hand YAML plus the overlay."""
    from tcp_muscle_control.params.files import ParamFile
    from tcp_muscle_control.params.controller import make_finger_loop
    node = f'/hand/{finger}/force_controller'
    raw = dict(ParamFile(CONFIG).node_params(node))
    raw.update(ParamFile(overlay).node_params(node))
    return make_finger_loop(finger, raw).config


# --------------------------------------------------------------------------- tests


@pytest.mark.timeout(120)
def test_stale_measurement_zeroes_the_finger_and_recovers(processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path)
    probe.send_setpoint('index', SETPOINT_N)
    # A start-up gap on a loaded machine (discovery) may already have counted one.
    before = int(values_of(regulating(probe, hw, 'index'))['stale_events'])

    # The ADC side dies without a word: no sample reaches the controller any more.
    chain.load_cells.kill()
    chain.load_cells.wait(10.0)
    assert probe.spin_until(lambda: hw.muscle_v('index') == 0.0, 10.0), chain.logs()

    cfg = finger_config_from(chain.overlay, 'index')
    limit_s = cfg.values['stale_timeout_periods'] * cfg.period_s
    st = probe.wait_status('/hand/index/force_controller', lambda s: s.level == ERROR)
    assert st is not None and 'stale measurement' in st.message
    v = values_of(st)
    assert v['stale'] == 'true' and v['voltage_squared'] == '0.000'
    assert f'(limit {limit_s:.2f} s)' in v['last_fault']
    # The controller's own zero, not the DAC's watchdog: it keeps commanding 0 while stale.
    assert probe.commands['index'][-1] == 0.0
    dac = probe.wait_status('/hand/dac_driver: index', lambda s: True)
    assert dac is not None and 'timeout' not in dac.message, dac
    assert values_of(dac)['applied_v2'] == '0.0000'
    assert chain.controllers['index'].poll() is None

    # A new ADC driver: samples resume and the kept setpoint is regulated again.
    chain.start_load_cells()
    st = regulating(probe, hw, 'index', 30.0)
    # The kill made a stale event, and it is over. A machine that stalls the restarted chain
    # for longer than the stale timeout (0.3 s stalls were seen under the suite) makes
    # another one, which is over too: printed, not failed.
    assert values_of(st)['stale'] == 'false'
    events = int(values_of(st)['stale_events'])
    assert events >= before + 1
    if events > before + 1:
        print(f'{events - before - 1} more stale event(s) after the restart')


@pytest.mark.timeout(120)
def test_sigkill_of_the_dac_is_zeroed_by_its_guardian_and_a_new_driver_zeroes_first(
        processes, bus, probe, tmp_path):
    # The chip keeps its last code (it has no watchdog); the driver's guardian zeroes it.
    chain, hw = start(processes, bus, probe, tmp_path)
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    chain.dac.kill()
    chain.dac.wait(10.0)
    assert probe.spin_until(hw.all_zero, 5.0), bus.dac_voltages()
    # A new driver zeroes the chip before it accepts a command, then resumes.
    record = tmp_path / 'dac_writes.txt'
    chain.dac = start_recorded(processes, record, f'{NODES}.dac_driver', '--ros-args',
                               '--params-file', str(CONFIG), '--params-file', chain.overlay,
                               name='dac_driver_2')
    assert probe.spin_until(lambda: len(recorded_writes(record)) >= CHANNELS, 30.0), \
        chain.logs()
    assert_zero_first(record)
    regulating(probe, hw, 'index', 30.0)


@pytest.mark.timeout(120)
def test_dac_watchdog_zeroes_the_channel_after_the_controller_is_sigkilled(
        processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path)
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    n_forces = len(probe.forces['index'])

    # No shutdown handler runs: the last non-zero command is all the DAC ever got. The
    # watchdog writes (and reports) a zero only over a driven channel, and the shipped MPC
    # commands 0 V**2 at times while it holds: kill it while the channel is driven.
    assert probe.spin_until(lambda: probe.applied['index'][-1:] > [0.0]
                            and hw.muscle_v('index') > 0.0, 10.0), chain.logs()
    applied = len(probe.applied['index'])
    chain.controllers['index'].kill()
    chain.controllers['index'].wait(10.0)
    assert probe.spin_until(lambda: hw.muscle_v('index') == 0.0, 10.0), chain.logs()
    # The zero the watchdog wrote is reported (after any command the DAC applied before).
    assert probe.spin_until(lambda: 0.0 in probe.applied['index'][applied:], 10.0), \
        (probe.applied['index'][applied:], chain.logs())

    timeout = hw.config.values['command_timeout_s']
    st = probe.wait_status('/hand/dac_driver: index', lambda s: s.level == ERROR)
    assert st is not None and 'command timeout' in st.message, st
    v = values_of(st)
    assert f'no V**2 command for {timeout:g} s' in v['last_fault']
    assert v['applied_v2'] == '0.0000' and v['code'] == '0'
    assert probe.status('/hand/dac_driver').level == ERROR
    # The rest of the hand runs on: the load cell still reports the (relaxing) muscle.
    assert probe.spin_until(lambda: len(probe.forces['index']) > n_forces + 5, 5.0)
    assert chain.dac.poll() is None and chain.load_cells.poll() is None
    assert log_lines(processes, chain.dac, 'index: command timeout')


# Fault mode on the bus -> the kind the load-cell driver reports.
ADC_FAULT_KINDS = {
    'saturate_high': 'saturated_high',
    'saturate_low': 'saturated_low',
    'protocol_break': 'protocol_break',
    'no_data_ready': 'data_ready_timeout',
    'spike': 'implausible',
}


def cell_status_name(finger):
    return f'/hand/load_cell_driver: {finger}'


@pytest.mark.timeout(150)
def test_adc_faults_are_never_forces_and_zero_the_finger_until_cleared(
        processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path)
    plausible_n = 2.0  # the YAML's plausible_force_n; checked against diagnostics below
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    ctl = '/hand/index/force_controller'
    for mode, kind in ADC_FAULT_KINDS.items():
        t_inject = probe.now_s()
        bus.set_adc_fault('index', mode, every=1, value_n=SPIKE_N)
        st = probe.wait_status(cell_status_name('index'), lambda s: s.level == ERROR)
        assert st is not None, f'{mode}: no fault reported\n{chain.logs()}'
        v = values_of(st)
        assert v['state'] == 'fault' and v['last_fault'].startswith(kind), (mode, v)
        assert st.message.startswith(f'fault state: {kind}'), (mode, st.message)
        assert probe.spin_until(lambda: hw.muscle_v('index') == 0.0, 10.0), mode
        st = probe.wait_status(ctl, lambda s: s.level == ERROR)
        assert st is not None and 'stale measurement' in st.message, mode
        assert probe.status('/hand/load_cell_driver').level == ERROR
        assert 'index' in probe.status('/hand/load_cell_driver').message

        t_clear = probe.now_s()
        bus.set_adc_fault('index', 'none')
        st = probe.wait_status(cell_status_name('index'), lambda s: s.level == OK, 15.0)
        assert st is not None, f'{mode}: never cleared'
        assert values_of(st)['last_fault'].startswith(kind)
        assert probe.spin_until(lambda: hw.muscle_v('index') > 0.0, 15.0), mode
        # Not one sample of the faulty stretch was published as a force (one period of
        # slack at each end for a conversion in flight when the mode changed).
        during = [f for s, f in probe.forces['index']
                  if t_inject + PERIOD_S < s < t_clear - PERIOD_S]
        assert during == [], (mode, during)
    regulating(probe, hw, 'index')
    assert float(values_of(probe.status(cell_status_name('index')))['faults_total']) > 0
    assert all(abs(f) <= plausible_n for _, f in probe.forces['index'])

    # An isolated spike (every 4th conversion) is dropped, reported, and the finger keeps
    # being regulated: a single fault is not a fault state. The cell stays in 'warn', the
    # controller never goes stale and goes on driving the muscle. (Whether its own law asks
    # for 0 V at some instant, on the way back from the last fault, is not what this checks.)
    stale_before = int(values_of(probe.status(ctl))['stale_events'])
    n_commands = len(probe.commands['index'])
    bus.set_adc_fault('index', 'spike', every=4, value_n=SPIKE_N)
    cell_states, volts = set(), []

    def watch():
        cell = probe.status(cell_status_name('index'))
        if cell is not None:
            cell_states.add(values_of(cell)['state'])
        volts.append(hw.muscle_v('index'))
    probe.watch = watch
    st = probe.wait_status(cell_status_name('index'), lambda s: s.level == WARN)
    assert st is not None and 'implausible' in st.message
    assert values_of(st)['state'] == 'warn'
    probe.spin_for(1.0)
    probe.watch = None
    bus.set_adc_fault('index', 'none')
    st = probe.wait_status(ctl, lambda s: True)
    assert st is not None
    assert int(values_of(st)['stale_events']) == stale_before, values_of(st)
    assert 'fault' not in cell_states, cell_states
    # About 1.5 s of control at 10 Hz with every 4th sample dropped: commands kept coming.
    commands = probe.commands['index'][n_commands:]
    assert len(commands) >= 5 and max(commands) > 0.0, commands
    assert max(volts) > 0.0
    assert all(abs(f) <= plausible_n for _, f in probe.forces['index'])
    assert chain.alive()


@pytest.mark.timeout(120)
def test_bad_input_on_topics_is_refused_logged_throttled_and_never_applied(
        processes, bus, probe, tmp_path):
    # middle's held command comes from this test's timer, not from a real-time process: a
    # loaded machine that holds up this process for DAC_TIMEOUT_S (a fresh-clone CI run did)
    # lets the driver's command timeout zero the channel, which is not what this checks.
    chain, hw = start(processes, bus, probe, tmp_path, dac_driver={'command_timeout_s': 10.0})
    cfg = finger_config_from(chain.overlay, 'index')
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    ctl = '/hand/index/force_controller'
    # Settled first: on its way up, a TSK that crosses the setpoint may ask 0 V for a sample,
    # which is not a bad input applied (a random order found the watch below starting there).

    def settled():
        last = [y for _, y in probe.forces['index'][-10:]]
        return len(last) == 10 and all(abs(y - SETPOINT_N) <= 0.002 for y in last)
    assert probe.spin_until(settled, 30.0), probe.forces['index'][-10:]
    # middle has no controller here: the test holds its DAC channel at a known command.
    held_v2 = 9.0
    held = hw.config.fingers['middle'].output.quantise(held_v2, hw.config.fingers[
        'middle'].ceiling_v)
    timer = probe.create_timer(0.1, lambda: probe.v2_pubs['middle'].publish(
        Float64(data=held_v2)))
    assert probe.spin_until(lambda: hw.muscle_v('middle') == pytest.approx(held.volts), 10.0)
    index_v, middle_v = [], []
    losses_before = int(values_of(probe.status(ctl))['actuator_losses'])

    def watch():
        index_v.append(hw.muscle_v('index'))
        middle_v.append(hw.muscle_v('middle'))
    probe.watch = watch

    # Setpoints: NaN, +-inf, negative, above max_force_n; each several times.
    bad_setpoints = [math.nan, math.inf, -math.inf, -0.01, cfg.max_force_n + 0.05] * 4
    for value in bad_setpoints:
        probe.send_setpoint('index', value)
        probe.spin_for(0.05)
    # JointStates: an unknown name, names/efforts of different lengths, a repeated name.
    bad_joints = [JointState(name=['index', 'pinky'], effort=[0.05, 0.05]),
                  JointState(name=['index', 'middle'], effort=[0.05]),
                  JointState(name=['index', 'index'], effort=[0.05, 0.06])] * 4
    for msg in bad_joints:
        probe.joint_pub.publish(msg)
        probe.spin_for(0.05)
    # V**2 commands: NaN, +-inf, negative.
    bad_v2 = [math.nan, math.inf, -math.inf, -1.0] * 5
    for value in bad_v2:
        probe.v2_pubs['middle'].publish(Float64(data=value))
        probe.spin_for(0.02)

    total = len(bad_setpoints) + len(bad_joints)
    # A sample gap under load shows as 'samples missed' for RECENT_S (2 s): the bad input
    # changed nothing, so a status that says regulating follows within that.
    st = probe.wait_status(ctl, lambda s: values_of(s)['rejected_setpoints'] == str(total)
                           and s.message == 'regulating')
    assert st is not None, values_of(probe.status(ctl))
    assert st.level == OK
    assert float(values_of(st)['setpoint_n']) == pytest.approx(SETPOINT_N, abs=1e-4)
    dac = probe.wait_status('/hand/dac_driver: middle',
                            lambda s: values_of(s)['rejected'] == str(len(bad_v2)))
    assert dac is not None, values_of(probe.status('/hand/dac_driver: middle'))
    assert dac.level == WARN and 'bad V**2 command rejected' in dac.message
    assert values_of(dac)['applied_v2'] == f'{held.voltage_squared:.4f}'
    probe.destroy_timer(timer)
    probe.watch = None

    # Never applied: index was driven throughout, middle never left its held command. A
    # machine that holds up the driver's reports makes the loop command 0 V until they come
    # back (actuator lost, FingerLoop._check_actuator): that is the only excuse for a zero.
    fresh = probe.wait_status(ctl, lambda s: True)
    losses = int(values_of(fresh)['actuator_losses']) - losses_before
    print(f'index: lowest {min(index_v):.3f} V in the window, {losses} actuator losses')
    assert min(index_v) > 0.0 or losses > 0
    assert all(v == pytest.approx(held.volts) for v in middle_v)
    assert all(math.isfinite(v) and v >= 0.0 for f in FINGERS for v in probe.applied[f])
    assert chain.alive(), chain.logs()
    # Logged, throttled: dozens of bad messages within a few seconds, a few lines each.
    for proc, text, sent in (
            (chain.controllers['index'], 'force_setpoint refused', len(bad_setpoints)),
            (chain.controllers['index'], '/hand/force_setpoints refused', len(bad_joints)),
            (chain.dac, 'rejected V**2 command', len(bad_v2))):
        lines = log_lines(processes, proc, text)
        assert 1 <= len(lines) <= sent // 4, (text, lines)


@pytest.mark.timeout(120)
def test_thermal_guard_derates_a_sustained_high_command_below_the_ceiling(
        processes, bus, probe, tmp_path):
    limit_v2 = 4.0
    chain, hw = start(processes, bus, probe, tmp_path, dac_driver={
        'index.guard.time_constant_s': 1.0, 'index.guard.limit_v2': limit_v2})
    cfg = finger_config_from(chain.overlay, 'index')
    # The largest setpoint needs more than the guard lets through for long: the controller
    # saturates and asks for V_max**2, far above the guard's sustained limit.
    probe.send_setpoint('index', cfg.max_force_n)
    ceiling_v = hw.config.fingers['index'].ceiling_v
    assert cfg.tsk.v_max_v ** 2 > limit_v2 and math.sqrt(limit_v2) < ceiling_v

    st = probe.wait_status('/hand/dac_driver: index', lambda s: values_of(s)['guard_state'] in (
        'derating', 'limited'), 20.0)
    assert st is not None, chain.logs()
    assert st.level == WARN and 'thermal guard' in st.message
    probe.spin_for(2.0)
    st = probe.wait_status('/hand/dac_driver: index', lambda s: True)
    v = values_of(st)
    # The estimate settles at the limit from below (the allowance tends to it), and the
    # 8-bit code sits under the allowance, so either state may show.
    assert v['guard_state'] in ('derating', 'limited')
    assert float(v['allowed_v']) < ceiling_v
    assert float(v['requested_v2']) > float(v['applied_v2'])
    assert float(v['guard_heat_v2']) <= limit_v2 * 1.05
    assert v['guard_limit_v2'] == f'{limit_v2:g}'
    # Held at the sustained limit (one code step of slack), well below the ceiling.
    assert 0.0 < hw.muscle_v('index') <= math.sqrt(limit_v2) + hw.lsb_v('index')
    ctl = probe.status('/hand/index/force_controller')
    assert float(values_of(ctl)['measured_n']) < cfg.max_force_n


@pytest.mark.timeout(120)
def test_estop_topic_and_service_latch_every_channel_until_release_and_new_setpoints(
        processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path)
    ctl = '/hand/index/force_controller'
    for source in ('topic', 'service'):
        probe.send_setpoint('index', SETPOINT_N)
        regulating(probe, hw, 'index')
        if source == 'topic':
            probe.estop_pub.publish(Bool(data=True))
        else:
            resp = probe.call(SetBool, '/hand/estop', SetBool.Request(data=True))
            assert resp.success, resp.message
        assert probe.spin_until(hw.all_zero, 10.0), (source, bus.dac_voltages())
        st = probe.wait_status('/hand/dac_driver', lambda s: values_of(s)['estop'] == 'true')
        assert st is not None and st.message == 'e-stop latched', source
        assert source in values_of(st)['estop_source']
        st = probe.wait_status(ctl, lambda s: values_of(s)['estop'] == 'true')
        assert st is not None and st.level == WARN and 'e-stop' in st.message, source
        assert values_of(st)['setpoint_n'] == 'none'
        # Latched: a setpoint and a raw command change nothing.
        probe.send_setpoint('index', SETPOINT_N)
        probe.v2_pubs['middle'].publish(Float64(data=9.0))
        probe.watch = lambda: (assert_all_zero(hw, source))
        probe.spin_for(0.5)

        if source == 'topic':
            probe.estop_pub.publish(Bool(data=False))
        else:
            resp = probe.call(SetBool, '/hand/estop', SetBool.Request(data=False))
            assert resp.success, resp.message
        st = probe.wait_status('/hand/dac_driver', lambda s: values_of(s)['estop'] == 'false')
        assert st is not None, source
        # Released, the finger is idle; a sample gap under load would show as 'samples
        # missed' for RECENT_S (2 s) first.
        st = probe.wait_status(ctl, lambda s: values_of(s)['estop'] == 'false'
                               and s.message == 'idle: no setpoint')
        assert st is not None, (source, values_of(probe.status(ctl)))
        # Released, but nothing moves until setpoints are sent again.
        probe.spin_for(0.5)
        probe.watch = None
        assert values_of(probe.wait_status(ctl, lambda s: True))['setpoint_n'] == 'none'
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    assert chain.alive()


def assert_all_zero(hw, context):
    assert hw.all_zero(), (context, hw.bus.dac_voltages())


def preload(bus):
    """Leave every DAC channel driven, as a crashed earlier run would."""
    for channel in range(CHANNELS):
        bus.set_dac_voltage(channel, PRELOAD_DAC_V)
    assert all(v == PRELOAD_DAC_V for v in bus.dac_voltages())


def assert_zero_first(record):
    """The first writes the emulator saw are code 0 on all eight channels."""
    writes = recorded_writes(record)
    first = writes[:CHANNELS]
    assert sorted(c for c, _ in first) == list(range(CHANNELS)), writes[:20]
    assert all(v == 0.0 for _, v in first), first


def assert_zero_last(record, bus):
    """The last write of every channel was 0, and the bus shows 0 everywhere."""
    last = {}
    for channel, volts in recorded_writes(record):
        last[channel] = volts
    assert sorted(last) == list(range(CHANNELS)) and set(last.values()) == {0.0}, last
    assert all(v == 0.0 for v in bus.dac_voltages()), bus.dac_voltages()


@pytest.mark.timeout(120)
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_dac_driver_writes_zero_first_at_start_and_last_on_signal(processes, bus, probe,
                                                                  tmp_path, sig):
    preload(bus)
    record = tmp_path / 'dac_writes.txt'
    chain, hw = start(processes, bus, probe, tmp_path, record=record)
    assert_zero_first(record)
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    # The controller keeps commanding while the driver goes; nothing else may write after.
    assert processes.stop(chain.dac, sig) == 0, processes.output(chain.dac)
    assert_zero_last(record, bus)
    assert 'all 8 channels at code 0; exiting' in processes.output(chain.dac)
    probe.spin_for(0.5)
    assert hw.all_zero()
    assert chain.controllers['index'].poll() is None


# A start-up value out of range for each node: (module, node section, parameter, value).
BAD_START = [
    ('dac_driver', 'dac_driver', 'command_timeout_s', 100.0),
    ('dac_driver', 'dac_driver', 'index.v_ceiling_v', -1.0),
    ('load_cell_driver', 'load_cell_driver', 'fault_threshold', 0),
    ('muscle_sim', 'muscle_sim', 'supply_v', -5.0),
    ('force_controller', 'index', 'stale_timeout_periods', 0),
    ('force_controller', 'index', 'tsk.kp', -1.0),
]


def spec_of(module, name):
    """The ParamSpec the node checks ``name`` against."""
    from tcp_muscle_control.params.dac import all_specs as dac_specs
    from tcp_muscle_control.params.load_cell import all_specs as cell_specs
    from tcp_muscle_control.params.muscle_sim import MUSCLE_SIM_PARAMS
    from tcp_muscle_control.params.controller import CONTROLLER_PARAMS
    tables = {'dac_driver': dac_specs(), 'load_cell_driver': cell_specs(),
              'muscle_sim': MUSCLE_SIM_PARAMS, 'force_controller': CONTROLLER_PARAMS}
    return {s.name: s for s in tables[module]}[name]


@pytest.mark.timeout(120)
def test_bad_start_up_parameters_stop_each_node_naming_the_parameter_and_range(
        processes, bus, tmp_path):
    procs = []
    for i, (module, section, name, value) in enumerate(BAD_START):
        overlay = write_overlay(tmp_path / f'bad_{i}.yaml', bus.name, **{section: {name: value}})
        args = ['--params-file', str(CONFIG), '--params-file', overlay]
        if module == 'force_controller':
            args = ['-r', f'__ns:=/hand/{section}'] + args
        procs.append(processes.start(f'{NODES}.{module}', *args, name=f'bad_{i}_{module}'))
    for (module, section, name, value), proc in zip(BAD_START, procs):
        try:
            code = proc.wait(60.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f'{module} kept running with {name} = {value!r}')
        text = processes.output(proc)
        assert code == 2, (module, name, text)
        spec = spec_of(module, name)
        assert f"parameter '{name}': got {value!r}, expected {spec.allowed()}" in text, text
    # The DAC refused before it opened the chip: it never wrote anything.
    assert all(bus.dac_writes(c) == 0 for c in range(CHANNELS))


def names_parameter_and_range(reason, spec, value):
    """
    Return True when ``reason`` names the parameter, the value and its allowed range.

    rclpy checks the descriptor's (inclusive) range before the node's callback runs, in its
    own words; anything that passes it meets the node's own check and message.
    """
    ours = f"parameter '{spec.name}': got {value!r}, expected {spec.allowed()}"
    cast = float if spec.kind is float else int
    rclpys = (f'Parameter {spec.name} out of range',
              f'Min: {cast(spec.minimum)}, Max: {cast(spec.maximum)}, value: {value}')
    return ours in reason or all(part in reason for part in rclpys)


@pytest.mark.timeout(120)
def test_bad_run_time_parameters_are_refused_with_a_reason_and_nothing_applied(
        processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path)
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    cfg = finger_config_from(chain.overlay, 'index')
    nodes = {'dac_driver': '/hand/dac_driver', 'load_cell_driver': '/hand/load_cell_driver',
             'force_controller': '/hand/index/force_controller'}
    # (module, a valid change, a bad change): together, atomically, then the bad one alone.
    cases = [
        ('dac_driver', ('log_throttle_s', 5.0), ('command_timeout_s', -1.0)),
        # On the inclusive end of the descriptor's range but outside the spec's (0, 60].
        ('dac_driver', ('log_throttle_s', 5.0), ('command_timeout_s', 0.0)),
        ('dac_driver', ('index.guard.limit_v2', 20.0), ('index.v_ceiling_v', 31.0)),
        ('load_cell_driver', ('fault_threshold', 5), ('plausible_force_n', -1.0)),
        ('force_controller', ('tsk.kp', 400.0), ('stale_timeout_periods', 0)),
        ('force_controller', ('pi.ki', 10.0), ('tsk.v_max_v', 40.0)),
    ]
    for module, (good, good_value), (bad, bad_value) in cases:
        node = nodes[module]
        before = probe.get_parameters(node, [good, bad])
        spec = spec_of(module, bad)
        result = probe.set_parameters(node, {good: good_value, bad: bad_value}, atomic=True)
        assert not result.successful, module
        assert names_parameter_and_range(result.reason, spec, bad_value), result.reason
        result, = probe.set_parameters(node, {bad: bad_value})
        assert not result.successful, module
        assert names_parameter_and_range(result.reason, spec, bad_value), result.reason
        assert probe.get_parameters(node, [good, bad]) == before, module
    # Read-only wiring and cross-field rules are refused the same way.
    result, = probe.set_parameters(nodes['dac_driver'], {'backend': 'spidev'})
    assert not result.successful and 'backend' in result.reason and 'read-only' in result.reason
    result, = probe.set_parameters(nodes['force_controller'], {'max_force_n': 0.05})
    assert not result.successful and 'max_force_n' in result.reason
    assert probe.get_parameters(nodes['force_controller'], ['max_force_n']) == {
        'max_force_n': cfg.max_force_n}
    # What the nodes run on is unchanged: the DAC's timeout as it reports it, the finger
    # still regulated, every process alive.
    dac = probe.wait_status('/hand/dac_driver', lambda s: True)
    assert values_of(dac)['command_timeout_s'] == str(DAC_TIMEOUT_S)
    cell = probe.wait_status(cell_status_name('index'), lambda s: True)
    assert cell.level == OK
    regulating(probe, hw, 'index')
    assert chain.alive(), chain.logs()
