"""
Parameters of the PWM driver (``<ns>/pwm_driver``, a PCA9685) and the configuration built.

The chip and wiring table (:data:`PWM_PARAMS`) and the per-finger table
(:data:`FINGER_PWM_PARAMS`, declared as ``<finger>.<name>``). The watchdog, diagnostics and
log settings and the per-finger ceiling and thermal guard are the DAC driver's own specs
(:mod:`~tcp_muscle_control.params.dac`), taken from its tables by name, so both
drivers mean the same by them.

Defaults and why:

* ``pwm_frequency_hz`` 200 Hz: a period of 5 ms, three orders of magnitude below the
  muscle's thermal time constant (seconds), so the muscle sees the mean power; slow enough
  for a logic-level MOSFET driven straight from the chip's 10 mA totem-pole output to
  switch cleanly (a few microseconds per edge is about 0.1 % of the period).
* ``supply_v`` 12 V: the muscle rail of the sim (``muscle_sim`` ``supply_v``). The full-scale
  V**2 is ``supply_v**2`` = 144 V**2 in 4096 steps of 0.035 V**2.
* ``i2c_address`` 0x40 (A0-A5 open), bus 1 (the 40-pin header's I2C on a Raspberry Pi; a
  Jetson's header pins 3/5 are another bus number, see ``doc/pwm_driver.md``).
"""

from dataclasses import dataclass

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.pca9685 import ADDRESS_RANGE, CHANNELS, FREQ_RANGE_HZ, PwmOutput
from tcp_muscle_control.params.dac import DAC_PARAMS, FINGER_DAC_PARAMS, finger_guard, FingerDac
from tcp_muscle_control.params.spec import (check_own_per_finger, node_values, ParameterError,
                                            ParamSpec, per_finger, SIM_BUS_PARAM, spec_table,
                                            with_fingers)

PWM_NODE_NAME = '/hand/pwm_driver'
_DAC = spec_table(DAC_PARAMS)
_FINGER_DAC = spec_table(FINGER_DAC_PARAMS)
SHARED_NODE_PARAMS = ('command_timeout_s', 'watchdog_period_s', 'diagnostics_period_s',
                      'log_throttle_s')
SHARED_FINGER_PARAMS = ('v_ceiling_v', 'guard.enabled', 'guard.time_constant_s',
                        'guard.limit_v2', 'guard.derate_start')

PWM_PARAMS = (
    ParamSpec('backend', 'sim', 'Hardware backend: i2c (a PCA9685 on /dev/i2c-<i2c_bus> '
              'through smbus2) or sim (the register-level PCA9685 emulator writing to the sim '
              'bus).', choices=('i2c', 'sim'), read_only=True),
    SIM_BUS_PARAM,
    ParamSpec('i2c_bus', 1, 'I2C bus number N of /dev/i2c-N.', 0, 255, read_only=True),
    ParamSpec('i2c_address', 0x40, "The PCA9685's 7-bit I2C address, 0x40-0x7F (64-127; "
              'A0-A5 strapping).', ADDRESS_RANGE[0], ADDRESS_RANGE[1], read_only=True),
    ParamSpec('pwm_frequency_hz', 200.0, "PWM frequency, Hz: the chip's range with its "
              '25 MHz oscillator (prescale 3-255).', FREQ_RANGE_HZ[0], FREQ_RANGE_HZ[1],
              read_only=True),
    ParamSpec('supply_v', 12.0, 'Muscle supply switched by the MOSFETs, V: duty = V**2 / '
              'supply_v**2.', 0.0, 100.0, exclusive_minimum=True, read_only=True),
) + tuple(_DAC[name] for name in SHARED_NODE_PARAMS)

FINGER_PWM_PARAMS = (
    ParamSpec('channel', 0, "PCA9685 output 0..15 (LED0..LED15) driving this finger's "
              'MOSFET.', 0, CHANNELS - 1, read_only=True),
) + tuple(_FINGER_DAC[name] for name in SHARED_FINGER_PARAMS)


def finger_specs(finger):
    """Return the per-finger table ``<finger>.<name>``; the channel defaults to the index."""
    return per_finger(FINGER_PWM_PARAMS, finger, {'channel': FINGERS.index(finger)})


def all_specs():
    """Every parameter the PWM driver declares."""
    return with_fingers(PWM_PARAMS, finger_specs)


def check_pwm_values(values, context=''):
    """
    Cross-field rules of the PWM driver's parameters, and the ranges again.

    The ranges are checked here too, so a configuration built without ROS (a tool, the
    zeroing step) is refused with the same message before anything touches the chip.

    :raises ParameterError: naming the parameter.
    """
    prefix = f'{context}: ' if context else ''
    for spec in all_specs():
        if spec.name in values:
            try:
                spec.check(values[spec.name])
            except ParameterError as exc:
                raise ParameterError(f'{prefix}{exc}') from None
    check_own_per_finger(values, 'channel', context, 'PCA9685 output')


@dataclass(frozen=True)
class PwmConfig:
    """The validated configuration of the PWM driver."""

    values: dict
    fingers: dict

    @property
    def channel_count(self):
        """Outputs of the chip (every one is zeroed at once)."""
        return CHANNELS


def build_config(values):
    """
    Build a :class:`PwmConfig` from a complete ``{name: value}``.

    :raises ParameterError: when the values do not make a consistent configuration.
    """
    check_pwm_values(values)
    fingers = {}
    for finger in FINGERS:
        output = PwmOutput(values[f'{finger}.channel'], values['supply_v'])
        fingers[finger] = FingerDac(finger, output, *finger_guard(values, finger, output))
    return PwmConfig(dict(values), fingers)


#: The name the shared driver shell calls the cross-field rule by.
check_values = check_pwm_values


def pwm_values(raw, context=PWM_NODE_NAME):
    """
    Validate the PWM driver's raw parameters and fill in defaults (other keys are ignored).

    :raises ParameterError: naming the parameter and its allowed range.
    """
    return node_values(all_specs(), raw, context, check_pwm_values)
