"""The load-cell driver node in this process: a fresh Context, bounded spin_once loops."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_srvs.srv import Trigger

from conftest import spin_until
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
from tcp_muscle_control.params.load_cell import DEFAULT_SCALE_N_PER_COUNT
from tcp_muscle_control.params.spec import ParameterError


pytestmark = pytest.mark.dds

FAST = [Parameter('rate_sps', value=80), Parameter('sample_period_s', value=0.05),
        Parameter('data_ready_timeout_s', value=0.04),
        Parameter('diagnostics_period_s', value=0.2)]


@pytest.fixture
def rig(rclpy_context, bus):
    """The driver and a listener node sharing one executor."""
    made = []

    def make(*overrides):
        driver = LoadCellDriver(context=rclpy_context, parameter_overrides=[
            Parameter('sim_bus', value=bus.name), *FAST, *overrides])
        listener = Node('listener', context=rclpy_context)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(driver)
        executor.add_node(listener)
        forces = {f: [] for f in FINGERS}
        diags = []
        for f in FINGERS:
            listener.create_subscription(
                WrenchStamped, f'/hand/{f}/force',
                lambda m, f=f: forces[f].append(m.wrench.force.z), qos_profile_sensor_data)
        listener.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
        made.append((executor, driver, listener))
        return executor, driver, listener, forces, diags

    yield make
    for executor, driver, listener in made:
        executor.shutdown()
        driver.destroy_node()
        listener.destroy_node()


def status(diags, name):
    for array in reversed(diags):
        for s in array.status:
            if s.name == name:
                return s
    return None


def call(executor, listener, name, timeout_s=10.0):
    client = listener.create_client(Trigger, name)
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, timeout_s)
    return future.result()


def test_tare_fails_cleanly_without_clean_samples(rig, bus):
    executor, driver, listener, forces, diags = rig(Parameter('tare_samples', value=3))
    assert spin_until(executor, lambda: forces['little'], 10.0)
    bus.set_adc_fault('little', 'no_data_ready')
    response = call(executor, listener, '/hand/little/tare')
    assert not response.success and '0 of 3' in response.message
    assert driver.get_parameter('little.offset_counts').value == 0.0
    # The other fingers kept being sampled while the tare waited.
    before = len(forces['index'])
    assert spin_until(executor, lambda: len(forces['index']) > before, 5.0)
    bus.set_adc_fault('little', 'none')
    bus.set_force('little', 0.0)
    response = call(executor, listener, '/hand/little/tare')
    assert response.success, response.message


def test_missing_simulator_heartbeat_is_a_warning(rig, bus):
    executor, driver, listener, forces, diags = rig()
    name = driver.get_fully_qualified_name()
    assert spin_until(executor, lambda: status(diags, name) is not None, 10.0)
    s = status(diags, name)
    assert s.level == DiagnosticStatus.WARN and 'heartbeat' in s.message
    listener.create_timer(0.05, bus.beat)
    assert spin_until(executor, lambda: status(diags, name).level == DiagnosticStatus.OK, 10.0)
    values = {kv.key: kv.value for kv in status(diags, name).values}
    assert values['simulator_alive'] == 'True' and values['backend'] == 'sim'


def test_spike_filter_switched_on_at_run_time(rig, bus):
    executor, driver, listener, forces, diags = rig()
    bus.set_force('middle', 0.1)
    # Spikes inside the plausibility bound (2 N) reach the topic without the filter...
    bus.set_adc_fault('middle', 'spike', every=3, value_n=0.5)
    assert spin_until(executor, lambda: any(f > 0.5 for f in forces['middle']), 10.0)
    result = driver.set_parameters([Parameter('spike_filter', value=True)])[0]
    assert result.successful
    count = len(forces['middle'])
    assert spin_until(executor, lambda: len(forces['middle']) > count + 12, 10.0)
    # ...and none with it: the median of three never picks an isolated spike.
    filtered = forces['middle'][count + 2:]
    assert all(abs(f - 0.1) <= DEFAULT_SCALE_N_PER_COUNT for f in filtered)


def test_run_time_change_is_all_or_nothing(rig, bus):
    executor, driver, listener, forces, diags = rig()
    results = driver.set_parameters_atomically([
        Parameter('index.scale_n_per_count', value=2e-6),
        Parameter('data_ready_timeout_s', value=1.0)])
    assert not results.successful and 'data_ready_timeout_s' in results.reason
    assert driver.get_parameter('index.scale_n_per_count').value == DEFAULT_SCALE_N_PER_COUNT
    assert driver.cells['index'].calibration.scale_n_per_count == DEFAULT_SCALE_N_PER_COUNT


def test_constructor_refuses_bad_values(rclpy_context, bus):
    with pytest.raises(ParameterError, match='ring.offset_counts'):
        LoadCellDriver(context=rclpy_context, parameter_overrides=[
            Parameter('sim_bus', value=bus.name), Parameter('ring.offset_counts', value=1e9)])


def test_tare_refuses_at_once_where_coroutines_cannot_run(rclpy_context, bus):
    # As the hand builds it for the events executor, which cannot run the tare coroutine.
    driver = LoadCellDriver(context=rclpy_context, coroutine_services=False,
                            parameter_overrides=[Parameter('sim_bus', value=bus.name), *FAST])
    listener = Node('listener', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(driver)
    executor.add_node(listener)
    try:
        response = call(executor, listener, '/hand/index/tare')
        assert not response.success and 'single or multi' in response.message
        assert driver.get_parameter('index.offset_counts').value == 0.0
    finally:
        executor.shutdown()
        driver.destroy_node()
        listener.destroy_node()
