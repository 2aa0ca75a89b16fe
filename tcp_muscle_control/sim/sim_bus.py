"""
The sim bus: a small named shared-memory segment through which the simulated parts talk.

On the ``sim`` backend the HX711 emulator (inside ``load_cell_driver``), the TLV5628 emulator
(inside ``dac_driver``) or the PCA9685 emulator (inside ``pwm_driver``) and the muscle
simulator (``muscle_sim``) may run in one process or in three. They exchange state here, not
over DDS, so the drivers run their real protocol code unchanged and the only thing that
differs from the hardware is the chip on the other end of the SPI or I2C port.

The segment is a file ``/dev/shm/tcp_muscle_bus.<name>`` (the system temporary directory
where ``/dev/shm`` does not exist) mapped with ``mmap``. Whoever opens a name first creates
it, fully initialised, by writing a temporary file and linking it into place (``link`` fails
if another process won the race, which then simply attaches). The segment outlives the
processes, like the hardware it stands for; :meth:`SimBus.unlink` (or a bus from
:meth:`SimBus.for_test`) removes it.

Layout, little-endian, version :data:`VERSION` (see ``doc/simulation.md``)::

    header   40 bytes: magic b'TCPB', u16 version, u16 n_fingers (5), u16 n_channels (8),
             u16 + u32 padding, u64 sim_seq (offset 16), f64 sim_time_s (24),
             u64 i2c_writes (32): I2C write transactions the PCA9685 emulator has seen
    finger i (index in hand_names.FINGERS order), 64 bytes each:
             f64 force_n       force at the load cell, N (the simulator's true force plus
                               its measurement noise, when enabled); read by the HX711 emulator
             f64 true_force_n  noise-free force, N, for plots and tests
             u32 adc_fault     one of ADC_FAULTS (index)
             u32 fault_every   spike: every k-th conversion is spiked (>= 1)
             f64 fault_value_n spike: force added to a spiked conversion, N
             u64 conversions   conversions the HX711 emulator has produced
             f64 slope_n_per_s the force's rate of change with the inputs held, N/s
             f64 force_time_s  time.monotonic() at which force_n holds
             f64 slope_until_s the slope holds up to this time (force_time_s + one step)
    channel c (0..7), 32 bytes each:
             f64 voltage_v     DAC output voltage, V; written by the TLV5628 emulator
             u64 writes        DAC updates the emulator has applied to this channel
             u32 dac_fault     0 = none; other values are defined by the TLV5628 emulator
             u32 pad
             f64 written_s     time.monotonic() of the last update (0 before the first)
    PWM channel p (0..15), 32 bytes each:
             f64 duty          PCA9685 output duty in [0, 1]; written by the PCA9685 emulator
             u64 writes        duty updates the emulator has applied to this output
             u32 pwm_fault     0 = none; other values are defined by the PCA9685 emulator
             u32 pad
             f64 written_s     time.monotonic() of the last update (0 before the first)

Every 8-byte field sits at an 8-byte aligned offset, and each has one writer. Single fields
are read and written in the host's native format (little-endian on the x86-64 and aarch64
hosts this runs on) through memoryviews cast to the field's type, which CPython copies
with one fixed-size ``memcpy`` after the value is converted: a single aligned access, so a
reader never sees a torn value, nor a value never written, and no lock is needed
(:mod:`~tcp_muscle_control.sim.segment`; not ``struct.pack_into``, which zero-fills the
field before it stores the value, so a reader in between saw a held force as 0 N).
``sim_seq`` is the simulator's heartbeat: it counts simulator updates, and ``sim_time_s`` is
``time.monotonic()`` (system-wide CLOCK_MONOTONIC on Linux) at the last step, so any process
can tell a live simulator from a dead one (:meth:`SimBus.sim_alive`). An output's
``written_s`` is written after its value, so a reader that reads the time first and sees a
new time also sees the new value; the simulator applies each update from that time on
(:meth:`SimBus.dac_write_times`).

This module never imports rclpy.
"""

import os
import re
import struct
import sys
import tempfile
import time
import uuid

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.sim import segment
from tcp_muscle_control.sim.segment import Segment, SizeMismatch

MAGIC = b'TCPB'
VERSION = 4
N_FINGERS = len(FINGERS)
N_CHANNELS = 8
N_PWM_CHANNELS = 16
DEFAULT_NAME = 'tcp_muscle_sim'

#: ADC fault modes, in the order of their codes in the ``adc_fault`` slot.
ADC_FAULTS = ('none', 'saturate_high', 'saturate_low', 'no_data_ready', 'protocol_break',
              'spike')

_HEADER = struct.Struct('<4sHHHHIQdQ')
_FINGER = struct.Struct('<ddIIdQddd')
_CHANNEL = struct.Struct('<dQIId')
_FINGER_BASE = _HEADER.size
_CHANNEL_BASE = _FINGER_BASE + N_FINGERS * _FINGER.size
_PWM_BASE = _CHANNEL_BASE + N_CHANNELS * _CHANNEL.size
SIZE = _PWM_BASE + N_PWM_CHANNELS * _CHANNEL.size

# Byte offsets of single fields, so each writer touches only its own 8 or 4 bytes.
_SEQ = 16
_SIM_TIME = 24
_I2C_WRITES = 32
_F_FORCE, _F_TRUE, _F_FAULT, _F_EVERY, _F_VALUE, _F_CONV = 0, 8, 16, 20, 24, 32
_F_SLOPE, _F_TIME, _F_UNTIL = 40, 48, 56
_C_VOLT, _C_WRITES, _C_FAULT, _C_TIME = 0, 8, 16, 24

if sys.byteorder != 'little':
    raise ImportError('the sim bus layout is little-endian; this host is not')

_NAME_RE = re.compile(r'[A-Za-z0-9_.-]{1,100}')


class SimBusError(RuntimeError):
    """The segment cannot be opened, or is of another layout version."""


#: Environment variable naming another directory for the segments (tests keep two
#: simulated hands with their default bus names apart from any other run this way).
DIRECTORY_ENV = 'TCP_MUSCLE_SIM_BUS_DIR'


def bus_directory():
    """
    Return the directory holding the segments.

    ``$TCP_MUSCLE_SIM_BUS_DIR`` when set, else ``/dev/shm`` where it exists, else the temp
    directory.
    """
    override = os.environ.get(DIRECTORY_ENV)
    if override:
        return override
    return '/dev/shm' if os.path.isdir('/dev/shm') else tempfile.gettempdir()


def bus_path(name):
    """
    Return the file path of the segment called ``name``.

    :raises SimBusError: when ``name`` is not 1-100 characters of ``[A-Za-z0-9_.-]``.
    """
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name) or name in ('.', '..'):
        raise SimBusError(f'sim bus name {name!r}: use 1-100 characters of A-Z a-z 0-9 _ . -')
    return os.path.join(bus_directory(), f'tcp_muscle_bus.{name}')


def _initial_bytes():
    data = bytearray(SIZE)
    _HEADER.pack_into(data, 0, MAGIC, VERSION, N_FINGERS, N_CHANNELS, 0, 0, 0, 0.0, 0)
    for i in range(N_FINGERS):
        _FINGER.pack_into(data, _FINGER_BASE + i * _FINGER.size, 0.0, 0.0, 0, 1, 0.0, 0,
                          0.0, 0.0, 0.0)
    return bytes(data)


def _fault_code(mode):
    if isinstance(mode, int) and 0 <= mode < len(ADC_FAULTS):
        return mode
    try:
        return ADC_FAULTS.index(mode)
    except ValueError:
        raise ValueError(f'ADC fault mode {mode!r}: expected one of '
                         f'{", ".join(ADC_FAULTS)}') from None


class SimBus(Segment):
    """
    A create-or-attach handle on the named sim bus segment.

    :param name: segment name (the nodes' ``sim_bus`` parameter).
    :param create: ``False`` (default): attach, creating the segment if it does not exist
        yet. ``True``: the segment must not exist; it is created fresh (tests use this).
    :raises SimBusError: on a bad name, an unreadable segment or a layout mismatch.
    :raises FileExistsError: with ``create=True`` when the segment already exists.
    """

    _unlink_on_close = False

    def __init__(self, name=DEFAULT_NAME, create=False):
        self.name = name
        self.path = bus_path(name)
        self.created = self._create() if create else False
        if not self.created and not create:
            self.created = self._create(may_exist=True)
        try:
            self._map_file(self.path, SIZE)
        except SizeMismatch as exc:
            raise SimBusError(f'sim bus {name!r} ({self.path}): size {exc.size} bytes, layout '
                              f'version {VERSION} needs {SIZE}; remove the stale file') from None
        except OSError as exc:
            raise SimBusError(f'sim bus {name!r} ({self.path}): cannot open: '
                              f'{exc.strerror}') from None
        magic, version, n_fingers, n_channels = _HEADER.unpack_from(self._buf, 0)[:4]
        if (magic, version, n_fingers, n_channels) != (MAGIC, VERSION, N_FINGERS, N_CHANNELS):
            self.close()
            raise SimBusError(f'sim bus {name!r} ({self.path}): layout {magic!r} version '
                              f'{version}, expected {MAGIC!r} version {VERSION}; remove the '
                              'stale file')

    def _create(self, may_exist=False):
        """Atomically create an initialised segment; return False if it already exists."""
        if may_exist and os.path.exists(self.path):
            return False
        try:
            created = segment.create_file(self.path, _initial_bytes())
        except OSError as exc:
            raise SimBusError(f'sim bus {self.name!r} ({self.path}): cannot create: '
                              f'{exc.strerror}') from None
        if not created and not may_exist:
            raise FileExistsError(f'sim bus {self.name!r} already exists at {self.path}')
        return created

    @classmethod
    def for_test(cls, tag=''):
        """
        Create a fresh segment with a unique name, removed again by :meth:`close`.

        Use it as a context manager and pass ``bus.name`` to the nodes' ``sim_bus``
        parameter, so parallel tests never share a bus.

        :param tag: readable part of the name (e.g. the test's domain id).
        """
        tag = re.sub(r'[^A-Za-z0-9_.-]', '_', str(tag))[:40]
        bus = cls(f'test_{tag}_{os.getpid()}_{uuid.uuid4().hex[:12]}', create=True)
        bus._unlink_on_close = True
        return bus

    @staticmethod
    def unlink(name):
        """Remove the segment called ``name``; attached handles keep working until closed."""
        segment.unlink(bus_path(name))

    def close(self):
        """Unmap the segment (and remove it, for a bus from :meth:`for_test`)."""
        super().close()
        if self._unlink_on_close:
            self._unlink_on_close = False
            SimBus.unlink(self.name)

    @staticmethod
    def _finger_offset(finger, field):
        index = FINGERS.index(finger) if isinstance(finger, str) else int(finger)
        if not 0 <= index < N_FINGERS:
            raise IndexError(f'finger index {index} out of range 0..{N_FINGERS - 1}')
        return _FINGER_BASE + index * _FINGER.size + field

    @staticmethod
    def _channel_offset(channel, field, base=_CHANNEL_BASE, count=N_CHANNELS, kind='DAC'):
        channel = int(channel)
        if not 0 <= channel < count:
            raise IndexError(f'{kind} channel {channel} out of range 0..{count - 1}')
        return base + channel * _CHANNEL.size + field

    @classmethod
    def _pwm_offset(cls, channel, field):
        return cls._channel_offset(channel, field, _PWM_BASE, N_PWM_CHANNELS, 'PWM')

    # -- forces (simulator -> HX711 emulator) --------------------------------------------

    def set_force(self, finger, force_n, true_force_n=None, slope_n_per_s=0.0, span_s=0.0,
                  now_s=None):
        """
        Write the force the load cell of ``finger`` (name or index) sees, N.

        :param true_force_n: the noise-free force; defaults to ``force_n``.
        :param slope_n_per_s: how fast the force changes from ``now_s`` on, N/s, for
            ``span_s`` (the simulator's next step): :meth:`force_at` follows it.
        :param now_s: ``time.monotonic()`` at which ``force_n`` holds (default: now).
        """
        now = time.monotonic() if now_s is None else float(now_s)
        # The slope's window first: a read racing this write extrapolates the old force
        # by at most one step's change.
        self._put('d', self._finger_offset(finger, _F_SLOPE), float(slope_n_per_s))
        self._put('d', self._finger_offset(finger, _F_TIME), now)
        self._put('d', self._finger_offset(finger, _F_UNTIL), now + max(float(span_s), 0.0))
        self._put('d', self._finger_offset(finger, _F_FORCE), float(force_n))
        self._put('d', self._finger_offset(finger, _F_TRUE),
                  float(force_n if true_force_n is None else true_force_n))

    def force(self, finger):
        """Force at the load cell of ``finger`` as written, N."""
        return self._get('d', self._finger_offset(finger, _F_FORCE))

    def force_at(self, finger, now_s=None):
        """
        Force at the load cell of ``finger`` at ``now_s`` (default: now), N.

        The written force moved on along its slope, for at most the slope's span: a
        simulator stepping every 10 ms writes where the force will be, not where it was.
        """
        now = time.monotonic() if now_s is None else float(now_s)
        since = self._get('d', self._finger_offset(finger, _F_TIME))
        until = self._get('d', self._finger_offset(finger, _F_UNTIL))
        force = self._get('d', self._finger_offset(finger, _F_FORCE))
        slope = self._get('d', self._finger_offset(finger, _F_SLOPE))
        return force + slope * (min(max(now, since), until) - since)

    def true_force(self, finger):
        """Noise-free force of ``finger``, N."""
        return self._get('d', self._finger_offset(finger, _F_TRUE))

    # -- ADC fault injection -------------------------------------------------------------

    def set_adc_fault(self, finger, mode, every=1, value_n=10.0):
        """
        Make the HX711 emulator of ``finger`` fail.

        :param mode: one of :data:`ADC_FAULTS` (name or code); ``'none'`` clears it.
        :param every: for ``spike``: spike every ``every``-th conversion (1 = all).
        :param value_n: for ``spike``: force added to a spiked conversion, N.
        :raises ValueError: on an unknown mode or ``every`` < 1.
        """
        code = _fault_code(mode)
        if int(every) < 1:
            raise ValueError(f'every must be >= 1, got {every!r}')
        self._put('I', self._finger_offset(finger, _F_EVERY), int(every))
        self._put('d', self._finger_offset(finger, _F_VALUE), float(value_n))
        # Mode last: a reader that sees the new mode sees its arguments too.
        self._put('I', self._finger_offset(finger, _F_FAULT), code)

    def adc_fault(self, finger):
        """Return ``(mode_name, every, value_n)`` of ``finger``'s injected ADC fault."""
        code = self._get('I', self._finger_offset(finger, _F_FAULT))
        mode = ADC_FAULTS[code] if code < len(ADC_FAULTS) else 'protocol_break'
        return (mode, self._get('I', self._finger_offset(finger, _F_EVERY)),
                self._get('d', self._finger_offset(finger, _F_VALUE)))

    def count_conversion(self, finger):
        """Count one conversion produced by ``finger``'s HX711 emulator; return the count."""
        offset = self._finger_offset(finger, _F_CONV)
        count = self._get('Q', offset) + 1
        self._put('Q', offset, count)
        return count

    def conversions(self, finger):
        """Conversions ``finger``'s HX711 emulator has produced so far."""
        return self._get('Q', self._finger_offset(finger, _F_CONV))

    # -- DAC channels (TLV5628 emulator -> simulator) -------------------------------------

    def _set_output(self, offset_of, channel, value, now_s=None):
        # The value before its time: see the module docstring.
        self._put('d', offset_of(channel, _C_VOLT), float(value))
        self._put('d', offset_of(channel, _C_TIME),
                  time.monotonic() if now_s is None else float(now_s))
        offset = offset_of(channel, _C_WRITES)
        self._put('Q', offset, self._get('Q', offset) + 1)

    def set_dac_voltage(self, channel, voltage_v, now_s=None):
        """
        Write DAC ``channel``'s output voltage, V, and count the update.

        :param now_s: ``time.monotonic()`` of the update (default: now).
        """
        self._set_output(self._channel_offset, channel, voltage_v, now_s)

    def dac_voltage(self, channel):
        """DAC ``channel``'s output voltage, V."""
        return self._get('d', self._channel_offset(channel, _C_VOLT))

    def dac_voltages(self):
        """All eight DAC output voltages, V, as a list."""
        return [self.dac_voltage(c) for c in range(N_CHANNELS)]

    def dac_writes(self, channel):
        """Return how many updates DAC ``channel`` has received."""
        return self._get('Q', self._channel_offset(channel, _C_WRITES))

    def dac_write_times(self):
        """``time.monotonic()`` of each DAC channel's last update, s (0 before the first)."""
        return [self._get('d', self._channel_offset(c, _C_TIME)) for c in range(N_CHANNELS)]

    def set_dac_fault(self, channel, code):
        """Set DAC ``channel``'s fault code (0 = none; meaning defined by the emulator)."""
        self._put('I', self._channel_offset(channel, _C_FAULT), int(code))

    def dac_fault(self, channel):
        """DAC ``channel``'s fault code."""
        return self._get('I', self._channel_offset(channel, _C_FAULT))

    # -- PWM outputs (PCA9685 emulator -> simulator) --------------------------------------

    def set_pwm_duty(self, channel, duty, now_s=None):
        """Write PWM output ``channel``'s duty (0..1) and count the update (at ``now_s``)."""
        self._set_output(self._pwm_offset, channel, duty, now_s)

    def pwm_duty(self, channel):
        """PWM output ``channel``'s duty, 0..1."""
        return self._get('d', self._pwm_offset(channel, _C_VOLT))

    def pwm_duties(self):
        """All sixteen PWM duties as a list."""
        return [self.pwm_duty(c) for c in range(N_PWM_CHANNELS)]

    def pwm_writes(self, channel):
        """Return how many updates PWM output ``channel`` has received."""
        return self._get('Q', self._pwm_offset(channel, _C_WRITES))

    def pwm_write_times(self):
        """``time.monotonic()`` of each PWM output's last update, s (0 before the first)."""
        return [self._get('d', self._pwm_offset(c, _C_TIME)) for c in range(N_PWM_CHANNELS)]

    def set_pwm_fault(self, channel, code):
        """Set PWM output ``channel``'s fault code (0 = none; defined by the emulator)."""
        self._put('I', self._pwm_offset(channel, _C_FAULT), int(code))

    def pwm_fault(self, channel):
        """PWM output ``channel``'s fault code."""
        return self._get('I', self._pwm_offset(channel, _C_FAULT))

    def count_i2c_write(self):
        """Count one I2C write transaction seen by the PCA9685 emulator; return the count."""
        count = self._get('Q', _I2C_WRITES) + 1
        self._put('Q', _I2C_WRITES, count)
        return count

    @property
    def i2c_writes(self):
        """I2C write transactions the PCA9685 emulator has seen on this bus."""
        return self._get('Q', _I2C_WRITES)

    # -- simulator heartbeat -------------------------------------------------------------

    def beat(self, now_s=None):
        """Record one simulator update: bump the sequence and stamp ``time.monotonic()``."""
        self._put('d', _SIM_TIME, time.monotonic() if now_s is None else float(now_s))
        self._put('Q', _SEQ, self._get('Q', _SEQ) + 1)

    @property
    def sim_seq(self):
        """Simulator updates so far (0: no simulator has run on this bus)."""
        return self._get('Q', _SEQ)

    @property
    def sim_time_s(self):
        """``time.monotonic()`` of the last simulator step, s."""
        return self._get('d', _SIM_TIME)

    def sim_alive(self, max_age_s=1.0, now_s=None):
        """Return True when a simulator has stepped within the last ``max_age_s`` seconds."""
        now_s = time.monotonic() if now_s is None else now_s
        return self.sim_seq > 0 and now_s - self.sim_time_s <= max_age_s
