"""
The pwm_driver node: start-up refusals in this process, and the executable over real DDS.

Every check reads what the register-level PCA9685 emulator put on the sim bus (duties, the
count of I2C writes), so the driver's real write sequence is in the loop.
"""

import signal
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool
# The DAC driver's probe, helpers and test node fixture serve this driver's topics as well.
from test_dac_driver import command_until_applied, Probe, ros, wait_for  # noqa: F401

from conftest import CONFIG, spin_until
from tcp_muscle_control.hw.pca9685 import CHANNELS, COUNTS, prescale_for
from tcp_muscle_control.nodes.hand import Hand, parse_args
from tcp_muscle_control.nodes.pwm_driver import PwmDriverNode
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.pwm import build_config, PWM_NODE_NAME, pwm_values
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.sim_bus import SimBus

MODULE = 'tcp_muscle_control.nodes.pwm_driver'
STALE_DUTY = 0.25


@pytest.fixture
def bus(domain_id):
    handle = SimBus.for_test(f'pwm{domain_id}')
    # As if an earlier run had left every output driven: the driver must turn them off.
    for channel in range(CHANNELS):
        handle.set_pwm_duty(channel, STALE_DUTY)
    yield handle
    handle.close()


@pytest.fixture(scope='module')
def config():
    return build_config(pwm_values(ParamFile(CONFIG).node_params(PWM_NODE_NAME)))


def make_node(context, bus, **params):
    overrides = [Parameter('sim_bus', value=bus.name)]
    overrides += [Parameter(k.replace('__', '.'), value=v) for k, v in params.items()]
    return PwmDriverNode(context=context, parameter_overrides=overrides)


@pytest.mark.dds
@pytest.mark.parametrize('params, match', [
    ({'i2c_address': 0x3F}, r"'i2c_address'.*\[64, 127\]"),
    ({'i2c_address': 0x80}, r"'i2c_address'.*\[64, 127\]"),
    ({'pwm_frequency_hz': 1600.0}, r"'pwm_frequency_hz'.*\[24, 1526\]"),
    ({'pwm_frequency_hz': 20.0}, r"'pwm_frequency_hz'.*\[24, 1526\]"),
    ({'supply_v': 0.0}, r"'supply_v'.*\(0, 100\]"),
    ({'supply_v': -5.0}, r"'supply_v'.*\(0, 100\]"),
    ({'middle__channel': 16}, r"'middle\.channel'.*\[0, 15\]"),
    ({'ring__channel': 0}, r'thumb\.channel and ring\.channel'),
])
def test_bad_start_up_value_names_it_and_writes_nothing(rclpy_context, bus, params, match):
    with pytest.raises(ParameterError, match=match):
        make_node(rclpy_context, bus, **params)
    assert bus.i2c_writes == 0
    assert bus.pwm_duties() == [STALE_DUTY] * CHANNELS


@pytest.mark.dds
def test_start_up_turns_everything_off_and_sets_the_frequency(rclpy_context, bus):
    node = make_node(rclpy_context, bus, pwm_frequency_hz=500.0)
    try:
        emu = node.emulator
        assert bus.pwm_duties() == [0.0] * CHANNELS
        assert emu.prescale == prescale_for(500.0) and not emu.asleep
        assert emu.early_restarts == 0 and emu.blocked_prescale_writes == 0
        result = node.supervisor.command('index', 36.0, 0.0)
        # 6 V of the 12 V rail: a quarter of the power, 1024 counts of 4096.
        assert result.applied.code == COUNTS // 4 and result.applied.voltage_squared == 36.0
        assert bus.pwm_duty(1) == 0.25
        writes = bus.i2c_writes
    finally:
        node.destroy_node()
    assert bus.pwm_duties() == [0.0] * CHANNELS
    assert bus.i2c_writes == writes + 1   # one ALL_LED_OFF write


def start_driver(processes, bus):
    extra = processes.log_dir / 'pwm_test_params.yaml'
    extra.write_text(f'{PWM_NODE_NAME}:\n  ros__parameters:\n    sim_bus: {bus.name}\n')
    return processes.start(MODULE, '--params-file', str(CONFIG), '--params-file', str(extra),
                           name='pwm_driver')


@pytest.mark.system
def test_bad_parameter_is_exit_2_naming_it(processes, bus):
    proc = processes.start(MODULE, '-p', f'sim_bus:={bus.name}', '-p', 'supply_v:=0.0',
                           name='pwm_driver')
    assert proc.wait(60) == 2
    assert "'supply_v'" in processes.output(proc)
    assert bus.i2c_writes == 0


@pytest.mark.system
def test_over_dds_ceiling_estop_and_off_on_sigterm(processes, bus, ros, config):  # noqa: F811
    node, executor = ros
    proc = start_driver(processes, bus)
    probe = Probe(node, ('index', 'little'))
    assert wait_for(lambda: bus.pwm_duties() == [0.0] * CHANNELS), processes.output(proc)
    assert wait_for(probe.connected, executor=executor), processes.output(proc)

    u = 20.0
    expected = config.fingers['index'].output.quantise(u, config.fingers['index'].ceiling_v)
    assert command_until_applied(probe, executor, 'index', u, expected.voltage_squared)
    assert bus.pwm_duty(1) == pytest.approx(expected.code / COUNTS)
    assert abs(expected.voltage_squared - u) <= 144.0 / COUNTS / 2

    ceiling = config.fingers['little'].ceiling_v
    top = config.fingers['little'].output.quantise(1000.0, ceiling)
    assert top.clamped and top.voltage_squared <= ceiling ** 2
    assert command_until_applied(probe, executor, 'little', 1000.0, top.voltage_squared)
    assert bus.pwm_duty(4) * 144.0 <= ceiling ** 2

    client = node.create_client(SetBool, '/hand/estop')
    assert client.wait_for_service(timeout_sec=15.0)
    future = client.call_async(SetBool.Request(data=True))
    assert spin_until(executor, future.done, 15.0)
    assert future.result().success
    assert bus.pwm_duties() == [0.0] * CHANNELS
    future = client.call_async(SetBool.Request(data=False))
    assert spin_until(executor, future.done, 15.0)
    probe.applied['index'].clear()
    assert command_until_applied(probe, executor, 'index', u, expected.voltage_squared)
    assert bus.pwm_duty(1) == pytest.approx(expected.code / COUNTS)

    assert processes.stop(proc, signal.SIGTERM) == 0
    assert bus.pwm_duties() == [0.0] * CHANNELS
    assert 'full off; exiting' in processes.output(proc)


@pytest.mark.dds
def test_hand_with_the_pwm_driver_drives_the_simulated_muscle(rclpy_context, domain_id):
    with SimBus.for_test(f'handpwm{domain_id}') as bus:
        hand = Hand('sim', bus.name, context=rclpy_context, fingers=(),
                    muscle_driver='pwm')
        executor = SingleThreadedExecutor(context=rclpy_context)
        try:
            assert isinstance(hand.dac, PwmDriverNode)
            sim = next(n for n in hand.nodes if n.get_name() == 'muscle_sim')
            assert sim.plant.drive == 'pwm'
            for node in hand.nodes:
                executor.add_node(node)
            hand.dac.supervisor.command('index', 36.0, time.monotonic())
            assert bus.pwm_duty(1) == 0.25
            # The simulator turns the duty into the muscle's mean power: 6 V of 12 V.
            assert spin_until(executor, lambda: bus.true_force('index') > 0.01, 10.0)
            assert sim.plant.muscle_v['index'] == pytest.approx(6.0)
            assert bus.true_force('thumb') == 0.0
        finally:
            executor.shutdown()
            hand.shutdown()
        assert bus.pwm_duties() == [0.0] * CHANNELS


@pytest.mark.unit
def test_hand_option_chooses_the_muscle_driver():
    assert parse_args([])[0].muscle_driver == 'dac'
    assert parse_args(['--muscle-driver', 'pwm'])[0].muscle_driver == 'pwm'
    with pytest.raises(SystemExit):
        parse_args(['--muscle-driver', 'relay'])
