"""
The bit-banged HX711 (two GPIO lines) against its line-level emulator.

The protocol code is the driver's own (hw/hx711_gpio.py); the chip is the emulator on a
sim bus, on a clock the test controls, so the over-long PD_SCK high phase (a pre-emption
between the two edges of a pulse) is injected exactly where it is wanted.
"""

import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
# Emulated time that stands still unless the test (or a sleep) moves it.
from test_hx711 import FakeClock

from conftest import spin_until
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.hx711 import Calibration, LoadCell, ProtocolBreak, Saturated, to_signed
from tcp_muscle_control.hw.hx711_gpio import (ClockStretched, GpiodLines, GpioError, Hx711Gpio,
                                              MAX_HIGH_S)
from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
from tcp_muscle_control.params.load_cell import all_specs, check_load_cell_values
from tcp_muscle_control.params.spec import ParameterError, validate_values
from tcp_muscle_control.sim.hx711_emulator import Hx711LineEmulator
from tcp_muscle_control.sim.sim_bus import SimBus

SCALE = 3.45e-6
OFFSET = 1000.0


@pytest.fixture
def rig():
    with SimBus.for_test('hx711gpio') as bus:
        clock = FakeClock()
        emu = Hx711LineEmulator(bus, 'index', offset_counts=OFFSET, scale_n_per_count=SCALE,
                                rate_sps=80, clock=clock)
        chip = Hx711Gpio(emu, rate_sps=80, sleep=clock.sleep)
        chip.reset()
        yield bus, clock, emu, chip


def next_conversion(clock, chip):
    """Let the next conversion finish, as the chip's data rate does."""
    clock.sleep(1.0 / 80)
    assert chip.ready()


@pytest.mark.unit
def test_reads_the_force_in_25_pulses_and_dout_is_data_ready(rig):
    bus, clock, emu, chip = rig
    bus.set_force('index', 0.2)
    assert not chip.ready()  # just reset: the first conversion is not done yet
    clock.sleep(0.06)        # past the 50 ms settling of 80 SPS
    assert chip.ready()
    conv = chip.read()
    assert conv.settled and conv.counts == round(OFFSET + 0.2 / SCALE)
    assert emu.pulses == 25
    # Read once, the same conversion is not ready again.
    assert not chip.ready()
    next_conversion(clock, chip)
    assert chip.read().counts == conv.counts


@pytest.mark.unit
@pytest.mark.parametrize('gain, ratio', [('A64', 0.5), ('B32', 0.0)])
def test_gain_pulses_select_the_next_conversion(rig, gain, ratio):
    bus, clock, emu, chip = rig
    bus.set_force('index', 0.1)
    clock.sleep(0.06)
    chip.set_gain(gain)
    chip.read()                      # 26 or 27 pulses: the next conversion uses them
    next_conversion(clock, chip)
    assert emu.selection == gain
    conv = chip.read()
    assert not conv.settled          # a gain change settles again
    assert conv.counts == round((OFFSET + 0.1 / SCALE) * ratio)


@pytest.mark.unit
def test_a_pd_sck_high_over_50_us_discards_the_conversion(rig):
    bus, clock, emu, chip = rig
    bus.set_force('index', 0.05)
    clock.sleep(0.06)
    cell = LoadCell(chip, Calibration(OFFSET, SCALE))
    emu.stretch(7, MAX_HIGH_S + 5e-6)  # 55 us: too long, but the chip stays powered
    assert chip.ready()
    sample = cell.process(clock(), chip.read)
    assert isinstance(sample.fault, ClockStretched) and sample.fault.pulse == 7
    assert not sample.ok and sample.force_n is None
    assert cell.fault_kinds['clock_stretched'] == 1 and emu.power_downs == 1  # the reset
    # The next conversion is clean and trusted again.
    next_conversion(clock, chip)
    sample = cell.process(clock(), chip.read)
    assert sample.ok and sample.force_n == pytest.approx(0.05, abs=SCALE)


@pytest.mark.unit
def test_over_60_us_the_chip_powers_down_and_the_driver_assumes_a_reset(rig):
    bus, clock, emu, chip = rig
    bus.set_force('index', 0.05)
    clock.sleep(0.06)
    chip.set_gain('A64')
    chip.read()
    next_conversion(clock, chip)
    cell = LoadCell(chip, Calibration(OFFSET, SCALE))
    emu.stretch(3, 200e-6)            # descheduled for 200 us with PD_SCK high
    sample = cell.process(clock(), chip.read)
    assert isinstance(sample.fault, ClockStretched)
    assert emu.power_downs == 2 and emu.selection == 'A128'
    # The chip restarted: nothing is ready until its first conversion, then it settles.
    assert not chip.ready()
    next_conversion(clock, chip)
    assert chip.pending_gain == 'A128'
    assert not cell.process(clock(), chip.read).ok      # settling after the reset
    clock.sleep(0.06)
    assert chip.ready() and cell.process(clock(), chip.read).ok


@pytest.mark.unit
def test_faults_of_the_line_protocol(rig):
    bus, clock, emu, chip = rig
    clock.sleep(0.06)
    bus.set_adc_fault('index', 'protocol_break')
    with pytest.raises(ProtocolBreak):
        chip.read()
    bus.set_adc_fault('index', 'saturate_high')
    next_conversion(clock, chip)
    with pytest.raises(Saturated):
        chip.read()
    bus.set_adc_fault('index', 'no_data_ready')
    clock.sleep(0.1)
    assert not chip.ready()
    bus.set_adc_fault('index', 'none')
    assert chip.ready() and to_signed(chip.read().counts) == round(OFFSET)


@pytest.mark.unit
def test_gpiod_lines_name_the_chip_when_they_cannot_be_requested(tmp_path):
    with pytest.raises(GpioError, match='gpiochip9'):
        GpiodLines(str(tmp_path / 'gpiochip9'), 5, 6)


@pytest.mark.unit
def test_gpiod_wiring_needs_a_line_per_signal():
    values = validate_values(all_specs(), {'backend': 'gpiod', 'ring.dout_line': 5})
    with pytest.raises(ParameterError, match=r'thumb\.pd_sck_line and ring\.dout_line'):
        check_load_cell_values(values)


@pytest.mark.dds
def test_driver_on_the_line_emulators_publishes_and_counts_a_stretch(rclpy_context):
    with SimBus.for_test('lcgpio') as bus:
        for finger in FINGERS:
            bus.set_force(finger, 0.01)
        node = LoadCellDriver(context=rclpy_context, parameter_overrides=[
            Parameter('backend', value='sim_gpiod'), Parameter('sim_bus', value=bus.name),
            Parameter('rate_sps', value=80), Parameter('sample_period_s', value=0.05),
            Parameter('data_ready_timeout_s', value=0.04)])
        sent = []
        node.wire_sample_sink('thumb', sent.append)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        try:
            cell = node.cells['thumb']
            assert spin_until(executor, lambda: len(sent) >= 3, 20.0)
            assert sent[-1].wrench.force.z == pytest.approx(0.01, abs=1e-5)
            node.ports['thumb'].stretch(10, 300e-6)
            assert spin_until(executor, lambda: cell.fault_kinds['clock_stretched'] >= 1,
                              20.0)
            # Nothing stretched was published: every message is a valid sample.
            assert len(sent) == cell.sample_count
            status = node._cell_status('thumb', time.monotonic(), 1.0)
            values = {kv.key: kv.value for kv in status.values}
            assert int(values['discarded_clock_stretched']) >= 1
            assert float(values['longest_pd_sck_high_us']) >= 300.0
            assert 'clock_stretched' in values['faults_by_kind']
            count = len(sent)
            assert spin_until(executor, lambda: len(sent) > count + 2, 20.0)
        finally:
            executor.shutdown()
            node.destroy_node()
