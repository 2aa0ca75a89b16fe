"""
TI TLV5628 octal 8-bit DAC: serial word, spidev framing, code <-> volts, amplifier stage.

The chip (datasheet SLAS108A) shifts a 12-bit command word in on DATA, MSB first, one bit on
each falling edge of CLK while LOAD is high::

    bit  11  10  9   8    7  6  5  4  3  2  1  0
         A2  A1  A0  RNG  D7 D6 D5 D4 D3 D2 D1 D0

``A2..A0`` select DACA..DACH (0..7), ``RNG`` selects the x1 (0) or x2 (1) output range and
``D7..D0`` is the code. A falling edge of LOAD moves the word from the shift register to the
selected DAC's input latch; the shift register keeps the last 12 bits clocked in, so leading
extra bits are ignored. The output is ``REF * code / 256 * (1 + RNG)`` with REF1 feeding
DACA..DACD and REF2 DACE..DACH. Two update styles (both supported here):

* **individual** (LDAC held low): the output of the addressed channel changes at LOAD's
  falling edge;
* **simultaneous** (LDAC high while loading): every word only reaches its input latch; one
  low pulse on LDAC then moves all input latches to the outputs at once.

Framing on spidev (see :func:`frame_word`): SPI mode 1 (CPOL 0, CPHA 1: DATA changes on the
rising edge and is sampled on the falling edge, as the chip latches) and either

* ``bits_per_word = 8`` (default, any controller): 16 clocks, two bytes
  ``0000 A2 A1 A0 RNG`` and ``D7..D0``; the four leading zeros fall out of the 12-bit shift
  register (the datasheet's own two-byte framing for 8-bit hosts), or
* ``bits_per_word = 12``: exactly 12 clocks; Linux packs each word right-justified in a
  little-endian 16-bit unit, so the bytes are ``word & 0xFF, word >> 8``.

LOAD is driven either by the chip select, opened active-high (``SPI_CS_HIGH``): it is high
while the word is clocked and falls when the transfer ends, which is the latching edge
(``load_mode = chip_select``; the TLV5628's CLK must then not be clocked by other devices
while its LOAD idles low), or by a GPIO line behind :class:`OutputLine`, pulsed low after each
transfer (``load_mode = gpio``; the datasheet's waveform exactly, LOAD idling high). LDAC is
a GPIO line or tied low. The chip's CLK limit is 1 MHz; GPIO toggles from user space take
microseconds, far longer than the chip's LOAD and LDAC minimum pulse widths.

The amplifier (op-amp + Darlington) makes the muscle voltage
``max(0, gain * v_dac + offset_v)``; :class:`ChannelOutput` maps a v**2 command to the code
whose muscle voltage is nearest in v**2 without exceeding a ceiling.

Nothing here imports ROS; I/O is an injected :class:`~tcp_muscle_control.hw.spi.SpiPort`.
"""

import bisect
from dataclasses import dataclass
import math
from typing import Protocol, runtime_checkable

from tcp_muscle_control.hw.quantised import Quantised
from tcp_muscle_control.hw.spi import SpiError

CHANNELS = 8
CODE_MAX = 255
CODES = 256
WORD_BITS = 12
MAX_CLOCK_HZ = 1_000_000
SPI_MODE = 1
UPDATE_INDIVIDUAL = 'individual'
UPDATE_SIMULTANEOUS = 'simultaneous'
CHANNEL_NAMES = tuple(f'DAC{c}' for c in 'ABCDEFGH')


def encode_word(channel, code, rng):
    """
    Build the 12-bit command word ``A2 A1 A0 RNG D7..D0``.

    :param channel: DAC 0..7 (DACA..DACH).
    :param code: 0..255.
    :param rng: 0 (x1) or 1 (x2); a bool is accepted.
    :return: the word as an int in 0..0xFFF.
    :raises ValueError: on an out-of-range field.
    """
    channel, code, rng = int(channel), int(code), int(rng)
    if not 0 <= channel < CHANNELS:
        raise ValueError(f'channel must be 0..7, got {channel}')
    if not 0 <= code <= CODE_MAX:
        raise ValueError(f'code must be 0..255, got {code}')
    if rng not in (0, 1):
        raise ValueError(f'rng must be 0 or 1, got {rng}')
    return (channel << 9) | (rng << 8) | code


def decode_word(word):
    """
    Split a 12-bit command word.

    :return: ``(channel, rng, code)``.
    """
    word = int(word) & 0xFFF
    return (word >> 9) & 0x7, (word >> 8) & 0x1, word & 0xFF


def frame_word(word, bits_per_word=8):
    """
    Return the bytes handed to ``spidev`` ``xfer2`` for one command word.

    :param word: a 12-bit word from :func:`encode_word`.
    :param bits_per_word: 8 (two bytes, four leading zero bits) or 12 (one 12-bit SPI word,
        right-justified in a little-endian 16-bit unit).
    :raises ValueError: on another word size.
    """
    word = int(word) & 0xFFF
    if bits_per_word == 8:
        return bytes(((word >> 8) & 0xFF, word & 0xFF))
    if bits_per_word == 12:
        return bytes((word & 0xFF, (word >> 8) & 0x0F))
    raise ValueError(f'bits_per_word must be 8 or 12, got {bits_per_word!r}')


def clocked_bits(data, bits_per_word=8):
    """
    Return the bits a controller clocks out on MOSI for ``data``, in time order (MSB first).

    The inverse view of :func:`frame_word`, used by the emulator.

    :raises ValueError: on a bad word size or an odd length with 12-bit words.
    """
    data = bytes(data)
    if bits_per_word == 8:
        return [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]
    if bits_per_word == 12:
        if len(data) % 2:
            raise ValueError('12-bit SPI words come in 2-byte units')
        bits = []
        for k in range(0, len(data), 2):
            word = data[k] | (data[k + 1] << 8)
            bits.extend((word >> (11 - i)) & 1 for i in range(12))
        return bits
    raise ValueError(f'bits_per_word must be 8 or 12, got {bits_per_word!r}')


def code_to_volts(code, ref_v, rng):
    """DAC output voltage of ``code``, V: ``REF * code / 256 * (1 + RNG)``."""
    return float(ref_v) * int(code) / CODES * (1 + int(rng))


def volts_to_code(volts, ref_v, rng):
    """
    Return the code whose DAC output is nearest ``volts`` (ties round down), clamped to 0..255.

    :raises ValueError: on a non-finite voltage.
    """
    volts = float(volts)
    if not math.isfinite(volts):
        raise ValueError(f'volts must be finite, got {volts!r}')
    exact = volts * CODES / (float(ref_v) * (1 + int(rng)))
    code = math.ceil(exact - 0.5)
    return min(max(code, 0), CODE_MAX)


def lsb_volts(ref_v, rng):
    """One code step at the DAC output, V."""
    return float(ref_v) * (1 + int(rng)) / CODES


@dataclass(frozen=True)
class AmplifierCalibration:
    """
    One channel's amplifier: muscle voltage = ``max(0, gain * v_dac + offset_v)``.

    :param gain: muscle volts per DAC volt (> 0).
    :param offset_v: muscle voltage at 0 V from the DAC, V (a Darlington drop outside the
        op-amp loop shows as a negative offset).
    """

    gain: float = 4.0
    offset_v: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.gain) and self.gain > 0.0):
            raise ValueError(f'amplifier gain must be > 0, got {self.gain!r}')
        if not math.isfinite(self.offset_v):
            raise ValueError(f'amplifier offset must be finite, got {self.offset_v!r}')

    def muscle_volts(self, dac_v):
        """Muscle voltage for a DAC output voltage, V."""
        return max(0.0, self.gain * float(dac_v) + self.offset_v)

    def dac_volts(self, muscle_v):
        """DAC output voltage that gives ``muscle_v`` (may be outside the DAC's range), V."""
        return (float(muscle_v) - self.offset_v) / self.gain


class ChannelOutput:
    """
    One muscle channel: DAC channel, reference, range bit and amplifier.

    :param channel: DAC channel 0..7.
    :param ref_v: the reference feeding this channel (REF1 for 0..3, REF2 for 4..7), V.
    :param rng: range bit, 0 (x1) or 1 (x2).
    :param amplifier: an :class:`AmplifierCalibration`.
    """

    def __init__(self, channel, ref_v, rng, amplifier):
        encode_word(channel, 0, rng)
        if not (math.isfinite(ref_v) and ref_v > 0.0):
            raise ValueError(f'ref_v must be > 0, got {ref_v!r}')
        self.channel = int(channel)
        self.ref_v = float(ref_v)
        self.rng = int(rng)
        self.amplifier = amplifier
        # Muscle volts of every code; non-decreasing, so bisect finds codes.
        self.table_v = [amplifier.muscle_volts(code_to_volts(c, ref_v, rng))
                        for c in range(CODES)]

    @property
    def full_scale_v(self):
        """Muscle voltage at code 255, V."""
        return self.table_v[CODE_MAX]

    def muscle_volts(self, code):
        """Muscle voltage of ``code``, V."""
        return self.table_v[int(code)]

    def _lowest_code_of(self, code):
        # Codes below an amplifier's negative offset all give 0 V; use the smallest of them.
        return bisect.bisect_left(self.table_v, self.table_v[code])

    def quantise(self, voltage_squared, ceiling_v):
        """
        Map a v**2 command to a code, never above ``ceiling_v``.

        The request is capped at ``ceiling_v``; then the code nearest in v**2 is chosen
        (force follows v**2) among the codes whose voltage does not exceed the ceiling; ties
        go to the lower code. A zero request always gives the lowest code of the lowest
        voltage (code 0 unless the amplifier's offset is negative).

        :param voltage_squared: finite, >= 0, V**2.
        :param ceiling_v: allowed muscle voltage, V.
        :raises ValueError: on a negative or non-finite request.
        """
        u = float(voltage_squared)
        if not (math.isfinite(u) and u >= 0.0):
            raise ValueError(f'voltage_squared must be finite and >= 0, got {voltage_squared!r}')
        ceiling_v = max(0.0, float(ceiling_v))
        v = math.sqrt(u)
        clamped = v > ceiling_v
        v_cap = min(v, ceiling_v)
        u_cap = v_cap * v_cap
        table = self.table_v
        # Highest code not above the capped request, and highest code not above the ceiling.
        lo = bisect.bisect_right(table, v_cap) - 1
        top = bisect.bisect_right(table, ceiling_v) - 1
        if lo < 0:
            code = 0
        else:
            code = lo
            hi = lo + 1
            if hi <= min(top, CODE_MAX) and (table[hi] ** 2 - u_cap) < (u_cap - table[lo] ** 2):
                code = hi
        code = self._lowest_code_of(code)
        volts = table[code]
        return Quantised(code, volts, volts * volts, clamped)


@runtime_checkable
class OutputLine(Protocol):
    """A digital output (LOAD or LDAC): ``set(True)`` drives it high, ``set(False)`` low."""

    def set(self, high: bool) -> None:
        """Drive the line."""


class TiedLine:
    """A pin wired to a fixed level on the board: setting it does nothing."""

    def __init__(self, level=False):
        self.level = bool(level)

    def set(self, high: bool) -> None:
        pass


class SysfsGpioLine:
    """
    An output through ``/sys/class/gpio/gpio<N>`` (exported and set to output on open).

    :param number: the kernel GPIO number.
    :param initial: level to drive at once.
    :param root: the sysfs directory (injectable for tests).
    :raises SpiError: when the line cannot be exported, configured or driven.
    """

    def __init__(self, number, initial=True, root='/sys/class/gpio'):
        self.number = int(number)
        self.label = f'{root}/gpio{self.number}'
        try:
            try:
                with open(f'{self.label}/direction', 'w', encoding='ascii') as stream:
                    stream.write('high' if initial else 'low')
            except FileNotFoundError:
                with open(f'{root}/export', 'w', encoding='ascii') as stream:
                    stream.write(str(self.number))
                with open(f'{self.label}/direction', 'w', encoding='ascii') as stream:
                    stream.write('high' if initial else 'low')
            self._value = open(f'{self.label}/value', 'w', encoding='ascii')
        except OSError as exc:
            raise SpiError(f'{self.label}: cannot configure as output: {exc}') from exc

    def set(self, high: bool) -> None:
        try:
            # Each write is a whole new value for the attribute, from offset 0.
            self._value.seek(0)
            self._value.write('1' if high else '0')
            self._value.flush()
        except (OSError, ValueError) as exc:
            raise SpiError(f'{self.label}: cannot write: {exc}') from exc

    def close(self):
        try:
            self._value.close()
        except OSError:
            pass


class Tlv5628:
    """
    Writes codes to a TLV5628 through an SPI port and two control lines.

    :param port: a :class:`~tcp_muscle_control.hw.spi.SpiPort`.
    :param bits_per_word: 8 or 12, as the port was opened (see :func:`frame_word`).
    :param load_line: an :class:`OutputLine` pulsed low after each word, or None when the
        port's chip select (active high) drives LOAD.
    :param ldac_line: an :class:`OutputLine` on LDAC, or None when LDAC is tied low.
    :param update_mode: ``individual`` (each word updates its output) or ``simultaneous``
        (words load the input latches, then one LDAC pulse updates them all; needs
        ``ldac_line``).
    :raises ValueError: on an inconsistent combination.
    """

    def __init__(self, port, bits_per_word=8, load_line=None, ldac_line=None,
                 update_mode=UPDATE_INDIVIDUAL):
        frame_word(0, bits_per_word)
        if update_mode not in (UPDATE_INDIVIDUAL, UPDATE_SIMULTANEOUS):
            raise ValueError(f'update_mode must be individual or simultaneous, '
                             f'got {update_mode!r}')
        if update_mode == UPDATE_SIMULTANEOUS and ldac_line is None:
            raise ValueError('simultaneous update needs an LDAC line')
        self.port = port
        self.bits_per_word = bits_per_word
        self.load_line = load_line
        self.ldac_line = ldac_line
        self.update_mode = update_mode
        self.words_written = 0
        if load_line is not None:
            load_line.set(True)
        if ldac_line is not None:
            # Held low, each LOAD updates its output; held high, only the LDAC pulse does.
            ldac_line.set(update_mode == UPDATE_SIMULTANEOUS)

    def _write_word(self, word):
        self.port.xfer(frame_word(word, self.bits_per_word))
        if self.load_line is not None:
            self.load_line.set(False)
            self.load_line.set(True)
        self.words_written += 1

    def write(self, codes, rng):
        """
        Write ``{channel: code}``; the outputs change together in simultaneous mode.

        :param rng: range bit for every word.
        :raises SpiError: when the port or a line fails.
        :raises ValueError: on a bad channel or code.
        """
        words = [encode_word(ch, code, rng) for ch, code in sorted(codes.items())]
        for word in words:
            self._write_word(word)
        if self.update_mode == UPDATE_SIMULTANEOUS and words:
            self.ldac_line.set(False)
            self.ldac_line.set(True)

    def zero_all(self, rng):
        """Write code 0 to all eight channels (the safe state)."""
        self.write({ch: 0 for ch in range(CHANNELS)}, rng)

    def close(self):
        """Release the port and lines."""
        for line in (self.load_line, self.ldac_line):
            close = getattr(line, 'close', None)
            if close is not None:
                close()
        self.port.close()
