"""
HX711 on two GPIO lines, bit-banged: PD_SCK out, DOUT in (the common module wiring).

The protocol is the datasheet's: DOUT low means a conversion is ready; a read is 25, 26 or
27 PD_SCK pulses (A x128, B x32, A x64 for the *next* conversion); after each rising edge
DOUT shifts out the next data bit, MSB first, and is read after the falling edge; the 25th
pulse pulls DOUT high again. PD_SCK high for more than 60 us powers the chip down, and the
next low powers it up again (channel A x128, output settling anew).

PD_SCK may be high for at most 50 us per pulse. From user space the high phase is a few
microseconds unless the process is pre-empted (or a page fault, an interrupt storm, another
thread holding the GIL) between the rising and the falling edge: then the chip may have
shifted on a wrong edge, or powered down half-way through the word. So the clock is read
just before every rising and just after every falling edge; a pulse whose measured high
phase exceeds :data:`MAX_HIGH_S` makes the whole conversion untrusted: it is discarded as a
:class:`ClockStretched` fault (counted in the load cell's faults by kind, never a force). A
measured phase over :data:`POWER_DOWN_S` may have reset the chip, so the driver then also
assumes the power-up state (A x128, settling).

The lines are behind a small interface, :class:`Hx711Lines` (set PD_SCK, read DOUT, a
monotonic clock), with a libgpiod v2 implementation (:class:`GpiodLines`, the ``gpiod``
Python bindings, imported only when it is used) and a line-level emulator
(:class:`~tcp_muscle_control.sim.hx711_emulator.Hx711LineEmulator`) behind the sim bus, so the
same protocol code runs against both.

Nothing here imports ROS.
"""

import time
from typing import Protocol, runtime_checkable

from tcp_muscle_control.hw.hx711 import (DEFAULT_GAIN, GAIN_PULSES, Hx711, Hx711Fault,
                                         POWER_DOWN_S as RESET_HOLD_S, ProtocolBreak, SETTLING_S)

#: Longest PD_SCK high phase the datasheet allows, s.
MAX_HIGH_S = 50e-6
#: A high phase this long may have powered the chip down (datasheet: > 60 us), s.
POWER_DOWN_S = 60e-6
_DATA_BITS = 24


class GpioError(OSError):
    """A GPIO line could not be requested or driven; the message names the chip and line."""


class GpioFault(Hx711Fault):
    """Setting PD_SCK or reading DOUT failed."""

    kind = 'gpio_error'


class ClockStretched(Hx711Fault):
    """A PD_SCK high phase was longer than 50 us: the conversion is untrusted."""

    kind = 'clock_stretched'

    def __init__(self, high_s, pulse):
        self.high_s = high_s
        self.pulse = pulse
        super().__init__(f'PD_SCK high for {high_s * 1e6:.0f} us at pulse {pulse} (> '
                         f'{MAX_HIGH_S * 1e6:.0f} us, pre-empted): conversion discarded')


@runtime_checkable
class Hx711Lines(Protocol):
    """The two lines of one HX711 and the clock they are timed with."""

    def set_clock(self, high: bool) -> None:
        """Drive PD_SCK."""

    def read_data(self) -> int:
        """Return DOUT, 0 or 1."""

    def now_s(self) -> float:
        """Return a monotonic time, s."""

    def close(self) -> None:
        """Release the lines."""


class GpiodLines:
    """
    PD_SCK and DOUT through libgpiod v2 (``gpiod.request_lines``), PD_SCK starting low.

    :param chip: the GPIO chip device, e.g. ``/dev/gpiochip0``.
    :param pd_sck: line offset of PD_SCK on that chip (an output).
    :param dout: line offset of DOUT (an input).
    :param consumer: the label the kernel shows for the request.
    :raises GpioError: when the bindings are missing or the lines cannot be requested.
    """

    def __init__(self, chip, pd_sck, dout, consumer='tcp_muscle_control'):
        self.label = f'{chip} lines {pd_sck}/{dout}'
        try:
            import gpiod
            from gpiod.line import Direction, Value
        except ImportError as exc:
            raise GpioError(f'{self.label}: the gpiod (libgpiod v2) bindings are not '
                            f'installed: {exc}') from exc
        self._active, self._inactive = Value.ACTIVE, Value.INACTIVE
        self.pd_sck, self.dout = int(pd_sck), int(dout)
        try:
            self._request = gpiod.request_lines(chip, consumer=consumer, config={
                self.pd_sck: gpiod.LineSettings(direction=Direction.OUTPUT,
                                                output_value=Value.INACTIVE),
                self.dout: gpiod.LineSettings(direction=Direction.INPUT)})
        except (OSError, ValueError) as exc:
            raise GpioError(f'{self.label}: cannot request the lines: {exc}') from exc
        self._set = self._request.set_value
        self._get = self._request.get_value

    def set_clock(self, high: bool) -> None:
        self._set(self.pd_sck, self._active if high else self._inactive)

    def read_data(self) -> int:
        return 1 if self._get(self.dout) == self._active else 0

    now_s = staticmethod(time.monotonic)

    def close(self) -> None:
        self._request.release()


class Hx711Gpio(Hx711):
    """
    One HX711 bit-banged on :class:`Hx711Lines`; the same interface as :class:`Hx711`.

    :param lines: the lines (gpiod or the emulator); their clock times the pulses.
    :param gain: channel/gain to convert at.
    :param rate_sps: 10 or 80, as the RATE pin is wired.
    :param sleep: sleep function, s (for the reset's 100 us high).
    """

    def __init__(self, lines, gain=DEFAULT_GAIN, rate_sps=10, sleep=time.sleep):
        super().__init__(lines, gain, rate_sps, clock=lines.now_s, sleep=sleep)
        self.lines = lines
        self._pulses = _DATA_BITS + GAIN_PULSES[self.gain]
        #: The longest PD_SCK high phase measured so far, s (for diagnostics and benches).
        self.longest_high_s = 0.0

    def _io(self, action, *args):
        try:
            return action(*args)
        except OSError as exc:
            raise GpioFault(f'GPIO: {exc}') from exc

    def set_gain(self, gain):
        super().set_gain(gain)
        self._pulses = _DATA_BITS + GAIN_PULSES[self.gain]

    def ready(self):
        """Return True when DOUT is low (a conversion is ready); PD_SCK stays low."""
        return self._io(self.lines.read_data) == 0

    def _hold_high(self):
        lines = self.lines
        self._io(lines.set_clock, True)
        self.sleep(RESET_HOLD_S)
        return lines

    def reset(self):
        """Hold PD_SCK high for 100 us, then low: channel A x128, output settling anew."""
        self._io(self._hold_high().set_clock, False)
        self.pending_gain = DEFAULT_GAIN
        self.settle_until = self.clock() + SETTLING_S[self.rate_sps]

    def power_down(self):
        """Leave PD_SCK high: the chip powers down (until :meth:`reset`)."""
        self._hold_high()

    def _clock_frame(self):
        lines, now = self.lines, self.lines.now_s
        bits = []
        longest, at = 0.0, 0
        try:
            for pulse in range(1, self._pulses + 1):
                t_rise = now()
                lines.set_clock(True)
                lines.set_clock(False)
                high_s = now() - t_rise
                if high_s > longest:
                    longest, at = high_s, pulse
                bits.append(lines.read_data())
        except OSError as exc:
            lines_low(lines)
            raise GpioFault(f'GPIO: {exc}') from exc
        self.longest_high_s = max(self.longest_high_s, longest)
        return bits, longest, at

    def _decode(self, raw):
        bits, longest, at = raw
        if longest > MAX_HIGH_S:
            if longest > POWER_DOWN_S:
                # The chip may have reset: assume its power-up state.
                self.pending_gain = DEFAULT_GAIN
                self.settle_until = self.clock() + SETTLING_S[self.rate_sps]
            raise ClockStretched(longest, at)
        if not all(bits[_DATA_BITS:]):
            raise ProtocolBreak('DOUT not high after the 25th PD_SCK pulse')
        code = 0
        for bit in bits[:_DATA_BITS]:
            code = (code << 1) | bit
        return code


def lines_low(lines):
    """Try to leave PD_SCK low after a failure (a high line would power the chip down)."""
    try:
        lines.set_clock(False)
    except OSError:
        pass
