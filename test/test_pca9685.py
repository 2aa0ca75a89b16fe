"""PCA9685 at the register level: prescale, duty words, sleep/restart order, all-off, emulator."""

import errno
import math

import pytest

from tcp_muscle_control.backends.pwm import write_all_off
from tcp_muscle_control.hw import pca9685 as chip
from tcp_muscle_control.hw.pca9685 import (COUNTS, counts_of, duty_words, frequency_of, Pca9685,
                                           prescale_for, PwmOutput)
from tcp_muscle_control.params.pwm import all_specs, build_config, pwm_values
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.pca9685_emulator import Pca9685Emulator
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.unit


class Clock:
    """A clock the sleep function advances, so the 500 us wait is visible to the emulator."""

    def __init__(self):
        self.t = 100.0
        self.slept = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += s


@pytest.mark.parametrize('freq, prescale', [
    # round(25 MHz / (4096 f)) - 1, the datasheet's formula, worked by hand.
    (200.0, 30), (50.0, 121), (1000.0, 5), (1526.0, 3), (24.0, 253), (60.0, 101)])
def test_prescale_for_a_frequency(freq, prescale):
    assert prescale_for(freq) == prescale
    assert prescale == round(25e6 / (4096 * freq)) - 1
    # The frequency it gives is the nearest the chip can make.
    assert abs(frequency_of(prescale) - freq) <= abs(frequency_of(prescale + 1) - freq)


@pytest.mark.parametrize('freq', [1600.0, 20.0, 0.0, math.nan])
def test_prescale_outside_the_chip_range_is_refused(freq):
    with pytest.raises(ValueError):
        prescale_for(freq)


@pytest.mark.parametrize('counts, words', [
    (0, [0x00, 0x00, 0x00, 0x10]),      # full off: bit 4 of LEDn_OFF_H
    (4096, [0x00, 0x10, 0x00, 0x00]),   # full on: bit 4 of LEDn_ON_H
    (1, [0x00, 0x00, 0x01, 0x00]),
    (2048, [0x00, 0x00, 0x00, 0x08]),
    (4095, [0x00, 0x00, 0xFF, 0x0F]),
])
def test_duty_words_and_back(counts, words):
    assert duty_words(counts) == words
    assert counts_of(words) == counts


def test_full_off_wins_and_a_shifted_on_time_counts_modulo_4096():
    assert counts_of([0, 0x10, 0, 0x10]) == 0
    # ON at 4000, OFF at 100: on for 196 counts across the period's end.
    assert counts_of([4000 & 0xFF, 4000 >> 8, 100, 0]) == 196
    with pytest.raises(ValueError):
        duty_words(4097)


def test_duty_is_v2_over_supply_squared_and_never_above_the_ceiling():
    out = PwmOutput(3, 12.0)
    q = out.quantise(36.0, 8.0)  # (6 V)^2 of a 12 V supply: a quarter of the power
    assert (q.code, q.voltage_squared, q.clamped) == (1024, 36.0, False)
    step = 144.0 / COUNTS
    for u in (0.0, 0.01, 1.0, 10.3, 50.0, 63.99):
        q = out.quantise(u, 8.0)
        assert q.voltage_squared == pytest.approx(q.code / COUNTS * 144.0)
        assert abs(q.voltage_squared - u) <= step / 2 + 1e-12
    top = out.quantise(1000.0, 8.0)
    assert top.clamped and top.voltage_squared <= 64.0
    assert out.voltage_squared(top.code + 1) > 64.0
    assert out.quantise(1000.0, 30.0).code == COUNTS   # clamped to duty 1 by the supply
    assert out.quantise(5.0, 0.0).code == 0
    with pytest.raises(ValueError):
        PwmOutput(0, 0.0)


def test_start_order_sleep_prescale_wake_wait_restart():
    clock = Clock()
    emu = Pca9685Emulator(clock=clock)
    assert emu.asleep  # power-on state
    dev = Pca9685(emu, 0x40, sleep=clock.sleep)
    dev.start(200.0)
    registers = [r for r, _ in emu.log]
    # All off first, then MODE2, MODE1 asleep, PRE_SCALE, MODE1 awake, MODE1 RESTART.
    assert emu.log[0] == (chip.ALL_LED_OFF_H, chip.FULL)
    assert registers == [chip.ALL_LED_OFF_H, chip.MODE2, chip.MODE1, chip.PRE_SCALE,
                         chip.MODE1, chip.MODE1]
    assert emu.log[2][1] & chip.SLEEP and emu.log[2][1] & chip.AI
    assert not emu.log[4][1] & chip.SLEEP
    assert emu.log[5][1] & chip.RESTART
    assert clock.slept == [chip.OSC_SETTLE_S]
    assert emu.prescale == 30 and emu.blocked_prescale_writes == 0
    assert emu.early_restarts == 0 and not emu.asleep
    assert emu.duty == [0.0] * chip.CHANNELS


def test_emulator_blocks_prescale_while_awake_and_counts_an_early_restart():
    clock = Clock()
    emu = Pca9685Emulator(clock=clock)
    emu.write_byte_data(0x40, chip.MODE1, chip.AI)          # wake without a prescale
    emu.write_byte_data(0x40, chip.PRE_SCALE, 5)
    assert emu.prescale == chip.PRESCALE_POWER_ON and emu.blocked_prescale_writes == 1
    emu.write_byte_data(0x40, chip.MODE1, chip.AI | chip.RESTART)  # no 500 us wait
    assert emu.early_restarts == 1


def test_sleep_pauses_running_channels_until_restart():
    clock = Clock()
    emu = Pca9685Emulator(clock=clock)
    dev = Pca9685(emu, 0x40, sleep=clock.sleep)
    dev.start(100.0)
    dev.write({2: 1000, 5: COUNTS})
    assert emu.duty[2] == pytest.approx(1000 / COUNTS) and emu.duty[5] == 1.0
    emu.write_byte_data(0x40, chip.MODE1, chip.AI | chip.SLEEP)
    assert emu.read_byte_data(0x40, chip.MODE1) & chip.RESTART
    assert emu.duty[2] == 0.0 and emu.duty[5] == 1.0   # no PWM without the oscillator
    emu.write_byte_data(0x40, chip.MODE1, chip.AI)
    assert emu.duty[2] == 0.0                          # paused until RESTART
    clock.sleep(chip.OSC_SETTLE_S)
    emu.write_byte_data(0x40, chip.MODE1, chip.AI | chip.RESTART)
    assert emu.duty[2] == pytest.approx(1000 / COUNTS)
    assert not emu.read_byte_data(0x40, chip.MODE1) & chip.RESTART


def test_block_write_needs_auto_increment_and_all_led_off_reaches_every_channel():
    emu = Pca9685Emulator()
    emu.write_byte_data(0x40, chip.MODE1, 0)  # awake, AI off
    emu.write_i2c_block_data(0x40, chip.led_register(0), duty_words(2048))
    # Without AI every byte landed on LED0_ON_L: the channel never got its OFF word.
    assert emu.counts(0) == 0
    dev = Pca9685(emu, 0x40)
    dev.start(200.0)
    dev.write({ch: 100 * (ch + 1) for ch in range(chip.CHANNELS)})
    assert [emu.counts(ch) for ch in range(chip.CHANNELS)] == [100 * (c + 1) for c in range(16)]
    dev.all_off()
    assert emu.duty == [0.0] * chip.CHANNELS
    assert emu.read_byte_data(0x40, chip.ALL_LED_OFF_H) == 0  # write-only register
    with pytest.raises(OSError) as err:
        emu.write_byte_data(0x41, chip.MODE1, 0)
    assert err.value.errno == errno.EREMOTEIO


def test_emulator_on_the_bus_keeps_outputs_across_restarts_and_reports_duties():
    with SimBus.for_test('pca') as bus:
        first = Pca9685(Pca9685Emulator(bus), 0x40)
        first.start(200.0)
        first.write({1: 2048})
        assert bus.pwm_duty(1) == 0.5
        # A new process finds the chip still driving, as hardware would.
        again = Pca9685Emulator(bus)
        assert again.duty[1] == 0.5 and not again.asleep
        writes = bus.i2c_writes
        Pca9685(again, 0x40).all_off()
        assert bus.pwm_duty(1) == 0.0 and bus.i2c_writes == writes + 1


def test_write_all_off_from_parameters_and_nothing_written_on_bad_ones():
    with SimBus.for_test('pcaoff') as bus:
        values = pwm_values({'sim_bus': bus.name})
        dev = Pca9685(Pca9685Emulator(bus), 0x40)
        dev.start(200.0)
        dev.write({0: 4000, 4: 10})
        writes = bus.i2c_writes
        with pytest.raises(ParameterError, match='pwm_frequency_hz'):
            write_all_off(dict(values, pwm_frequency_hz=2000.0))
        assert bus.i2c_writes == writes and bus.pwm_duty(0) > 0.9
        write_all_off(values)
        assert bus.pwm_duties() == [0.0] * chip.CHANNELS
        assert bus.i2c_writes == writes + 1


@pytest.mark.parametrize('raw, name', [
    ({'i2c_address': 0x3F}, 'i2c_address'), ({'i2c_address': 0x80}, 'i2c_address'),
    ({'pwm_frequency_hz': 23.0}, 'pwm_frequency_hz'),
    ({'pwm_frequency_hz': 1527.0}, 'pwm_frequency_hz'),
    ({'supply_v': 0.0}, 'supply_v'), ({'supply_v': -12.0}, 'supply_v'),
    ({'index.channel': 16}, 'index.channel'), ({'ring.channel': 0}, 'ring.channel'),
])
def test_bad_parameters_name_themselves(raw, name):
    with pytest.raises(ParameterError, match=name.replace('.', r'\.')):
        pwm_values(raw)


def test_config_maps_every_finger_to_its_output():
    config = build_config(pwm_values({'thumb.channel': 15, 'index.channel': 7}))
    assert config.fingers['thumb'].channel == 15 and config.fingers['index'].channel == 7
    assert {s.name for s in all_specs()} >= {'supply_v', 'i2c_address', 'little.v_ceiling_v'}
