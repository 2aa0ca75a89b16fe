"""
The load-cell driver over real DDS, started as its own process on the sim backend.

The test process owns the sim bus: it sets forces and injects ADC faults there, exactly as the
muscle simulator and the fault-injection suite do, and listens on the public topics.
"""

import signal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time
from std_srvs.srv import Trigger
import yaml

from conftest import call_service, CONFIG, spin_until
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.load_cell import DEFAULT_SCALE_N_PER_COUNT


pytestmark = pytest.mark.system

MODULE = 'tcp_muscle_control.nodes.load_cell_driver'
DRIVER = '/hand/load_cell_driver'
# One count of the default calibration, N: forces are quantised to it.
LSB_N = DEFAULT_SCALE_N_PER_COUNT


def overlay(path, **params):
    """
    Write a params file that overrides the driver's section of the hand config.

    ``-p name:=value`` cannot do it: rcl gives a node's own section precedence over ``-p``
    (which applies to ``/**``), so a second ``--params-file`` is how users override it too.
    Dotted names become nested keys.
    """
    tree = {}
    for name, value in params.items():
        *parents, leaf = name.split('.')
        node = tree
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    path.write_text(yaml.safe_dump({DRIVER: {'ros__parameters': tree}}))
    return str(path)


def start_driver(processes, bus, tmp_path, **params):
    extra = overlay(tmp_path / 'overlay.yaml', sim_bus=bus.name, **params)
    return processes.start(MODULE, '--params-file', str(CONFIG), '--params-file', extra)


class Listener:
    """Collects /hand/<finger>/force and /diagnostics in the test process."""

    def __init__(self, context):
        self.node = Node('load_cell_listener', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.forces = {f: [] for f in FINGERS}
        self.diagnostics = []
        for finger in FINGERS:
            self.node.create_subscription(
                WrenchStamped, f'/hand/{finger}/force',
                lambda msg, f=finger: self.forces[f].append(msg), qos_profile_sensor_data)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      self.diagnostics.append, 10)

    def now_ns(self):
        return self.node.get_clock().now().nanoseconds

    def spin_until(self, predicate, timeout_s=15.0):
        return spin_until(self.executor, predicate, timeout_s)

    def after(self, finger, t_ns):
        """Force messages of ``finger`` stamped after ``t_ns``."""
        return [m for m in self.forces[finger] if Time.from_msg(m.header.stamp).nanoseconds
                > t_ns]

    def cell_status(self, finger):
        """The latest diagnostics status of ``finger``'s load cell, or None."""
        name = f'{DRIVER}: {finger}'
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name == name:
                    return status
        return None

    def call(self, srv_type, name, request, timeout_s=15.0):
        return call_service(self.node, self.spin_until, srv_type, name, request, timeout_s)

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def listener(rclpy_context):
    lis = Listener(rclpy_context)
    yield lis
    lis.close()


def values_of(status):
    return {kv.key: kv.value for kv in status.values}


def first_force_after(listener, finger, t_ns, timeout_s=10.0):
    assert listener.spin_until(lambda: listener.after(finger, t_ns), timeout_s), \
        f'no {finger} force after the change'
    return listener.after(finger, t_ns)[0]


def test_force_on_the_emulator_comes_out_within_one_sample(processes, bus, listener, tmp_path):
    for i, finger in enumerate(FINGERS):
        bus.set_force(finger, 0.01 * (i + 1))
    proc = start_driver(processes, bus, tmp_path, **{'thumb.sim_offset_error_counts': 4000.0})
    assert listener.spin_until(lambda: all(listener.forces[f] for f in FINGERS), 20.0), \
        processes.output(proc)
    for i, finger in enumerate(FINGERS[1:], start=1):
        msg = listener.forces[finger][-1]
        assert msg.header.frame_id == f'{finger}_load_cell'
        assert msg.wrench.force.z == pytest.approx(0.01 * (i + 1), abs=LSB_N)
        assert msg.wrench.force.x == msg.wrench.force.y == 0.0
    # The emulated thumb chip reads 4000 counts high: the driver shows it until tared.
    assert listener.forces['thumb'][-1].wrench.force.z == pytest.approx(
        0.01 + 4000 * LSB_N, abs=LSB_N)

    for force in (0.15, -0.02, 0.075):
        t_set = listener.now_ns()
        bus.set_force('index', force)
        # The very next sample stamped after the change already carries it: the latency is
        # at most one sample period, whatever the wall-clock speed of this machine.
        msg = first_force_after(listener, 'index', t_set + 1_000_000)
        assert msg.wrench.force.z == pytest.approx(force, abs=LSB_N)

    stamps = [Time.from_msg(m.header.stamp).nanoseconds for m in listener.forces['index']]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)

    # Tare the relaxed thumb: the offset moves by the emulated error and forces read 0.
    bus.set_force('thumb', 0.0)
    response = listener.call(Trigger, '/hand/thumb/tare', Trigger.Request(), 30.0)
    assert response.success, response.message
    assert 'offset_counts' in response.message
    got = listener.call(GetParameters, f'{DRIVER}/get_parameters',
                        GetParameters.Request(names=['thumb.offset_counts']))
    assert got.values[0].double_value == pytest.approx(4000.0, abs=1.0)
    t_tared = listener.now_ns()
    msg = first_force_after(listener, 'thumb', t_tared + 1_000_000)
    assert msg.wrench.force.z == pytest.approx(0.0, abs=LSB_N)

    # SIGTERM ends the node as cleanly as SIGINT.
    assert processes.stop(proc, signal.SIGTERM) == 0, processes.output(proc)


FAULTS = [('saturate_high', 'saturated_high'), ('saturate_low', 'saturated_low'),
          ('no_data_ready', 'data_ready_timeout'), ('protocol_break', 'protocol_break'),
          ('spike', 'implausible')]


def test_adc_faults_are_never_forces_and_show_in_diagnostics(processes, bus, listener,
                                                             tmp_path):
    for finger in FINGERS:
        bus.set_force(finger, 0.05)
    # A faster sampling rate keeps the test short; the logic is rate-independent.
    proc = start_driver(processes, bus, tmp_path, rate_sps=80, sample_period_s=0.05,
                        data_ready_timeout_s=0.04, diagnostics_period_s=0.25)
    assert listener.spin_until(lambda: listener.forces['ring'] and listener.cell_status('ring')
                               and listener.cell_status('ring').level == DiagnosticStatus.OK,
                               20.0), processes.output(proc)
    for mode, kind in FAULTS:
        t_fault = listener.now_ns()
        bus.set_adc_fault('ring', mode, every=1, value_n=10.0)

        def in_fault_state():
            status = listener.cell_status('ring')
            return (status is not None and status.level == DiagnosticStatus.ERROR
                    and kind in status.message)
        assert listener.spin_until(in_fault_state), (mode, listener.cell_status('ring'))
        status = listener.cell_status('ring')
        assert values_of(status)['state'] == 'fault'
        assert values_of(status)['last_fault'].startswith(kind)
        t_clear = listener.now_ns()
        # The other fingers keep publishing while the ring finger fails: a middle sample
        # taken after the fault was reported arrives before the fault is cleared.
        assert listener.spin_until(lambda: listener.after('middle', t_clear), 5.0), mode
        t_clear = listener.now_ns()
        bus.set_adc_fault('ring', 'none')
        # Allow for a sample already in flight when the fault was injected.
        published = [m for m in listener.after('ring', t_fault + 5_000_000)
                     if Time.from_msg(m.header.stamp).nanoseconds < t_clear]
        assert published == [], f'{mode}: a fault was published as a force'
        msg = first_force_after(listener, 'ring', t_clear)
        assert msg.wrench.force.z == pytest.approx(0.05, abs=LSB_N)
        assert listener.spin_until(
            lambda: listener.cell_status('ring').level == DiagnosticStatus.OK), mode
    assert all(abs(m.wrench.force.z - 0.05) <= LSB_N for m in listener.forces['ring'])
    overall = [s for a in listener.diagnostics for s in a.status if s.name == DRIVER]
    assert overall and any(s.level == DiagnosticStatus.ERROR for s in overall)


def test_run_time_parameter_changes_are_checked(processes, bus, listener, tmp_path):
    proc = start_driver(processes, bus, tmp_path)
    service = f'{DRIVER}/set_parameters'

    def set_param(name, value, kind):
        field = {ParameterType.PARAMETER_DOUBLE: 'double_value',
                 ParameterType.PARAMETER_INTEGER: 'integer_value'}[kind]
        pvalue = ParameterValue(type=kind, **{field: value})
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pvalue)])
        return listener.call(SetParameters, service, request, 20.0).results[0]

    refused = set_param('data_ready_timeout_s', 0.5, ParameterType.PARAMETER_DOUBLE)
    assert not refused.successful
    assert 'data_ready_timeout_s' in refused.reason and 'sample_period_s' in refused.reason
    refused = set_param('thumb.spi_hz', 100000, ParameterType.PARAMETER_INTEGER)
    assert not refused.successful
    accepted = set_param('index.scale_n_per_count', 2 * LSB_N, ParameterType.PARAMETER_DOUBLE)
    assert accepted.successful, accepted.reason
    bus.set_force('index', 0.04)
    t_set = listener.now_ns()
    msg = first_force_after(listener, 'index', t_set + 1_000_000)
    # The emulated chip still encodes with the true scale, so the reading doubles.
    assert msg.wrench.force.z == pytest.approx(0.08, abs=2 * LSB_N)
    assert proc.poll() is None


@pytest.mark.parametrize('params, names', [
    ({'plausible_force_n': -1.0}, ['plausible_force_n', '(0, 1000]']),
    ({'rate_sps': 40}, ['rate_sps', '10 or 80']),
    ({'index.gain': 'A32'}, ['index.gain', 'A128, A64, B32']),
    ({'data_ready_timeout_s': 0.3}, ['data_ready_timeout_s', 'sample_period_s']),
    ({'backend': 'spidev', 'ring.spi_bus': 1, 'ring.spi_device': 0},
     ['thumb.spi_bus/spi_device', 'ring.spi_bus/spi_device']),
])
def test_bad_parameter_stops_the_node_naming_it(processes, bus, tmp_path, params, names):
    proc = start_driver(processes, bus, tmp_path, **params)
    assert proc.wait(30.0) != 0
    output = processes.output(proc)
    for name in names:
        assert name in output, output


def test_bad_command_line_value_stops_the_node(processes, bus, tmp_path):
    # Without a node section to shadow it, -p reaches the node.
    proc = processes.start(MODULE, '-p', f'sim_bus:={bus.name}', '-p', 'tare_samples:=0')
    assert proc.wait(30.0) != 0
    output = processes.output(proc)
    assert 'tare_samples' in output and '[1, 1000]' in output, output
