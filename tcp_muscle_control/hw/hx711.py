"""
HX711 24-bit load-cell ADC over an SPI port: framing, decoding, calibration and faults.

Wiring assumption: the HX711's PD_SCK input is driven by the SPI controller's **MOSI** and
its DOUT output goes to **MISO**; SCLK and chip select are not connected to the HX711 (each
load cell has its own SPI device, i.e. its own MOSI/MISO pair or a chip select gating an
external buffer). Every MOSI bit therefore holds PD_SCK at one level for one SCLK period
``1 / spi_hz``, and every MISO bit is DOUT sampled in the middle of that period (SPI mode 0:
MOSI changes on the falling SCLK edge, MISO is sampled on the rising one). MOSI must idle low
between transfers (or the frame's last bit, which is always 0 here): PD_SCK high for more
than 60 us powers the chip down.

Bit patterns (MOSI, MSB first, 8 bits per word):

* one PD_SCK pulse is the bit pair ``1 0``: high for one bit time, low for one;
* data-ready probe: ``0x00`` (PD_SCK stays low); the last MISO bit is DOUT, low = ready;
* a conversion read is 25, 26 or 27 pulses, padded with 0 bits to whole bytes::

      A x128 (25 pulses): AA AA AA AA AA AA 80
      B x32  (26 pulses): AA AA AA AA AA AA A0
      A x64  (27 pulses): AA AA AA AA AA AA A8

  Data bit k (MSB first) is the MISO bit sampled in the *low* half of pulse k+1, i.e. MISO
  bit ``2k + 1`` of the frame, when DOUT has settled (it changes after the rising edge).
  The 25th pulse must pull DOUT high: every MISO bit from the low half of pulse 25 to the
  end of the frame must read 1, otherwise the read broke the protocol.
* power-down/reset: ``0xFF`` bytes holding PD_SCK high for at least 100 us (datasheet:
  more than 60 us), then the next transfer, which starts low, powers the chip up again
  with channel A x128 selected.

Timing against the datasheet: PD_SCK high and low time 0.2-50 us, so the SPI clock must be
20 kHz - 5 MHz (:data:`SPI_HZ_RANGE`, 1 MHz by default); DOUT is valid 0.1 us after a
rising edge, well before MISO is sampled half a bit time later. A frame takes 56 bit times
(56 us at 1 MHz). The gain chosen by the extra pulses applies from the *next* conversion, and
after a reset or gain change the output needs 400 ms (10 SPS) or 50 ms (80 SPS) to settle:
:class:`Hx711` marks such conversions as not settled.

The data rate (10 or 80 SPS) is set by the chip's RATE pin, not over the wire; the driver is
told which it is. This module never imports rclpy; time and sleep are injected.
"""

import collections
from dataclasses import dataclass, field
import math
import time
from typing import Callable, Optional

from tcp_muscle_control.hw.spi import SpiError

#: Channel/gain selections and the pulses that follow the 24 data pulses.
GAIN_PULSES = {'A128': 1, 'B32': 2, 'A64': 3}
#: The selection after power-up or reset.
DEFAULT_GAIN = 'A128'
RATES_SPS = (10, 80)
#: Output settling time after reset or gain change, s (datasheet).
SETTLING_S = {10: 0.4, 80: 0.05}
SPI_HZ_RANGE = (20_000, 5_000_000)
#: Shortest PD_SCK high time that is certain to power the chip down, s (datasheet: > 60 us).
POWER_DOWN_S = 100e-6

#: Saturation codes, as unsigned 24-bit words.
CODE_MAX = 0x7FFFFF
CODE_MIN = 0x800000
PROBE = b'\x00'
_DATA_BITS = 24


class Hx711Fault(Exception):
    """A reading that is not a force; ``kind`` names the fault for diagnostics."""

    kind = 'fault'


class Saturated(Hx711Fault):
    """The ADC returned a saturation code (0x7FFFFF or 0x800000)."""

    def __init__(self, code):
        self.code = code
        self.kind = 'saturated_high' if code == CODE_MAX else 'saturated_low'
        super().__init__(f'ADC saturated (code 0x{code:06X})')


class DataReadyTimeout(Hx711Fault):
    """DOUT did not go low (data ready) in time."""

    kind = 'data_ready_timeout'


class ProtocolBreak(Hx711Fault):
    """DOUT was not high after the 25th pulse: the read was not a clean conversion."""

    kind = 'protocol_break'


class Implausible(Hx711Fault):
    """The force is beyond the plausibility bound."""

    kind = 'implausible'


class SpiFault(Hx711Fault):
    """The SPI transfer itself failed."""

    kind = 'spi_error'


def check_gain(gain):
    """
    Return ``gain`` if it is one of :data:`GAIN_PULSES`.

    :raises ValueError: otherwise.
    """
    if gain not in GAIN_PULSES:
        raise ValueError(f'HX711 gain {gain!r}: expected one of {", ".join(GAIN_PULSES)}')
    return gain


def _pack_bits(bits):
    """MSB-first bits -> bytes, padded with 0 bits to whole bytes."""
    bits = list(bits) + [0] * (-len(bits) % 8)
    out = bytearray()
    for i in range(0, len(bits), 8):
        byte = 0
        for bit in bits[i:i + 8]:
            byte = (byte << 1) | (1 if bit else 0)
        out.append(byte)
    return bytes(out)


def unpack_bits(data):
    """Bytes -> list of MSB-first bits."""
    return [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]


def pulse_frame(gain=DEFAULT_GAIN):
    """
    Return the MOSI bytes of one conversion read selecting ``gain`` for the next one.

    :param gain: ``'A128'``, ``'B32'`` or ``'A64'`` (25, 26 or 27 pulses).
    """
    pulses = _DATA_BITS + GAIN_PULSES[check_gain(gain)]
    return _pack_bits([1, 0] * pulses)


def power_down_frame(spi_hz, hold_s=POWER_DOWN_S):
    """Return ``0xFF`` bytes holding PD_SCK high for at least ``hold_s`` at ``spi_hz``."""
    return b'\xff' * max(1, math.ceil(hold_s * spi_hz / 8.0))


def is_ready(miso):
    """Return True when the probe's answer says DOUT is low (a conversion is ready)."""
    return bool(miso) and (miso[-1] & 1) == 0


def decode_frame(miso, gain=DEFAULT_GAIN):
    """
    Return the unsigned 24-bit code read back during :func:`pulse_frame`.

    :param miso: the bytes read while ``pulse_frame(gain)`` was sent.
    :raises ProtocolBreak: on a short frame or when DOUT is not high after the 25th pulse.
    """
    expected = len(pulse_frame(gain))
    if len(miso) != expected:
        raise ProtocolBreak(f'frame of {len(miso)} bytes, expected {expected}')
    bits = unpack_bits(miso)
    code = 0
    for k in range(_DATA_BITS):
        code = (code << 1) | bits[2 * k + 1]
    tail = bits[2 * _DATA_BITS + 1:]
    if not all(tail):
        raise ProtocolBreak('DOUT not high after the 25th PD_SCK pulse')
    return code


def to_signed(code):
    """Sign-extend a 24-bit two's complement code."""
    code &= 0xFFFFFF
    return code - (1 << 24) if code & 0x800000 else code


def to_code(counts):
    """Return the 24-bit two's complement word of ``counts`` (clamped to the ADC range)."""
    counts = max(-(1 << 23), min((1 << 23) - 1, int(counts)))
    return counts & 0xFFFFFF


@dataclass
class Calibration:
    """
    Linear load-cell calibration: ``force_n = (counts - offset_counts) * scale_n_per_count``.

    :param offset_counts: tare offset, counts (the reading at zero force).
    :param scale_n_per_count: N per count at the configured gain.
    """

    offset_counts: float = 0.0
    scale_n_per_count: float = 3.45e-6

    def force_n(self, counts):
        """Return the force of a signed reading, N."""
        return (counts - self.offset_counts) * self.scale_n_per_count

    def counts(self, force_n):
        """Return the (unrounded) reading that corresponds to ``force_n``."""
        return self.offset_counts + force_n / self.scale_n_per_count


@dataclass
class Conversion:
    """One clean conversion: the signed counts, the gain it was made at, and if settled."""

    counts: int
    gain: str
    settled: bool


class Hx711:
    """
    One HX711 on an :class:`~tcp_muscle_control.hw.spi.SpiPort`.

    :param port: the SPI port (spidev or the emulator).
    :param gain: channel/gain to convert at, see :data:`GAIN_PULSES`.
    :param rate_sps: 10 or 80, as the RATE pin is wired.
    :param spi_hz: SPI clock, Hz, for the power-down length.
    :param clock: monotonic time source, s.
    :param sleep: sleep function, s.
    """

    def __init__(self, port, gain=DEFAULT_GAIN, rate_sps=10, spi_hz=1_000_000,
                 clock=time.monotonic, sleep=time.sleep):
        if rate_sps not in RATES_SPS:
            raise ValueError(f'HX711 rate {rate_sps!r}: expected 10 or 80 SPS')
        self.port = port
        self.gain = check_gain(gain)
        self.rate_sps = rate_sps
        self.spi_hz = spi_hz
        self.clock = clock
        self.sleep = sleep
        self._frame = pulse_frame(self.gain)
        # The selection the conversion in progress is being made at.
        self.pending_gain = DEFAULT_GAIN
        self.settle_until = 0.0

    def _xfer(self, data):
        try:
            out = self.port.xfer(data)
        except SpiError as exc:
            raise SpiFault(str(exc)) from exc
        if len(out) != len(data):
            raise ProtocolBreak(f'SPI answered {len(out)} bytes to {len(data)}')
        return out

    def set_gain(self, gain):
        """Select ``gain`` from the next read on; conversions settle again after it."""
        self.gain = check_gain(gain)
        self._frame = pulse_frame(gain)

    def reset(self):
        """Power the chip down and up again: channel A x128, output settling anew."""
        self._xfer(power_down_frame(self.spi_hz))
        self._xfer(PROBE)
        self.pending_gain = DEFAULT_GAIN
        self.settle_until = self.clock() + SETTLING_S[self.rate_sps]

    def power_down(self):
        """Leave PD_SCK high: the chip powers down (until the next transfer)."""
        self._xfer(power_down_frame(self.spi_hz))

    def ready(self):
        """Probe DOUT without clocking PD_SCK; return True when a conversion is ready."""
        return is_ready(self._xfer(PROBE))

    def _clock_frame(self):
        """Send the read's pulses; return what :meth:`_decode` needs (the MISO bytes)."""
        return self._xfer(self._frame)

    def _decode(self, raw):
        """Return the 24-bit code of a read, or raise ProtocolBreak."""
        return decode_frame(raw, self.gain)

    def read(self):
        """
        Clock out the ready conversion and select the configured gain for the next one.

        Call only after :meth:`ready` returned True.

        :return: :class:`Conversion`.
        :raises Saturated: on the codes 0x7FFFFF / 0x800000.
        :raises ProtocolBreak: when the frame is not clean.
        :raises SpiFault: when the port fails.
        """
        made_at = self.pending_gain
        raw = self._clock_frame()
        # The pulses were sent whatever the frame holds, so the next conversion uses them.
        self.pending_gain = self.gain
        if made_at != self.gain:
            self.settle_until = max(self.settle_until,
                                    self.clock() + SETTLING_S[self.rate_sps])
        code = self._decode(raw)
        if code in (CODE_MAX, CODE_MIN):
            raise Saturated(code)
        settled = made_at == self.gain and self.clock() >= self.settle_until
        return Conversion(to_signed(code), made_at, settled)


@dataclass
class Sample:
    """
    The outcome of one sampling attempt of one load cell.

    ``force_n`` is set only for a valid force; ``fault`` (an :class:`Hx711Fault`) only for a
    fault; neither while the chip is settling.
    """

    time_s: float
    force_n: Optional[float] = None
    counts: Optional[int] = None
    fault: Optional[Hx711Fault] = None

    @property
    def ok(self):
        return self.force_n is not None


@dataclass
class LoadCell:
    """
    An HX711 with its calibration, plausibility bound, spike filter and fault state.

    A fault is never turned into a force. ``fault_threshold`` consecutive faults put the cell
    in the fault state; ``clear_threshold`` consecutive valid samples clear it.

    :param chip: the :class:`Hx711`.
    :param calibration: offset and scale.
    :param plausible_force_n: a force with a larger magnitude is an :class:`Implausible`
        fault.
    :param spike_filter: publish the median of the last three valid forces.
    """

    chip: Hx711
    calibration: Calibration = field(default_factory=Calibration)
    plausible_force_n: float = 2.0
    spike_filter: bool = False
    fault_threshold: int = 3
    clear_threshold: int = 3
    faulted: bool = False
    consecutive_faults: int = 0
    consecutive_ok: int = 0
    fault_count: int = 0
    #: Faults by kind (``saturated_high``, ``clock_stretched``, ...), for diagnostics.
    fault_kinds: collections.Counter = field(default_factory=collections.Counter)
    sample_count: int = 0
    last_fault: Optional[Hx711Fault] = None
    last_fault_time_s: Optional[float] = None
    last_counts: Optional[int] = None
    _recent: list = field(default_factory=list)
    tap: Optional[Callable[[int], None]] = None

    def process(self, time_s, read):
        """
        Turn one attempt into a :class:`Sample` and update the fault state.

        :param time_s: time of the attempt.
        :param read: a callable returning a :class:`Conversion` or raising Hx711Fault.
        """
        try:
            conv = read()
        except Hx711Fault as fault:
            return self._fault(time_s, fault)
        if not conv.settled:
            return Sample(time_s, counts=conv.counts)
        self.last_counts = conv.counts
        if self.tap is not None:
            # Taring must work even when the old offset makes the force look implausible.
            self.tap(conv.counts)
        force = self.calibration.force_n(conv.counts)
        if not abs(force) <= self.plausible_force_n:
            return self._fault(time_s, Implausible(
                f'force {force:.4g} N beyond the plausibility bound '
                f'{self.plausible_force_n:g} N'))
        self._recent = (self._recent + [force])[-3:]
        if self.spike_filter:
            force = sorted(self._recent)[len(self._recent) // 2]
        self.sample_count += 1
        self.consecutive_faults = 0
        self.consecutive_ok += 1
        if self.faulted and self.consecutive_ok >= self.clear_threshold:
            self.faulted = False
        return Sample(time_s, force_n=None if self.faulted else force, counts=conv.counts)

    def _fault(self, time_s, fault):
        self.fault_count += 1
        self.fault_kinds[fault.kind] += 1
        self.consecutive_faults += 1
        self.consecutive_ok = 0
        self.last_fault = fault
        self.last_fault_time_s = time_s
        if self.consecutive_faults >= self.fault_threshold:
            self.faulted = True
        # A spike must not stay in the median window either.
        self._recent = []
        return Sample(time_s, fault=fault)


class CellPoller:
    """
    Sample load cells without ever waiting: one data-ready probe per pending cell per call.

    A sampling round starts with :meth:`start` (at each sample period): every cell becomes
    pending, with one shared deadline ``timeout_s`` later. :meth:`start` and :meth:`poll`
    probe each pending cell's DOUT once (one byte), read the ones that are ready at once and
    return their samples, stamped when each was read; a cell still not ready at the
    deadline gives a :class:`DataReadyTimeout` fault. The caller publishes what is returned
    and calls :meth:`poll` again later (a short retry timer) while :attr:`pending` is not
    empty, so nothing ever sleeps: a dead chip costs one probe per retry, not a blocked
    thread, and the other cells' samples go out as soon as they are read.

    :param cells: ``{key: LoadCell}``.
    :param clock: monotonic time source, s.
    """

    def __init__(self, cells, clock=time.monotonic):
        self.cells = cells
        self.clock = clock
        self.pending = {}
        self.deadline_s = None
        self.timeout_s = None

    def start(self, timeout_s, emit=None):
        """
        Begin a sampling round; return the samples read at once, as ``[(key, Sample)]``.

        Cells still pending from the previous round time out first: that round is over.

        :param emit: optional ``emit(key, sample)`` called as soon as each sample is made,
            before the next cell is probed (so the first cell's sample is not held back by
            the others).
        """
        out = self._expire(emit, force=True)
        self.timeout_s = timeout_s
        self.deadline_s = self.clock() + timeout_s
        self.pending = dict(self.cells)
        return out + self._probe(emit)

    def poll(self, emit=None):
        """Probe the pending cells once more; return ``[(key, Sample)]`` read or timed out."""
        if not self.pending:
            return []
        return self._probe(emit) + self._expire(emit)

    def _probe(self, emit):
        out = []
        for key, cell in list(self.pending.items()):
            try:
                ready = cell.chip.ready()
            except Hx711Fault as fault:
                sample = cell.process(self.clock(), _raiser(fault))
            else:
                if not ready:
                    continue
                sample = cell.process(self.clock(), cell.chip.read)
            del self.pending[key]
            out.append((key, sample))
            if emit is not None:
                emit(key, sample)
        return out

    def _expire(self, emit, force=False):
        if not self.pending:
            return []
        now = self.clock()
        if not force and now < self.deadline_s:
            return []
        out = []
        for key, cell in self.pending.items():
            out.append((key, cell.process(now, _raiser(DataReadyTimeout(
                f'DOUT not low within {self.timeout_s * 1e3:.0f} ms')))))
            if emit is not None:
                emit(*out[-1])
        self.pending = {}
        return out


def sample_all(cells, timeout_s, clock=time.monotonic, sleep=time.sleep, poll_s=0.001):
    """
    Sample every load cell once, waiting (sleeping) until each is ready or time runs out.

    A blocking convenience over :class:`CellPoller` for scripts and tests; the driver node
    uses the poller itself and never sleeps. The cells share one deadline, so one dead chip
    costs at most ``timeout_s`` per call, not ``timeout_s`` per chip.

    :param cells: ``{key: LoadCell}``.
    :param timeout_s: how long to wait for data ready, s.
    :return: ``{key: Sample}`` in the order of ``cells``.
    """
    poller = CellPoller(cells, clock)
    out = dict(poller.start(timeout_s))
    while poller.pending:
        sleep(min(poll_s, max(poller.deadline_s - clock(), 0.0)))
        out.update(poller.poll())
    return {key: out[key] for key in cells}


def _raiser(fault):
    def read():
        raise fault
    return read
