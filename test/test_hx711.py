"""HX711 protocol layer and emulator: framing and decoding against the datasheet, faults."""

import numpy as np
import pytest

from tcp_muscle_control.hw.hx711 import (Calibration, CellPoller, CODE_MAX, CODE_MIN,
                                         DataReadyTimeout, decode_frame, GAIN_PULSES, Hx711,
                                         Hx711Fault, Implausible, is_ready, LoadCell,
                                         power_down_frame, PROBE, ProtocolBreak, pulse_frame,
                                         sample_all, Saturated, SETTLING_S, to_code, to_signed,
                                         unpack_bits)
from tcp_muscle_control.sim.hx711_emulator import Hx711Emulator
from tcp_muscle_control.sim.sim_bus import SimBus


pytestmark = pytest.mark.unit


class FakeClock:
    """A monotonic clock that only moves when told to (sleep advances it)."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


def pulses_and_widths(frame):
    """Return the PD_SCK high-run lengths (in bits) of a MOSI frame."""
    bits = unpack_bits(frame)
    runs, run = [], 0
    for bit in bits + [0]:
        if bit:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    return bits, runs


def miso_for_word(word, gain, tail_high=True):
    """Build what DOUT looks like during pulse_frame(gain) from the datasheet's timing."""
    pulses = 24 + GAIN_PULSES[gain]
    bits = []
    for k in range(pulses):
        dout = (word >> (23 - k)) & 1 if k < 24 else (1 if tail_high else 0)
        bits += [dout, dout]  # DOUT changes after the rising edge and holds while low
    n = len(pulse_frame(gain)) * 8
    bits += [1 if tail_high else 0] * (n - len(bits))
    return bytes(int(''.join(map(str, bits[i:i + 8])), 2) for i in range(0, n, 8))


@pytest.fixture
def bus():
    with SimBus.for_test('hx711') as b:
        yield b


@pytest.mark.parametrize('gain', sorted(GAIN_PULSES))
def test_pulse_frame_has_24_plus_gain_pulses_one_bit_wide(gain):
    bits, runs = pulses_and_widths(pulse_frame(gain))
    assert len(runs) == 24 + GAIN_PULSES[gain]
    assert set(runs) == {1}
    assert len(bits) % 8 == 0 and len(bits) - 2 * len(runs) < 8
    # Ends low: an idle MOSI that holds the last bit keeps the chip powered.
    assert bits[-1] == 0


def test_known_frame_bytes():
    # 0xAA is four pulses; the last byte carries the gain pulses.
    assert pulse_frame('A128') == bytes([0xAA] * 6 + [0b10000000])
    assert pulse_frame('B32') == bytes([0xAA] * 6 + [0b10100000])
    assert pulse_frame('A64') == bytes([0xAA] * 6 + [0b10101000])


@pytest.mark.parametrize('word', [0x000000, 0x000001, 0x7FFFFE, 0x800001, 0xFFFFFF, 0x123456,
                                  0xA5A5A5])
@pytest.mark.parametrize('gain', sorted(GAIN_PULSES))
def test_decode_known_words(word, gain):
    assert decode_frame(miso_for_word(word, gain), gain) == word


def test_sign_extension():
    assert to_signed(0x000000) == 0
    assert to_signed(0x7FFFFF) == (1 << 23) - 1
    assert to_signed(0x800000) == -(1 << 23)
    assert to_signed(0xFFFFFF) == -1
    assert to_signed(0x800001) == -(1 << 23) + 1
    for counts in (-(1 << 23), -12345, -1, 0, 1, 424242, (1 << 23) - 1):
        assert to_signed(to_code(counts)) == counts


def test_protocol_break_when_dout_stays_low_after_25th_pulse():
    with pytest.raises(ProtocolBreak):
        decode_frame(miso_for_word(0x123456, 'A128', tail_high=False), 'A128')
    with pytest.raises(ProtocolBreak):
        decode_frame(b'\x00' * 3, 'A128')


def test_ready_probe_and_power_down_length():
    assert PROBE == b'\x00'
    assert is_ready(b'\x00') and not is_ready(b'\xff') and not is_ready(b'')
    for spi_hz in (20_000, 1_000_000, 5_000_000):
        frame = power_down_frame(spi_hz)
        assert set(frame) == {0xFF}
        assert len(frame) * 8 / spi_hz > 60e-6


class ScriptedPort:
    """An SPI port that answers from a list of MISO replies and records MOSI."""

    def __init__(self, replies):
        self.replies = list(replies)
        self.sent = []

    def xfer(self, data):
        self.sent.append(bytes(data))
        return self.replies.pop(0)

    def close(self):
        pass


@pytest.mark.parametrize('code', [CODE_MAX, CODE_MIN])
def test_saturation_codes_are_faults(code):
    clock = FakeClock()
    port = ScriptedPort([miso_for_word(code, 'A128')])
    chip = Hx711(port, clock=clock, sleep=clock.sleep)
    with pytest.raises(Saturated) as info:
        chip.read()
    assert info.value.code == code


def test_gain_applies_from_the_next_conversion():
    clock = FakeClock()
    replies = [miso_for_word(100, 'A64'), miso_for_word(200, 'A64')]
    port = ScriptedPort(replies)
    chip = Hx711(port, gain='A64', clock=clock, sleep=clock.sleep)
    first = chip.read()
    # The conversion in progress at power-up was made at A x128, so it is not usable.
    assert first.gain == 'A128' and not first.settled
    clock.t += SETTLING_S[10]
    second = chip.read()
    assert second.gain == 'A64' and second.settled and second.counts == 200
    assert port.sent == [pulse_frame('A64')] * 2


@pytest.mark.parametrize('gain', sorted(GAIN_PULSES))
@pytest.mark.parametrize('rate_sps', [10, 80])
def test_emulator_and_driver_agree(bus, gain, rate_sps):
    clock = FakeClock()
    emu = Hx711Emulator(bus, 'ring', offset_counts=-5000.0, scale_n_per_count=2e-6,
                        calibration_gain=gain, rate_sps=rate_sps, clock=clock)
    chip = Hx711(emu, gain=gain, rate_sps=rate_sps, clock=clock, sleep=clock.sleep)
    chip.reset()
    assert emu.power_downs == 1
    cal = Calibration(-5000.0, 2e-6)
    clock.t += SETTLING_S[rate_sps]
    assert chip.ready()
    chip.read()  # made at the power-up selection
    clock.t += SETTLING_S[rate_sps]  # a gain change settles anew
    for force in np.linspace(-1.0, 1.0, 9):
        bus.set_force('ring', force)
        clock.t += 1.0 / rate_sps
        assert chip.ready()
        conv = chip.read()
        assert conv.settled and conv.gain == gain
        assert conv.counts == round(cal.counts(force))
        assert abs(cal.force_n(conv.counts) - force) <= cal.scale_n_per_count
        assert not chip.ready()  # DOUT high again until the next conversion


def test_emulator_selects_gain_by_pulse_count(bus):
    clock = FakeClock()
    emu = Hx711Emulator(bus, 0, offset_counts=0.0, scale_n_per_count=1e-5, clock=clock)
    bus.set_force(0, 0.5)  # 50000 counts at A x128
    chip = Hx711(emu, gain='A64', clock=clock, sleep=clock.sleep)
    clock.t += 0.1
    assert chip.read().counts == 50000
    clock.t += 0.1
    assert chip.read().counts == 25000  # A x64: half the counts of A x128
    chip.set_gain('B32')
    clock.t += 0.1
    assert chip.read().counts == 25000
    clock.t += 0.1
    assert chip.read().counts == 0  # channel B has nothing wired


def test_emulator_saturates_on_overload(bus):
    clock = FakeClock()
    emu = Hx711Emulator(bus, 0, scale_n_per_count=1e-6, clock=clock)
    chip = Hx711(emu, clock=clock, sleep=clock.sleep)
    for force, code in ((100.0, CODE_MAX), (-100.0, CODE_MIN)):
        bus.set_force(0, force)
        clock.t += 0.1
        with pytest.raises(Saturated) as info:
            chip.read()
        assert info.value.code == code


def make_cell(bus, finger, clock, **kwargs):
    emu = Hx711Emulator(bus, finger, offset_counts=1000.0, scale_n_per_count=1e-5,
                        clock=clock)
    chip = Hx711(emu, clock=clock, sleep=clock.sleep)
    clock.t += SETTLING_S[10]
    return LoadCell(chip, Calibration(1000.0, 1e-5), **kwargs)


@pytest.mark.parametrize('mode, kind', [('saturate_high', 'saturated_high'),
                                        ('saturate_low', 'saturated_low'),
                                        ('no_data_ready', 'data_ready_timeout'),
                                        ('protocol_break', 'protocol_break'),
                                        ('spike', 'implausible')])
def test_faults_are_never_forces_and_latch_then_clear(bus, mode, kind):
    clock = FakeClock()
    cell = make_cell(bus, 'thumb', clock, fault_threshold=3, clear_threshold=2)
    bus.set_force('thumb', 0.05)
    good = sample_all({'thumb': cell}, 0.15, clock, clock.sleep)['thumb']
    assert good.ok and abs(good.force_n - 0.05) < 1e-4
    bus.set_adc_fault('thumb', mode, every=1, value_n=10.0)
    for i in range(4):
        clock.t += 0.2
        sample = sample_all({'thumb': cell}, 0.15, clock, clock.sleep)['thumb']
        assert not sample.ok and sample.force_n is None
        assert isinstance(sample.fault, Hx711Fault) and sample.fault.kind == kind
        assert cell.faulted == (i >= 2)
    bus.set_adc_fault('thumb', 'none')
    outputs = []
    for _ in range(3):
        clock.t += 0.2
        outputs.append(sample_all({'thumb': cell}, 0.15, clock, clock.sleep)['thumb'])
    # Nothing is published until clear_threshold clean samples have been seen.
    assert outputs[0].force_n is None
    assert not cell.faulted and outputs[-1].ok
    assert abs(outputs[-1].force_n - 0.05) < 1e-4


def test_spike_filter_removes_isolated_spikes(bus):
    clock = FakeClock()
    cell = make_cell(bus, 'middle', clock, spike_filter=True, plausible_force_n=5.0)
    bus.set_force('middle', 0.1)
    bus.set_adc_fault('middle', 'spike', every=4, value_n=1.0)
    forces = []
    for _ in range(16):
        clock.t += 0.2
        sample = sample_all({'middle': cell}, 0.15, clock, clock.sleep)['middle']
        assert sample.ok
        forces.append(sample.force_n)
    assert max(abs(f - 0.1) for f in forces) < 1e-4
    assert bus.conversions('middle') >= 16


def test_implausible_force_is_a_fault(bus):
    clock = FakeClock()
    cell = make_cell(bus, 'little', clock, plausible_force_n=0.5)
    bus.set_force('little', 0.6)
    sample = sample_all({'little': cell}, 0.15, clock, clock.sleep)['little']
    assert isinstance(sample.fault, Implausible) and sample.force_n is None


def test_one_dead_chip_costs_one_timeout_for_all(bus):
    clock = FakeClock()
    cells = {f: make_cell(bus, f, clock) for f in ('thumb', 'index', 'middle')}
    bus.set_adc_fault('index', 'no_data_ready')
    start = clock.t
    out = sample_all(cells, 0.1, clock, clock.sleep)
    assert isinstance(out['index'].fault, DataReadyTimeout)
    assert out['thumb'].ok and out['middle'].ok
    assert clock.t - start == pytest.approx(0.1, abs=2e-3)


def test_emulator_converts_continuously_at_its_rate(bus):
    clock = FakeClock()
    emu = Hx711Emulator(bus, 'index', scale_n_per_count=1e-5, rate_sps=80, clock=clock)
    chip = Hx711(emu, rate_sps=80, clock=clock, sleep=clock.sleep)
    t0, period = clock.t, 1.0 / 80
    clock.t = t0 + 0.5 * period
    assert not chip.ready()  # the first conversion ends one period after power-up
    # Reads late in a period do not move the grid: conversion k is ready at t0 + k T.
    for k in range(1, 6):
        clock.t = t0 + (k + 0.9) * period
        assert chip.ready()
        bus.set_force('index', 0.01 * k)
        assert chip.read().counts == round(0.01 * k / 1e-5)
        assert not chip.ready()
        clock.t = t0 + (k + 1) * period
        assert chip.ready()  # the next one, on the grid, not a full period after the read
        assert emu.ready_at == pytest.approx(t0 + (k + 1) * period)
    # Unread conversions are overwritten: after three periods one read takes the latest.
    clock.t = t0 + 9.5 * period
    bus.set_force('index', 0.2)
    assert chip.read().counts == round(0.2 / 1e-5)
    assert not chip.ready()
    clock.t = t0 + 10 * period
    assert chip.ready()


def test_poller_never_waits_and_emits_each_cell_as_it_is_read(bus):
    clock = FakeClock()
    cells = {f: make_cell(bus, f, clock) for f in ('thumb', 'index', 'middle')}
    slept = []
    for cell in cells.values():
        cell.chip.sleep = slept.append
    cells['index'].chip.port.read_index = cells['index'].chip.port.latest_index()
    emitted = []
    poller = CellPoller(cells, clock)
    start = clock.t
    out = poller.start(0.05, lambda key, sample: emitted.append((key, clock.t)))
    # The two ready cells came out at once, the third stays pending; no time passed.
    assert [k for k, _ in out] == ['thumb', 'middle'] == [k for k, _ in emitted]
    assert all(sample.ok for _, sample in out)
    assert set(poller.pending) == {'index'} and clock.t == start and not slept
    assert poller.poll() == []  # still not ready: nothing, and no wait
    clock.t += 0.1  # its next conversion ends
    (key, sample), = poller.poll()
    assert key == 'index' and sample.ok and sample.time_s == clock.t
    assert not poller.pending
    # A chip that never gets ready times out at the shared deadline, no sooner.
    bus.set_adc_fault('middle', 'no_data_ready')
    clock.t += 0.1
    out = poller.start(0.05)
    assert set(poller.pending) == {'middle'} and len(out) == 2
    clock.t += 0.049
    assert poller.poll() == []
    clock.t += 0.002
    (key, sample), = poller.poll()
    assert key == 'middle' and isinstance(sample.fault, DataReadyTimeout)
    # A round still pending when the next one starts ends as a timeout first.
    poller.start(0.05)
    out = poller.start(0.05)
    assert isinstance(dict(out)['middle'].fault, DataReadyTimeout)
