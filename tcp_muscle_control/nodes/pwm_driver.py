"""
The PCA9685 PWM muscle driver node: ``<ns>/pwm_driver`` (``/hand/pwm_driver`` by default).

The other muscle driver beside ``dac_driver``, for rigs that switch each muscle with a
low-side MOSFET from one PCA9685 output. The same shell (:class:`~tcp_muscle_control.nodes.
muscle_driver.MuscleDriverNode`), supervisor, topics, safety and diagnostics as the DAC
driver; the command maps to the duty ``V**2 / supply_v**2`` in 12-bit counts
(:class:`~tcp_muscle_control.hw.pca9685.PwmOutput`). Backends: ``i2c`` (``smbus2`` on
``/dev/i2c-<i2c_bus>``) and ``sim`` (the register-level emulator, whose duties the muscle
simulator reads from the sim bus when its ``muscle_driver`` is ``pwm``).

Start-up: every parameter is checked first (a bad one is a start-up error naming it, and
nothing is written to the chip); then ALL_LED_OFF, MODE2, MODE1 with SLEEP, PRE_SCALE,
wake, RESTART (:meth:`~tcp_muscle_control.hw.pca9685.Pca9685.start`). On exit, SIGINT,
SIGTERM, the watchdog and the e-stop: *full off* on every output through ALL_LED_OFF.

* subscribes ``<ns>/<finger>/voltage_squared`` (std_msgs/Float64, V**2, reliable, 10);
* publishes ``<ns>/<finger>/applied_voltage_squared`` (std_msgs/Float64): the V**2 of the
  12-bit duty actually written, ``counts / 4096 * supply_v**2``;
* subscribes, publishes and serves ``<ns>/estop``; publishes ``/diagnostics``.

The one-shot zeroing of this chip without a node is
:func:`tcp_muscle_control.backends.pwm.write_all_off` (from the same parameters).

Run it::

    pwm_driver --ros-args --params-file config/hbs2_hand.yaml
    pwm_driver --ros-args --params-file config/hbs2_hand.yaml -p backend:=i2c
"""

from tcp_muscle_control.backends.pwm import open_pwm_backend, write_all_off
from tcp_muscle_control.hw.pca9685 import CHANNELS
from tcp_muscle_control.nodes.common import run
from tcp_muscle_control.nodes.muscle_driver import Chip, MuscleDriverNode
from tcp_muscle_control.params import pwm as pwm_params

__all__ = ['PwmDriverNode', 'main', 'write_all_off']


class PwmDriverNode(MuscleDriverNode):
    """
    ``<ns>/pwm_driver``: V**2 commands in, PCA9685 duty counts out, safely.

    :param kwargs: passed to ``Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    :raises ParameterError: on a bad parameter, naming it (nothing is written to the chip).
    :raises I2cError: when the I2C bus cannot be opened.
    :raises OSError: when the chip does not answer the start-up writes.
    :raises SimBusError: when the sim bus cannot be opened.
    """

    CHIP = Chip('pwm_driver', 'pca9685', f'all {CHANNELS} outputs full off', pwm_params,
                open_pwm_backend, guardian='pca9685')

    def channel_label(self, channel):
        return f'LED{channel}'

    def write_codes(self, codes):
        self.device.write(codes)

    def start_chip(self, values):
        self.device.start(values['pwm_frequency_hz'])

    def zero_chip(self):
        self.device.all_off()

    def summary_values(self, values):
        prescale = self.device.prescale if self.device is not None else None
        return [('backend', values['backend']), ('i2c_bus', values['i2c_bus']),
                ('i2c_address', f'0x{values["i2c_address"]:02X}'),
                ('pwm_frequency_hz', values['pwm_frequency_hz']), ('prescale', prescale),
                ('supply_v', values['supply_v'])]


def main(args=None):
    """Run the PWM driver; SIGINT and SIGTERM turn every output off first."""
    return run(PwmDriverNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
