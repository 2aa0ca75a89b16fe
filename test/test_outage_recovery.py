"""
Outages at a held grasp: a DAC-driver SIGKILL and respawn, then a load-cell driver restart.

One process group serves the whole run, each node its own process as under the launch file
(but started by hand): the muscle simulator, the load-cell driver, the DAC driver and three
controllers, one of each integrating kind: thumb ``pi``, index ``tsk``, middle ``mpc``. The
fingers step from rest to their setpoints (the reference step), then each outage hits all
three at once. After each, every finger must settle no later than the reference step did
(plus 1 s for a live run's jitter), and pi and tsk must come back with at most 1 mN of
overshoot (or, where the reference step itself overshot, no more than it plus 0.5 mN). The
MPC lands in one move, so a command that lands late passes the setpoint by what it adds:
its target is 1 mN too, met in 18 of 20 judged outages with a busy loop beside the test and
in 18 of 20 with another copy of this test beside it (worst 2.0 mN), so the test bounds it
by ``MPC_MAX_OVERSHOOT_N``; before the MPC knew the actuation delay it came back 5 to 33 mN
over. The forces are read on the sim bus (noise-free), as a probe on the muscle would read
them.

A command held longer than a period passes its target by what it adds, whatever the law: when
the machine stalls the finger's pipeline during the recovery (``pipeline_watch``: on the sim
bus, its conversions or its DAC writes come irregularly), that outage's overshoot is
printed, not asserted; its settling time still is, unless the machine missed one of the
finger's samples (an interval over two periods). Every outage must still settle.
"""

import signal
import time

from pipeline_watch import MISSED_SAMPLE_SHARES, PipelineWatch
import pytest
from std_msgs.msg import Float64
import yaml

from conftest import CONFIG
from tcp_muscle_control.nodes.common import LATCHED_QOS
from tcp_muscle_control.params.controller import load_finger_config

pytestmark = pytest.mark.system

KINDS = {'thumb': 'pi', 'index': 'tsk', 'middle': 'mpc'}
PERIOD_S = load_finger_config(CONFIG, 'middle').period_s
SETPOINTS_N = {'thumb': 0.06, 'index': 0.08, 'middle': 0.07}
BAND_N = 0.002
DWELL_S = 2.0
#: An outage lasts until every finger has lost this much force (a real outage, not a blip).
DROP_N = 0.005
MAX_OVERSHOOT_N = 0.001
SLACK_N = 0.0005
MPC_MAX_OVERSHOOT_N = 0.003


def overlay(path, bus):
    tree = {f'/hand/{node}': {'ros__parameters': {'sim_bus': bus.name}}
            for node in ('dac_driver', 'load_cell_driver', 'muscle_sim')}
    for finger, kind in KINDS.items():
        tree[f'/hand/{finger}/force_controller'] = {'ros__parameters': {'controller': kind}}
    path.write_text(yaml.safe_dump(tree))
    return str(path)


class Forces:
    """The true forces on the bus, sampled while the test node spins, and its counters."""

    def __init__(self, ros, bus):
        self.node, self.executor = ros
        self.bus = bus
        self.trace = []
        self.watch = PipelineWatch(bus.name, KINDS, PERIOD_S)

    def spin_until(self, predicate, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            self.trace.append((now, {f: self.bus.true_force(f) for f in KINDS}))
            self.watch.look(self.bus, now)
            if predicate(now):
                return now
        raise AssertionError(f'timed out after {timeout_s:g} s waiting for {what}; last '
                             f'forces {self.trace[-1][1] if self.trace else None}')

    def settled(self, since_s):
        """Predicate: every finger within the band for DWELL_S, counted from ``since_s``."""
        def check(now):
            window = [f for t, f in self.trace if t >= now - DWELL_S]
            return (now - since_s >= DWELL_S and self.trace[0][0] <= now - DWELL_S
                    and all(abs(f[k] - SETPOINTS_N[k]) <= BAND_N
                            for f in window for k in KINDS))
        return check

    def metrics(self, since_s):
        """Per finger ``(overshoot_n, settling_s)`` of the trace after ``since_s``."""
        part = [(t, f) for t, f in self.trace if t >= since_s]
        out = {}
        for k in KINDS:
            outside = [t for t, f in part if abs(f[k] - SETPOINTS_N[k]) > BAND_N]
            out[k] = (max(f[k] for _, f in part) - SETPOINTS_N[k],
                      (outside[-1] - since_s) if outside else 0.0)
        return out


def test_outages_end_without_overshoot(processes, bus, ros, tmp_path, request):
    params = overlay(tmp_path / 'outage.yaml', bus)

    def start(module, *extra, name):
        return processes.start(f'tcp_muscle_control.nodes.{module}', '--params-file',
                               str(CONFIG), '--params-file', params, *extra, name=name)
    # Before the nodes: the emulators stamp their conversions and updates from their start.
    forces = Forces(ros, bus)
    request.addfinalizer(forces.watch.close)
    start('muscle_sim', name='muscle_sim')
    load_cell = start('load_cell_driver', name='load_cell_driver')
    dac = start('dac_driver', name='dac_driver')
    for finger in KINDS:
        start('force_controller', '-r', f'__ns:=/hand/{finger}', name=f'{finger}_controller')
    node, _ = ros
    # Nothing before the loop is closed: the load-cell driver samples and the chip is on.
    forces.spin_until(lambda now: bus.conversions('index') > 0 and bus.sim_seq > 0, 90.0,
                      'the simulator and the load-cell driver')
    pubs = {f: node.create_publisher(Float64, f'/hand/{f}/force_setpoint', LATCHED_QOS)
            for f in KINDS}
    for finger, pub in pubs.items():
        pub.publish(Float64(data=SETPOINTS_N[finger]))
    started = forces.spin_until(lambda now: any(bus.dac_voltages()), 60.0, 'a first command')
    forces.spin_until(forces.settled(started), 60.0, 'the reference step to settle')
    reference = forces.metrics(started)

    def outage(kill, restart, what):
        kill()
        before = dict(forces.trace[-1][1])
        forces.spin_until(lambda now: all(forces.trace[-1][1][k] < before[k] - DROP_N
                                          for k in KINDS), 30.0, f'the {what} to bite')
        restarted = time.monotonic()
        proc = restart()
        back = forces.spin_until(
            lambda now: all(forces.trace[-1][1][k] > forces.trace[-2][1][k] for k in KINDS),
            60.0, f'the fingers to rise again after the {what}')
        done = forces.spin_until(forces.settled(back), 60.0,
                                 f'the fingers to settle after the {what}')
        result = forces.metrics(back)
        print(f'{what}: (overshoot N, settling s) {result}; reference step {reference}')
        for k in KINDS:
            overshoot, settling = result[k]
            # A missed sample moves the settling time; any irregular interval the overshoot.
            missed = forces.watch.stall(k, restarted, done, shares=MISSED_SAMPLE_SHARES)
            if missed is not None:
                print(f'{what}: {k} missed a sample ({missed}): settling {settling:.2f} s '
                      f'and overshoot {overshoot * 1e3:.2f} mN not judged')
                continue
            assert settling <= reference[k][1] + 1.0, (what, k, result, reference)
            stall = forces.watch.stall(k, restarted, done)
            if stall is not None:
                print(f'{what}: {k} stalled ({stall}): overshoot {overshoot * 1e3:.2f} mN '
                      'not judged')
                continue
            bound = (MPC_MAX_OVERSHOOT_N if KINDS[k] == 'mpc'
                     else max(MAX_OVERSHOOT_N, reference[k][0] + SLACK_N))
            assert overshoot <= bound, (what, k, result, reference)
        return proc

    dac = outage(lambda: dac.send_signal(signal.SIGKILL),
                 lambda: start('dac_driver', name='dac_driver_respawned'), 'DAC driver outage')
    outage(lambda: processes.stop(load_cell, signal.SIGTERM),
           lambda: start('load_cell_driver', name='load_cell_driver_restarted'),
           'load-cell driver outage')
    assert dac.poll() is None, processes.output(dac)
