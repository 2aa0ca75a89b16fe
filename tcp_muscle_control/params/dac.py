"""
Parameters of the DAC driver (``/hand/dac_driver``) and the configuration built from them.

One table for the chip and its wiring (:data:`DAC_PARAMS`) and one per finger
(:data:`FINGER_DAC_PARAMS`, declared as ``<finger>.<name>``). The node declares exactly these;
:func:`load_dac_config` reads the same section of a ``--params-file`` without ROS (for tools
and the muscle simulator, which needs the channel map and amplifier calibration to turn the
emulated DAC voltages into muscle voltages).

Defaults and why:

* REF1 = REF2 = 1.25 V with RNG = 1 (x2): DAC full scale 2.49 V, within the TLV5628's output
  swing at a 3.3 V supply (its reference may be at most VDD - 1.5 V = 1.8 V). Through the
  amplifier (gain 4.0 muscle V per DAC V) that is 9.96 V at the muscle, 53 % above Table 6's
  largest V_max (6.5 V, little finger), in steps of 39.1 mV.
* ``v_ceiling_v`` 8.0 V: above every V_max and above the 7.7 V a PI step with K_p = 300 asks
  for at a 0.2 N step (section 5), below the 9.6 V of the K_p = 464 run that broke a muscle.
* Guard: time constant 10 s, sustained limit 30 V**2 (5.5 V rms), derating from 80 % of it;
  placeholders to be calibrated on the real muscle (see ``doc/dac_driver.md``).
"""

from dataclasses import dataclass
import math

from tcp_muscle_control.control.guard import (GUARD_LIMIT_V2, GUARD_TIME_CONSTANT_S,
                                              ThermalGuardParams)
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.tlv5628 import (AmplifierCalibration, ChannelOutput, CHANNELS,
                                           UPDATE_INDIVIDUAL, UPDATE_SIMULTANEOUS)
from tcp_muscle_control.params.spec import (check_own_per_finger, float_param as _f,
                                            int_param as _i, node_values, ParameterError,
                                            ParamSpec, per_finger, SIM_BUS_PARAM, with_fingers)

DAC_NODE_NAME = '/hand/dac_driver'


DAC_PARAMS = (
    ParamSpec('backend', 'sim', 'Hardware backend: spidev (a TLV5628 on /dev/spidevB.D) or '
              'sim (the byte-level TLV5628 emulator writing to the sim bus).',
              choices=('spidev', 'sim'), read_only=True),
    SIM_BUS_PARAM,
    _i('spi_bus', 0, 'SPI bus number B of /dev/spidevB.D.', 0, 255, read_only=True),
    _i('spi_device', 0, 'SPI chip-select number D of /dev/spidevB.D.', 0, 255, read_only=True),
    _i('spi_speed_hz', 500000, 'SPI clock, Hz (the TLV5628 allows up to 1 MHz).', 1000,
       1000000, read_only=True),
    _i('spi_mode', 1, 'SPI mode; the TLV5628 samples DATA on the falling CLK edge, so 1 '
       '(CPOL 0, CPHA 1) or 2 (CPOL 1, CPHA 0).', 1, 2, read_only=True),
    _i('spi_bits_per_word', 8, 'SPI word size: 8 (a 16-clock frame with 4 leading zero bits) '
       'or 12 (one 12-bit word).', 8, 12, read_only=True),
    ParamSpec('load_mode', 'chip_select', 'How LOAD is driven: chip_select (the SPI chip '
              'select, opened active-high, falls at the end of each word) or gpio '
              '(load_gpio pulsed low after each word).', choices=('chip_select', 'gpio'),
              read_only=True),
    _i('load_gpio', -1, 'Kernel GPIO number of LOAD for load_mode gpio (-1: none).', -1,
       4095, read_only=True),
    _i('ldac_gpio', -1, 'Kernel GPIO number of LDAC (-1: LDAC tied low on the board).', -1,
       4095, read_only=True),
    ParamSpec('update_mode', UPDATE_INDIVIDUAL, 'individual: each word updates its channel '
              '(LDAC low); simultaneous: LDAC high while loading, then pulsed low (needs '
              'ldac_gpio on spidev).', choices=(UPDATE_INDIVIDUAL, UPDATE_SIMULTANEOUS),
              read_only=True),
    _f('ref1_v', 1.25, 'Voltage on REF1 (feeds DACA..DACD), V.', 0.0, 2.1, positive=True,
       read_only=True),
    _f('ref2_v', 1.25, 'Voltage on REF2 (feeds DACE..DACH), V.', 0.0, 2.1, positive=True,
       read_only=True),
    ParamSpec('range_x2', True, 'RNG bit: true for the x2 output range (REF * code / 128), '
              'false for x1.', read_only=True),
    _f('command_timeout_s', 1.0, 'Watchdog: a channel whose V**2 commands stop for longer '
       'than this is set to 0 V, s.', 0.0, 60.0, positive=True),
    _f('watchdog_period_s', 0.05, 'Period of the watchdog and thermal-guard check, s.',
       0.005, 1.0, read_only=True),
    _f('diagnostics_period_s', 1.0, 'Period of /diagnostics, s.', 0.1, 10.0, read_only=True),
    _f('log_throttle_s', 2.0, 'Least time between two log lines about rejected commands of '
       'one finger, s.', 0.0, 600.0),
)

FINGER_DAC_PARAMS = (
    _i('channel', 0, 'TLV5628 channel 0..7 (DACA..DACH) driving this finger.', 0, CHANNELS - 1,
       read_only=True),
    _f('amplifier_gain', 4.0, 'Amplifier gain, muscle volts per DAC volt.', 0.0, 100.0,
       positive=True),
    _f('amplifier_offset_v', 0.0, 'Amplifier offset: muscle voltage at 0 V from the DAC, V '
       '(muscle V = max(0, gain * DAC V + offset)).', -5.0, 1.0),
    _f('v_ceiling_v', 8.0, 'Hardware voltage ceiling of this muscle, V: never exceeded, '
       'whatever the controller asks (0 disables the channel).', 0.0, 30.0),
    ParamSpec('guard.enabled', True, 'Thermal guard on (false: tracked and reported, never '
              'derates).'),
    _f('guard.time_constant_s', GUARD_TIME_CONSTANT_S, 'Thermal time constant of the heat '
       'estimate, s (default: C/H_0 of the thermal muscle model, doc/thermal_plant.md).', 0.0,
       3600.0, positive=True),
    _f('guard.limit_v2', GUARD_LIMIT_V2, 'Largest sustained v**2, V**2: the heat estimate is '
       'held at or below it (default: H_0 R_0 theta_max of the thermal muscle model, which '
       'keeps it at or below 100 K above the ambient).', 0.0, 900.0, positive=True),
    _f('guard.derate_start', 0.8, 'Fraction of guard.limit_v2 at which derating starts.',
       0.0, 1.0, positive=True),
)


def finger_specs(finger, index=None):
    """Return the per-finger table ``<finger>.<name>``; the channel defaults to the index."""
    index = FINGERS.index(finger) if index is None else index
    return per_finger(FINGER_DAC_PARAMS, finger, {'channel': index})


def all_specs():
    """Every parameter the DAC driver declares."""
    return with_fingers(DAC_PARAMS, finger_specs)


def check_dac_values(values, context=''):
    """
    Cross-field rules of the DAC driver's parameters.

    :raises ParameterError: naming the parameters involved.
    """
    prefix = f'{context}: ' if context else ''
    if values['spi_bits_per_word'] not in (8, 12):
        raise ParameterError(f"{prefix}parameter 'spi_bits_per_word': got "
                             f'{values["spi_bits_per_word"]!r}, expected 8 or 12')
    check_own_per_finger(values, 'channel', context)
    if values['backend'] == 'spidev':
        if values['load_mode'] == 'gpio' and values['load_gpio'] < 0:
            raise ParameterError(f"{prefix}parameter 'load_gpio': load_mode gpio needs a "
                                 'GPIO number in [0, 4095]')
        if values['update_mode'] == UPDATE_SIMULTANEOUS and values['ldac_gpio'] < 0:
            raise ParameterError(f"{prefix}parameter 'ldac_gpio': update_mode "
                                 'simultaneous needs a GPIO number in [0, 4095]')


@dataclass(frozen=True)
class FingerDac:
    """One finger's output path: channel, amplifier, ceiling and guard settings."""

    finger: str
    output: ChannelOutput
    ceiling_v: float
    guard: ThermalGuardParams

    @property
    def channel(self):
        return self.output.channel


@dataclass(frozen=True)
class DacConfig:
    """The validated configuration of the DAC driver."""

    values: dict
    fingers: dict

    @property
    def channel_count(self):
        """Outputs of the chip (every one is zeroed at once)."""
        return CHANNELS

    @property
    def rng(self):
        return 1 if self.values['range_x2'] else 0

    def ref_v(self, channel):
        """Return the reference of ``channel``: REF1 for DACA..DACD, REF2 for DACE..DACH, V."""
        return self.values['ref1_v'] if channel < 4 else self.values['ref2_v']

    def muscle_volts(self, finger, dac_v):
        """Muscle voltage of ``finger`` for a DAC output voltage (the amplifier), V."""
        return self.fingers[finger].output.amplifier.muscle_volts(dac_v)


def build_config(values):
    """
    Build a :class:`DacConfig` from a complete, validated ``{name: value}``.

    :raises ParameterError: when the values do not make a consistent configuration.
    """
    check_dac_values(values)
    rng = 1 if values['range_x2'] else 0
    fingers = {}
    for finger in FINGERS:
        v = {s.name: values[f'{finger}.{s.name}'] for s in FINGER_DAC_PARAMS}
        ch = v['channel']
        ref = values['ref1_v'] if ch < 4 else values['ref2_v']
        try:
            amp = AmplifierCalibration(v['amplifier_gain'], v['amplifier_offset_v'])
            output = ChannelOutput(ch, ref, rng, amp)
        except ValueError as exc:
            raise ParameterError(f'{finger}: {exc}') from None
        fingers[finger] = FingerDac(finger, output, *finger_guard(values, finger, output))
    return DacConfig(dict(values), fingers)


def finger_guard(values, finger, output):
    """
    Return ``(v_ceiling_v, ThermalGuardParams)`` of ``finger`` from ``<finger>.*`` values.

    Shared by the DAC and the PWM driver, which declare the same ceiling and guard specs.
    ``output`` is the finger's quantiser (its ``quantise(v2, ceiling_v)``): how close to the
    limit it can hold the muscle.

    :raises ParameterError: when the guard settings are inconsistent.
    """
    ceiling = values[f'{finger}.v_ceiling_v']
    limit = values[f'{finger}.guard.limit_v2']
    gap, top_v2 = 0.0, output.quantise(ceiling ** 2, ceiling).voltage_squared
    if math.isfinite(limit) and 0.0 < limit < top_v2:
        # The output can pass the limit: its highest value at or below it.
        gap = limit - output.quantise(limit, math.sqrt(limit)).voltage_squared
    try:
        guard = ThermalGuardParams(values[f'{finger}.guard.time_constant_s'], limit,
                                   values[f'{finger}.guard.derate_start'], ceiling,
                                   values[f'{finger}.guard.enabled'],
                                   # Covers a watchdog tick one period late.
                                   2.0 * values['watchdog_period_s'], gap)
    except ValueError as exc:
        raise ParameterError(f'{finger}: {exc}') from None
    return ceiling, guard


#: The name the shared driver shell calls the cross-field rule by.
check_values = check_dac_values


def dac_values(raw, context=DAC_NODE_NAME):
    """
    Validate the DAC driver's raw parameters and fill in defaults.

    Unrelated keys (``sample_period_s`` from a ``/**`` section) are ignored.

    :raises ParameterError: naming the parameter and its allowed range.
    """
    return node_values(all_specs(), raw, context, check_dac_values)


def load_dac_config(path, node_name=DAC_NODE_NAME):
    """
    Read the DAC driver's configuration from a ``--params-file``.

    :raises ConfigError: naming the file and the offending parameter.
    """
    from tcp_muscle_control.params.files import ConfigError, ParamFile
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    try:
        return build_config(dac_values(pfile.node_params(node_name), node_name))
    except ParameterError as exc:
        raise ConfigError(f'{pfile.path}: {exc}') from None


def quantisation_table(config, finger, volts=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 6.5)):
    """
    Rows ``(v, lsb_v, lsb_v2)``: one code step at the muscle near ``v``, in V and in V**2.

    ``lsb_v2`` is the v**2 step between the two codes around ``v`` (about ``2 v lsb_v``).
    """
    output = config.fingers[finger].output
    rows = []
    for v in volts:
        q = output.quantise(v * v, math.inf)
        code = min(q.code, 254)
        lo, hi = output.muscle_volts(code), output.muscle_volts(code + 1)
        rows.append((v, hi - lo, hi * hi - lo * lo))
    return rows
