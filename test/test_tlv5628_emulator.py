"""The TLV5628 emulator and the driver's write sequence agree, in every framing and mode."""

import itertools

import pytest

from tcp_muscle_control.hw.spi import SpiError, SpiPort
from tcp_muscle_control.hw.tlv5628 import (CHANNELS, code_to_volts, encode_word, frame_word,
                                           Tlv5628, UPDATE_SIMULTANEOUS)
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.tlv5628_emulator import dac_fault_code, Tlv5628Emulator


pytestmark = pytest.mark.unit

REF1, REF2 = 1.25, 1.1


def _pair(bits_per_word=8, load_gpio=False, simultaneous=False, bus=None):
    emu = Tlv5628Emulator(bus, REF1, REF2, bits_per_word, load_on_chip_select=not load_gpio)
    dev = Tlv5628(emu, bits_per_word, load_line=emu.load_line if load_gpio else None,
                  ldac_line=emu.ldac_line if simultaneous else None,
                  update_mode=UPDATE_SIMULTANEOUS if simultaneous else 'individual')
    return emu, dev


def test_emulator_is_an_spi_port():
    assert isinstance(Tlv5628Emulator(), SpiPort)


def test_power_on_outputs_are_zero():
    emu = Tlv5628Emulator()
    assert emu.dac_volts == [0.0] * CHANNELS


@pytest.mark.parametrize('bits_per_word, load_gpio',
                         list(itertools.product((8, 12), (False, True))))
def test_every_code_on_every_channel_agrees(bits_per_word, load_gpio):
    emu, dev = _pair(bits_per_word, load_gpio)
    for channel in range(CHANNELS):
        ref = REF1 if channel < 4 else REF2
        for rng in (0, 1):
            for code in range(256):
                dev.write({channel: code}, rng)
                assert emu.output[channel] == (code, rng)
                assert emu.dac_volts[channel] == pytest.approx(code_to_volts(code, ref, rng))
    assert emu.short_loads == 0


def test_simultaneous_update_waits_for_ldac():
    emu, dev = _pair(simultaneous=True)
    seen = []
    xfer = emu.xfer

    def spy(data):
        out = xfer(data)
        seen.append(list(emu.dac_volts))
        return out

    emu.xfer = spy
    codes = {0: 10, 1: 20, 4: 30}
    dev.write(codes, 1)
    # While the words were loaded the outputs stayed at power-on zero ...
    assert all(v == [0.0] * CHANNELS for v in seen)
    assert len(seen) == len(codes)
    # ... and the LDAC pulse moved all of them at once.
    for ch, code in codes.items():
        assert emu.output[ch] == (code, 1)


def test_individual_update_changes_each_output_at_its_load():
    emu, dev = _pair(load_gpio=True)
    emu.xfer(frame_word(encode_word(3, 77, 0)))
    assert emu.output[3] == (0, 0)  # clocked in, LOAD not pulsed yet
    emu.load_line.set(False)
    assert emu.output[3] == (77, 0)
    emu.load_line.set(True)


def test_leading_bits_fall_out_of_the_shift_register():
    emu = Tlv5628Emulator()
    # Garbage first, then the real word in the same transfer: only the last 12 bits count.
    emu.xfer(b'\xff' + frame_word(encode_word(6, 0x42, 1)))
    assert emu.output[6] == (0x42, 1)


def test_short_transfer_is_counted():
    emu = Tlv5628Emulator()
    emu.xfer(b'\x01')
    assert emu.short_loads == 1


def test_zero_all_writes_every_channel():
    emu, dev = _pair()
    for ch in range(CHANNELS):
        dev.write({ch: 200}, 1)
    dev.zero_all(1)
    assert emu.dac_volts == [0.0] * CHANNELS


def test_emulator_writes_the_sim_bus_and_injects_faults():
    with SimBus.for_test('tlv5628') as bus:
        emu, dev = _pair(bus=bus)
        before = bus.dac_writes(2)
        dev.write({2: 128}, 1)
        assert bus.dac_voltage(2) == pytest.approx(code_to_volts(128, REF1, 1))
        assert bus.dac_writes(2) == before + 1
        bus.set_dac_fault(2, dac_fault_code('stuck'))
        dev.write({2: 5}, 1)
        assert bus.dac_voltage(2) == pytest.approx(code_to_volts(128, REF1, 1))
        bus.set_dac_fault(2, dac_fault_code('spi_error'))
        with pytest.raises(SpiError):
            dev.write({2: 0}, 1)
        bus.set_dac_fault(2, 0)
        dev.write({2: 0}, 1)
        assert bus.dac_voltage(2) == 0.0


def test_closed_port_raises():
    emu = Tlv5628Emulator()
    emu.close()
    with pytest.raises(SpiError):
        emu.xfer(b'\x00\x00')


def test_on_a_bus_the_chip_keeps_its_outputs_across_driver_restarts():
    with SimBus.for_test('tlv5628_keep') as bus:
        emu, dev = _pair(bus=bus)
        dev.write({3: 99}, 1)
        again = Tlv5628Emulator(bus, REF1, REF2)
        assert again.dac_volts[3] == pytest.approx(code_to_volts(99, REF1, 1))
        assert bus.dac_voltage(3) == pytest.approx(code_to_volts(99, REF1, 1))
