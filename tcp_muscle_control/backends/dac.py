"""
Opening the TLV5628 the DAC driver's parameters describe: the real chip or its emulator.

``backend = spidev`` gives the :class:`~tcp_muscle_control.hw.tlv5628.Tlv5628` on
``/dev/spidevB.D`` (with sysfs GPIO lines for LOAD and LDAC when wired); ``backend = sim``
gives the same class over the byte-level emulator behind the sim bus, so the real driver
code always runs. Nothing here imports ROS: the driver node, ``zero_outputs`` and the tests
open the chip the same way.

The ``dac_driver`` executable opens and zeroes the chip before it imports rclpy
(:mod:`~tcp_muscle_control.nodes.dac_driver_entry`) and :func:`hold` s it; the node then
:func:`take_backend` s that same open chip, so it is opened once and never left undriven.
"""

import logging

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.spi import open_spidev
from tcp_muscle_control.hw.tlv5628 import SysfsGpioLine, Tlv5628, UPDATE_SIMULTANEOUS
from tcp_muscle_control.params import dac as dac_params
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.stamp_ring import StampRing
from tcp_muscle_control.sim.tlv5628_emulator import Tlv5628Emulator

#: The chip opened before the node was built: ``[(values, (device, emulator, bus))]``.
_HELD = []

_log = logging.getLogger(__name__)


def open_backend(values, stamps=True):
    """
    Open the chip the parameters describe.

    :param stamps: attach the timestamp hook when a benchmark made its segment (the output
        guardian, a second writer of the same chip, does not).

    :return: ``(device, emulator, bus)``; ``emulator`` and ``bus`` are None on spidev.
    :raises SpiError: when the SPI device or a GPIO line cannot be opened.
    :raises SimBusError: when the sim bus cannot be opened.
    """
    bits = values['spi_bits_per_word']
    simultaneous = values['update_mode'] == UPDATE_SIMULTANEOUS
    gpio_load = values['load_mode'] == 'gpio'
    if values['backend'] == 'sim':
        bus = SimBus(values['sim_bus'])
        # The timestamp hook is on only when someone (a benchmark) made the segment.
        stamps = StampRing.attach(values['sim_bus']) if stamps else None
        answers = {spec.channel: FINGERS.index(f) for f, spec in dac_params.build_config(
            values).fingers.items()}
        emu = Tlv5628Emulator(bus, values['ref1_v'], values['ref2_v'], bits,
                              load_on_chip_select=not gpio_load, stamps=stamps,
                              answers=answers)
        device = Tlv5628(emu, bits, load_line=emu.load_line if gpio_load else None,
                         ldac_line=emu.ldac_line if simultaneous else None,
                         update_mode=values['update_mode'])
        return device, emu, bus
    # With load_mode chip_select the chip select idles low and rises during a transfer, so
    # its falling edge at the end of the word is LOAD.
    port = open_spidev(values['spi_bus'], values['spi_device'], values['spi_speed_hz'],
                       values['spi_mode'], bits, cs_high=not gpio_load)
    lines = []
    try:
        load = SysfsGpioLine(values['load_gpio'], True) if gpio_load else None
        lines.append(load)
        ldac = None
        if values['ldac_gpio'] >= 0:
            ldac = SysfsGpioLine(values['ldac_gpio'], simultaneous)
        lines.append(ldac)
        return Tlv5628(port, bits, load, ldac, values['update_mode']), None, None
    except Exception:
        for line in lines:
            if line is not None:
                line.close()
        port.close()
        raise


def close_backend(opened):
    """Close what :func:`open_backend` returned (the device, then the bus)."""
    for item in (opened[0], opened[2]):
        if item is not None:
            try:
                item.close()
            except (OSError, BufferError, ValueError):
                pass


def hold(values, opened):
    """
    Keep ``opened`` (what :func:`open_backend` returned for ``values``) for the node.

    The ``dac_driver`` executable's first stage calls it once it has zeroed the chip.
    """
    while _HELD:
        close_backend(_HELD.pop()[1])
    _HELD.append((dict(values), opened))


def take_backend(values):
    """
    Return the chip :func:`hold` kept for these ``values``, else open it (:func:`open_backend`).

    A chip held for other values (the first stage read the command line otherwise than rcl)
    is closed, with a warning, and the chip the node's values describe is opened.
    """
    if _HELD:
        held, opened = _HELD.pop()
        if held == values:
            return opened
        changed = sorted(k for k in set(held) | set(values) if held.get(k) != values.get(k))
        _log.warning('the chip zeroed before rclpy was opened with other parameter values '
                     'than the node has (%s); opening the one the node names',
                     ', '.join(changed))
        close_backend(opened)
    return open_backend(values)
