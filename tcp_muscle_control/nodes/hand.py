"""
The ``hand`` executable: every node of the hand in one process and one executor.

It composes the muscle driver (the DAC driver ``<ns>/dac_driver``, or with
``--muscle-driver pwm`` the PCA9685 driver ``<ns>/pwm_driver``), the muscle simulator
(``<ns>/muscle_sim``, sim backend only), the load-cell driver (``<ns>/load_cell_driver``) and
the five force controllers (``<ns>/<finger>/force_controller``): the pip path, and the
low-overhead deployment on the Jetson. ``<ns>`` is the hand's namespace, ``/hand`` unless
``--namespace NS`` or the standard ``--ros-args -r __ns:=NS`` says otherwise (both give the
same graph; the hand takes the ``__ns`` remap itself, so each controller still gets its own
``NS/<finger>``). ``launch/hand.launch.py`` builds the same graph as separate processes from
the same YAML. See ``doc/bringup.md``.

Usage::

    hand --backend sim --params-file config/hbs2_hand.yaml
    hand --backend spidev --executor events --ros-args --params-file my_overrides.yaml
    hand --fingers index middle --wiring topics
    hand --namespace left_hand                # or: hand --ros-args -r __ns:=/left_hand

``--wiring direct`` (the default) is the in-process direct path: each finger's force sample
goes from the load-cell driver to its controller, and the controller's command to the DAC
driver, by direct calls of the handlers their subscriptions use, inside the callback that
read the sample; every topic is still published (``/force``, ``/voltage_squared``,
``/applied_voltage_squared``), so observers, bags and regressions see what they did, and
setpoints, the e-stop and V**2 commands from other publishers still arrive over DDS.
``--wiring topics`` makes every hop a DDS message, as between separate processes.
``--fingers`` composes the controllers of a subset of the fingers only (the load-cell and
DAC drivers always serve all five). The control_msgs action servers (``<ns>/gripper_actions``,
doc/planner_interface.md) run on an executor and a thread of their own;
``--no-action-servers`` leaves them out.

``--control-loop thread`` (the default) runs the control path in a thread of its own
(:mod:`~tcp_muscle_control.nodes.control_loop`): the sampling rounds, each sample's control
step and DAC word, the DAC watchdog, the controllers' stale watchdog and the simulator's
``true_force`` publishes; the in-process simulator has no step timer and advances its plant
exactly when the load cells are read and before each DAC word. The executor wakes only for
setpoints, the e-stop, commands of other publishers, services and parameters (and at most
every :data:`IDLE_SPIN_S` when idle): the hand's one diagnostics job runs in a thread of its
own too (:class:`~tcp_muscle_control.nodes.control_loop.Periodic`); it publishes every
node's statuses in one ``/diagnostics`` message, the loop's among them
(``<ns>/control_loop``: rounds, overruns, lateness), and zeroes every output when the loop
thread has stopped. ``--control-loop executor`` keeps the nodes' own
timers, as separate processes run them. ``--external-sim`` (sim backend) leaves the muscle
simulator out: run ``muscle_sim`` as a process of its own on the same sim bus (the control
path alone, as on a robot).

``--muscle-driver dac|pwm`` (default dac) chooses the muscle driver; with ``pwm`` and
``--backend spidev`` the PWM driver's backend is ``i2c`` (the PCA9685 is an I2C chip), and
the muscle simulator is told to read the PWM duties.
``--backend`` and ``--sim-bus`` override the drivers' and the simulator's ``backend`` and
``sim_bus`` parameters whatever the YAML says; without ``--sim-bus`` the sim bus is the
namespace's own (``tcp_muscle_sim`` for ``/hand``), so two simulated hands never share one.
Everything after ``--ros-args`` but the ``__ns`` remap goes to rcl unchanged; note that
``-p name:=value`` applies to ``/**`` and so loses to a node's own section of the YAML (rcl's
precedence): override per-node values with a second ``--params-file``.
``--strict-parameters`` adds ``-p strict_parameters:=true``: a params file or ``-p`` that names
a parameter no node of the package declares, or a params-file section that names none of the
hand's nodes, then refuses the start (exit status 2) instead of a WARN
(``doc/configuration.md``).

The composed controllers read each other's ``max_force_n`` directly for the whole-message
checks of ``<ns>/force_setpoints`` and ``<ns>/force_trajectory`` (separate processes learn
them from ``<ns>/force_status``).

Safety: the DAC driver is created first, so its start-up zero is written before anything
else runs; on SIGINT or SIGTERM (which end the spin loop at once, see
:class:`~tcp_muscle_control.nodes.common.StopSignals`) the control loop thread is stopped and
every channel is written to 0 before any node is destroyed, and again when the DAC node
itself is destroyed. Under systemd it sends READY, WATCHDOG and STOPPING notifications
(:mod:`.systemd_notify`).
"""

import argparse
import functools
import gc
from pathlib import Path
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from tcp_muscle_control import hand_names as names
from tcp_muscle_control.backends.guardian import GuardianError, prestart
from tcp_muscle_control.contract_ros import use_message_info
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes import dds_profile, dds_shm
from tcp_muscle_control.nodes.common import (publish_statuses, SPIN_ONCE_S, spin_until_stopped,
                                             StopSignals)
from tcp_muscle_control.nodes.parameters import check_sections, params_files
from tcp_muscle_control.nodes.systemd_notify import ServiceNotifier
from tcp_muscle_control.params.spec import ParameterError

BACKENDS = ('sim', 'spidev')
EXECUTORS = ('single', 'events', 'multi')
MUSCLE_DRIVERS = ('dac', 'pwm')
WIRINGS = ('direct', 'topics')
CONTROL_LOOPS = ('thread', 'executor')
#: The hand zeroes every output when its control loop has not run for this long, s.
LOOP_DEAD_S = 1.0
#: The longest wait of the executor of a hand whose periodic work runs in threads, s: every
#: wake-up rebuilds its wait set (every entity of every node, the lifecycle services among
#: them), and a signal, a shutdown or any message ends a wait at once anyway.
IDLE_SPIN_S = 10.0
CONFIG_NAME = 'hbs2_hand.yaml'
# How long the executor's threads get to finish their callbacks at shutdown, s.
EXECUTOR_JOIN_S = 5.0


def default_params_file():
    """
    Find ``config/hbs2_hand.yaml``: in the source tree, or in an installed ``share/``.

    :return: the path, or None when neither exists.
    """
    return dds_profile.package_file(CONFIG_NAME)


def take_namespace_remap(ros_args):
    """
    Take the global ``__ns`` remap (``-r __ns:=NS``, ``--remap __ns:=NS``) out of ``ros_args``.

    rcl would give every node of the process that one namespace, the five controllers
    included; the hand instead puts its drivers in ``NS`` and each controller in
    ``NS/<finger>``. Node-specific rules (``dac_driver:__ns:=...``) stay for rcl.

    :return: ``(namespace or None, remaining ros_args)``; the first rule wins, as in rcl.
    """
    namespace = None
    rest = []
    i = 0
    while i < len(ros_args):
        arg = ros_args[i]
        if arg in ('-r', '--remap') and i + 1 < len(ros_args) and \
                ros_args[i + 1].startswith('__ns:='):
            if namespace is None:
                namespace = ros_args[i + 1][len('__ns:='):]
            i += 2
            continue
        rest.append(arg)
        i += 1
    return namespace, rest


def parse_args(argv):
    """
    Parse the hand's own options; return ``(options, ros_args)``.

    ``options.namespace`` is the checked, fully qualified hand namespace, from
    ``--namespace`` or ``--ros-args -r __ns:=`` (the remap is taken out of ``ros_args``).

    :param argv: arguments without the program name.
    """
    if '--ros-args' in argv:
        cut = argv.index('--ros-args')
        own, ros_args = argv[:cut], argv[cut + 1:]
    else:
        own, ros_args = argv, []
    remapped, ros_args = take_namespace_remap(ros_args)
    parser = argparse.ArgumentParser(
        prog='hand', description='All nodes of the HBS 2.0 hand in one process.')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help=f'the hand namespace (default {names.DEFAULT_NAMESPACE}); the '
                             'drivers run in NS, each controller in NS/<finger>. Same as '
                             '--ros-args -r __ns:=NS')
    parser.add_argument('--backend', choices=BACKENDS, default='sim',
                        help='hardware backend of the drivers (default: sim); sim adds '
                             'the muscle simulator')
    parser.add_argument('--params-file', type=Path, default=None,
                        help=f'rcl parameter file (default: config/{CONFIG_NAME})')
    parser.add_argument('--executor', choices=EXECUTORS, default='single',
                        help='single (SingleThreadedExecutor, default), events '
                             '(rclpy.experimental.EventsExecutor) or multi '
                             '(MultiThreadedExecutor, 2 threads)')
    parser.add_argument('--sim-bus', default=None,
                        help="name of the sim bus (default: the YAML's sim_bus)")
    parser.add_argument('--wiring', choices=WIRINGS, default='direct',
                        help='direct (default): force -> controller -> DAC driver by direct '
                             'calls in this process, topics still published; topics: every '
                             'hop over DDS')
    parser.add_argument('--muscle-driver', choices=MUSCLE_DRIVERS, default='dac',
                        help='dac (TLV5628 over SPI, default) or pwm (PCA9685 over I2C, '
                             'one MOSFET per muscle)')
    parser.add_argument('--control-loop', choices=CONTROL_LOOPS, default='thread',
                        help='thread (default): sampling, control steps, DAC words and '
                             'watchdogs in a thread of their own; executor: in the '
                             'timers of the nodes')
    parser.add_argument('--external-sim', action='store_true',
                        help='sim backend without the in-process muscle simulator (run '
                             'muscle_sim as its own process on the same sim bus)')
    parser.add_argument('--strict-parameters', action='store_true',
                        help='refuse to start (exit 2) when a params file or -p names a '
                             'parameter no node declares (strict_parameters:=true on every '
                             'node; without it such a name is a WARN)')
    parser.add_argument('--autostart', choices=('true', 'false'), default='true',
                        help='true (default): every driver and controller configures and '
                             'activates itself as it starts; false: they wait unconfigured, '
                             'no output driven, for a lifecycle manager or ros2 lifecycle set '
                             '(every hop then goes over topics and the nodes keep their own '
                             'timers)')
    parser.add_argument('--description', action='store_true',
                        help='also publish <ns>/robot_description, /tf_static and /tf, as '
                             'robot_state_publisher does (the pip path; doc/description.md)')
    parser.add_argument('--no-action-servers', action='store_true',
                        help='leave out the control_msgs action servers (<ns>/gripper_actions)')
    parser.add_argument('--no-lifecycle-services', action='store_true',
                        help='the managed nodes without their lifecycle services and '
                             'transition_event publishers (to measure their cost: nothing '
                             'can then change a node state from outside)')
    parser.add_argument('--fingers', nargs='+', choices=FINGERS, default=list(FINGERS),
                        metavar='FINGER',
                        help='compose the controllers of these fingers only (default: all '
                             f'five: {" ".join(FINGERS)})')
    opts = parser.parse_args(own)
    try:
        given = [names.check_namespace(ns) for ns in (opts.namespace, remapped)
                 if ns is not None]
    except names.NamespaceError as exc:
        parser.error(str(exc))
    if len(set(given)) > 1:
        parser.error(f'--namespace {opts.namespace!r} and -r __ns:={remapped} disagree')
    opts.namespace = given[0] if given else names.DEFAULT_NAMESPACE
    if opts.params_file is None:
        opts.params_file = default_params_file()
        if opts.params_file is None:
            parser.error(f'no --params-file given and no {CONFIG_NAME} found')
    if not opts.params_file.is_file():
        parser.error(f'--params-file {opts.params_file}: no such file')
    return opts, ros_args


def make_executor(kind, context=None):
    """Build the executor named ``kind`` (one of :data:`EXECUTORS`)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'multi':
        return MultiThreadedExecutor(num_threads=2, context=context)
    return SingleThreadedExecutor(context=context)


class Hand:
    """
    The composed graph: builds the nodes in a safe order and tears them down safely.

    :param backend: ``sim`` or ``spidev``.
    :param sim_bus: sim bus name overriding the YAML's, or None.
    :param context: the rclpy Context (default: the global one), for tests.
    :param fingers: the fingers whose controllers are composed (default: all five).
    :param wiring: ``direct`` (force -> controller -> DAC by direct calls, topics still
        published) or ``topics`` (every hop over DDS).
    :param executor: the executor kind the nodes will be spun by (``events`` cannot run
        the load-cell driver's coroutine tare service, which then refuses at once).
    :param namespace: the hand namespace ``<ns>``: drivers in ``<ns>``, controllers in
        ``<ns>/<finger>``.
    :param muscle_driver: ``dac`` (TLV5628, default) or ``pwm`` (PCA9685).
    :param control_loop: ``thread`` (default: the control path in a thread of its own,
        started at once, see :mod:`~tcp_muscle_control.nodes.control_loop`) or
        ``executor`` (the nodes' own timers).
    :param simulator: with the sim backend, compose the muscle simulator (default True).
    :param action_servers: compose the control_msgs action servers (default True).
    :param description: ``<ns>/hand_state`` also publishes robot_description and TF.
    :param lifecycle_services: give the managed nodes their lifecycle services and
        ``transition_event`` publishers (default True; False only to measure their cost:
        nothing can then change a node's state from outside).
    :raises ParameterError: when a node refuses its parameters (the nodes already built are
        destroyed, the DAC zeroed).
    :raises NamespaceError: on an invalid namespace, before any node is built.
    """

    def __init__(self, backend='sim', sim_bus=None, context=None, fingers=FINGERS,
                 wiring='direct', executor='single', namespace=names.DEFAULT_NAMESPACE,
                 muscle_driver='dac', control_loop='thread', simulator=True, autostart=True,
                 action_servers=True, description=False, lifecycle_services=True):
        if control_loop not in CONTROL_LOOPS:
            raise ValueError(f'control_loop {control_loop!r}: expected thread or executor')
        if wiring not in WIRINGS:
            raise ValueError(f'wiring {wiring!r}: expected one of {", ".join(WIRINGS)}')
        if muscle_driver not in MUSCLE_DRIVERS:
            raise ValueError(f'muscle_driver {muscle_driver!r}: expected dac or pwm')
        self.namespace = names.check_namespace(namespace)
        # The events executor cannot pass MessageInfo to a command input's readers.
        use_message_info(executor != 'events')
        if muscle_driver == 'pwm':
            from tcp_muscle_control.nodes.pwm_driver import PwmDriverNode as DriverNode
        else:
            from tcp_muscle_control.nodes.dac_driver import DacDriverNode as DriverNode
        from tcp_muscle_control.nodes.force_controller import ForceControllerNode
        from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
        self.backend = backend
        # Nodes that wait unconfigured cannot be wired directly or sampled by the loop
        # thread at start (both need their configured topics, timers and devices).
        self.autostart = bool(autostart)
        wiring = wiring if self.autostart else 'topics'
        control_loop = control_loop if self.autostart else 'executor'
        self.wiring = wiring
        self.nodes = []
        self.load_cell = None
        self.dac = None
        self.controllers = {}
        self.sim = None
        self.loop = None
        self.actions = None
        self.state = None
        self._diagnostics = None
        self.threaded = control_loop == 'thread'
        backend_params = [Parameter('backend', value=backend)]
        driver_backend = 'i2c' if muscle_driver == 'pwm' and backend == 'spidev' else backend
        bus = [Parameter('sim_bus', value=sim_bus)] if sim_bus else []
        common = {'context': context} if context is not None else {}
        common['namespace'] = self.namespace
        lifecycle = {'enable_communication_interface': bool(lifecycle_services)}
        managed = [] if self.autostart else [Parameter('autostart', value=False)]
        try:
            # The muscle driver first: its start-up zero precedes everything else.
            self.dac = self._add(DriverNode(
                parameter_overrides=[Parameter('backend', value=driver_backend)] + bus
                + managed, **common, **lifecycle))
            if backend == 'sim' and simulator:
                from tcp_muscle_control.nodes.muscle_sim import MuscleSim
                self.sim = self._add(MuscleSim(parameter_overrides=bus + [
                    Parameter('muscle_driver', value=muscle_driver)],
                    on_demand=self.threaded, **common))
            self.load_cell = self._add(LoadCellDriver(
                parameter_overrides=backend_params + bus + managed,
                coroutine_services=executor != 'events', **common, **lifecycle))
            for finger in FINGERS:
                if finger in fingers:
                    self.controllers[finger] = self._add(ForceControllerNode(
                        finger=finger, parameter_overrides=managed, **lifecycle,
                        **dict(common, namespace=names.join(self.namespace, finger))))
            # The control_msgs action servers (doc/planner_interface.md), a client of the
            # controllers like any planner.
            if action_servers:
                # On an executor and a thread of their own: the hand's executor never wakes
                # for their state subscriptions (doc/performance.md, the action servers).
                from tcp_muscle_control.nodes.gripper_actions import (GripperActionsNode,
                                                                      OwnExecutor)
                self.actions = GripperActionsNode(**common)
                self._actions_spin = OwnExecutor(self.actions)
            # <ns>/joint_states (and with description TF), on its own executor too: its
            # timer never wakes the hand's (doc/description.md).
            from tcp_muscle_control.nodes.gripper_actions import OwnExecutor
            from tcp_muscle_control.nodes.hand_state import HandStateNode
            self.state = HandStateNode(parameter_overrides=[
                Parameter('frame_prefix', value=self.load_cell.get_parameter(
                    'frame_prefix').value), Parameter('description', value=description)],
                **common)
            self._state_spin = OwnExecutor(self.state)
            advance = self.sim.advance if self.sim is not None and self.threaded else None
            if self.wiring == 'direct':
                # Before a DAC word the plant only needs to reach the moment the voltage
                # changes; the load cells' forces are written before the next read.
                hold = None if advance is None else functools.partial(advance, forces=False)
                for node in self.controllers.values():
                    node.wire_direct(self.load_cell, self.dac, before_command=hold)
            self._watchdog = None
            self._watchdog_period_s = None
            for node in self.controllers.values():
                node.share_watchdog(self._arm_watchdog)
                # In one process the controllers read each other's max_force_n directly.
                node.share_limits(self._limits)
            self._arm_watchdog()
            self._share_diagnostics()
            self._listen_for_others()
            if self.threaded:
                self._start_loop(advance)
                # Watches the loop, so started after it.
                self._diagnostics.start()
            if self.wiring == 'direct' or self.threaded:
                # Wired into this process at start: a cleanup here is final.
                for node in [self.dac, self.load_cell] + list(self.controllers.values()):
                    node.reconfigurable = False
        except BaseException:
            self.shutdown()
            raise

    def _share_diagnostics(self):
        """One diagnostics timer for every node (and the loop), not one per node."""
        timed = [n for n in self.nodes if getattr(n, 'diagnostics_timer', None) is not None]
        period_ns = min(n.diagnostics_timer.timer_period_ns for n in timed)
        for node in timed:
            node.destroy_timer(node.diagnostics_timer)
            node.diagnostics_timer = None
        self._diagnosed = timed
        host = self.nodes[0]
        self._diag_pub = host.create_publisher(DiagnosticArray, '/diagnostics', 10)
        if self.threaded:
            # In a thread of its own, as the control loop it watches: an idle hand's
            # executor then waits for outside work alone and never rebuilds its wait set
            # for a timer (doc/performance.md, the lifecycle services).
            from tcp_muscle_control.nodes.control_loop import Periodic
            self._diagnostics = Periodic('diagnostics', period_ns * 1e-9,
                                         self._publish_diagnostics, logger=host.get_logger())
        else:
            self._diag_timer = host.create_timer(period_ns * 1e-9, self._publish_diagnostics)

    def _start_loop(self, advance):
        """Hand the periodic work of the control path to a thread of its own, and start it."""
        from tcp_muscle_control.nodes.control_loop import ControlLoop, Job
        self.load_cell.hand_over_timers()
        dac = self.dac
        period_s = dac.watchdog_timer.timer_period_ns * 1e-9
        dac.destroy_timer(dac.watchdog_timer)
        dac.watchdog_timer = None
        jobs = [Job('watchdog', lambda: period_s, dac.watchdog_tick)]
        if self.controllers:
            jobs.append(Job('stale', lambda: self._watchdog_period_s, self._check_stale))
        if self.sim is not None and self.sim.true_force_period_s is not None:
            jobs.append(Job('true_force', lambda: self.sim.true_force_period_s,
                            self.sim.publish_true_force))
        if self.sim is not None and self.sim.state_period_s is not None:
            # The MuJoCo plant's joint_states, contacts and slips (doc/mujoco.md).
            jobs.append(Job('grasp_state', lambda: self.sim.state_period_s,
                            self.sim.publish_state))
        # The load cells read the plant as it is at the moment of the read.
        self.loop = ControlLoop(self.load_cell, jobs, logger=self.load_cell.get_logger(),
                                before_read=advance)
        self.loop.start()

    def _listen_for_others(self):
        if self.wiring == 'direct' and self.controllers:
            self.dac.listen_for_others(list(self.controllers))

    def _publish_diagnostics(self):
        """Every node's statuses, and the control loop's, in one ``/diagnostics`` message."""
        self._listen_for_others()
        statuses = [s for node in self._diagnosed for s in node.collect_diagnostics()]
        if self.loop is not None:
            statuses.append(self._loop_status())
        publish_statuses(self.nodes[0], self._diag_pub, statuses)

    def _loop_status(self):
        """Return the control loop's status (a dead loop zeroes every output first)."""
        level, message = DiagnosticStatus.OK, 'running'
        since = self.loop.last_run_s
        if not self.loop.alive or (since is not None
                                   and time.monotonic() - since > LOOP_DEAD_S):
            level, message = DiagnosticStatus.ERROR, 'control loop stopped: outputs at 0'
            self.dac.make_safe()
        elif self.loop.overruns:
            level, message = DiagnosticStatus.WARN, f'{self.loop.overruns} overrun(s)'
        return DiagnosticStatus(
            level=level, name=names.join(self.namespace, 'control_loop'), message=message,
            hardware_id='control_loop',
            values=[KeyValue(key=k, value=v) for k, v in self.loop.status_values().items()])

    def _arm_watchdog(self):
        """
        One timer for every controller's stale watchdog, at the shortest period they need.

        Five timers of the same period would wake the executor five times; one wakes it
        once and checks all fingers.
        """
        if not self.controllers:
            return
        period = min(node.watchdog_period_s for node in self.controllers.values())
        if period == self._watchdog_period_s:
            return
        if self.threaded:
            # The control loop's stale job reads the period at every run.
            self._watchdog_period_s = period
            return
        host = next(iter(self.controllers.values()))
        if self._watchdog is not None:
            host.destroy_timer(self._watchdog)
        self._watchdog_period_s = period
        self._watchdog = host.create_timer(period, self._check_stale)

    def _limits(self):
        return {f: node.loop.config.max_force_n for f, node in self.controllers.items()
                if node.loop is not None}

    def _check_stale(self):
        for node in self.controllers.values():
            node.check_stale()

    def _add(self, node):
        self.nodes.append(node)
        return node

    def stop_loop(self):
        """Stop the control loop thread (no sample is read or answered after it returns)."""
        # The diagnostics first: a loop stopped on purpose is not reported as dead.
        if self._diagnostics is not None and not self._diagnostics.stop():
            self.load_cell.get_logger().error('diagnostics thread did not stop')
        if self.loop is not None and not self.loop.stop():
            self.load_cell.get_logger().error('control loop thread did not stop')

    def make_safe(self):
        """Stop the control loop, then write 0 to every DAC channel now."""
        self.stop_loop()
        if self.dac is not None:
            self.dac.make_safe()

    def shutdown(self):
        """Zero the DAC, then destroy every node (the DAC last, which zeroes it again)."""
        self.make_safe()
        if self.actions is not None:
            self._actions_spin.stop()
            self.actions.destroy_node()
            self.actions = None
        if self.state is not None:
            self._state_spin.stop()
            self.state.destroy_node()
            self.state = None
        context_ok = bool(self.nodes) and self.nodes[0].context.ok()
        for finger, node in self.controllers.items():
            if context_ok:
                node.publish_zero()
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes = []
        self.controllers = {}
        self.dac = None
        self.load_cell = None


def main(args=None):
    """Run the hand; SIGINT and SIGTERM zero every DAC channel before exit."""
    argv = list(sys.argv[1:] if args is None else args[1:])
    opts, ros_args = parse_args(argv)
    rcl_args = ['hand', '--ros-args', '--params-file', str(opts.params_file), *ros_args]
    # SIGINT and SIGTERM alike end the spin loop; the context is shut down after it, not by
    # the signal (nodes.common.StopSignals says why).
    stop = StopSignals()
    # The muscle driver's output guardian starts now, so its Python start overlaps the hand's.
    prestart('pca9685' if opts.muscle_driver == 'pwm' else 'tlv5628')
    dds_profile.prepare()
    # Fast DDS files of killed processes (a robot that restarts its hand often, doc/robot.md).
    stale = dds_shm.remove_stale()
    if opts.strict_parameters:
        rcl_args += ['-p', 'strict_parameters:=true']
    rclpy.init(args=rcl_args, signal_handler_options=SignalHandlerOptions.NO)
    logger = rclpy.logging.get_logger('hand')
    if stale:
        logger.info(f'removed {len(stale)} Fast DDS shared-memory files of dead processes')
    notifier = ServiceNotifier()
    hand = None
    executor = None
    node = None
    code = 0
    try:
        hand = Hand(opts.backend, opts.sim_bus, fingers=opts.fingers, wiring=opts.wiring,
                    executor=opts.executor, namespace=opts.namespace,
                    muscle_driver=opts.muscle_driver, control_loop=opts.control_loop,
                    simulator=not opts.external_sim, autostart=opts.autostart == 'true',
                    action_servers=not opts.no_action_servers, description=opts.description,
                    lifecycle_services=not opts.no_lifecycle_services)
        hand.dac.stop_request = stop.request
        check_sections([opts.params_file, *params_files(ros_args)], hand.namespace, hand.nodes,
                       logger, [n.get_fully_qualified_name() for n in (hand.actions, hand.state)
                                if n is not None])
        executor = make_executor(opts.executor)
        for node in hand.nodes:
            executor.add_node(node)
        if notifier.period_s is not None:
            # From the executor: a hung executor stops the notifications, and systemd
            # kills the hand (ExecStopPost then zeroes the outputs).
            hand.nodes[0].create_timer(notifier.period_s, notifier.watchdog)
        text = (f'hand up in {opts.namespace}: {len(hand.nodes)} nodes, backend '
                f'{opts.backend}, muscle driver {opts.muscle_driver}, {opts.executor} '
                f'executor, {hand.wiring} wiring, control loop in the '
                f'{"thread" if hand.threaded else "executor"}, autostart {opts.autostart}, '
                f'parameters {opts.params_file}')
        logger.info(text)
        notifier.ready(text)
        # Bounded waits for every executor: the events executor's spin() in this rclpy
        # build busy-loops and never returns. With the loop and the diagnostics in threads,
        # an idle executor has no timer: it waits up to IDLE_SPIN_S for outside work.
        spin_until_stopped(executor, stop,
                           bound_s=IDLE_SPIN_S if hand.threaded else SPIN_ONCE_S)
    except ParameterError as exc:
        logger.fatal(f'refusing to start: {exc}')
        code = 2
    except GuardianError as exc:
        logger.fatal(f'refusing to start without an output guardian: {exc}')
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not rclpy.ok():
            # The context was shut down from outside while the nodes were built or spun
            # (rclpy then raises NotInitializedException or RCLError): a normal exit.
            pass
        else:
            # A backend that cannot be opened (SPI device, sim bus) stops the hand cleanly.
            logger.fatal(f'cannot start the hand: {type(exc).__name__}: {exc}')
            code = 1
    finally:
        # A second signal must not interrupt the zeroing below.
        StopSignals.ignore()
        notifier.stopping('zeroing the outputs')
        if hand is not None:
            hand.make_safe()
            code = (hand.dac.exit_code if hand.dac is not None else 0) or code
        # close_down() must hold the last references, so that it decides when they go.
        parts = [executor, hand]
        executor = hand = node = None
        close_down(parts, logger)
    return code


def close_down(parts, logger):
    """
    Tear down in the one order that is safe: executor, then nodes, then the context.

    No node is destroyed while an executor thread may still run one of its callbacks (a
    multi-threaded executor gets :data:`EXECUTOR_JOIN_S` to finish them), and the executor's
    own handles (wait set, guard conditions; a C++ object for the events executor) are
    released before ``rclpy.try_shutdown()``, not by the garbage collector after it, when
    the context they belong to is gone.

    :param parts: ``[executor, hand]`` (either may be None); emptied, as this drops them.
    """
    executor, hand = parts
    parts.clear()
    if executor is not None:
        if not executor.shutdown(timeout_sec=EXECUTOR_JOIN_S):
            logger.warning(f'executor threads still busy after {EXECUTOR_JOIN_S:g} s')
    if hand is not None:
        hand.shutdown()
        print('[hand] DAC channels at 0; exiting', file=sys.stderr)
    del executor, hand
    gc.collect()
    rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
