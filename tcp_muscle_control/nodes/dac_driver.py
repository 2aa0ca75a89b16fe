"""
The TLV5628 DAC / amplifier driver node: ``<ns>/dac_driver`` (``<ns>`` default ``/hand``).

The TLV5628 side of the shared muscle-driver shell (:class:`~tcp_muscle_control.nodes.
muscle_driver.MuscleDriverNode`, over :class:`~tcp_muscle_control.control.output_supervisor.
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

The ``dac_driver`` executable (:mod:`~tcp_muscle_control.nodes.dac_driver_entry`) opens the
chip and writes those zeros before it imports rclpy; the node then takes that open chip.
Run it::

    dac_driver --ros-args --params-file config/hbs2_hand.yaml
    dac_driver --ros-args -r __ns:=/left_hand --params-file config/hbs2_hand.yaml

The sim backend's bus defaults to the namespace's own (``hand_names.default_sim_bus``).
"""

from tcp_muscle_control.backends.dac import take_backend
from tcp_muscle_control.hw.tlv5628 import CHANNEL_NAMES, CHANNELS
from tcp_muscle_control.nodes.common import run
from tcp_muscle_control.nodes.muscle_driver import Chip, MuscleDriverNode
from tcp_muscle_control.params import dac as dac_params


class DacDriverNode(MuscleDriverNode):
    """
    ``<ns>/dac_driver``: V**2 commands in, DAC codes out, safely.

    :param kwargs: passed to ``Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    :raises ParameterError: on a bad parameter, naming it and its range.
    :raises SpiError: when the hardware cannot be opened or zeroed.
    :raises SimBusError: when the sim bus cannot be opened.
    """

    CHIP = Chip('dac_driver', 'tlv5628', f'all {CHANNELS} channels at code 0', dac_params,
                take_backend, guardian='tlv5628')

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
