"""
``<ns>/load_cell_driver``: the five HX711 load-cell ADCs, sampled together.

Every name is relative to the node's namespace ``<ns>`` (default ``/hand``; ``-r __ns:=``
moves it); only ``/diagnostics`` is absolute.

Every ``sample_period_s`` one timer starts a sampling round of all five load cells
(sharing one data-ready deadline): it probes each chip's DOUT once (one byte, no wait),
reads each ready cell at once and publishes its force immediately as
geometry_msgs/WrenchStamped on ``<ns>/<finger>/force`` (sensor-data QoS;
``wrench.force.z`` in N; ``header.stamp`` the time the conversion was read;
``header.frame_id`` ``<frame_prefix><finger>_load_cell``). Cells not ready yet are probed
again by a short retry timer (every :data:`RETRY_PERIOD_S`) until they are, or until the
deadline makes them a data-ready timeout; no callback ever sleeps. When a round is over,
``<ns>/force_states`` (sensor_msgs/JointState) carries all five forces in one message
(``effort``, N; NaN for a cell without a valid sample in the round; ``header.stamp`` the
latest read time of the round). A fault (saturation, data
ready timeout, protocol break, implausible force, SPI error) is never published as a force;
``fault_threshold`` consecutive faults put the load cell in the fault state until
``clear_threshold`` consecutive valid samples clear it. ``/diagnostics`` reports each cell
at ``diagnostics_period_s``.

``<ns>/<finger>/tare`` (std_srvs/Trigger) averages ``tare_samples`` samples of the relaxed
finger and makes their mean the new ``<finger>.offset_counts`` (the parameter is updated, so
``ros2 param get`` shows it; put it in the YAML to keep it).

``/hand/<finger>/calibrate_scale`` (std_srvs/Trigger), after a tare and with a known weight
on the finger (``calibration.force_n``, or ``calibration.mass_kg`` times standard gravity):
averages ``calibration.samples`` clean samples and sets ``<finger>.scale_n_per_count`` to
the reference force over the change of the reading, or refuses with the reason (saturated,
too few samples, too small to resolve, wrong sign, unsettled; see
:mod:`~tcp_muscle_control.params.calibration`). ``~/save_calibration`` (std_srvs/Trigger)
writes every cell's offset and scale to ``calibration_file`` as a params-file fragment
under the node's full name, to be given after the hand config.

Backends: ``spidev`` opens ``/dev/spidev<bus>.<device>`` per cell; ``sim`` puts an
:class:`~tcp_muscle_control.sim.hx711_emulator.Hx711Emulator` behind the same protocol code,
reading forces from the sim bus. See ``doc/load_cell_driver.md``.

In the composed ``hand`` (``--wiring direct``) a finger's force message is also handed to
its controller's force handler by a direct call (:meth:`LoadCellDriver.wire_sample_sink`),
right after it is published. With the hand's control loop thread (``--control-loop thread``)
the driver has no timers of its own (:meth:`LoadCellDriver.hand_over_timers`): the loop runs
the rounds (:meth:`~LoadCellDriver.start_round`, :meth:`~LoadCellDriver.poll_round`), and
the hand's one diagnostics timer calls :meth:`~LoadCellDriver.publish_diagnostics`.
"""

import collections
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from tcp_muscle_control.hand_names import FINGERS, load_cell_frame
from tcp_muscle_control.hw.hx711 import (Calibration, CellPoller, Hx711, Hx711Fault, LoadCell,
                                         SpiFault)
from tcp_muscle_control.hw.hx711_gpio import GpiodLines, GpioError, Hx711Gpio
from tcp_muscle_control.hw.spi import open_spidev, SpiError
from tcp_muscle_control.nodes.common import (COMMAND_QOS, publish_statuses, QuietEvents,
                                             resolve_sim_bus, run, sim_bus_default)
from tcp_muscle_control.nodes.lifecycle import declare_autostart, Managed
from tcp_muscle_control.nodes.parameters import declare_parameters, ParameterBinding
from tcp_muscle_control.params.calibration import (calibrate_scale, fragment_text,
                                                   reference_force_n, write_fragment)
from tcp_muscle_control.params.load_cell import all_specs, check_load_cell_values
from tcp_muscle_control.params.spec import ParameterError

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
#: How often cells that were not ready at the start of a round are probed again, s. One
#: probe is one byte (8 us at 1 MHz), so a 1 ms retry costs little and adds at most 1 ms
#: between a conversion becoming ready and its read.
RETRY_PERIOD_S = 0.001


class _DeadPort:
    """Port or lines of a load cell whose device could not be opened: every access fails."""

    def __init__(self, reason):
        self.reason = reason
        self.now_s = time.monotonic

    def xfer(self, data):
        raise SpiError(self.reason)

    def set_clock(self, high):
        raise SpiError(self.reason)

    read_data = xfer

    def close(self):
        pass


class LoadCellDriver(Managed, QuietEvents, LifecycleNode):
    """The HX711 load-cell driver node."""

    def __init__(self, coroutine_services=True, **kwargs):
        """
        Build the driver.

        :param coroutine_services: False under an executor that cannot run coroutine
            callbacks (rclpy's EventsExecutor): the tare services then answer at once that
            taring needs another executor, instead of failing inside the executor.
        :param kwargs: passed to ``rclpy.node.Node``.
        """
        kwargs.setdefault('namespace', '/hand')
        super().__init__('load_cell_driver', **kwargs)
        self.init_managed()
        self._coroutine_services = coroutine_services
        self._specs = all_specs()
        values = resolve_sim_bus(self, declare_parameters(self, self._specs,
                                                          sim_bus_default(self)))
        self.values = values
        self._lock = threading.Lock()
        self._bus = None
        self._stamps = None
        self.ports = {}
        self.cells = {}
        self.poller = None
        self.parameters = None
        self.hardware_ids = {}
        self.sample_sinks = {}
        self._states_pub = None
        self._timer = self._retry_timer = None
        self.ticks = 0
        self.overruns = 0
        self.retries = 0
        self.rephases = 0
        # From construction on, so that /diagnostics says the state in every state.
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._sample_group = MutuallyExclusiveCallbackGroup()
        self._service_group = MutuallyExclusiveCallbackGroup()
        self.diagnostics_timer = self.create_timer(values['diagnostics_period_s'],
                                                   self.publish_diagnostics,
                                                   callback_group=self._sample_group)
        self.autostart(declare_autostart(self))

    # -- lifecycle (nodes/lifecycle.py) -------------------------------------------------

    def configure_node(self):
        """Check the parameters, open the cells' ports, make the topics, timers and services."""
        specs = self._specs
        values = resolve_sim_bus(self, {s.name: self.get_parameter(s.name).value
                                        for s in specs})
        check_load_cell_values(values, self.get_fully_qualified_name())
        self.values = values
        self.frame_ids = {f: load_cell_frame(values['frame_prefix'], f) for f in FINGERS}
        self.ports = {}
        self.hardware_ids = {}
        self._open_backend(values)
        self.cells = make_cells(values, self.ports, self.get_logger())
        for finger, cell in self.cells.items():
            cell.tap = self._make_tap(finger)
        self._published = {f: collections.deque() for f in FINGERS}
        self._last_force = {f: None for f in FINGERS}
        self._reported_faults = {f: 0 for f in FINGERS}
        self._tare = {}
        self.poller = CellPoller(self.cells)
        self.parameters = ParameterBinding(
            self, specs, values, check=lambda candidate, _: check_load_cell_values(candidate),
            apply=lambda changes, candidate, _: self._on_change(set(changes), candidate))

        self._pubs = {f: self.create_publisher(WrenchStamped, f'{f}/force',
                                               qos_profile_sensor_data) for f in FINGERS}
        # The hand's state topic, in the joint_state_broadcaster convention (reliable).
        self._states_pub = (self.create_publisher(JointState, 'force_states', COMMAND_QOS)
                            if values['publish_force_states'] else None)
        self._round = {}
        self._timer = self.create_timer(values['sample_period_s'], self._tick,
                                        callback_group=self._sample_group)
        self._retry_timer = self.create_timer(RETRY_PERIOD_S, self._retry,
                                              callback_group=self._sample_group,
                                              autostart=False)
        coroutine_services = self._coroutine_services
        for finger in FINGERS:
            tare = self._make_tare(finger) if coroutine_services else self._no_tare
            self.create_service(Trigger, f'{finger}/tare', tare,
                                callback_group=self._service_group)
            calibrate = self._make_calibrate(finger) if coroutine_services else self._no_tare
            self.create_service(Trigger, f'{finger}/calibrate_scale', calibrate,
                                callback_group=self._service_group)
        self.create_service(Trigger, '~/save_calibration', self._save_calibration,
                            callback_group=self._service_group)
        self.get_logger().info(
            f'sampling 5 load cells every {values["sample_period_s"]:g} s '
            f'({values["backend"]} backend, {values["rate_sps"]} SPS)')

    def cleanup_node(self):
        """Close the cells' ports and the sim bus; drop what configure built."""
        for port in self.ports.values():
            try:
                port.close()
            except OSError:
                pass
        self.ports = {}
        if self._bus is not None:
            self._bus.close()
            self._bus = None
        if self._stamps is not None:
            self._stamps.close()
            self._stamps = None
        if self.parameters is not None:
            self.parameters.close()
            self.parameters = None
        self.cells = {}
        self.poller = None
        self._states_pub = None
        self._timer = self._retry_timer = None

    # -- set-up -----------------------------------------------------------------------

    def _open_backend(self, values):
        if values['backend'] in ('sim', 'sim_gpiod'):
            from tcp_muscle_control.sim.sim_bus import SimBus
            from tcp_muscle_control.sim.stamp_ring import StampRing
            self._bus = SimBus(values['sim_bus'])
            # The timestamp hook is on only when someone (a benchmark) made the segment.
            self._stamps = StampRing.attach(values['sim_bus'])
            self.ports = sim_ports(values, self._bus, self._stamps)
            for finger in FINGERS:
                self.hardware_ids[finger] = (f'hx711 {values["backend"]}:{values["sim_bus"]}/'
                                             f'{finger}')
            return
        if values['backend'] == 'gpiod':
            for finger in FINGERS:
                chip, pd_sck, dout = (values['gpio_chip'], values[f'{finger}.pd_sck_line'],
                                      values[f'{finger}.dout_line'])
                self.hardware_ids[finger] = f'hx711 {chip} PD_SCK {pd_sck} DOUT {dout}'
                try:
                    self.ports[finger] = GpiodLines(chip, pd_sck, dout,
                                                    consumer=f'hx711 {finger}')
                except GpioError as exc:
                    self.get_logger().error(f'{finger}: {exc}')
                    self.ports[finger] = _DeadPort(str(exc))
            return
        for finger in FINGERS:
            bus, dev = values[f'{finger}.spi_bus'], values[f'{finger}.spi_device']
            self.hardware_ids[finger] = f'hx711 /dev/spidev{bus}.{dev}'
            try:
                self.ports[finger] = open_spidev(bus, dev, values[f'{finger}.spi_hz'],
                                                 mode=0, bits_per_word=8)
            except SpiError as exc:
                # The other fingers keep working; this one reports the error as a fault.
                self.get_logger().error(f'{finger}: {exc}')
                self.ports[finger] = _DeadPort(str(exc))

    def _apply(self, values):
        """Push run-time tunable values into the load cells."""
        configure_cells(self.cells, values)

    def _on_change(self, changed, values):
        with self._lock:
            self.values = values
            self._apply(values)
        if 'sample_period_s' in changed and self._timer is not None:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(values['sample_period_s'], self._tick,
                                            callback_group=self._sample_group)
        self.get_logger().info('parameters changed: ' + ', '.join(sorted(changed)))

    # -- sampling -----------------------------------------------------------------------

    def wire_sample_sink(self, finger, handler):
        """
        Hand every force message of ``finger`` to ``handler(msg)`` too, right after publishing.

        The in-process direct path of the ``hand``: ``handler`` is the controller's own
        force-subscription callback, called in this callback, so the sample needs no DDS hop.
        """
        self.sample_sinks[finger] = handler

    def _emitter(self):
        """Return ``emit(finger, sample)`` publishing one sample with its read time."""
        # One clock pair per round: stamps are read times mapped onto the ROS clock.
        offset_ns = self.get_clock().now().nanoseconds - time.monotonic_ns()
        frames = self.frame_ids

        def emit(finger, sample):
            if not sample.ok or not self.context.ok() or not self.active:
                # Inactive (lifecycle): the cells are read, nothing is published.
                return
            msg = WrenchStamped()
            stamp_ns = int(sample.time_s * 1e9) + offset_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.header.frame_id = frames[finger]
            msg.wrench.force.z = float(sample.force_n)
            self._pubs[finger].publish(msg)
            self._round[finger] = (sample.force_n, stamp_ns)
            self._published[finger].append(sample.time_s)
            self._last_force[finger] = sample.force_n
            sink = self.sample_sinks.get(finger)
            if sink is not None:
                sink(msg)
        return emit

    #: How often cells not ready at the start of a round are probed again, s.
    retry_period_s = RETRY_PERIOD_S

    def hand_over_timers(self):
        """
        Destroy the sampling and retry timers: the owner runs the rounds instead.

        The owner (the hand's control loop) calls :meth:`start_round` every
        ``sample_period_s`` and :meth:`poll_round` every :attr:`retry_period_s` while
        :attr:`round_pending`.
        """
        for timer in (self._timer, self._retry_timer):
            timer.cancel()
            self.destroy_timer(timer)
        self._timer = self._retry_timer = None

    @property
    def round_pending(self):
        """True while cells of the current round are still to be read."""
        return self.poller is not None and bool(self.poller.pending)

    def start_round(self):
        """
        Begin a sampling round: probe every cell, publish the ready ones at once.

        :return: True when cells are still pending (call :meth:`poll_round` again).
        """
        if self.poller is None:
            # Cleaned up (lifecycle): nothing to read.
            return False
        emit = self._emitter()
        with self._lock:
            if self.poller.pending:
                # The last round had not finished when this one began.
                self.overruns += 1
                self._publish_states()
            self.poller.start(self.values['data_ready_timeout_s'], emit)
            pending = bool(self.poller.pending)
        if not pending:
            self._publish_states()
        self._expire_tares(time.monotonic())
        self.ticks += 1
        return pending

    def poll_round(self):
        """
        Probe the cells still pending once more.

        :return: None while cells are pending; at the end of the round, True when the round
            should be moved (its start came just before the chips' conversions were ready,
            and every late cell then gave a sample), else False.
        """
        if self.poller is None:
            return False
        emit = self._emitter()
        with self._lock:
            out = self.poller.poll(emit)
            done = not self.poller.pending
        self.retries += 1
        if not done:
            return None
        self._publish_states()
        if out and all(sample.fault is None for _, sample in out):
            self.rephases += 1
            return True
        return False

    def _tick(self):
        if self.start_round():
            self._retry_timer.reset()

    def _retry(self):
        rephase = self.poll_round()
        if rephase is None:
            return
        self._retry_timer.cancel()
        if rephase:
            # Move the tick to just after the chips' conversions, so the next rounds find
            # every cell ready at the first probe.
            self._timer.reset()

    def _publish_states(self):
        """Publish the round's forces on ``force_states``, one message for the five cells."""
        got, self._round = self._round, {}
        if not got or self._states_pub is None or not self.context.ok() or not self.active:
            return
        self._states_pub.publish(states_message(got))

    # -- tare -------------------------------------------------------------------------

    def _make_tap(self, finger):
        def tap(counts):
            job = self._tare.get(finger)
            if job is not None:
                job['counts'].append(counts)
                if len(job['counts']) >= job['n']:
                    self._finish_tare(finger)
        return tap

    def _finish_tare(self, finger):
        job = self._tare.pop(finger, None)
        if job is not None and not job['future'].done():
            job['future'].set_result(job['counts'])

    def _expire_tares(self, now):
        for finger, job in list(self._tare.items()):
            if now >= job['deadline']:
                self._finish_tare(finger)

    def _no_tare(self, request, response):
        response.success = False
        response.message = ('tare and calibrate_scale wait for samples in a coroutine, which '
                            'this executor (events) cannot run; use the single or multi '
                            'executor')
        return response

    async def _collect(self, finger, n):
        """
        Await ``n`` clean readings of ``finger`` (or the deadline).

        :return: ``(counts, saturated, wait_s)``: the readings, the saturation codes seen
            meanwhile, and the time allowed.
        """
        wait_s = 2.0 * n * self.values['sample_period_s'] + 1.0
        kinds = self.cells[finger].fault_kinds
        before = kinds['saturated_high'] + kinds['saturated_low']
        future = Future(executor=self.executor)
        self._tare[finger] = {'n': n, 'counts': [], 'future': future,
                              'deadline': time.monotonic() + wait_s}
        counts = await future
        return counts, kinds['saturated_high'] + kinds['saturated_low'] - before, wait_s

    def _busy(self, finger, response):
        response.success = False
        response.message = f'{finger}: a tare or calibration is already running'
        return response

    def _make_tare(self, finger):
        # A coroutine: it awaits samples the sampling timer collects, so it never blocks an
        # executor thread, and works in the single-threaded executor of the hand process.
        async def serve(request, response):
            if finger in self._tare:
                return self._busy(finger, response)
            n = self.values['tare_samples']
            counts, _, wait_s = await self._collect(finger, n)
            if len(counts) < n:
                response.success = False
                response.message = (f'{finger}: only {len(counts)} of {n} clean samples in '
                                    f'{wait_s:g} s; offset unchanged')
                return response
            offset = float(np.mean(counts))
            name = f'{finger}.offset_counts'
            result = self.set_parameters([Parameter(name, value=offset)])[0]
            response.success = result.successful
            if result.successful:
                response.message = (f'{finger}: offset_counts = {offset:.1f} (mean of {n} '
                                    f'samples, std {float(np.std(counts)):.1f} counts)')
                self.get_logger().info(f'tare {response.message}')
            else:
                response.message = f'{finger}: tare refused: {result.reason}'
            return response
        return serve

    def _make_calibrate(self, finger):
        async def serve(request, response):
            if finger in self._tare:
                return self._busy(finger, response)
            response.success = False
            v = self.values
            try:
                reference = reference_force_n(v['calibration.force_n'], v['calibration.mass_kg'])
            except ParameterError as exc:
                response.message = f'{finger}: no reference: {exc}'
                return response
            n = v['calibration.samples']
            counts, saturated, _ = await self._collect(finger, n)
            result = calibrate_scale(counts, self.cells[finger].calibration.offset_counts,
                                     reference, n, v['calibration.max_spread'],
                                     v['calibration.min_counts'], saturated)
            if not result.ok:
                response.message = f'{finger}: {result.message}'
                self.get_logger().warning(f'calibrate_scale {response.message}')
                return response
            name = f'{finger}.scale_n_per_count'
            outcome = self.set_parameters([Parameter(name, value=result.scale_n_per_count)])[0]
            response.success = outcome.successful
            response.message = (f'{finger}: {result.message}' if outcome.successful
                                else f'{finger}: calibration refused: {outcome.reason}')
            self.get_logger().info(f'calibrate_scale {response.message}')
            return response
        return serve

    def _save_calibration(self, request, response):
        path = self.values['calibration_file']
        response.success = False
        if not path:
            response.message = 'calibration_file is not set; nothing saved'
            return response
        cells = {f: (self.values[f'{f}.offset_counts'], self.values[f'{f}.scale_n_per_count'])
                 for f in FINGERS}
        try:
            write_fragment(path, fragment_text(self.get_fully_qualified_name(), cells))
        except (OSError, ValueError) as exc:
            response.message = f'cannot write {path}: {exc}'
            return response
        response.success = True
        response.message = f'load-cell calibration of 5 cells written to {path}'
        self.get_logger().info(response.message)
        return response

    # -- diagnostics ------------------------------------------------------------------

    def _cell_status(self, finger, now, window_s):
        cell = self.cells[finger]
        times = self._published[finger]
        while times and times[0] < now - window_s:
            times.popleft()
        rate_hz = len(times) / window_s
        new_faults = cell.fault_count - self._reported_faults[finger]
        self._reported_faults[finger] = cell.fault_count
        fault = cell.last_fault
        fault_text = f'{fault.kind}: {fault}' if fault is not None else 'none'
        if cell.faulted:
            level, state = ERROR, 'fault'
            message = f'fault state: {fault_text}'
        elif isinstance(fault, SpiFault) and new_faults:
            level, state, message = ERROR, 'fault', f'SPI error: {fault}'
        elif new_faults:
            level, state = WARN, 'warn'
            message = f'{new_faults} fault(s) in the last {window_s:g} s: {fault_text}'
        elif not times:
            level, state, message = WARN, 'warn', 'no valid sample in the last window'
        else:
            level, state, message = OK, 'ok', 'ok'
        age = (f'{now - cell.last_fault_time_s:.1f}' if cell.last_fault_time_s is not None
               else 'never')
        values = {
            'state': state,
            'sample_rate_hz': f'{rate_hz:.2f}',
            'last_fault': fault_text,
            'last_fault_age_s': age,
            'faults_total': str(cell.fault_count),
            'faults_by_kind': ', '.join(f'{k}={n}' for k, n in sorted(cell.fault_kinds.items()))
                              or 'none',
            'discarded_clock_stretched': str(cell.fault_kinds['clock_stretched']),
            'longest_pd_sck_high_us': (f'{cell.chip.longest_high_s * 1e6:.1f}'
                                       if hasattr(cell.chip, 'longest_high_s') else 'n/a'),
            'consecutive_faults': str(cell.consecutive_faults),
            'samples_total': str(cell.sample_count),
            'last_force_n': ('none' if self._last_force[finger] is None
                             else f'{self._last_force[finger]:.6f}'),
            'last_counts': 'none' if cell.last_counts is None else str(cell.last_counts),
            'offset_counts': f'{cell.calibration.offset_counts:.1f}',
            'scale_n_per_count': f'{cell.calibration.scale_n_per_count:.6g}',
            'gain': cell.chip.gain,
            'rate_sps': str(cell.chip.rate_sps),
        }
        return DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: {finger}',
            message=message, hardware_id=self.hardware_ids[finger],
            values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def publish_diagnostics(self):
        """Publish every cell's and the driver's status on ``/diagnostics``."""
        publish_statuses(self, self._diag_pub, self.collect_diagnostics())

    def collect_diagnostics(self):
        """Return every cell's status and the driver's, as ``/diagnostics`` carries them."""
        if self.poller is None:
            message = (f'unconfigured (configure failed: {self.configure_failure})'
                       if self.configure_failure else 'unconfigured: no sample is published')
            return [DiagnosticStatus(
                level=WARN, name=self.get_fully_qualified_name(), message=message,
                hardware_id='hx711 x5', values=[KeyValue(key=k, value=v) for k, v in
                                                self.lifecycle_values().items()])]
        now = time.monotonic()
        window_s = max(self.values['diagnostics_period_s'], self.values['sample_period_s'])
        with self._lock:
            statuses = [self._cell_status(f, now, window_s) for f in FINGERS]
        level, message = OK, 'ok'
        values = {'backend': self.values['backend'],
                  'sample_period_s': f'{self.values["sample_period_s"]:g}',
                  'ticks': str(self.ticks), 'overruns': str(self.overruns),
                  'retries': str(self.retries), 'rephases': str(self.rephases)}
        if self._bus is not None:
            alive = self._bus.sim_alive(self.values['sim_alive_timeout_s'])
            values['sim_bus'] = self.values['sim_bus']
            values['simulator_alive'] = str(alive)
            values['simulator_updates'] = str(self._bus.sim_seq)
            if not alive:
                level, message = WARN, 'muscle simulator heartbeat missing: forces are frozen'
        values.update(self.lifecycle_values())
        if not self.active:
            level, message = WARN, 'inactive: no sample is published until activated'
        worst = max(s.level for s in statuses)
        if worst > level:
            level = worst
            message = 'load cell fault: ' + ', '.join(
                f.split(': ')[-1] for f in (s.name for s in statuses if s.level == worst))
        statuses.append(DiagnosticStatus(
            level=level, name=self.get_fully_qualified_name(), message=message,
            hardware_id='hx711 x5',
            values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        return statuses

    def destroy_node(self):
        """Close the ports and the sim bus, then destroy the node."""
        self.cleanup_node()
        return super().destroy_node()


def states_message(got):
    """
    Return the ``force_states`` JointState of one round.

    :param got: ``{finger: (force_n, stamp_ns)}`` of the cells read in the round; the others
        are NaN, and the stamp is the latest read.
    """
    msg = JointState(name=list(FINGERS))
    msg.effort = [float(got[f][0]) if f in got else float('nan') for f in FINGERS]
    stamp_ns = max(stamp for _, stamp in got.values())
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def sim_ports(values, bus, stamps=None):
    """
    Return ``{finger: emulator}``: the five emulated HX711s of the ``sim`` backends.

    :param values: the driver's parameter values (``backend`` ``sim`` or ``sim_gpiod``).
    :param bus: the :class:`~tcp_muscle_control.sim.sim_bus.SimBus` they read forces from.
    :param stamps: the timestamp hook, or None.
    """
    from tcp_muscle_control.sim.hx711_emulator import Hx711Emulator, Hx711LineEmulator
    emulator = Hx711LineEmulator if values['backend'] == 'sim_gpiod' else Hx711Emulator
    ports = {}
    for i, finger in enumerate(FINGERS):
        offset = (values[f'{finger}.offset_counts']
                  + values[f'{finger}.sim_offset_error_counts'])
        ports[finger] = emulator(
            bus, finger, offset_counts=offset,
            scale_n_per_count=(values[f'{finger}.scale_n_per_count']
                               * values[f'{finger}.sim_scale_factor']),
            calibration_gain=values[f'{finger}.gain'], rate_sps=values['rate_sps'],
            **({} if emulator is Hx711LineEmulator else {
                'spi_hz': values[f'{finger}.spi_hz']}),
            noise_counts=values['sim_noise_counts'],
            rng=np.random.default_rng([values['sim_seed'], i]), stamps=stamps)
    return ports


def make_cells(values, ports, logger=None):
    """
    Return ``{finger: LoadCell}`` over ``ports``, each chip reset, calibrated from ``values``.

    :param logger: where a chip that cannot be reset is reported (it stays, and faults).
    """
    cells = {}
    gpio = values['backend'] in ('gpiod', 'sim_gpiod')
    for finger in FINGERS:
        if gpio:
            chip = Hx711Gpio(ports[finger], gain=values[f'{finger}.gain'],
                             rate_sps=values['rate_sps'])
        else:
            chip = Hx711(ports[finger], gain=values[f'{finger}.gain'],
                         rate_sps=values['rate_sps'], spi_hz=values[f'{finger}.spi_hz'])
        try:
            chip.reset()
        except Hx711Fault as exc:
            if logger is not None:
                logger.error(f'{finger}: cannot reset the HX711: {exc}')
        cells[finger] = LoadCell(chip)
    configure_cells(cells, values)
    return cells


def configure_cells(cells, values):
    """Set the run-time tunable values (calibration, bounds, thresholds) of ``cells``."""
    for finger, cell in cells.items():
        cell.calibration = Calibration(values[f'{finger}.offset_counts'],
                                       values[f'{finger}.scale_n_per_count'])
        cell.plausible_force_n = values['plausible_force_n']
        cell.spike_filter = values['spike_filter']
        cell.fault_threshold = values['fault_threshold']
        cell.clear_threshold = values['clear_threshold']


def main(args=None):
    """Run the load-cell driver."""
    return run(LoadCellDriver, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
