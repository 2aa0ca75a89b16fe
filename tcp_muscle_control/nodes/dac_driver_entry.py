"""
The ``dac_driver`` executable: every channel at code 0 first, then rclpy and the node.

A respawned DAC driver's first word to its chip should not wait for rclpy, the message type
supports and the DDS participant, which are most of its CPU to ready (doc/performance.md,
section 8). :func:`main` runs in two stages:

1. **Without ROS.** Read the node's parameters from the command line as rcl will
   (:mod:`~tcp_muscle_control.params.rcl_args`: the params files, ``-p``, the remaps of the
   node's name and namespace), check them with the node's own table and cross-field rules,
   open the chip they name (:func:`~tcp_muscle_control.backends.dac.open_backend`: the SPI
   device and its GPIO lines, or the emulator on the sim bus), write code 0 to all eight
   channels and keep the chip open (:func:`~tcp_muscle_control.backends.dac.hold`); then
   start the output guardian, armed with the same values, so its own start overlaps stage 2.
2. **The node.** Import :mod:`~tcp_muscle_control.nodes.dac_driver` (rclpy with it) and run
   it as before. Its configure takes the held chip when the values rclpy gave the node are
   the same (:func:`~tcp_muscle_control.backends.dac.take_backend`: no second open, no moment
   in which the chip is not held) and the guardian armed with them; it waits for the guardian
   as always, writes its start-up zero and only then drives anything. Values that differ
   (a command line this reading of rcl got wrong) close the early chip, with a warning, and
   the node opens its own under a new guardian.

Stage 1 writes only the safe state, and only where the node would write it too: when every
value passes the node's checks and ``autostart`` is true. Otherwise (an argument it does not
follow, a file it cannot read, a refused value, ``autostart:=false``, ``strict_parameters``
true with names the node does not declare, a chip it cannot open) it writes nothing and says
why on stderr, and the node does what it always did, refusals included. A driver killed
between its early zero and its guardian's arming leaves its chip at 0 V: the value it wrote.

``python -m tcp_muscle_control.nodes.dac_driver`` still runs the node alone (rclpy first).
"""

import sys

from tcp_muscle_control.backends import dac as dac_backend
from tcp_muscle_control.backends import guardian as output_guardian
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE, default_sim_bus
from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.params import dac as dac_params
from tcp_muscle_control.params.declared import own_names
from tcp_muscle_control.params.files import ConfigError
from tcp_muscle_control.params.rcl_args import node_parameters, UnsupportedArgs
from tcp_muscle_control.params.spec import AUTOSTART_PARAM, ParameterError, STRICT_PARAM
from tcp_muscle_control.sim.sim_bus import SimBusError

#: The node's name and namespace before any remap (as ``DacDriverNode`` makes it).
NODE_NAME, NODE_NAMESPACE = 'dac_driver', DEFAULT_NAMESPACE
#: The start of stage 1's line on stderr once the chip is at 0 V.
ZEROED_TEXT = f'all {CHANNELS} channels at code 0 before rclpy'
#: The guardian's chip kind of the DAC driver.
GUARDIAN_CHIP = 'tlv5628'


def first_values(argv):
    """
    Return ``(fqn, values)``: the node's name and checked parameter values, from ``argv``.

    :return: ``(fqn, None, why)`` when stage 1 must write nothing, else ``(fqn, values, '')``.
    """
    fqn = f'{NODE_NAMESPACE}/{NODE_NAME}'
    try:
        namespace, fqn, given = node_parameters(argv, NODE_NAME, NODE_NAMESPACE)
        specs = dac_params.all_specs()
        if not AUTOSTART_PARAM.check(given.get(AUTOSTART_PARAM.name, AUTOSTART_PARAM.default)):
            return fqn, None, 'autostart is false: nothing is opened until configure'
        if STRICT_PARAM.check(given.get(STRICT_PARAM.name, STRICT_PARAM.default)) and (
                set(given) - own_names(specs)):
            return fqn, None, 'strict_parameters with names the node does not declare'
        raw = dict(given)
        raw.setdefault('sim_bus', default_sim_bus(namespace))
        values = dac_params.dac_values(raw, fqn)
    except (UnsupportedArgs, ConfigError, ParameterError) as exc:
        return fqn, None, str(exc)
    if not values['sim_bus']:
        values['sim_bus'] = default_sim_bus(namespace)
    return fqn, values, ''


def first_word(argv):
    """
    Stage 1: open the chip ``argv`` names, zero every channel, hold it, arm its guardian.

    :return: the values the chip was opened with, or None when nothing was written.
    """
    fqn, values, why = first_values(argv)
    if values is None:
        _say(fqn, f'no word before rclpy ({why}); the node opens the chip')
        return None
    try:
        opened = dac_backend.open_backend(values)
    except (SpiError, SimBusError, OSError) as exc:
        _say(fqn, f'no word before rclpy (cannot open the chip: {exc}); the node opens it')
        return None
    try:
        opened[0].zero_all(dac_params.build_config(values).rng)
    except OSError as exc:
        dac_backend.close_backend(opened)
        _say(fqn, f'no word before rclpy (the zero failed: {exc}); the node opens the chip')
        return None
    dac_backend.hold(values, opened)
    _say(fqn, f'{ZEROED_TEXT} (backend {values["backend"]})')
    try:
        output_guardian.prestart(GUARDIAN_CHIP, values)
    except output_guardian.GuardianError:
        # The node starts its own and refuses to run without one, saying why.
        pass
    return values


def _say(fqn, text):
    print(f'[{NODE_NAME}] {fqn}: {text}', file=sys.stderr, flush=True)


def main(args=None):
    """Zero the chip, then run the DAC driver node (see the module notes); its exit code."""
    first_word(sys.argv if args is None else args)
    # Stage 2: rclpy, the type supports and the node, once the chip is at 0 V.
    from tcp_muscle_control.nodes.dac_driver import main as run_node
    return run_node(args)


if __name__ == '__main__':
    raise SystemExit(main())
