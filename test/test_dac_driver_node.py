"""The dac_driver node in this process, on a fresh Context: parameters at start-up and run time."""

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from conftest import spin_until
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.nodes.common import COMMAND_QOS
from tcp_muscle_control.nodes.dac_driver import DacDriverNode
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.dds


@pytest.fixture
def bus(domain_id):
    with SimBus.for_test(f'dacnode{domain_id}') as handle:
        for channel in range(CHANNELS):
            handle.set_dac_voltage(channel, 0.7)
        yield handle


def make_node(context, bus, **params):
    overrides = [Parameter('sim_bus', value=bus.name)]
    overrides += [Parameter(k.replace('__', '.'), value=v) for k, v in params.items()]
    return DacDriverNode(context=context, parameter_overrides=overrides)


def test_start_up_zeroes_and_destroy_zeroes(rclpy_context, bus):
    node = make_node(rclpy_context, bus)
    try:
        assert bus.dac_voltages() == [0.0] * CHANNELS
        node.supervisor.command('index', 25.0, 0.0)
        assert bus.dac_voltage(1) > 0.0
    finally:
        node.destroy_node()
    assert bus.dac_voltages() == [0.0] * CHANNELS


@pytest.mark.parametrize('params, match', [
    ({'index__v_ceiling_v': 31.0}, r"'index\.v_ceiling_v'.*\[0, 30\]"),
    ({'command_timeout_s': 0.0}, r"'command_timeout_s'.*\(0, 60\]"),
    ({'backend': 'usb'}, r"'backend'.*spidev, sim"),
    ({'ring__channel': 0}, r'thumb\.channel and ring\.channel'),
])
def test_bad_start_up_value_stops_the_node_naming_it(rclpy_context, bus, params, match):
    with pytest.raises(ParameterError, match=match):
        make_node(rclpy_context, bus, **params)
    # Refused before the chip was touched: the stale voltages are still there.
    assert bus.dac_voltages() == [0.7] * CHANNELS


def test_run_time_changes_are_validated_and_applied_at_once(rclpy_context, bus):
    node = make_node(rclpy_context, bus)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        node.supervisor.command('ring', 49.0, 0.0)
        cfg = node.config
        high = cfg.muscle_volts('ring', bus.dac_voltage(3))
        assert high > 6.0

        bad = node.set_parameters([Parameter('ring.v_ceiling_v', value=-2.0)])[0]
        # Refused by the descriptor's range, in rclpy's words (they name range and value).
        assert not bad.successful and 'ring.v_ceiling_v' in bad.reason and '30' in bad.reason
        # Inside the descriptor's inclusive range, outside the spec's exclusive minimum.
        zero = node.set_parameters([Parameter('command_timeout_s', value=0.0)])[0]
        assert not zero.successful and "'command_timeout_s'" in zero.reason
        assert '(0, 60]' in zero.reason
        ro = node.set_parameters([Parameter('ring.channel', value=6)])[0]
        assert not ro.successful and 'read-only' in ro.reason
        assert node.config.fingers['ring'].channel == 3

        # All or nothing: one bad value refuses the good one with it.
        mixed = node.set_parameters_atomically([Parameter('ring.v_ceiling_v', value=4.0),
                                                Parameter('log_throttle_s', value=-1.0)])
        assert not mixed.successful
        assert node.config.fingers['ring'].ceiling_v == 8.0

        ok = node.set_parameters([Parameter('ring.v_ceiling_v', value=4.0)])[0]
        assert ok.successful, ok.reason
        assert node.config.fingers['ring'].ceiling_v == 4.0
        # The held output was lowered at once, not at the next command.
        assert 0.0 < cfg.muscle_volts('ring', bus.dac_voltage(3)) <= 4.0
    finally:
        executor.shutdown()
        node.destroy_node()
    assert bus.dac_voltages() == [0.0] * CHANNELS


def test_diagnostics_cover_every_finger_and_the_driver(rclpy_context, bus):
    node = make_node(rclpy_context, bus)
    try:
        node.set_estop(True, 'test')
        statuses = {s.name: s for s in node.diagnostic_statuses()}
        assert set(statuses) == {'/hand/dac_driver', *(f'/hand/dac_driver: {f}'
                                                       for f in FINGERS)}
        for name, st in statuses.items():
            keys = {kv.key for kv in st.values}
            assert 'estop' in keys
            if name != '/hand/dac_driver':
                assert {'command_rate_hz', 'last_fault', 'guard_state',
                        'guard_heat_v2'} <= keys
                assert st.level == b'\x01' and 'e-stop' in st.message
    finally:
        node.destroy_node()


def test_missing_spi_device_is_a_clean_error(rclpy_context, bus):
    # No TLV5628 on this machine: the spidev backend must fail with a message, not hang.
    with pytest.raises(SpiError, match='/dev/spidev9.9'):
        make_node(rclpy_context, bus, backend='spidev', spi_bus=9, spi_device=9)


def test_direct_command_is_applied_once_and_other_publishers_still_apply(rclpy_context, bus):
    node = make_node(rclpy_context, bus)
    peer = Node('peer', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(peer)
    applied = []
    peer.create_subscription(Float64, '/hand/index/applied_voltage_squared',
                             lambda m: applied.append(m.data), COMMAND_QOS)
    pub = peer.create_publisher(Float64, '/hand/index/voltage_squared', COMMAND_QOS)
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
        # As a wired controller does: the DAC first, then the same message on the topic.
        msg = Float64(data=4.0)
        node.direct_command('index', msg)
        pub.publish(msg)
        assert bus.dac_voltage(1) > 0.0
        assert spin_until(executor, lambda: node.dropped_echoes == 1 and applied, 10.0)
        executor.spin_once(timeout_sec=0.2)
        assert applied == [applied[0]] and applied[0] > 0.0
        # A command the driver was not handed (another publisher's) is applied.
        before = bus.dac_voltage(1)
        pub.publish(Float64(data=9.0))
        assert spin_until(executor, lambda: len(applied) == 2, 10.0)
        assert bus.dac_voltage(1) > before and node.dropped_echoes == 1
        assert node.direct_commands == 1
    finally:
        executor.shutdown()
        peer.destroy_node()
        node.destroy_node()
