"""
The ``zero_outputs`` executable: open the muscle driver's hardware, write 0 everywhere, exit.

The one-shot zeroing step that runs after the muscle driver (or the composed ``hand``) died,
whatever killed it: the launch file's ``OnProcessExit`` handler and the systemd unit's
``ExecStopPost`` run it. A SIGKILL, a crash or a watchdog kill leaves the TLV5628 at its last
code (the chip has no watchdog); this step brings every channel back to code 0 before the
driver is respawned or the hand is left stopped.

It reads the driver's parameters exactly as the driver does: it builds a short-lived node
called ``dac_driver`` in the hand namespace, so the same ``--params-file`` sections and
``-p`` overrides apply, declares the driver's ParamSpec table and opens the backend they
describe (``spidev`` or ``sim``) with the driver's own code. The node has no parameter
services, no ``/rosout``, no topics; it exists only for the parameters.

Usage::

    zero_outputs --params-file config/hbs2_hand.yaml --backend spidev
    zero_outputs --driver dac --namespace /hand --backend sim --sim-bus tcp_muscle_sim
    zero_outputs --ros-args --params-file config/hbs2_hand.yaml -p backend:=sim
    zero_outputs --driver pwm --params-file config/hbs2_hand.yaml --backend i2c

Exit status: 0 when every channel was written to 0; 1 when the device cannot be opened or
the write fails (the message names the device); 2 when the parameters are refused (the
driver would refuse them too, see ``doc/safety.md``). SIGINT and SIGTERM are ignored while
it runs.

Muscle drivers: ``--driver`` picks the node name and the zeroing function from
:data:`ZEROERS`: ``dac`` (the TLV5628, backends ``spidev`` and ``sim``) and ``pwm`` (the
PCA9685, ``i2c`` and ``sim``: ``hw.pwm_backend.write_all_off``, every output full off). With
``--driver pwm`` a ``--backend spidev`` means the hardware, so it is taken as ``i2c``, as
``hand`` and the launch file do. Another driver plugs in with one more entry.
"""

import argparse
from pathlib import Path
import signal
import sys

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from tcp_muscle_control import hand_names as names
from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.nodes.common import resolve_sim_bus, sim_bus_default
from tcp_muscle_control.nodes.parameters import declare_parameters
from tcp_muscle_control.params.dac import all_specs, build_config, check_dac_values
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.sim_bus import SimBusError

EXIT_OK, EXIT_HARDWARE, EXIT_PARAMETERS = 0, 1, 2
# spidev is the TLV5628's hardware backend, i2c the PCA9685's; sim serves both.
BACKENDS = ('sim', 'spidev', 'i2c')


def zero_dac(node):
    """
    Zero all eight TLV5628 channels with the DAC driver's parameters declared on ``node``.

    :return: what was done, for the log.
    :raises ParameterError: when the driver's parameters are refused.
    :raises SpiError: when the SPI device or a GPIO line cannot be opened or written.
    :raises SimBusError: when the sim bus cannot be opened.
    """
    # Imported here: it pulls in the driver node, which the pwm path does not need.
    from tcp_muscle_control.backends.dac import open_backend
    # As the driver declares them: an empty sim_bus is the namespace's own bus.
    values = resolve_sim_bus(node, declare_parameters(node, all_specs(), sim_bus_default(node)))
    check_dac_values(values, node.get_fully_qualified_name())
    config = build_config(values)
    device, _emulator, bus = open_backend(values)
    try:
        device.zero_all(config.rng)
    finally:
        for item in (device, bus):
            if item is not None:
                item.close()
    where = (f'sim bus {values["sim_bus"]}' if values['backend'] == 'sim'
             else f'/dev/spidev{values["spi_bus"]}.{values["spi_device"]}')
    return f'TLV5628 on {where}: all {CHANNELS} channels at code 0'


def zero_pwm(node):
    """
    Turn every PCA9685 output off with the PWM driver's parameters declared on ``node``.

    :return: what was done, for the log.
    :raises ParameterError: when the driver's parameters are refused.
    :raises OSError: when the I2C device cannot be opened or written.
    :raises SimBusError: when the sim bus cannot be opened.
    """
    from tcp_muscle_control.params import pwm as pwm_params
    from tcp_muscle_control.backends.pwm import write_all_off
    values = resolve_sim_bus(node, declare_parameters(node, pwm_params.all_specs(),
                                                      sim_bus_default(node)))
    write_all_off(values, node.get_fully_qualified_name())
    where = (f'sim bus {values["sim_bus"]}' if values['backend'] == 'sim'
             else f'/dev/i2c-{values["i2c_bus"]}')
    return f'PCA9685 on {where}: every output full off'


#: ``--driver`` name -> (node name whose parameter sections apply, zeroing function).
ZEROERS = {
    'dac': ('dac_driver', zero_dac),
    'pwm': ('pwm_driver', zero_pwm),
}


def parse_args(argv):
    """Split ``argv`` at ``--ros-args``; return ``(options, ros_args)``."""
    if '--ros-args' in argv:
        cut = argv.index('--ros-args')
        own, ros_args = argv[:cut], argv[cut + 1:]
    else:
        own, ros_args = argv, []
    parser = argparse.ArgumentParser(
        prog='zero_outputs',
        description='Write 0 to every output of the muscle driver, then exit.')
    parser.add_argument('--driver', choices=sorted(ZEROERS), default='dac',
                        help='which muscle driver to zero (default: dac)')
    parser.add_argument('--namespace', default=names.DEFAULT_NAMESPACE,
                        help='the hand namespace whose driver parameters apply (default: '
                             f'{names.DEFAULT_NAMESPACE})')
    parser.add_argument('--params-file', type=Path, action='append', default=[],
                        help='rcl parameter file, as given to the driver (repeatable)')
    parser.add_argument('--backend', choices=BACKENDS, default=None,
                        help="override the driver's backend parameter")
    parser.add_argument('--sim-bus', default=None,
                        help="override the driver's sim_bus parameter")
    opts = parser.parse_args(own)
    try:
        opts.namespace = names.check_namespace(opts.namespace)
    except names.NamespaceError as exc:
        parser.error(str(exc))
    for path in opts.params_file:
        if not path.is_file():
            parser.error(f'--params-file {path}: no such file')
    return opts, ros_args


def main(args=None):
    """Zero the muscle driver's outputs; return the exit status (see the module doc)."""
    argv = list(sys.argv[1:] if args is None else args[1:])
    opts, ros_args = parse_args(argv)
    node_name, zero = ZEROERS[opts.driver]
    rcl_args = ['zero_outputs', '--ros-args']
    for path in opts.params_file:
        rcl_args += ['--params-file', str(path)]
    rcl_args += ros_args
    overrides = []
    if opts.backend is not None:
        backend = opts.backend
        if opts.driver == 'pwm' and backend == 'spidev':
            backend = 'i2c'
        overrides.append(Parameter('backend', value=backend))
    if opts.sim_bus is not None:
        overrides.append(Parameter('sim_bus', value=opts.sim_bus))
    context = Context()
    # A SIGINT or SIGTERM (a second Ctrl-C, systemd stopping) must not cut the write short.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    rclpy.init(args=rcl_args, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    fqn = names.node_name(opts.namespace, node_name)
    try:
        node = Node(node_name, namespace=opts.namespace, context=context,
                    parameter_overrides=overrides, start_parameter_services=False,
                    enable_rosout=False)
        text = zero(node)
    except ParameterError as exc:
        print(f'[zero_outputs] {fqn}: refusing: {exc}; nothing was written', file=sys.stderr)
        return EXIT_PARAMETERS
    except (SpiError, SimBusError, OSError) as exc:
        print(f'[zero_outputs] {fqn}: cannot zero the outputs: {type(exc).__name__}: {exc}',
              file=sys.stderr)
        return EXIT_HARDWARE
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    print(f'[zero_outputs] {fqn}: {text}', file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
