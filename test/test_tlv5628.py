"""TLV5628 protocol: command word, spidev framing, code <-> volts, amplifier, quantisation."""

import math
import random

import pytest

from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import (AmplifierCalibration, ChannelOutput, clocked_bits,
                                           CODE_MAX, code_to_volts, CODES, decode_word,
                                           encode_word, frame_word, lsb_volts, SysfsGpioLine,
                                           volts_to_code)


pytestmark = pytest.mark.unit

# Datasheet word layout A2 A1 A0 RNG D7..D0, written out bit by bit.
KNOWN_WORDS = [
    # (channel, rng, code, word bits as in the datasheet, MSB first)
    (0, 0, 0x00, '000' '0' '00000000'),
    (1, 1, 0x80, '001' '1' '10000000'),
    (2, 0, 0x01, '010' '0' '00000001'),
    (5, 1, 0xA5, '101' '1' '10100101'),
    (7, 0, 0xFF, '111' '0' '11111111'),
]


@pytest.mark.parametrize('channel, rng, code, bits', KNOWN_WORDS)
def test_known_words(channel, rng, code, bits):
    word = encode_word(channel, code, rng)
    assert format(word, '012b') == bits
    assert decode_word(word) == (channel, rng, code)


@pytest.mark.parametrize('channel, rng, code, bits', KNOWN_WORDS)
def test_two_byte_frame_has_four_leading_zeros(channel, rng, code, bits):
    frame = frame_word(encode_word(channel, code, rng), 8)
    assert len(frame) == 2
    assert ''.join(format(b, '08b') for b in frame) == '0000' + bits
    assert ''.join(map(str, clocked_bits(frame, 8))) == '0000' + bits


@pytest.mark.parametrize('channel, rng, code, bits', KNOWN_WORDS)
def test_twelve_bit_frame_is_little_endian_right_justified(channel, rng, code, bits):
    word = encode_word(channel, code, rng)
    frame = frame_word(word, 12)
    assert frame[0] | (frame[1] << 8) == word
    assert frame[1] >> 4 == 0
    assert ''.join(map(str, clocked_bits(frame, 12))) == bits


def test_every_word_round_trips():
    for channel in range(8):
        for rng in (0, 1):
            for code in range(CODES):
                word = encode_word(channel, code, rng)
                assert decode_word(word) == (channel, rng, code)


@pytest.mark.parametrize('args', [(8, 0, 0), (-1, 0, 0), (0, 256, 0), (0, -1, 0), (0, 0, 2)])
def test_bad_fields_are_refused(args):
    with pytest.raises(ValueError):
        encode_word(*args)


def test_bad_word_size_is_refused():
    with pytest.raises(ValueError):
        frame_word(0, 16)
    with pytest.raises(ValueError):
        clocked_bits(b'\x00\x00\x00', 12)


def test_output_follows_the_datasheet_formula():
    ref = 1.25
    for code in range(CODES):
        assert code_to_volts(code, ref, 0) == pytest.approx(ref * code / 256)
        assert code_to_volts(code, ref, 1) == pytest.approx(2 * ref * code / 256)


def test_rng_doubles_every_code():
    for code in range(CODES):
        assert code_to_volts(code, 1.1, 1) == pytest.approx(2 * code_to_volts(code, 1.1, 0))
    assert lsb_volts(1.1, 1) == pytest.approx(2 * lsb_volts(1.1, 0))


@pytest.mark.parametrize('rng', [0, 1])
@pytest.mark.parametrize('ref_v', [1.0, 1.25, 1.8])
def test_code_volts_round_trip_at_every_code(ref_v, rng):
    for code in range(CODES):
        assert volts_to_code(code_to_volts(code, ref_v, rng), ref_v, rng) == code


def test_volts_to_code_rounds_to_nearest_and_clamps():
    ref, rng = 1.25, 1
    lsb = lsb_volts(ref, rng)
    assert volts_to_code(10 * lsb + 0.49 * lsb, ref, rng) == 10
    assert volts_to_code(10 * lsb + 0.51 * lsb, ref, rng) == 11
    assert volts_to_code(10.5 * lsb, ref, rng) == 10  # ties round down
    assert volts_to_code(-1.0, ref, rng) == 0
    assert volts_to_code(100.0, ref, rng) == CODE_MAX
    with pytest.raises(ValueError):
        volts_to_code(math.nan, ref, rng)


def test_amplifier_calibration():
    amp = AmplifierCalibration(4.0, -0.5)
    assert amp.muscle_volts(1.0) == pytest.approx(3.5)
    assert amp.muscle_volts(0.0) == 0.0  # the stage cannot drive below 0 V
    assert amp.dac_volts(amp.muscle_volts(1.2)) == pytest.approx(1.2)
    with pytest.raises(ValueError):
        AmplifierCalibration(0.0, 0.0)


def _output(gain=4.0, offset_v=0.0, ref_v=1.25, rng=1):
    return ChannelOutput(1, ref_v, rng, AmplifierCalibration(gain, offset_v))


def test_quantise_round_trip_at_every_code():
    out = _output()
    for code in range(CODES):
        v = out.muscle_volts(code)
        q = out.quantise(v * v, math.inf)
        assert q.code == code
        assert q.voltage_squared == pytest.approx(v * v)
        assert not q.clamped


def test_full_scale_covers_table6_vmax_with_headroom():
    out = _output()
    # Table 6's largest V_max is 6.5 V (little finger).
    assert out.full_scale_v > 1.2 * 6.5
    assert out.full_scale_v == pytest.approx(4.0 * code_to_volts(CODE_MAX, 1.25, 1))


def test_quantise_picks_the_code_nearest_in_v_squared():
    out = _output()
    rnd = random.Random(3)
    for _ in range(2000):
        u = rnd.uniform(0.0, out.full_scale_v ** 2)
        q = out.quantise(u, math.inf)
        best = min(range(CODES), key=lambda c: (abs(out.muscle_volts(c) ** 2 - u), c))
        assert q.code == best, u


def test_quantise_never_exceeds_the_ceiling():
    out = _output()
    rnd = random.Random(4)
    for _ in range(2000):
        ceiling = rnd.uniform(0.0, 12.0)
        u = rnd.uniform(0.0, 150.0)
        q = out.quantise(u, ceiling)
        assert q.volts <= ceiling + 1e-12
        assert q.clamped == (math.sqrt(u) > ceiling)
        if q.clamped and ceiling < out.full_scale_v:
            # The highest code under the ceiling: the next one would exceed it.
            assert out.muscle_volts(q.code + 1) > ceiling


def test_quantise_zero_is_code_zero_with_a_negative_offset():
    out = _output(offset_v=-1.2)
    q = out.quantise(0.0, 8.0)
    assert q.code == 0 and q.volts == 0.0
    # Within the dead band every code gives 0 V; the request picks the lowest of them.
    assert out.quantise(1e-6, 8.0).code == 0
    v = out.muscle_volts(200)
    assert out.quantise(v * v, 8.0).code == 200


@pytest.mark.parametrize('bad', [math.nan, math.inf, -1.0])
def test_quantise_refuses_bad_requests(bad):
    with pytest.raises(ValueError):
        _output().quantise(bad, 8.0)


def test_sysfs_gpio_line_configures_and_drives(tmp_path):
    # A stand-in sysfs tree with GPIO 17 already exported.
    (tmp_path / 'gpio17').mkdir()
    line = SysfsGpioLine(17, initial=True, root=str(tmp_path))
    assert (tmp_path / 'gpio17' / 'direction').read_text() == 'high'
    line.set(False)
    assert (tmp_path / 'gpio17' / 'value').read_text() == '0'
    line.set(True)
    assert (tmp_path / 'gpio17' / 'value').read_text() == '1'
    line.close()


def test_sysfs_gpio_line_failure_names_the_line(tmp_path):
    with pytest.raises(SpiError, match='gpio5'):
        SysfsGpioLine(5, root=str(tmp_path / 'missing'))
