"""
Byte-level TLV5628 emulator: an SPI port that decodes command words into DAC voltages.

It implements :class:`~tcp_muscle_control.hw.spi.SpiPort`, so the driver's real framing
(:func:`~tcp_muscle_control.hw.tlv5628.frame_word`) and write sequence run unchanged against
it. It models the chip as the datasheet describes it:

* a 12-bit shift register that takes one bit per clock, MSB first, keeping the last 12;
* LOAD: with ``load_on_chip_select`` (the driver's ``load_mode = chip_select``) the end of
  every transfer is LOAD's falling edge; otherwise :attr:`load_line` is the LOAD pin and its
  falling edge latches. Either moves the word to the addressed channel's input latch;
* LDAC (:attr:`ldac_line`, low at power-on, i.e. tied low unless driven): while it is low a
  LOAD also updates the addressed output; a falling edge moves every input latch to its
  output;
* power-on reset: every code 0, but only when the emulator is built with
  ``power_on_reset`` (the default without a bus). On a bus the chip's outputs live in the
  segment and outlast the driver process, as a real chip keeps its codes when the driver
  restarts, so a fresh driver finds the last voltages there and must zero them itself.

Each output update writes the channel's DAC output voltage (``REF * code / 256 * (1+RNG)``)
to the :class:`~tcp_muscle_control.sim.sim_bus.SimBus` slot of that channel (when a bus is
given), where the muscle simulator reads it.

Fault injection through the bus's per-channel ``dac_fault`` slot (any channel's slot set
applies to the chip as a whole for ``spi_error``), codes in :data:`DAC_FAULTS`:

* ``spi_error``: :meth:`xfer` raises :class:`~tcp_muscle_control.hw.spi.SpiError`, as a
  broken cable or a missing device would;
* ``stuck``: the channel ignores every update and holds its output (a latched-up chip or a
  dead amplifier); the driver cannot see this, which is what the diagnostics test proves.

Timestamp hook: with ``stamps`` (a :class:`~tcp_muscle_control.sim.stamp_ring.StampRing`)
every output update of a channel on the bus is recorded as ``(update count, CLOCK_MONOTONIC
ns, tag)``, the tag being the conversion count of the finger that channel drives
(``answers``) at that moment: the newest sample read before the word.

Nothing here imports ROS.
"""

import time

from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import (CHANNELS, clocked_bits, code_to_volts, decode_word,
                                           WORD_BITS)
from tcp_muscle_control.sim.stamp_ring import dac_stream

DAC_FAULTS = ('none', 'spi_error', 'stuck')


def dac_fault_code(name):
    """Return the bus code of a DAC fault name (see :data:`DAC_FAULTS`)."""
    try:
        return DAC_FAULTS.index(name)
    except ValueError:
        raise ValueError(f'DAC fault {name!r}: expected one of {", ".join(DAC_FAULTS)}') from None


class _Pin:
    """An input pin of the emulated chip; calls back on a falling edge."""

    def __init__(self, level, on_fall, on_level=None):
        self.level = bool(level)
        self._on_fall = on_fall
        self._on_level = on_level

    def set(self, high: bool) -> None:
        high = bool(high)
        falling = self.level and not high
        self.level = high
        if falling:
            self._on_fall()
        if self._on_level is not None:
            self._on_level(high)


class Tlv5628Emulator:
    """
    An emulated TLV5628 behind an SPI port.

    :param bus: a :class:`~tcp_muscle_control.sim.sim_bus.SimBus`, or None to keep the
        outputs only in :attr:`dac_volts`.
    :param ref1_v: REF1 (DACA..DACD), V.
    :param ref2_v: REF2 (DACE..DACH), V.
    :param bits_per_word: the SPI word size the driver uses (8 or 12).
    :param load_on_chip_select: the end of each transfer is LOAD's falling edge.
    :param power_on_reset: start at code 0 and write that to the bus; default: only when
        there is no bus (otherwise the bus's voltages are the chip's present outputs).
    :param stamps: optional :class:`~tcp_muscle_control.sim.stamp_ring.StampRing` recording
        each update (timestamp hook); None records nothing.
    :param answers: ``{channel: finger index}`` for the stamps' tag (the finger whose
        newest conversion count tags an update of that channel).
    :param clock_ns: the hook's clock, ns.
    """

    def __init__(self, bus=None, ref1_v=1.25, ref2_v=1.25, bits_per_word=8,
                 load_on_chip_select=True, power_on_reset=None, stamps=None, answers=None,
                 clock_ns=time.monotonic_ns):
        self.bus = bus
        self.stamps = stamps if bus is not None else None
        self.answers = dict(answers or {})
        self.clock_ns = clock_ns
        self.refs_v = (float(ref1_v), float(ref2_v))
        self.bits_per_word = bits_per_word
        self.load_on_chip_select = load_on_chip_select
        self.shift_register = 0
        self.bits_since_load = 0
        self.input_latch = [(0, 0)] * CHANNELS
        self.output = [(0, 0)] * CHANNELS
        self.dac_volts = [0.0] * CHANNELS
        self.loads = 0
        self.short_loads = 0
        self.closed = False
        self.load_line = _Pin(True, self._load)
        self.ldac_line = _Pin(False, self._ldac)
        if power_on_reset is None:
            power_on_reset = bus is None
        if power_on_reset:
            for channel in range(CHANNELS):
                self._publish(channel)
        else:
            self.dac_volts = bus.dac_voltages()

    def ref_v(self, channel):
        """Return the reference feeding ``channel``, V."""
        return self.refs_v[0 if channel < 4 else 1]

    def _fault(self, channel):
        if self.bus is None:
            return 'none'
        code = self.bus.dac_fault(channel)
        return DAC_FAULTS[code] if code < len(DAC_FAULTS) else 'stuck'

    def _publish(self, channel):
        code, rng = self.output[channel]
        self.dac_volts[channel] = code_to_volts(code, self.ref_v(channel), rng)
        if self.bus is not None:
            self.bus.set_dac_voltage(channel, self.dac_volts[channel])
            if self.stamps is not None:
                finger = self.answers.get(channel)
                tag = self.bus.conversions(finger) if finger is not None else 0
                self.stamps.record(dac_stream(channel), self.bus.dac_writes(channel),
                                   self.clock_ns(), tag)

    def _update_output(self, channel):
        if self._fault(channel) == 'stuck':
            return
        self.output[channel] = self.input_latch[channel]
        self._publish(channel)

    def _load(self):
        self.loads += 1
        if self.bits_since_load < WORD_BITS:
            # The real chip latches whatever the register holds; count it so tests can see.
            self.short_loads += 1
        self.bits_since_load = 0
        channel, rng, code = decode_word(self.shift_register)
        self.input_latch[channel] = (code, rng)
        if not self.ldac_line.level:
            self._update_output(channel)

    def _ldac(self):
        for channel in range(CHANNELS):
            self._update_output(channel)

    def xfer(self, data: bytes) -> bytes:
        """Clock ``data`` in; the TLV5628 has no data output, so the answer is all zeros."""
        if self.closed:
            raise SpiError('TLV5628 emulator: port is closed')
        if any(self._fault(c) == 'spi_error' for c in range(CHANNELS)):
            raise SpiError('TLV5628 emulator: injected SPI failure')
        for bit in clocked_bits(data, self.bits_per_word):
            self.shift_register = ((self.shift_register << 1) | bit) & 0xFFF
            self.bits_since_load += 1
        if self.load_on_chip_select:
            self._load()
        return bytes(len(data))

    def close(self) -> None:
        """Release the port; the emulated chip keeps its outputs, as the hardware would."""
        self.closed = True
        if self.stamps is not None:
            self.stamps.close()
            self.stamps = None

    def muscle_codes(self):
        """Return the output latch of every channel as ``[(code, rng), ...]``."""
        return list(self.output)
