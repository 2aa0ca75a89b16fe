"""
NXP PCA9685 16-channel 12-bit PWM controller on I2C: registers, prescale, duty words, V**2.

The chip (datasheet PCA9685 rev. 4) is a register file behind one I2C address
(``0x40``-``0x7F``, set by the A0-A5 pins). The registers used here:

======================  ======  ===============================================================
register                 addr   meaning
======================  ======  ===============================================================
MODE1                    0x00   RESTART(7) EXTCLK(6) AI(5) SLEEP(4) SUB1-3(3-1) ALLCALL(0);
                                power-on value 0x11 (asleep, all-call on)
MODE2                    0x01   INVRT(4) OCH(3) OUTDRV(2) OUTNE(1-0); power-on 0x04 (totem pole)
LEDn_ON_L .. LEDn_OFF_H  0x06+  four bytes per channel n (``0x06 + 4 n``): the 12-bit counts at
                                which output n turns on and off in each 4096-count period; bit 4
                                of ON_H is *full on*, bit 4 of OFF_H *full off* (full off wins)
ALL_LED_ON_L .. OFF_H    0xFA   four bytes written to every channel at once (write only)
PRE_SCALE                0xFE   prescale of the 25 MHz oscillator; writable only while asleep
======================  ======  ===============================================================

The PWM frequency is ``osc / (4096 (prescale + 1))``, so ``prescale = round(osc / (4096 f))
- 1``, limited by the chip to 3..255: 1526 Hz .. 24 Hz with the internal 25 MHz oscillator
(:data:`FREQ_RANGE_HZ`). Changing it (datasheet 7.3.1.1 and 7.3.5): set SLEEP (the oscillator
stops), write PRE_SCALE, clear SLEEP, wait at least 500 us for the oscillator, then write 1 to
RESTART (which resumes channels that were running when SLEEP was set). :meth:`Pca9685.start`
does exactly that, after writing *full off* to every channel through ALL_LED_OFF, so nothing
turns on while the chip is reconfigured.

A muscle is driven by a low-side MOSFET from one output: its Joule heating averages the
power, so a V**2 command maps to the duty ``V**2 / V_supply**2`` (clamped to [0, 1]) and the
applied V**2 of ``counts`` out of 4096 is ``counts / 4096 * V_supply**2``. Counts 0 are
written as *full off*, 4096 as *full on*, anything between as ON = 0, OFF = counts.
:class:`PwmOutput` quantises a command to the count nearest in V**2 that does not exceed the
voltage ceiling, and returns the :class:`~tcp_muscle_control.hw.quantised.Quantised` the DAC's
quantiser returns, so the shared supervisor treats both drivers alike.

I/O is an injected :class:`I2cPort` (``smbus2.SMBus`` or the emulator); nothing here imports
ROS.
"""

import math
import time
from typing import Protocol, runtime_checkable

from tcp_muscle_control.hw.quantised import Quantised

CHANNELS = 16
COUNTS = 4096
OSC_HZ = 25_000_000.0
PRESCALE_MIN, PRESCALE_MAX = 3, 255
#: The PWM frequencies the internal oscillator allows, Hz (prescale 255 .. 3, rounded).
FREQ_RANGE_HZ = (24.0, 1526.0)
ADDRESS_RANGE = (0x40, 0x7F)
#: The oscillator needs this long after SLEEP is cleared before RESTART, s.
OSC_SETTLE_S = 500e-6

MODE1 = 0x00
MODE2 = 0x01
LED0_ON_L = 0x06
ALL_LED_ON_L = 0xFA
ALL_LED_OFF_L = 0xFC
ALL_LED_OFF_H = 0xFD
PRE_SCALE = 0xFE

RESTART = 0x80
EXTCLK = 0x40
AI = 0x20
SLEEP = 0x10
ALLCALL = 0x01
OUTDRV = 0x04
FULL = 0x10
MODE1_POWER_ON = SLEEP | ALLCALL
MODE2_POWER_ON = OUTDRV
PRESCALE_POWER_ON = 0x1E


def led_register(channel):
    """
    Return the address of LEDn_ON_L of ``channel`` (0..15).

    :raises ValueError: on another channel.
    """
    channel = int(channel)
    if not 0 <= channel < CHANNELS:
        raise ValueError(f'PCA9685 channel must be 0..15, got {channel}')
    return LED0_ON_L + 4 * channel


def prescale_for(freq_hz, osc_hz=OSC_HZ):
    """
    Return PRE_SCALE for a PWM frequency: ``round(osc / (4096 f)) - 1``.

    :raises ValueError: outside the datasheet's 24-1526 Hz (internal oscillator) or when the
        result is outside 3..255.
    """
    freq_hz = float(freq_hz)
    if not (math.isfinite(freq_hz) and freq_hz > 0.0):
        raise ValueError(f'PWM frequency must be > 0 Hz, got {freq_hz!r}')
    if osc_hz == OSC_HZ and not FREQ_RANGE_HZ[0] <= freq_hz <= FREQ_RANGE_HZ[1]:
        raise ValueError(f"PWM frequency {freq_hz:g} Hz outside the chip's "
                         f'{FREQ_RANGE_HZ[0]:g}-{FREQ_RANGE_HZ[1]:g} Hz')
    prescale = round(osc_hz / (COUNTS * freq_hz)) - 1
    if not PRESCALE_MIN <= prescale <= PRESCALE_MAX:
        raise ValueError(f'PWM frequency {freq_hz:g} Hz needs prescale {prescale}, outside '
                         f'{PRESCALE_MIN}..{PRESCALE_MAX} ({FREQ_RANGE_HZ[0]:g}-'
                         f'{FREQ_RANGE_HZ[1]:g} Hz)')
    return prescale


def frequency_of(prescale, osc_hz=OSC_HZ):
    """Return the PWM frequency a PRE_SCALE value gives, Hz."""
    return osc_hz / (COUNTS * (int(prescale) + 1))


def duty_words(counts):
    """
    Return the four LEDn bytes ``ON_L, ON_H, OFF_L, OFF_H`` for ``counts`` of 4096 on.

    0 is *full off*, 4096 *full on*; otherwise the output turns on at count 0 and off at
    ``counts``.

    :raises ValueError: outside 0..4096.
    """
    counts = int(counts)
    if not 0 <= counts <= COUNTS:
        raise ValueError(f'PWM counts must be 0..4096, got {counts}')
    if counts == 0:
        return [0, 0, 0, FULL]
    if counts == COUNTS:
        return [0, FULL, 0, 0]
    return [0, 0, counts & 0xFF, counts >> 8]


def counts_of(words):
    """
    Return the counts of 4096 an output is on for the four LEDn bytes (inverse of duty_words).

    Full off wins over full on; otherwise the on time is ``(OFF - ON) mod 4096``.
    """
    on_l, on_h, off_l, off_h = (int(w) & 0xFF for w in words)
    if off_h & FULL:
        return 0
    if on_h & FULL:
        return COUNTS
    on = on_l | ((on_h & 0x0F) << 8)
    off = off_l | ((off_h & 0x0F) << 8)
    return (off - on) % COUNTS


@runtime_checkable
class I2cPort(Protocol):
    """The three SMBus calls the driver makes (``smbus2.SMBus`` has them)."""

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        """Write one register."""

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: list) -> None:
        """Write consecutive registers from ``register`` on (MODE1.AI set)."""

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        """Read one register."""


class PwmOutput:
    """
    One muscle channel on the PCA9685: channel, supply voltage, 12-bit quantiser.

    :param channel: PCA9685 output 0..15.
    :param supply_v: the muscle supply switched by the MOSFET, V (> 0).
    """

    def __init__(self, channel, supply_v):
        led_register(channel)
        if not (math.isfinite(supply_v) and supply_v > 0.0):
            raise ValueError(f'supply_v must be > 0, got {supply_v!r}')
        self.channel = int(channel)
        self.supply_v = float(supply_v)
        self.full_scale_v2 = self.supply_v ** 2

    def voltage_squared(self, counts):
        """Return the V**2 of ``counts`` out of 4096: ``counts / 4096 * V_supply**2``."""
        return int(counts) / COUNTS * self.full_scale_v2

    def quantise(self, voltage_squared, ceiling_v):
        """
        Map a V**2 command to 12-bit counts, never above ``ceiling_v``.

        The duty is ``V**2 / V_supply**2`` clamped to [0, 1]; the counts are the nearest
        in V**2 (ties go down) among those whose V**2 does not exceed ``ceiling_v**2``.

        :raises ValueError: on a negative or non-finite request.
        """
        u = float(voltage_squared)
        if not (math.isfinite(u) and u >= 0.0):
            raise ValueError(f'voltage_squared must be finite and >= 0, got {voltage_squared!r}')
        ceiling_v = max(0.0, float(ceiling_v))
        cap = ceiling_v * ceiling_v
        clamped = u > cap
        top = min(COUNTS, math.floor(cap / self.full_scale_v2 * COUNTS + 1e-9))
        exact = min(u, cap) / self.full_scale_v2 * COUNTS
        counts = min(max(math.ceil(exact - 0.5), 0), top)
        v2 = self.voltage_squared(counts)
        return Quantised(counts, math.sqrt(v2), v2, clamped)


class Pca9685:
    """
    Writes duty counts to one PCA9685.

    :param port: an :class:`I2cPort`.
    :param address: the chip's 7-bit I2C address, 0x40..0x7F.
    :param sleep: sleep function, s (for the oscillator's 500 us).
    :raises ValueError: on an address outside 0x40..0x7F.
    """

    def __init__(self, port, address=0x40, sleep=time.sleep):
        address = int(address)
        if not ADDRESS_RANGE[0] <= address <= ADDRESS_RANGE[1]:
            raise ValueError(f'PCA9685 address must be 0x40..0x7F, got 0x{address:02X}')
        self.port = port
        self.address = address
        self.sleep = sleep
        self.prescale = None

    def all_off(self):
        """Turn every output off with one write: *full off* through ALL_LED_OFF_H."""
        self.port.write_byte_data(self.address, ALL_LED_OFF_H, FULL)

    def start(self, freq_hz, osc_hz=OSC_HZ):
        """
        Bring the chip up at ``freq_hz`` with every output off.

        ALL_LED_OFF first, then MODE2 (totem pole), MODE1 with SLEEP and AI, PRE_SCALE,
        MODE1 without SLEEP, 500 us for the oscillator, MODE1 with RESTART.

        :raises ValueError: when ``freq_hz`` is outside the chip's range (nothing written).
        :raises OSError: when the bus fails.
        """
        prescale = prescale_for(freq_hz, osc_hz)
        self.all_off()
        self.port.write_byte_data(self.address, MODE2, OUTDRV)
        self.port.write_byte_data(self.address, MODE1, AI | SLEEP)
        self.port.write_byte_data(self.address, PRE_SCALE, prescale)
        self.port.write_byte_data(self.address, MODE1, AI)
        self.sleep(OSC_SETTLE_S)
        self.port.write_byte_data(self.address, MODE1, AI | RESTART)
        self.prescale = prescale

    def write(self, counts):
        """
        Write ``{channel: counts}``: one four-byte block per channel (auto-increment).

        :raises ValueError: on a bad channel or counts (before anything is written).
        :raises OSError: when the bus fails.
        """
        blocks = [(led_register(ch), duty_words(c)) for ch, c in sorted(counts.items())]
        for register, words in blocks:
            self.port.write_i2c_block_data(self.address, register, words)

    def zero_all(self):
        """Turn every output off (the safe state)."""
        self.all_off()

    def close(self):
        """Release the port."""
        close = getattr(self.port, 'close', None)
        if close is not None:
            close()
