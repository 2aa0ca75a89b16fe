"""Offline regression on the recorded bags of test/data (no DDS)."""

import functools
from pathlib import Path
import subprocess
import sys

from effect_bags import setpoint_received_off
import numpy as np
import pytest

from tcp_muscle_control.bag.regression import recorded_parameters, regress_bag
from tcp_muscle_control.bag.storage import BagReader, BagWriter, typestore
from tcp_muscle_control.bag.topics import command_topic, force_topic, JOINT_STATE, LATCHED_SETPOINT

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]
CONTROLLER_BAGS = ['open_loop', 'p', 'fp', 'pi', 'tsk']
# One gain of each law, changed a little: regress must notice.
GAIN_CHANGES = {'open_loop': 'open_loop.gain_v2_per_n=45.0', 'p': 'p.kp=310.0',
                'fp': 'fp.kf=44.0', 'pi': 'pi.ki=72.0', 'tsk': 'tsk.kp=365.0'}


def regress_cli(*args):
    return subprocess.run([sys.executable, '-m', 'tcp_muscle_control.tools.regress', *args],
                          cwd=str(REPO), capture_output=True, text=True, timeout=120)


def _recorded_commands(bag_path):
    with BagReader(bag_path) as bag:
        return list(bag.messages({command_topic('index')}))


@pytest.mark.unit
@pytest.mark.parametrize('name', CONTROLLER_BAGS + ['stale', 'estop', 'switch'])
def test_recorded_runs_regress_clean(name):
    report = regress_bag(DATA / name)
    assert report.ok, report.text()
    (result,) = report.results
    assert result.finger == 'index'
    assert result.pairs and result.aligned == 0
    # Every recorded command was compared, but for a few at the start (see doc/bags.md).
    assert result.skipped <= 5
    assert len(result.pairs) + result.skipped == len(_recorded_commands(DATA / name))
    assert any(p.expected > 0.0 for p in result.pairs)


@pytest.mark.unit
def test_recording_time_parameters_are_used():
    text = recorded_parameters(DATA / 'pi')
    assert 'controller: pi' in text
    report = regress_bag(DATA / 'pi')
    assert report.ok
    # With the file's default law (tsk) the same inputs give other commands.
    other = regress_bag(DATA / 'pi', params_file=REPO / 'config' / 'hbs2_hand.yaml')
    assert not other.ok


@pytest.mark.unit
def test_stale_bag_compares_the_watchdog_zeros():
    (result,) = regress_bag(DATA / 'stale').results
    stale = [p for p in result.pairs if p.source == 'stale watchdog']
    assert stale and all(p.expected == 0.0 == p.got for p in stale)
    # Control resumed after the gap.
    last_stale = max(p.time_s for p in stale)
    assert any(p.expected > 0.0 for p in result.pairs if p.time_s > last_stale)


@pytest.mark.unit
def test_estop_bag_compares_the_latch_zero():
    (result,) = regress_bag(DATA / 'estop').results
    latch = [p for p in result.pairs if p.source == 'e-stop']
    assert len(latch) == 1 and latch[0].expected == 0.0 == latch[0].got


@pytest.mark.system
@pytest.mark.parametrize('name', CONTROLLER_BAGS)
def test_cli_passes_on_recorded_run(name):
    proc = regress_cli(str(DATA / name))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'PASS' in proc.stdout


@pytest.mark.system
@pytest.mark.parametrize('name', CONTROLLER_BAGS)
def test_a_changed_gain_makes_regress_fail(name):
    proc = regress_cli(str(DATA / name), '--set', f'index:{GAIN_CHANGES[name]}')
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'first divergence at t =' in proc.stdout
    assert 'expected' in proc.stdout and 'got' in proc.stdout
    assert 'FAIL' in proc.stdout
    assert 'Traceback' not in proc.stderr


@pytest.mark.system
def test_tolerance_decides():
    changed = regress_cli(str(DATA / 'p'), '--set', 'index:p.kp=300.001')
    assert changed.returncode == 1
    loose = regress_cli(str(DATA / 'p'), '--set', 'index:p.kp=300.001', '--tolerance', '0.1')
    assert loose.returncode == 0, loose.stdout


@pytest.mark.system
@pytest.mark.parametrize('name', ['jazzy_mcap', 'jazzy_sqlite3'])
def test_ros2_bag_layouts_regress_with_a_params_file(name):
    # A `ros2 bag record` bag has no parameter snapshot: regress asks for a params file.
    missing = regress_cli(str(DATA / name))
    assert missing.returncode == 2
    assert '--params-file' in missing.stderr and 'Traceback' not in missing.stderr
    proc = regress_cli(str(DATA / name), '--params-file', str(DATA / 'jazzy_params.yaml'))
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _cut(src, dst, from_sample):
    """Write the bag a recorder started mid-run would have written (from sample k on)."""
    with BagReader(src) as bag:
        samples = [m.timestamp_ns for m in bag.messages({force_topic('index')})]
        cut_ns = samples[from_sample] - 50_000_000
        latched = {}
        kept = []
        for m in bag.messages():
            if m.topic == '/parameter_events':
                kept.append((m.topic, cut_ns, m.data))
            elif m.timestamp_ns < cut_ns:
                if m.topic.endswith('force_setpoint') or m.topic == '/hand/estop':
                    latched[m.topic] = m.data
            else:
                kept.append((m.topic, m.timestamp_ns, m.data))
        topics = dict(bag.topics)
    with BagWriter(dst) as writer:
        for name, info in topics.items():
            writer.add_topic(name, info.msgtype, info.offered_qos)
        # A transient-local setpoint reaches a late recorder at once.
        for topic, data in latched.items():
            writer.write(topic, cut_ns, data)
        for topic, stamp, data in kept:
            writer.write(topic, stamp, data)


@pytest.mark.system
@pytest.mark.parametrize('name', ['pi', 'tsk'])
def test_bag_starting_mid_run_aligns_the_integral(tmp_path, name):
    _cut(DATA / name, tmp_path / 'late', 12)
    report = regress_bag(tmp_path / 'late')
    assert report.ok, report.text()
    assert report.results[0].aligned == 1
    changed = regress_cli(str(tmp_path / 'late'), '--set', f'index:{GAIN_CHANGES[name]}')
    assert changed.returncode == 1


@pytest.mark.system
def test_bad_arguments_exit_2():
    assert regress_cli(str(DATA / 'p'), '--set', 'index-p.kp').returncode == 2
    bad_value = regress_cli(str(DATA / 'p'), '--set', 'index:p.kp=-1')
    assert bad_value.returncode == 2
    assert "'p.kp'" in bad_value.stderr and 'Traceback' not in bad_value.stderr


@pytest.mark.unit
def test_run_time_parameter_changes_are_followed():
    # switch: pi, then the node switched to tsk and a tsk gain changed, both recorded by
    # the node's own /parameter_events.
    with BagReader(DATA / 'switch') as bag:
        changes = [m for _, m in bag.decoded({'/parameter_events'}) if m.changed_parameters]
    assert [p.name for m in changes for p in m.changed_parameters] == ['controller', 'tsk.kp']
    assert regress_bag(DATA / 'switch').ok
    assert not regress_bag(DATA / 'switch', apply_parameter_events=False).ok


def _with_joint_setpoints(src, dst, names):
    """Rewrite the index setpoints of ``src`` as /hand/force_setpoints JointState messages."""
    types = typestore().types
    with BagReader(src) as bag, BagWriter(dst) as writer:
        for name, info in bag.topics.items():
            if name != '/hand/index/force_setpoint':
                writer.add_topic(name, info.msgtype, info.offered_qos)
        for item, msg in bag.decoded():
            if item.topic != '/hand/index/force_setpoint':
                writer.write(item.topic, item.timestamp_ns, item.data)
                continue
            stamp = types['builtin_interfaces/msg/Time'](sec=0, nanosec=0)
            joint = types[JOINT_STATE](
                header=types['std_msgs/msg/Header'](stamp=stamp, frame_id=''),
                name=list(names), position=np.zeros(0), velocity=np.zeros(0),
                effort=np.array([msg.data] * len(names)))
            writer.write_message('/hand/force_setpoints', item.timestamp_ns, joint,
                                 JOINT_STATE, [LATCHED_SETPOINT])


@pytest.mark.unit
def test_joint_state_setpoints_drive_the_loop_like_float64_ones(tmp_path):
    _with_joint_setpoints(DATA / 'pi', tmp_path / 'joint', ['thumb', 'index'])
    assert regress_bag(tmp_path / 'joint').ok
    # A name that is no finger makes the node refuse the whole message: no setpoint.
    _with_joint_setpoints(DATA / 'pi', tmp_path / 'bad', ['index', 'wrist'])
    assert not regress_bag(tmp_path / 'bad').ok


def _delay_first_setpoint(src, dst, after_ns):
    """The first setpoint reached the recorder just after the next sample (a race)."""
    with BagReader(src) as bag, BagWriter(dst) as writer:
        items = list(bag.messages())
        for name, info in bag.topics.items():
            writer.add_topic(name, info.msgtype, info.offered_qos)
        first = next(i for i, m in enumerate(items) if m.topic.endswith('force_setpoint'))
        sample = next(m for m in items[first:] if m.topic == force_topic('index'))
        for i, m in enumerate(items):
            stamp = sample.timestamp_ns + after_ns if i == first else m.timestamp_ns
            writer.write(m.topic, stamp, m.data)


@pytest.mark.unit
def test_an_input_racing_a_sample_is_reordered_within_the_slack(tmp_path):
    _delay_first_setpoint(DATA / 'p', tmp_path / 'race', 5_000_000)
    (result,) = regress_bag(tmp_path / 'race').results
    assert result.ok and result.reordered == 1
    # Beyond the slack it is a divergence, not a race.
    assert not regress_bag(tmp_path / 'race', slack_s=0.001).ok


def _applied_behind(src, dst, backlog_ns):
    """
    The node ran ``backlog_ns`` behind when the first setpoint came.

    From the second sample before the one that answered the setpoint, every message reached
    the recorder ``backlog_ns`` late after its stamp, and the setpoint itself 60 ms before
    that sample: the node handled it only after the two samples it was still behind on.
    """
    with BagReader(src) as bag, BagWriter(dst) as writer:
        items = list(bag.messages())
        for name, info in bag.topics.items():
            writer.add_topic(name, info.msgtype, info.offered_qos)
        first = next(i for i, m in enumerate(items) if m.topic.endswith('force_setpoint'))
        samples = [i for i, m in enumerate(items) if m.topic == force_topic('index')]
        answer = samples.index(next(i for i in samples if i > first))
        behind = samples[answer - 2]
        for i, m in enumerate(items):
            stamp = m.timestamp_ns + (backlog_ns if i >= behind else 0)
            if i == first:
                stamp = items[behind].timestamp_ns + backlog_ns - 60_000_000
            writer.write(m.topic, stamp, m.data)


@pytest.mark.unit
def test_an_input_a_node_behind_handled_late_moves_past_the_samples_it_was_behind_on(
        tmp_path):
    # 60 ms and a period before the samples: beyond the slack, so a node on time diverges.
    _applied_behind(DATA / 'p', tmp_path / 'on_time', 0)
    assert not regress_bag(tmp_path / 'on_time').ok
    # The samples show the node 0.4 s behind: the setpoint moves past both, one at a time.
    _applied_behind(DATA / 'p', tmp_path / 'behind', 400_000_000)
    (result,) = regress_bag(tmp_path / 'behind').results
    assert result.ok, result.first_divergence_text()
    assert result.reordered == 2


@functools.lru_cache(maxsize=None)
def _pairs_of_p():
    (whole,) = regress_bag(DATA / 'p').results
    return len(whole.pairs)


@pytest.mark.unit
@pytest.mark.parametrize('shift', [4, -2])
def test_an_input_is_placed_where_the_nodes_status_shows_it_took_effect(tmp_path, shift):
    # Four samples (0.8 s) late or two early: beyond the slack and any backlog, so without
    # the node's status the recorder's order is a divergence.
    setpoint_received_off(DATA / 'p', tmp_path / 'bare', shift, statuses=False)
    assert not regress_bag(tmp_path / 'bare').ok
    setpoint_received_off(DATA / 'p', tmp_path / 'status', shift, statuses=True)
    (result,) = regress_bag(tmp_path / 'status').results
    assert result.ok, result.first_divergence_text()
    assert result.reordered == 0 and len(result.pairs) == _pairs_of_p()
