"""
The TLV5628 DAC / amplifier driver node: ``<ns>/dac_driver`` (``<ns>`` default ``/hand``).

The TLV5628 side of the shared muscle-driver shell (:class:`~tcp_muscle_control.nodes.
muscle_driver.MuscleDriverNode`, over :class:`~tcp_muscle_control.core.dac_supervisor.
DacSupervisor`: checks, ceiling, thermal guard, watchdog, e-stop) and
:class:`~tcp_muscle_control.hw.tlv5628.Tlv5628` (framing). It opens the backend (``spidev``:
the chip on ``/dev/spidevB.D``; ``sim``: the byte-level emulator writing to the sim bus),
writes code 0 to all eight channels before anything else, and again in ``destroy_node()``,
which ``main()`` reaches on SIGINT and SIGTERM alike. See ``doc/dac_driver.md``.

Topics and services (``<finger>`` in thumb, index, middle, ring, little):

* subscribes ``<ns>/<finger>/voltage_squared`` (std_msgs/Float64, V**2, reliable, 10);
* publishes ``<ns>/<finger>/applied_voltage_squared`` (std_msgs/Float64, V**2) once per
  write to that finger's channel: the v**2 actually applied after ceiling, guard and
  8-bit quantisation;
* subscribes, publishes and serves ``<ns>/estop``; publishes ``/diagnostics``
  (see :mod:`~tcp_muscle_control.nodes.muscle_driver`).

Run it::

    dac_driver --ros-args --params-file config/hbs2_hand.yaml
    dac_driver --ros-args -r __ns:=/left_hand --params-file config/hbs2_hand.yaml

The sim backend's bus defaults to the namespace's own (``core.names.default_sim_bus``).
"""

from tcp_muscle_control.core import dac_params
from tcp_muscle_control.core.params import FINGERS
from tcp_muscle_control.hw.sim_bus import SimBus
from tcp_muscle_control.hw.spi import open_spidev
from tcp_muscle_control.hw.stamp_ring import StampRing
from tcp_muscle_control.hw.tlv5628 import (CHANNEL_NAMES, CHANNELS, SysfsGpioLine, Tlv5628,
                                           UPDATE_SIMULTANEOUS)
from tcp_muscle_control.hw.tlv5628_emulator import Tlv5628Emulator
from tcp_muscle_control.nodes.common import run
from tcp_muscle_control.nodes.muscle_driver import Chip, MuscleDriverNode


def open_backend(values):
    """
    Open the chip the parameters describe.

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
        stamps = StampRing.attach(values['sim_bus'])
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


class DacDriverNode(MuscleDriverNode):
    """
    ``<ns>/dac_driver``: V**2 commands in, DAC codes out, safely.

    :param kwargs: passed to ``Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    :raises ParameterError: on a bad parameter, naming it and its range.
    :raises SpiError: when the hardware cannot be opened or zeroed.
    :raises SimBusError: when the sim bus cannot be opened.
    """

    CHIP = Chip('dac_driver', 'tlv5628', f'all {CHANNELS} channels at code 0', dac_params,
                open_backend)

    def write_codes(self, codes):
        self.device.write(codes, self.config.rng)

    def zero_chip(self):
        self.device.zero_all(self.config.rng)

    def channel_label(self, channel):
        return CHANNEL_NAMES[channel]

    def summary_values(self, values):
        return [('backend', values['backend']), ('update_mode', values['update_mode']),
                ('load_mode', values['load_mode'])]


def main(args=None):
    """Run the DAC driver; SIGINT and SIGTERM both write code 0 to every channel first."""
    return run(DacDriverNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
