"""
``tune --live`` against the simulated hand (the composed ``hand`` executable) over DDS.

The index muscle is perturbed in the simulator (``index.dc_gain_factor`` and
``index.pole_factor``), so the simulation-tuned set is no longer optimal for it: Delta = 1.25
on both in the smoke test, a DC gain 4 times the model's in the full test.

* The smoke test (in ``make test``): a budget of a few short candidates; the log is written
  and resumable, no command exceeds V_max**2, the YAML fragment is written with the live
  scores, and a latched e-stop aborts a run with setpoint 0.
* The full test (``make tune-live``, marked ``slow``): an 8-minute CMA-ES run of two
  episodes per candidate, then the start and the best set re-measured alternately, six times
  each; the live-tuned set must be better by more than two standard errors (Welch).
"""

import json
from pathlib import Path
import subprocess
import sys
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from pipeline_watch import PipelineWatch
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Bool, Float64
import yaml

from tcp_muscle_control.nodes.common import LATCHED_QOS
from tcp_muscle_control.offline.live_tuning import compare_scores, eq11_score
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.tools.tune_live import LiveFinger

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
START = REPO / 'config' / 'tuned' / 'index.yaml'
V_MAX_V = 5.0
FULL_DC_GAIN_FACTOR = 4.0
FULL_BUDGET_S = 480
FULL_EPISODES = 2
FULL_SIGMA0 = 0.3
REPEATS = 6
EXIT_ABORTED = 3


@pytest.fixture
def bus_name(domain_id):
    name = f'test_tune_live_{domain_id}_{uuid.uuid4().hex[:8]}'
    yield name
    SimBus.unlink(name)


def start_hand(processes, bus_name, dc_gain_factor, pole_factor, muscle_driver='dac',
               **sim_params):
    """Start the composed sim hand with the index muscle perturbed."""
    overrides = processes.log_dir / 'perturbed.yaml'
    overrides.write_text(yaml.safe_dump({'/hand/muscle_sim': {'ros__parameters': {
        **sim_params,
        'index': {'dc_gain_factor': dc_gain_factor, 'pole_factor': pole_factor}}}}))
    log = open(processes.log_dir / 'hand.log', 'w+b')
    cmd = [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--backend', 'sim',
           '--muscle-driver', muscle_driver, '--sim-bus', bus_name, '--params-file',
           str(CONFIG), '--ros-args', '--params-file', str(overrides)]
    proc = subprocess.Popen(cmd, env=processes.env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO))
    proc.log = log
    proc.name = 'hand'
    processes.procs.append(proc)
    return proc


def tune_live(processes, tmp_path, *args, timeout_s=120.0, wait=True):
    """Run ``tune --live`` on the index finger; return the CompletedProcess or Popen."""
    cmd = [sys.executable, '-m', 'tcp_muscle_control.tools.tune', '--live', '--finger',
           'index', '--config', str(CONFIG), '--start', str(START), '--output-dir',
           str(tmp_path / 'tuned'), '--log', str(tmp_path / 'live.jsonl'), '--wait-s', '60',
           *args]
    if not wait:
        return subprocess.Popen(cmd, env=processes.env, cwd=str(REPO),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=processes.env, cwd=str(REPO), capture_output=True,
                          text=True, timeout=timeout_s)


def records(tmp_path):
    path = tmp_path / 'live.jsonl'
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class Watcher(Node):
    """Publishes the e-stop; remembers the index setpoint and the controller's status."""

    def __init__(self, context):
        super().__init__('tune_live_watcher', context=context)
        self.estop_pub = self.create_publisher(Bool, '/hand/estop', LATCHED_QOS)
        self.setpoints = []
        self.create_subscription(Float64, '/hand/index/force_setpoint',
                                 lambda m: self.setpoints.append(m.data), LATCHED_QOS)
        self.status = None
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self)

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == '/hand/index/force_controller':
                self.status = {kv.key: kv.value for kv in st.values}

    def spin_until(self, predicate, timeout_s):
        end = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < end:
            self.exe.spin_once(timeout_sec=0.05)
        return bool(predicate())


@pytest.mark.unit
def test_eq11_score_can_leave_out_the_first_sample_of_each_setpoint():
    r = [0.04, 0.04, 0.07, 0.07, 0.07, 0.05, 0.05]
    y = [0.03, 0.041, 0.04, 0.068, 0.071, 0.07, 0.052]
    assert eq11_score(r, y) == pytest.approx(np.mean(np.square(np.subtract(r, y))))
    kept = [1, 3, 4, 6]
    assert eq11_score(r, y, skip_first=True) == pytest.approx(
        np.mean([(r[i] - y[i]) ** 2 for i in kept]))


@pytest.mark.unit
def test_compare_scores_is_welch_and_needs_the_margin():
    start = [1.00, 1.04, 0.97, 1.01]
    tuned = [0.90, 0.93, 0.88, 0.92]
    cmp = compare_scores(start, tuned)
    se = np.sqrt(np.var(start, ddof=1) / 4 + np.var(tuned, ddof=1) / 4)
    assert cmp.difference == pytest.approx(np.mean(start) - np.mean(tuned))
    assert cmp.se == pytest.approx(se) and cmp.t == pytest.approx(cmp.difference / se)
    assert cmp.significant and cmp.relative == pytest.approx(cmp.difference / np.mean(start))
    assert 3.0 <= cmp.dof <= 6.0
    # Means that differ by less than two standard errors are not a demonstrated gain.
    assert not compare_scores(start, [0.99, 1.03, 0.95, 1.02]).significant
    assert 'not significant' in compare_scores(start, start).summary()
    with pytest.raises(ValueError):
        compare_scores([1.0], tuned)


SMOKE = ('--steps', '0.04,0.06', '--hold-s', '1.0', '--cooldown-s', '0.2', '--popsize', '2',
         '--quiet')


@pytest.mark.system
@pytest.mark.timeout(240)
def test_live_tuning_smoke_log_resume_vmax_yaml_estop_and_mpc_switch(
        processes, bus_name, tmp_path, rclpy_context, request):
    # Before the hand: the emulators stamp their conversions and updates from their start.
    watch = PipelineWatch(bus_name, ['index'], load_finger_config(CONFIG, 'index').period_s)
    request.addfinalizer(watch.close)
    start_hand(processes, bus_name, 1.25, 1.25)
    first = tune_live(processes, tmp_path, '--budget-s', '4', '--repeat-best', '1', *SMOKE)
    assert first.returncode == 0, first.stderr
    recs = records(tmp_path)
    finals = {r['set']: r for r in recs if r['type'] == 'final'}
    assert set(finals) == {'start set', 'this set'}
    assert recs[0]['type'] == 'start' and recs[0]['v_max_v'] == V_MAX_V
    cands = [r for r in recs if r['type'] == 'candidate']
    assert cands[0]['generation'] == -1 and len(cands) >= 2
    for rec in cands:
        # Every candidate is set at the finger's V_max and no command went above it.
        assert rec['params']['tsk.v_max_v'] <= V_MAX_V
        assert 0.0 < rec['max_command_v2'] <= V_MAX_V ** 2 + 1e-9
        assert rec['samples'] >= 4 and rec['score'] > 0.0
    fragment = tmp_path / 'tuned' / 'index.yaml'
    text = fragment.read_text()
    assert 'live Eq. 11' in text
    cfg = load_finger_config(ParamFile(fragment), 'index')
    assert cfg.tsk.v_max_v == V_MAX_V
    # The written set is the best candidate only if it also won when re-measured.
    won = finals['this set']['score'] < finals['start set']['score']
    written = (finals['this set'] if won else cands[0])['params']
    assert cfg.tsk.kp == pytest.approx(written['tsk.kp'], rel=1e-5)
    assert ('the start set is kept' in text) == (not won and finals['this set']['params']
                                                 != cands[0]['params'])
    best = min(r['score'] for r in cands) if won else cands[0]['score']
    assert f'this set {best:.6g}' in text

    # Resume with no budget left and no re-measuring: the log is read back, nothing is scored
    # again, and the fragment is written from the log alone (the best single score).
    fragment.unlink()
    again = tune_live(processes, tmp_path, '--budget-s', '0', *SMOKE)
    assert again.returncode == 0, again.stderr
    assert [r for r in records(tmp_path) if r['type'] == 'candidate'] == cands
    assert f'this set {min(r["score"] for r in cands):.6g}' in fragment.read_text()

    # An e-stop during a run aborts it: exit 3, an abort record, setpoint 0.
    watcher = Watcher(rclpy_context)
    try:
        run = tune_live(processes, tmp_path, '--budget-s', '60', *SMOKE, wait=False)
        count = len(cands)
        assert watcher.spin_until(
            lambda: len([r for r in records(tmp_path) if r['type'] == 'candidate']) > count,
            60.0), 'the resumed run scored nothing'
        watcher.estop_pub.publish(Bool(data=True))
        out, err = run.communicate(timeout=60)
        assert run.returncode == EXIT_ABORTED, err
        assert records(tmp_path)[-1] == {'type': 'abort', 'reason': 'e-stop latched'}
        assert watcher.spin_until(lambda: watcher.setpoints and watcher.setpoints[-1] == 0.0,
                                  10.0)
        assert watcher.spin_until(lambda: watcher.status is not None
                                  and watcher.status['estop'] == 'true'
                                  and float(watcher.status['voltage_squared']) == 0.0, 10.0)
    finally:
        watcher.estop_pub.publish(Bool(data=False))
        watcher.spin_until(lambda: False, 0.3)
        watcher.destroy_node()

    # The same running controller switched to mpc over its parameters: it settles a step on
    # this muscle (gain and pole 1.25 times the model's) without overshoot and stays in V_max.
    # The overshoot is judged only if the machine kept the pipeline on its schedule.
    finger = LiveFinger('/hand', 'index', 5.0, context=rclpy_context)
    try:
        finger.wait_ready(30.0)
        assert finger.spin_until(lambda: not finger.estop, 5.0)
        finger.set_parameters({'controller': 'mpc'})
        finger.recording = True
        since = time.monotonic()
        finger.send_setpoint(0.07)
        with SimBus(bus_name) as bus:
            assert finger.spin_until(watch.watching(bus, lambda: len(finger.samples) >= 25),
                                     30.0)
        stall = watch.stall('index', since)
        forces = [y for _, y in finger.samples]
        overshoot = max(forces) - 0.07
        if stall is None:
            assert overshoot < 0.004, forces
        else:
            print(f'mpc: the pipeline stalled ({stall}): overshoot {overshoot * 1e3:.2f} mN '
                  'not judged')
        assert all(abs(y - 0.07) < 0.002 for y in forces[-10:])
        assert 0.0 < finger.max_command_v2 <= V_MAX_V ** 2 + 1e-9
    finally:
        finger.send_setpoint(0.0)
        finger.destroy_node()


@pytest.mark.system
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_live_tuned_set_beats_the_simulation_tuned_set_on_a_perturbed_muscle(
        processes, bus_name, tmp_path):
    # Within the Delta family (0.75 ... 1.25) the simulation-tuned set is within about 1 % of
    # the best these episodes allow, so the full test uses a muscle FULL_DC_GAIN_FACTOR times
    # as strong as the model, where it is far off (doc/identify_and_tune.md).
    start_hand(processes, bus_name, FULL_DC_GAIN_FACTOR, 1.0)
    run = tune_live(processes, tmp_path, '--budget-s', str(FULL_BUDGET_S), '--episodes',
                    str(FULL_EPISODES), '--sigma0', str(FULL_SIGMA0), '--repeat-best',
                    str(REPEATS), '--steps',
                    '0.04,0.07,0.1,0.05,0.08', timeout_s=1500.0)
    assert run.returncode == 0, run.stderr
    print(run.stdout)
    recs = records(tmp_path)
    finals = {name: [r['score'] for r in recs if r['type'] == 'final' and r['set'] == name]
              for name in ('start set', 'this set')}
    assert len(finals['start set']) == len(finals['this set']) == REPEATS
    assert all(r['max_command_v2'] <= V_MAX_V ** 2 + 1e-9 for r in recs
               if r['type'] in ('candidate', 'final'))
    cmp = compare_scores(finals['start set'], finals['this set'])
    print(f'live Eq. 11, re-measured {REPEATS} times each, alternately: {cmp.summary()}; '
          f'start {finals["start set"]}, tuned {finals["this set"]} N^2')
    # Measured over DDS on the perturbed muscle: the live-tuned set is better by more than two
    # standard errors of the difference of the means (Welch), and it is the set written.
    assert cmp.significant, cmp.summary()
    assert 'the start set is kept' not in (tmp_path / 'tuned' / 'index.yaml').read_text()
