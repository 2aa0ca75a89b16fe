"""
The floor of the pipeline benchmark: only the work a sample physically needs, in a plain loop.

For the same fingers, rate and parameters as a pipeline case, one process does what every
sample needs and nothing else: the same emulated SPI transfers to the five HX711s (the
driver always reads all five; :class:`~tcp_muscle_control.hw.hx711.CellPoller`, one probe
byte and one 27-pulse frame per conversion), the same controller step per driven finger
(:class:`~tcp_muscle_control.control.finger_loop.FingerLoop` from the hand config), the same
DAC words (:class:`~tcp_muscle_control.control.output_supervisor.DacSupervisor` over the
TLV5628 emulator) and the same publishes (``<f>/force``, ``<f>/voltage_squared``,
``<f>/applied_voltage_squared``, ``force_states`` per round and ``force_status`` when due,
with the nodes' message types and QoS). It runs in a plain loop that sleeps until the next
conversion is due (and 1 ms between data-ready probes, as the driver's retry does), with
one rclpy node for the publishers and no executor: no timers, no wait sets, no
diagnostics, no parameter services.

With ``--plant`` (the default) the simulated muscles are advanced in the same loop exactly
when they are read (:meth:`~tcp_muscle_control.sim.muscle_plant.HandPlant.advance`), which
is the least a simulated hand can do; ``--no-plant`` leaves the plant to another process
(``muscle_sim``), the reference of the control path alone.

The setpoint comes from the command line (``--setpoint-n``), so the loop drives the
muscles as the pipeline cases do. Run by the pipeline benchmark as the ``floor`` cases::

    python -m tcp_muscle_control.bench.floor --params-file config/hbs2_hand.yaml \
        --params-file case.yaml --sim-bus NAME --fingers index --setpoint-n 0.05

SIGINT and SIGTERM end the loop; every DAC channel is then written to 0.
"""

import argparse
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
import numpy as np
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from tcp_muscle_control.backends.dac import open_backend
from tcp_muscle_control.control.finger_loop import FingerLoop
from tcp_muscle_control.control.output_supervisor import DacSupervisor
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE, FINGERS, join, node_name
from tcp_muscle_control.hw.hx711 import CellPoller
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.nodes.common import COMMAND_QOS, STATUS_QOS
from tcp_muscle_control.nodes.load_cell_driver import make_cells, sim_ports, states_message
from tcp_muscle_control.params import dac as dac_params
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.load_cell import all_specs, check_load_cell_values
from tcp_muscle_control.params.muscle_sim import (finger_specs, MUSCLE_SIM_PARAMS,
                                                  simulated_continuous)
from tcp_muscle_control.params.spec import node_values
from tcp_muscle_control.sim.muscle_plant import FingerPlant, HandPlant
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.stamp_ring import StampRing

#: Between two data-ready probes of a cell not ready yet, s (the driver's retry period).
PROBE_S = 0.001


def _plant(pfile, namespace):
    """Return the simulated hand of the ``muscle_sim`` section, as the simulator builds it."""
    raw = pfile.node_params(node_name(namespace, 'muscle_sim'))
    specs = list(MUSCLE_SIM_PARAMS)
    values = node_values(specs, raw, 'muscle_sim', lambda v, c: None)
    for finger in FINGERS:
        specs.extend(finger_specs(finger, values))
    values = node_values(specs, raw, 'muscle_sim', lambda v, c: None)
    fingers = {f: FingerPlant(values[f'{f}.channel'],
                              AmplifierCalibration(values[f'{f}.amplifier_gain'],
                                                   values[f'{f}.amplifier_offset_v']),
                              *simulated_continuous(values, f), values[f'{f}.pwm_channel'])
               for f in FINGERS}
    return HandPlant(fingers, values['step_period_s'], supply_v=values['supply_v'],
                     rng=np.random.default_rng(values['seed']))


class Floor:
    """
    The floor loop of one case; :meth:`run` until :attr:`stop` is set.

    :param params_files: the ``--params-file`` arguments of the case, in order.
    :param sim_bus: the case's sim bus.
    :param fingers: the fingers driven (controller steps and DAC words).
    :param setpoint_n: the force every driven finger holds, N.
    :param plant: advance the simulated muscles here, when they are read.
    :param namespace: the hand's namespace (topic names).
    :param context: the rclpy context of the publishers.
    """

    def __init__(self, params_files, sim_bus, fingers, setpoint_n, plant=True,
                 namespace=DEFAULT_NAMESPACE, context=None):
        pfile = ParamFile(list(params_files))
        self.stop = False
        lc_name = node_name(namespace, 'load_cell_driver')
        values = node_values(all_specs(), pfile.node_params(lc_name), lc_name,
                             check_load_cell_values)
        values.update(backend='sim', sim_bus=sim_bus)
        self.values = values
        self.bus = SimBus(sim_bus)
        self.stamps = StampRing.attach(sim_bus)
        self.cells = make_cells(values, sim_ports(values, self.bus, self.stamps))
        self.poller = CellPoller(self.cells)
        dac_name = node_name(namespace, 'dac_driver')
        dac_values = dac_params.dac_values(pfile.node_params(dac_name), dac_name)
        dac_values.update(backend='sim', sim_bus=sim_bus)
        self.dac_config = dac_params.build_config(dac_values)
        self.device, self.emulator, self.dac_bus = open_backend(dac_values)
        self.device.zero_all(self.dac_config.rng)
        self.supervisor = DacSupervisor(
            self.dac_config, lambda codes: self.device.write(codes, self.dac_config.rng),
            time.monotonic(), zero=lambda: self.device.zero_all(self.dac_config.rng))
        self.loops = {}
        for finger in fingers:
            loop = FingerLoop(load_finger_config(pfile, finger, namespace),
                              join(namespace, finger, 'force_controller'))
            loop.set_setpoint(setpoint_n, time.monotonic())
            self.loops[finger] = loop
        self.plant = _plant(pfile, namespace) if plant else None
        self._plant_s = time.monotonic()
        self.node = rclpy.create_node('bench_floor', namespace=namespace, context=context)
        node = self.node
        self.clock = node.get_clock()
        self.frames = {f: f'{values["frame_prefix"]}{f}_load_cell' for f in FINGERS}
        self.force_pubs = {f: node.create_publisher(WrenchStamped, f'{f}/force',
                                                    qos_profile_sensor_data) for f in FINGERS}
        self.command_pubs = {f: node.create_publisher(Float64, f'{f}/voltage_squared',
                                                      COMMAND_QOS) for f in self.loops}
        self.applied_pubs = {f: node.create_publisher(
            Float64, f'{f}/applied_voltage_squared', COMMAND_QOS) for f in self.loops}
        self.states_pub = (node.create_publisher(JointState, 'force_states', COMMAND_QOS)
                           if values['publish_force_states'] else None)
        self.status_pub = node.create_publisher(DiagnosticArray, 'force_status', STATUS_QOS)
        self.rounds = 0
        self._round = {}

    # -- the work of one sample -------------------------------------------------------

    def _advance_plant(self):
        if self.plant is None:
            return
        now = time.monotonic()
        self.plant.advance(now - self._plant_s, self.bus.dac_voltages())
        self._plant_s = now
        for finger in FINGERS:
            self.bus.set_force(finger, self.plant.measured_force(finger),
                               self.plant.true_force(finger))
        self.bus.beat(now)

    def _emit(self, finger, sample, offset_ns):
        if not sample.ok:
            return
        stamp_ns = int(sample.time_s * 1e9) + offset_ns
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = self.frames[finger]
        msg.wrench.force.z = float(sample.force_n)
        self.force_pubs[finger].publish(msg)
        self._round[finger] = (sample.force_n, stamp_ns)
        loop = self.loops.get(finger)
        if loop is None:
            return
        now_s = self.clock.now().nanoseconds * 1e-9
        stamp_s = stamp_ns * 1e-9
        u = loop.on_sample(sample.force_n, stamp_s, now_s)
        if u is None:
            return
        result = self.supervisor.command(finger, u, time.monotonic())
        self.command_pubs[finger].publish(Float64(data=float(u)))
        if result.applied is not None:
            self.applied_pubs[finger].publish(Float64(data=result.applied.voltage_squared))
        if loop.status_due(now_s, stamp_s):
            st = loop.planner_status(now_s)
            status = DiagnosticArray(status=[DiagnosticStatus(
                level=bytes([st.level]), name=finger, message=st.message,
                hardware_id=f'{finger}_muscle',
                values=[KeyValue(key=k, value=v) for k, v in st.values.items()])])
            status.header.stamp.sec, status.header.stamp.nanosec = divmod(
                stamp_ns, 1_000_000_000)
            self.status_pub.publish(status)

    def _publish_states(self):
        got, self._round = self._round, {}
        if got and self.states_pub is not None:
            self.states_pub.publish(states_message(got))

    def round(self):
        """
        Read every cell once (probing again every :data:`PROBE_S` until ready), act on each.

        :return: True when some cell was not ready at the first probe (the round began early).
        """
        offset_ns = self.clock.now().nanoseconds - time.monotonic_ns()

        def emit(finger, sample):
            self._emit(finger, sample, offset_ns)

        self._advance_plant()
        self.poller.start(self.values['data_ready_timeout_s'], emit)
        early = bool(self.poller.pending)
        while self.poller.pending and not self.stop:
            time.sleep(PROBE_S)
            self._advance_plant()
            self.poller.poll(emit)
        self._publish_states()
        self.supervisor.tick(time.monotonic())
        self.rounds += 1
        return early

    def run(self):
        """Sample every ``sample_period_s`` until :attr:`stop`; moved after the chips' ready."""
        period = self.values['sample_period_s']
        due = time.monotonic()
        while not self.stop:
            delay = due - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            start = time.monotonic()
            early = self.round()
            # As the driver rephases its timer: the next round begins one period after the
            # chips were found ready, so it finds them ready at the first probe.
            due = (time.monotonic() if early else start) + period
            if due < time.monotonic():
                due = time.monotonic() + period

    def close(self):
        """Write 0 to every DAC channel and release the emulated chips."""
        self.device.zero_all(self.dac_config.rng)
        self.node.destroy_node()
        for item in (self.dac_bus, self.bus, self.stamps):
            if item is not None:
                item.close()


def main(argv=None):
    """Run the floor loop until SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(description='The pipeline benchmark floor.')
    parser.add_argument('--params-file', action='append', required=True)
    parser.add_argument('--sim-bus', required=True)
    parser.add_argument('--fingers', nargs='+', choices=FINGERS, default=list(FINGERS))
    parser.add_argument('--setpoint-n', type=float, default=0.05)
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE)
    parser.add_argument('--plant', action=argparse.BooleanOptionalAction, default=True,
                        help='advance the simulated muscles in this loop (default), or leave '
                             'them to a muscle_sim process')
    opts = parser.parse_args(sys.argv[1:] if argv is None else argv)
    rclpy.init(args=['bench_floor'], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    floor = Floor(opts.params_file, opts.sim_bus, opts.fingers, opts.setpoint_n, opts.plant,
                  opts.namespace)

    def on_signal(signum, frame):
        floor.stop = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        floor.run()
    finally:
        floor.close()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
