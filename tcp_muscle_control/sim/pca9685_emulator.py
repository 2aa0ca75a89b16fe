"""
Register-level PCA9685 emulator: an I2C port that turns register writes into PWM duties.

It implements the :class:`~tcp_muscle_control.hw.pca9685.I2cPort` calls ``smbus2.SMBus``
offers, so the driver's real write sequence (:class:`~tcp_muscle_control.hw.pca9685.
Pca9685`) runs unchanged against it. Written from the datasheet, it models:

* the register file: MODE1, MODE2, the 16 LEDn_ON/OFF words, PRE_SCALE; ALL_LED_ON/OFF
  writes go to every channel's registers (and read back 0, as on the chip);
* MODE1.AI: a block write goes to consecutive registers only with auto-increment on
  (without it every byte lands on the first register, which tests can see);
* MODE1.SLEEP: the oscillator stops. PRE_SCALE writes are ignored unless SLEEP is set
  (counted in :attr:`blocked_prescale_writes`); while asleep no PWM runs, so every output
  is off except one at *full on*. Setting SLEEP while a channel was running sets RESTART;
* waking up (SLEEP cleared): the oscillator runs after 500 us; with RESTART set the
  channels stay paused until 1 is written to RESTART (which clears it). A RESTART written
  before the 500 us is counted in :attr:`early_restarts` and not honoured (the oscillator
  is not stable yet; counted for any RESTART write, pending or not);
* an output's duty: *full off* wins over *full on*, else ``(OFF - ON) mod 4096 / 4096``.

Power-on state (``power_on_reset``, the default without a bus): MODE1 0x11 (asleep), MODE2
0x04, PRE_SCALE 0x1E, every LEDn_OFF_H with *full off*. On a bus the chip's outputs live in
the segment and outlast the driver process, so a fresh emulator starts awake with the bus's
duties in its LED registers, and the driver must turn them off itself.

Each change of an output's effective duty is written to the bus slot of that output, where
the muscle simulator reads it; every write transaction is counted on the bus
(:meth:`~tcp_muscle_control.sim.sim_bus.SimBus.count_i2c_write`). Fault injection through the
bus's per-output ``pwm_fault`` slot, codes in :data:`PWM_FAULTS` (``i2c_error``: any output's
slot makes every transaction raise ``OSError`` EREMOTEIO, as a chip that does not
acknowledge).

Nothing here imports ROS; the clock is injected.
"""

import errno
import time

from tcp_muscle_control.hw import pca9685 as chip

PWM_FAULTS = ('none', 'i2c_error')
_N_REGISTERS = 256


class Pca9685Emulator:
    """
    An emulated PCA9685 on an I2C bus.

    :param bus: a :class:`~tcp_muscle_control.sim.sim_bus.SimBus`, or None.
    :param address: the I2C address it answers, 0x40..0x7F.
    :param power_on_reset: start in the power-on state; default: only without a bus.
    :param clock: monotonic time source, s.
    """

    def __init__(self, bus=None, address=0x40, power_on_reset=None, clock=time.monotonic):
        self.bus = bus
        self.address = int(address)
        self.clock = clock
        self.registers = bytearray(_N_REGISTERS)
        self.closed = False
        self.log = []
        self.blocked_prescale_writes = 0
        self.early_restarts = 0
        self.woke_at = None
        self.paused = False
        if power_on_reset is None:
            power_on_reset = bus is None
        self.registers[chip.MODE2] = chip.MODE2_POWER_ON
        self.registers[chip.PRE_SCALE] = chip.PRESCALE_POWER_ON
        if power_on_reset:
            self.registers[chip.MODE1] = chip.MODE1_POWER_ON
            for ch in range(chip.CHANNELS):
                self.registers[chip.led_register(ch) + 3] = chip.FULL
        else:
            # Running, with the outputs the bus holds.
            self.registers[chip.MODE1] = chip.AI | chip.ALLCALL
            self.woke_at = -1.0
            for ch in range(chip.CHANNELS):
                counts = round(bus.pwm_duty(ch) * chip.COUNTS)
                base = chip.led_register(ch)
                self.registers[base:base + 4] = bytes(chip.duty_words(counts))
        self.duty = [self._effective(ch) for ch in range(chip.CHANNELS)]
        if power_on_reset and bus is not None:
            for ch in range(chip.CHANNELS):
                bus.set_pwm_duty(ch, self.duty[ch])

    # -- state -------------------------------------------------------------------------

    @property
    def asleep(self):
        """True while MODE1.SLEEP is set (oscillator off)."""
        return bool(self.registers[chip.MODE1] & chip.SLEEP)

    @property
    def prescale(self):
        """The PRE_SCALE register."""
        return self.registers[chip.PRE_SCALE]

    @property
    def frequency_hz(self):
        """The PWM frequency the prescale gives, Hz."""
        return chip.frequency_of(self.prescale)

    def counts(self, channel):
        """Return how many of 4096 counts ``channel`` is on, from its LED registers."""
        base = chip.led_register(channel)
        return chip.counts_of(self.registers[base:base + 4])

    def _effective(self, channel):
        counts = self.counts(channel)
        if self.asleep or self.paused:
            return 1.0 if counts == chip.COUNTS else 0.0
        return counts / chip.COUNTS

    def _update_outputs(self):
        for ch in range(chip.CHANNELS):
            duty = self._effective(ch)
            if duty != self.duty[ch]:
                self.duty[ch] = duty
                if self.bus is not None:
                    self.bus.set_pwm_duty(ch, duty)

    # -- register writes ----------------------------------------------------------------

    def _check(self, i2c_addr):
        if self.closed:
            raise OSError(errno.EBADF, 'PCA9685 emulator: bus is closed')
        if int(i2c_addr) != self.address:
            raise OSError(errno.EREMOTEIO, f'no device at I2C address 0x{int(i2c_addr):02X}')
        if self.bus is not None:
            if any(self.bus.pwm_fault(ch) == 1 for ch in range(chip.CHANNELS)):
                raise OSError(errno.EREMOTEIO, 'PCA9685 emulator: injected I2C failure')

    def _count(self):
        if self.bus is not None:
            self.bus.count_i2c_write()

    def _write_register(self, register, value):
        value &= 0xFF
        self.log.append((register, value))
        if register == chip.MODE1:
            self._write_mode1(value)
        elif register == chip.PRE_SCALE:
            if self.asleep:
                self.registers[register] = max(value, chip.PRESCALE_MIN)
            else:
                self.blocked_prescale_writes += 1
        elif chip.ALL_LED_ON_L <= register <= chip.ALL_LED_OFF_H:
            offset = register - chip.ALL_LED_ON_L
            for ch in range(chip.CHANNELS):
                self.registers[chip.led_register(ch) + offset] = value
            self.paused = False
        elif chip.LED0_ON_L <= register < chip.led_register(chip.CHANNELS - 1) + 4:
            self.registers[register] = value
            self.paused = False
        else:
            self.registers[register] = value

    def _write_mode1(self, value):
        old = self.registers[chip.MODE1]
        was_asleep = bool(old & chip.SLEEP)
        restart = old & chip.RESTART
        if value & chip.SLEEP and not was_asleep:
            running = any(0 < self.counts(ch) for ch in range(chip.CHANNELS))
            restart = chip.RESTART if running else 0
        if was_asleep and not value & chip.SLEEP:
            self.woke_at = self.clock()
            self.paused = bool(restart)
        if value & chip.RESTART and not value & chip.SLEEP:
            # Writing 1 clears RESTART and resumes the channels, once the oscillator runs.
            if self.woke_at is not None and self.clock() - self.woke_at < chip.OSC_SETTLE_S:
                self.early_restarts += 1
            else:
                restart = 0
                self.paused = False
        self.registers[chip.MODE1] = (value & ~chip.RESTART & 0xFF) | restart

    def write_byte_data(self, i2c_addr, register, value):
        """Write one register."""
        self._check(i2c_addr)
        self._count()
        self._write_register(int(register), int(value))
        self._update_outputs()

    def write_i2c_block_data(self, i2c_addr, register, data):
        """Write bytes from ``register`` on (consecutive registers only with MODE1.AI)."""
        self._check(i2c_addr)
        self._count()
        register = int(register)
        for value in data:
            self._write_register(register, int(value))
            if self.registers[chip.MODE1] & chip.AI:
                register = (register + 1) % _N_REGISTERS
        self._update_outputs()

    def read_byte_data(self, i2c_addr, register):
        """Read one register (ALL_LED registers read 0, as on the chip)."""
        self._check(i2c_addr)
        register = int(register)
        if chip.ALL_LED_ON_L <= register <= chip.ALL_LED_OFF_H:
            return 0
        return self.registers[register]

    def close(self):
        """Release the bus; the emulated chip keeps its outputs, as the hardware would."""
        self.closed = True
