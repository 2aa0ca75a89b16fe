"""
HX711 emulators: behind the SPI port the driver talks to, and behind two GPIO lines.

:class:`Hx711Emulator` is byte-level (an SPI port); :class:`Hx711LineEmulator` is the same
chip driven line by line, for the bit-banged GPIO backend.

It is written from the datasheet, not from the driver's framing code: it walks the MOSI bits
of every transfer as PD_SCK levels (one bit = one SCLK period), counts rising edges, shifts
the 24-bit word out MSB first on DOUT after each rising edge, forces DOUT high on the 25th
pulse, takes the 25th/26th/27th pulse count as the channel and gain of the *next*
conversion, powers down when PD_SCK stays high for more than 60 us and resets when it
returns low. MISO carries DOUT as it is in the middle of each bit.

Conversions run continuously, as on the chip: from power-up (or the end of a reset) at
``t0``, conversion ``k`` is ready at ``t0 + k / rate_sps`` whether or not anyone reads it.
DOUT goes low when a conversion newer than the last one read is ready and stays low until
it is read; a read returns the latest conversion (older unread ones are lost, as the chip
overwrites its output register), and DOUT is high again until the next conversion ends. A
driver polling at the chip's rate therefore finds a conversion ready every period, and one
polling slower reads the freshest one.

The word is encoded from the force the muscle simulator writes into the
:class:`~tcp_muscle_control.sim.sim_bus.SimBus`, as it is at the read
(:meth:`~tcp_muscle_control.sim.sim_bus.SimBus.force_at`), through the inverse of the load cell's
calibration: ``counts = offset + force / scale``, scaled by the ratio of the selected gain
to the calibration gain, plus optional Gaussian ADC noise, clamped to the 24-bit range (so an
overload produces the saturation codes a real chip would).

The bus's fault slots make it fail on purpose (see :data:`~tcp_muscle_control.sim.sim_bus.
ADC_FAULTS`): ``saturate_high`` / ``saturate_low`` answer 0x7FFFFF / 0x800000,
``no_data_ready`` keeps DOUT high and ignores pulses, ``protocol_break`` leaves DOUT low
after the 24th bit (a glitch on the line), ``spike`` adds a force to every k-th conversion.

An optional timestamp hook (``stamps``, a
:class:`~tcp_muscle_control.sim.stamp_ring.StampRing`) records ``(sequence,
CLOCK_MONOTONIC ns)`` of every conversion read, at the moment its word is latched (the
first PD_SCK pulse, when the bus counts the conversion), so a benchmark in another process
can time the pipeline from the exact moment of the ADC's answer.

This module never imports rclpy; the clock is injected.
"""

import time

import numpy as np

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.spi import SpiError

_GAIN_OF = {'A128': ('A', 128), 'B32': ('B', 32), 'A64': ('A', 64)}
_SELECTION_AFTER = {25: 'A128', 26: 'B32', 27: 'A64'}
_POWER_DOWN_S = 60e-6


class Hx711Emulator:
    """
    One emulated HX711 behind an SPI port (``xfer``/``close``).

    :param bus: the :class:`~tcp_muscle_control.sim.sim_bus.SimBus`.
    :param finger: finger name or index whose force and fault slots this chip reads.
    :param offset_counts: the reading at zero force, counts (the physical tare offset).
    :param scale_n_per_count: N per count at ``calibration_gain``.
    :param calibration_gain: the selection the calibration holds for.
    :param rate_sps: 10 or 80: conversions end every ``1 / rate_sps`` from power-up.
    :param spi_hz: SPI clock, Hz: the length of one PD_SCK level.
    :param noise_counts: standard deviation of Gaussian ADC noise, counts.
    :param rng: ``numpy.random.Generator`` for the noise.
    :param clock: monotonic time source, s.
    :param stamps: optional :class:`~tcp_muscle_control.sim.stamp_ring.StampRing` that
        records each conversion read (timestamp hook); None records nothing.
    :param clock_ns: the hook's clock, ns (CLOCK_MONOTONIC, comparable across processes).
    """

    def __init__(self, bus, finger, offset_counts=0.0, scale_n_per_count=3.45e-6,
                 calibration_gain='A128', rate_sps=10, spi_hz=1_000_000, noise_counts=0.0,
                 rng=None, clock=time.monotonic, stamps=None, clock_ns=time.monotonic_ns):
        self.bus = bus
        self.finger = FINGERS.index(finger) if isinstance(finger, str) else int(finger)
        self.offset_counts = float(offset_counts)
        self.scale_n_per_count = float(scale_n_per_count)
        self.calibration_gain = calibration_gain
        self.conversion_s = 1.0 / rate_sps
        self.bit_s = 1.0 / spi_hz
        self.noise_counts = float(noise_counts)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.clock = clock
        self.stamps = stamps
        self.clock_ns = clock_ns
        self.closed = False
        self.level = 0
        self.high_bits = 0
        self.powered = True
        self.power_downs = 0
        self._power_up()

    def _power_up(self):
        self.powered = True
        self.selection = 'A128'
        self.pulses = 0
        self.word = 0
        self.t0 = self.clock()
        # Index of the last conversion read (0: none yet); conversion k ends at t0 + k * T.
        self.read_index = 0
        self._reading = 0

    def latest_index(self):
        """Return the index of the latest finished conversion (0 before the first)."""
        # The epsilon keeps a conversion that ends exactly now from rounding to the last one.
        return int((self.clock() - self.t0) / self.conversion_s + 1e-9)

    @property
    def ready_at(self):
        """When DOUT goes (or went) low for the next unread conversion, s."""
        return self.t0 + (self.read_index + 1) * self.conversion_s

    def _ready(self, fault):
        return fault != 'no_data_ready' and self.latest_index() > self.read_index

    def _counts(self, fault):
        """Encode the bus force at the current selection as a 24-bit word."""
        count = self.bus.count_conversion(self.finger)
        if self.stamps is not None:
            self.stamps.record(self.finger, count, self.clock_ns())
        if fault == 'saturate_high':
            return 0x7FFFFF
        if fault == 'saturate_low':
            return 0x800000
        every, value_n = self.bus.adc_fault(self.finger)[1:]
        force = self.bus.force_at(self.finger)
        if fault == 'spike' and count % max(every, 1) == 0:
            force += value_n
        chan, gain = _GAIN_OF[self.selection]
        ref_chan, ref_gain = _GAIN_OF[self.calibration_gain]
        if chan == ref_chan:
            counts = (self.offset_counts + force / self.scale_n_per_count) * gain / ref_gain
        else:
            counts = 0.0  # nothing is wired to the other channel
        if self.noise_counts > 0.0:
            counts += self.rng.normal(0.0, self.noise_counts)
        counts = int(round(max(-(1 << 23), min((1 << 23) - 1, counts))))
        return counts & 0xFFFFFF

    def _dout(self, fault):
        if not self.powered:
            return 1
        if self.pulses == 0:
            return 0 if self._ready(fault) else 1
        if self.pulses <= 24:
            return (self.word >> (24 - self.pulses)) & 1
        # The 25th pulse pulls DOUT high; a glitching line does not.
        return 0 if fault == 'protocol_break' else 1

    def _rising(self, fault):
        if not self.powered:
            return
        if self.pulses == 0:
            if not self._ready(fault):
                return  # a pulse while DOUT is high selects nothing and reads nothing
            self._reading = self.latest_index()
            self.word = self._counts(fault)
        self.pulses += 1

    def _finish_read(self):
        if self.pulses > 24:
            self.selection = _SELECTION_AFTER.get(self.pulses, 'A128')
            self.pulses = 0
            self.read_index = self._reading

    def xfer(self, data: bytes) -> bytes:
        """Answer one full-duplex transfer (PD_SCK on MOSI, DOUT on MISO)."""
        if self.closed:
            raise SpiError(f'emulated HX711 {FINGERS[self.finger]}: port is closed')
        fault = self.bus.adc_fault(self.finger)[0]
        out = bytearray()
        for byte in bytes(data):
            miso = 0
            for i in range(8):
                bit = (byte >> (7 - i)) & 1
                if bit:
                    if self.level == 0:
                        self._rising(fault)
                    self.high_bits += 1
                    if self.powered and self.high_bits * self.bit_s > _POWER_DOWN_S:
                        self.powered = False
                        self.power_downs += 1
                else:
                    if not self.powered:
                        self._power_up()
                    self.high_bits = 0
                self.level = bit
                miso = (miso << 1) | self._dout(fault)
            out.append(miso)
        if self.level == 0:
            self._finish_read()
        return bytes(out)

    def close(self) -> None:
        """Close the port."""
        self.closed = True


class Hx711LineEmulator(Hx711Emulator):
    """
    The same emulated HX711 behind two lines, for the bit-banged driver.

    It implements :class:`~tcp_muscle_control.hw.hx711_gpio.Hx711Lines` (``set_clock``,
    ``read_data``, ``now_s``).

    Time is the injected clock plus :attr:`skew_s`, and the driver times its pulses with
    :meth:`now_s`, so a pre-emption can be injected exactly: :meth:`stretch` makes the
    high phase of a given pulse of the next read last ``extra_s`` longer, as if the process
    had been descheduled between the two edges. The chip then behaves as the real one:
    past 60 us high it powers down, DOUT reads high, and the falling edge powers it up
    again (A x128, conversions restart, nothing ready until the next one ends).

    A read ends (the pulse count selects the next gain) when the next conversion finishes,
    as on the chip, which counts pulses until then.

    The emulator's own work inside each call is taken out of the emulated time (a real line
    access is an ioctl of a microsecond or two), so only the driver's own delays, and real
    pre-emptions of its process, lengthen a measured high phase.

    :param bus: the :class:`~tcp_muscle_control.sim.sim_bus.SimBus`.
    :param finger: finger name or index.
    :param clock: monotonic time source, s.
    :param kwargs: the calibration and noise arguments of :class:`Hx711Emulator`.
    """

    def __init__(self, bus, finger, clock=time.monotonic, **kwargs):
        self._base_clock = clock
        self.skew_s = 0.0
        self._stretches = {}
        self._rise_s = None
        super().__init__(bus, finger, clock=self.now_s, **kwargs)

    def now_s(self):
        """Return the emulated time, s."""
        return self._base_clock() + self.skew_s

    def stretch(self, pulse, extra_s):
        """Hold PD_SCK high ``extra_s`` longer at pulse ``pulse`` (1..27) of the next read."""
        self._stretches[int(pulse)] = float(extra_s)

    def _check_open(self):
        if self.closed:
            raise OSError(f'emulated HX711 {FINGERS[self.finger]}: lines are released')

    def _settle_read(self):
        # The chip takes the pulse count when its next conversion ends.
        if self.pulses > 24 and self.level == 0 and self.latest_index() > self._reading:
            self._finish_read()

    def set_clock(self, high: bool) -> None:
        """Drive PD_SCK."""
        start = self._base_clock()
        try:
            self._set_clock(bool(high))
        finally:
            self.skew_s -= self._base_clock() - start

    def _set_clock(self, high):
        self._check_open()
        if high == bool(self.level):
            return
        fault = self.bus.adc_fault(self.finger)[0]
        if high:
            self._settle_read()
            self._rising(fault)
            self.level = 1
            self._rise_s = self.now_s()
            if self.pulses in self._stretches and self.powered:
                self.skew_s += self._stretches.pop(self.pulses)
            return
        if self.powered and self.now_s() - self._rise_s > _POWER_DOWN_S:
            self.powered = False
            self.power_downs += 1
        self.level = 0
        if not self.powered:
            self._power_up()

    def read_data(self) -> int:
        """Return DOUT as it is now."""
        start = self._base_clock()
        try:
            self._check_open()
            self._settle_read()
            return self._dout(self.bus.adc_fault(self.finger)[0])
        finally:
            self.skew_s -= self._base_clock() - start
