"""
Scale calibration with a known weight: the pure rule, and the service over real DDS.

Over DDS the load-cell driver and the muscle simulator run as their own processes on the sim
backend. The emulated thumb cell's true scale is 10 % off the configured one and its offset
1234 counts off, so the tare and the calibration have something to find; the known weight is
the simulator's ``thumb.external_force_n``, set through its parameter service.
"""

from pathlib import Path

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger
# A test node and its executor.
from test_dac_driver import ros  # noqa: F401
import yaml

from conftest import CONFIG, spin_until
from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
from tcp_muscle_control.params.calibration import (calibrate_scale, fragment_text,
                                                   reference_force_n, STANDARD_GRAVITY)
from tcp_muscle_control.params.load_cell import DEFAULT_SCALE_N_PER_COUNT
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.sim_bus import SimBus

SCALE_FACTOR = 1.1
TRUE_SCALE = DEFAULT_SCALE_N_PER_COUNT * SCALE_FACTOR
REFERENCE_N = 0.5
NODE = '/hand/load_cell_driver'


@pytest.mark.unit
def test_reference_is_a_force_or_a_mass_times_g():
    assert reference_force_n(0.5, 0.0) == 0.5
    assert reference_force_n(0.0, 0.02) == pytest.approx(0.02 * STANDARD_GRAVITY)
    with pytest.raises(ParameterError, match='neither'):
        reference_force_n(0.0, 0.0)
    with pytest.raises(ParameterError, match='both'):
        reference_force_n(0.1, 0.1)


@pytest.mark.unit
@pytest.mark.parametrize('counts, saturated, reason', [
    ([10_000] * 10, 0, ''),
    ([10_000] * 9, 0, 'too few samples'),
    ([10_000] * 10, 1, 'saturated'),
    ([500] * 10, 0, 'too small to resolve'),
    ([-10_000] * 10, 0, 'wrong sign'),
    ([9_000, 11_000] * 5, 0, 'unsettled'),
])
def test_calibration_rule_and_each_refusal(counts, saturated, reason):
    result = calibrate_scale(counts, 0.0, 1.0, 10, 0.02, 1000.0, saturated)
    assert result.reason == reason
    if not reason:
        assert result.scale_n_per_count == pytest.approx(1.0 / 10_000)
    else:
        assert result.scale_n_per_count is None and reason in result.message


@pytest.mark.unit
def test_fragment_is_a_params_file_for_the_node():
    text = fragment_text(NODE, {'thumb': (12.5, 3.7e-6), 'index': (-3.0, 3.45e-6)})
    doc = yaml.safe_load(text)
    assert doc == {NODE: {'ros__parameters': {
        'thumb': {'offset_counts': 12.5, 'scale_n_per_count': 3.7e-6},
        'index': {'offset_counts': -3.0, 'scale_n_per_count': 3.45e-6}}}}


def start_nodes(processes, bus, fragment):
    extra = processes.log_dir / 'calibration_params.yaml'
    extra.write_text(yaml.safe_dump({
        NODE: {'ros__parameters': {
            'sim_bus': bus.name, 'rate_sps': 80, 'sample_period_s': 0.05,
            'data_ready_timeout_s': 0.04, 'calibration_file': str(fragment),
            'calibration': {'force_n': REFERENCE_N, 'samples': 10},
            'thumb': {'sim_scale_factor': SCALE_FACTOR, 'sim_offset_error_counts': 1234.0}}},
        '/hand/muscle_sim': {'ros__parameters': {'sim_bus': bus.name}}}))
    files = ('--params-file', str(CONFIG), '--params-file', str(extra))
    sim = processes.start('tcp_muscle_control.nodes.muscle_sim', *files, name='muscle_sim')
    driver = processes.start('tcp_muscle_control.nodes.load_cell_driver', *files,
                             name='load_cell_driver')
    return sim, driver


def call(executor, client, request, timeout_s=30.0):
    future = client.call_async(request)
    assert spin_until(executor, future.done, timeout_s)
    return future.result()


def set_sim(executor, client, **values):
    params = []
    for name, value in values.items():
        if isinstance(value, bool):
            pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        params.append(ParameterMsg(name=name.replace('__', '.'), value=pv))
    results = call(executor, client, SetParameters.Request(parameters=params)).results
    assert all(r.successful for r in results), results


@pytest.mark.system
def test_calibrate_scale_over_dds_finds_the_scale_and_refuses(
        processes, bus, ros, tmp_path, rclpy_context):  # noqa: F811
    node, executor = ros
    fragment = tmp_path / 'calibration' / 'hand.yaml'
    sim, driver = start_nodes(processes, bus, fragment)
    tare = node.create_client(Trigger, '/hand/thumb/tare')
    calibrate = node.create_client(Trigger, '/hand/thumb/calibrate_scale')
    save = node.create_client(Trigger, f'{NODE}/save_calibration')
    sim_params = node.create_client(SetParameters, '/hand/muscle_sim/set_parameters')
    for client in (tare, calibrate, save, sim_params):
        assert client.wait_for_service(timeout_sec=30.0), processes.output(driver)

    assert spin_until(executor, lambda: bus.sim_seq > 0, 15.0), processes.output(sim)
    result = call(executor, tare, Trigger.Request())
    assert result.success, result.message

    # No weight on: nothing to resolve.
    result = call(executor, calibrate, Trigger.Request())
    assert not result.success and 'too small to resolve' in result.message, result.message

    # The known weight.
    set_sim(executor, sim_params, thumb__external_force_n=REFERENCE_N)
    assert spin_until(executor, lambda: bus.force('thumb') == pytest.approx(REFERENCE_N), 15.0)
    result = call(executor, calibrate, Trigger.Request())
    assert result.success, result.message

    # A swinging weight: the paper's noise, made 0.2 N wide.
    set_sim(executor, sim_params, noise_enabled=True, noise_n=0.2)
    result = call(executor, calibrate, Trigger.Request())
    assert not result.success and 'unsettled' in result.message, result.message

    # Far beyond the cell's range: the ADC saturates.
    set_sim(executor, sim_params, noise_enabled=False, thumb__external_force_n=100.0)
    result = call(executor, calibrate, Trigger.Request())
    assert not result.success and 'saturated' in result.message, result.message

    result = call(executor, save, Trigger.Request())
    assert result.success, result.message
    doc = yaml.safe_load(Path(fragment).read_text(encoding='utf-8'))
    cells = doc[NODE]['ros__parameters']
    scale = cells['thumb']['scale_n_per_count']
    # Within quantisation: the tare and the loaded mean are each within half a count.
    delta_counts = REFERENCE_N / TRUE_SCALE
    print(f'thumb: scale {scale:.7g} N/count, true {TRUE_SCALE:.7g}, relative error '
          f'{abs(scale - TRUE_SCALE) / TRUE_SCALE:.2g}, quantisation bound {1 / delta_counts:.2g}')
    assert abs(scale - TRUE_SCALE) / TRUE_SCALE <= 1.0 / delta_counts, scale
    assert cells['thumb']['offset_counts'] == pytest.approx(1234.0, abs=0.5)
    assert cells['index']['scale_n_per_count'] == DEFAULT_SCALE_N_PER_COUNT

    # The fragment loads after the hand config and wins.
    with SimBus.for_test('calload') as other:
        loaded = LoadCellDriver(context=rclpy_context,
                                cli_args=['--ros-args', '--params-file', str(CONFIG),
                                          '--params-file', str(fragment)],
                                parameter_overrides=[Parameter('sim_bus', value=other.name)])
        try:
            assert loaded.cells['thumb'].calibration.scale_n_per_count == scale
            assert loaded.cells['thumb'].calibration.offset_counts == (
                cells['thumb']['offset_counts'])
            # Without a calibration_file there is nowhere to save: refused, with the reason.
            refused = loaded._save_calibration(Trigger.Request(), Trigger.Response())
            assert not refused.success and 'calibration_file' in refused.message
        finally:
            loaded.destroy_node()
