"""
Opening the PCA9685 the PWM driver's parameters describe, and the one-shot all-off.

:func:`open_pwm_backend` gives the :class:`~tcp_muscle_control.hw.pca9685.Pca9685` on
``/dev/i2c-<i2c_bus>`` (``backend = i2c``, through ``smbus2``, imported only then) or on the
register-level emulator behind the sim bus (``backend = sim``). :func:`write_all_off` is the
zeroing step for tools and start-up scripts: validate the parameters, open the chip, write
*full off* to every output through ALL_LED_OFF, close. Neither writes anything when a
parameter is bad.

Nothing here imports ROS.
"""

from tcp_muscle_control.hw.pca9685 import Pca9685
from tcp_muscle_control.params.pwm import check_pwm_values
from tcp_muscle_control.sim.pca9685_emulator import Pca9685Emulator
from tcp_muscle_control.sim.sim_bus import SimBus


class I2cError(OSError):
    """An I2C bus could not be opened; the message names the device."""


def open_pwm_backend(values):
    """
    Open the chip ``values`` (the PWM driver's, validated) describe; write nothing.

    :return: ``(device, emulator, bus)``; ``emulator`` and ``bus`` are None on i2c.
    :raises I2cError: when ``/dev/i2c-<i2c_bus>`` cannot be opened.
    :raises SimBusError: when the sim bus cannot be opened.
    """
    address = values['i2c_address']
    if values['backend'] == 'sim':
        bus = SimBus(values['sim_bus'])
        emu = Pca9685Emulator(bus, address)
        return Pca9685(emu, address), emu, bus
    import smbus2
    path = f'/dev/i2c-{values["i2c_bus"]}'
    try:
        port = smbus2.SMBus(values['i2c_bus'])
    except OSError as exc:
        raise I2cError(f'{path}: cannot open: {exc.strerror or exc}') from exc
    return Pca9685(port, address), None, None


def write_all_off(values, context=''):
    """
    Turn every PCA9685 output off, once, from the PWM driver's parameters.

    :param values: the driver's ``{name: value}`` (e.g. ``pwm_params.pwm_values(raw)``).
    :param context: prefix of error messages (the node or file name).
    :raises ParameterError: on a bad parameter, before anything is opened or written.
    :raises OSError: when the chip cannot be opened or written.
    """
    check_pwm_values(values, context)
    device, _, bus = open_pwm_backend(values)
    try:
        device.all_off()
    finally:
        device.close()
        if bus is not None:
            bus.close()
