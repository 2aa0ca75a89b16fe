"""
Live regression: a recorded bag replayed over DDS into a running force_controller process.

The controller is started fresh from the hand's YAML; regress --live sets
the recording-time parameters on it, replays the bag's samples and setpoints, and compares
what the node publishes with the recorded commands.
"""

from pathlib import Path
import signal
import subprocess
import sys
import time

from effect_bags import setpoint_received_off
import pytest

from tcp_muscle_control.bag.live import attribute, compare_attributed, live_retiming, replay_gap
from tcp_muscle_control.bag.regression import regress_bag
from tcp_muscle_control.bag.storage import BagReader
from tcp_muscle_control.bag.topics import force_topic, setpoint_topic

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'


def _wait_for_text(processes, proc, text, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in processes.output(proc):
            return True
        time.sleep(0.1)
    return False


def _regress_live(processes, *args):
    return subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.regress', '--live', *map(str, args)],
        env=processes.env, cwd=str(REPO), capture_output=True, text=True, timeout=120)


def _against_fresh_controller(processes, namespace, *args, attempts=3):
    """
    Start a controller in ``namespace``, run regress --live; return (process, controller).

    A run in which the replay itself stalled past the stale timeout (the machine too busy:
    regress says so) is no comparison; it is repeated against a fresh controller.
    """
    for attempt in range(attempts):
        # Started with the file's law (tsk); regress sets the recorded one.
        controller = processes.start('tcp_muscle_control.nodes.force_controller', '-r',
                                     f'__ns:={namespace}', '--params-file', str(CONFIG),
                                     name=f'controller_{attempt}')
        assert _wait_for_text(processes, controller, 'max setpoint')
        proc = _regress_live(processes, *args)
        controller.send_signal(signal.SIGINT)
        try:
            controller.wait(10)
        except subprocess.TimeoutExpired:
            pass  # the process group stops it at the end of the test
        if 'the replay fell behind' not in proc.stdout:
            break
    return proc, controller


@pytest.mark.system
@pytest.mark.parametrize('name,change', [('tsk', None), ('pi', 'index:pi.ki=72.0')])
def test_live_regress_against_a_running_controller(processes, name, change):
    extra = ('--set', change) if change else ()
    proc, _ = _against_fresh_controller(processes, '/hand/index', DATA / name, '--rate', '2',
                                        *extra)
    assert 'Traceback' not in proc.stderr, proc.stderr
    if change is None:
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert 'PASS' in proc.stdout
    else:
        assert proc.returncode == 1, proc.stdout + proc.stderr
        assert 'first divergence at t =' in proc.stdout


@pytest.mark.system
def test_live_regress_without_a_controller_fails_cleanly(processes):
    proc = _regress_live(processes, DATA / 'p', '--wait', '2')
    assert proc.returncode == 2
    assert 'is not running' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.unit
def test_attribution_of_commands_to_samples():
    samples = [1.0, 1.2, 1.4]
    commands = [(0.9, 5.0), (1.01, 1.0), (1.05, 0.0), (1.21, 2.0), (1.45, 3.0), (1.5, 0.0)]
    assert attribute(samples, commands) == [
        [(1.01, 1.0), {0.0}], [(1.21, 2.0), set()], [(1.45, 3.0), {0.0}]]


@pytest.mark.unit
def test_a_node_that_ran_behind_has_its_late_answers_attributed_in_order():
    samples = [1.0, 1.2, 1.4, 1.6, 1.8]
    on_time = [(t + 0.01, float(k)) for k, t in enumerate(samples)]
    # Samples 1 and 2 were answered only after sample 3 was published.
    late = [(1.01, 0.0), (1.61, 1.0), (1.62, 2.0), (1.63, 3.0), (1.81, 4.0)]
    assert attribute(samples, late) == [[c, set()] for c in on_time[:1] + late[1:]]
    assert compare_attributed('index', 1e-6, samples, on_time, samples, late).ok
    # A sample no command answered (lost) leaves the next interval's extra commands alone.
    lost = [(1.01, 0.0), (1.41, 2.0), (1.45, 0.0), (1.61, 3.0)]
    assert attribute(samples[:4], lost) == [
        [(1.01, 0.0), set()], [None, set()], [(1.41, 2.0), {0.0}], [(1.61, 3.0), set()]]


@pytest.mark.unit
def test_a_watchdog_zero_after_the_last_sample_is_not_a_divergence():
    samples = [1.0 + 0.2 * k for k in range(8)]
    recorded = [(t + 0.01, float(k)) for k, t in enumerate(samples)]
    # The replay ended; the live controller's stale watchdog sent 0 a timeout later.
    live = recorded + [(samples[-1] + 1.05, 0.0)]
    assert compare_attributed('index', 1e-6, samples, recorded, samples, live).ok
    # The same zero in the middle of the run is one.
    live = sorted(recorded + [(samples[5] + 0.1, 0.0)])
    assert not compare_attributed('index', 1e-6, samples, recorded, samples, live).ok


@pytest.mark.system
def test_live_regress_into_another_namespace(processes):
    # The bag's hand was /hand; the running controller is the left hand's index.
    proc, controller = _against_fresh_controller(processes, '/left_hand/index', DATA / 'pi',
                                                 '--rate', '2', '--namespace', 'left_hand')
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'bag namespace /hand (detected from' in proc.stdout
    assert 'replayed into /left_hand' in proc.stdout and 'PASS' in proc.stdout
    # The recorded parameters (pi) were set on the left hand's controller.
    assert "controller='pi'" in processes.output(controller)


@pytest.mark.unit
def test_a_replay_that_stalls_is_told_apart():
    recorded = [0.0, 0.2, 0.4, 0.6, 2.8, 3.0]
    assert replay_gap(recorded, [10.0, 10.1, 10.2, 10.3, 11.4, 11.5], 2.0, 1.0) is None
    # Live 1.3 s without a sample where the recording had 0.1 s (at rate 2).
    assert replay_gap(recorded, [10.0, 10.1, 11.4, 11.5], 2.0, 1.0) == \
        pytest.approx((0.4, 1.3, 0.1))


@pytest.mark.unit
def test_a_live_replay_publishes_an_input_where_it_took_effect(tmp_path):
    setpoint_received_off(DATA / 'p', tmp_path / 'status', 4, statuses=True)
    ((topic, received_ns), at_ns), = live_retiming(tmp_path / 'status', ['index'],
                                                   '/hand').items()
    assert topic == setpoint_topic('index')
    # Published in the sample interval where it took effect: where the fixture has it.
    with BagReader(DATA / 'p') as bag:
        sent_ns = next(m.timestamp_ns for m in bag.messages({topic}))
        samples = [m.timestamp_ns for m in bag.messages({force_topic('index')})]
    before = max(t for t in samples if t < sent_ns)
    after = min(t for t in samples if t > sent_ns)
    assert before < at_ns < after < received_ns
    # Without the node's status, the bag's receive time is all there is.
    setpoint_received_off(DATA / 'p', tmp_path / 'bare', 4, statuses=False)
    assert live_retiming(tmp_path / 'bare', ['index'], '/hand') == {}


@pytest.mark.system
def test_live_regress_places_inputs_where_they_took_effect(processes, tmp_path):
    # The setpoint reached the recorder four samples after it took effect (0.8 s, two
    # samples at rate 2): offline regress places it by the node's status, and so must live.
    setpoint_received_off(DATA / 'p', tmp_path / 'status', 4, statuses=True)
    assert regress_bag(tmp_path / 'status').ok
    proc, _ = _against_fresh_controller(processes, '/hand/index', tmp_path / 'status',
                                        '--rate', '2')
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'PASS' in proc.stdout
    # Published at its receive time (the placement before), the same input diverges.
    setpoint_received_off(DATA / 'p', tmp_path / 'bare', 4, statuses=False)
    proc, _ = _against_fresh_controller(processes, '/hand/index', tmp_path / 'bare',
                                        '--rate', '2')
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'first divergence at t =' in proc.stdout
