"""
Bags whose writer died, torn records, split files, reindex and bag_info, without ROS.

The bags are synthetic (BagWriter with checkpoints and no close, files cut by hand), so
every cut point is known; test/test_record_crash.py kills the real recorder.
"""

import os
from pathlib import Path
import shutil
import sqlite3
import struct

from bag_readers import read_bag
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import Message
from mcap.stream_reader import StreamReader
import pytest
from robot_bags import write_split_bag
from rosbags.rosbag2 import Reader

from tcp_muscle_control.bag.convert import SNAPSHOT_KEY
from tcp_muscle_control.bag.maintenance import info_text, reindex
from tcp_muscle_control.bag.regression import regress_bag
from tcp_muscle_control.bag.storage import (BagReader, BagWriter, read_metadata, RECORDING_KEY,
                                            typestore)
from tcp_muscle_control.bag.topics import COMMAND, FLOAT64, SENSOR_DATA, WRENCH_STAMPED
from tcp_muscle_control.tools import bag_info

pytestmark = pytest.mark.unit

DATA = Path(__file__).resolve().parent / 'data'
T0 = 1_700_000_000_000_000_000
PERIOD_NS = 100_000_000
FORCE = '/hand/index/force'
COMMAND_TOPIC = '/hand/index/voltage_squared'


def _float64(value):
    return typestore().types['std_msgs/msg/Float64'](data=value)


def _write(writer, k):
    """Write sample k and its command (two messages)."""
    t = T0 + k * PERIOD_NS
    types = typestore().types
    sec, nanosec = divmod(t, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id='x')
    vec = types['geometry_msgs/msg/Vector3']
    wrench = types['geometry_msgs/msg/WrenchStamped'](
        header=header, wrench=types['geometry_msgs/msg/Wrench'](
            force=vec(x=0.0, y=0.0, z=0.001 * k), torque=vec(x=0.0, y=0.0, z=0.0)))
    writer.write_message(FORCE, t, wrench, WRENCH_STAMPED, [SENSOR_DATA])
    writer.write_message(COMMAND_TOPIC, t + 1000, _float64(float(k)), FLOAT64, [COMMAND])


def _killed_bag(path, storage, samples=40, checkpoint_every=5, **split):
    """
    Write ``samples`` samples with a checkpoint every ``checkpoint_every``, and never close.

    :return: how many samples were checkpointed (all later ones may be lost).
    """
    writer = BagWriter(path, storage, **split)
    writer.set_custom_data(SNAPSHOT_KEY, '/hand/index/force_controller:\n  x: 1\n')
    saved = 0
    for k in range(samples):
        _write(writer, k)
        if k % checkpoint_every == checkpoint_every - 1:
            writer.checkpoint()
            saved = k + 1
    # Dropped without close(), as a SIGKILL leaves it (Python's buffers are not flushed).
    return saved


def _commands(path):
    with BagReader(path) as bag:
        return [m.data for _, m in bag.decoded({COMMAND_TOPIC})]


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_killed_writer_leaves_a_bag_that_reads_to_its_last_checkpoint(tmp_path, storage,
                                                                        capsys):
    bag = tmp_path / 'run'
    saved = _killed_bag(bag, storage, samples=43)
    meta = read_metadata(bag)
    assert RECORDING_KEY in meta['custom_data']
    got = _commands(bag)
    # Everything up to the last checkpoint, in order, nothing decoded from a torn tail.
    assert got[:saved] == [float(k) for k in range(saved)]
    assert got == [float(k) for k in range(len(got))] and len(got) <= 43
    err = capsys.readouterr().err
    assert err.count('warning:') == 1 and 'was not closed' in err and f'reindex {bag}' in err
    with BagReader(bag) as reader:
        assert reader.not_closed and reader.custom_data[SNAPSHOT_KEY].startswith('/hand')
        assert RECORDING_KEY not in reader.custom_data
        assert reader.topics[FORCE].offered_qos[0].depth == SENSOR_DATA.depth


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_reindex_makes_a_killed_bag_whole_for_seeking_and_independent_readers(
        tmp_path, storage):
    bag = tmp_path / 'run'
    _killed_bag(bag, storage)
    held = _commands(bag)
    before, after = reindex(bag)
    assert before['not_closed'] and not after['not_closed']
    assert after['messages'] == before['messages'] == 2 * len(held)
    assert _commands(bag) == held
    meta = read_metadata(bag)
    assert RECORDING_KEY not in (meta['custom_data'] or {})
    assert meta['custom_data'][SNAPSHOT_KEY].startswith('/hand/index')
    assert meta['message_count'] == after['messages']
    ext = 'mcap' if storage == 'mcap' else 'db3'
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', f'run_0.{ext}']
    # rosbags' reader seeks through the summary (MCAP) and reads the .db3 as immutable.
    with Reader(bag) as raw:
        assert raw.message_count == after['messages']
    counts, decoded = read_bag(bag, storage)
    assert counts == {FORCE: len(held), COMMAND_TOPIC: len(held)}
    assert [m.data for m in decoded[COMMAND_TOPIC]] == held
    assert not (tmp_path / '.run.reindex').exists()


def _last_chunk(data):
    """Return ``(start, end)`` of the last chunk record of an MCAP file's data."""
    pos, found = 8, None
    while pos + 9 <= len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], 'little')
        if op == 0x06:
            found = (pos, pos + 9 + length)
        pos += 9 + length
    return found


@pytest.mark.parametrize('cut', [1, 9, 60, 'zeros'])
def test_a_torn_last_chunk_is_cut_away_never_decoded(tmp_path, cut, capsys):
    bag = tmp_path / 'run'
    _killed_bag(bag, 'mcap', samples=40, checkpoint_every=10)
    mcap = bag / 'run_0.mcap'
    whole = mcap.read_bytes()
    with BagReader(bag) as reader:
        assert reader.message_count == 80 and not reader.files[0].cut
    if cut == 'zeros':
        # A power cut: the file's last block allocated, never written.
        mcap.write_bytes(whole + bytes(4096))
    else:
        # Into the last chunk: its record header, its chunk header, its data's last bytes.
        start, end = _last_chunk(whole)
        mcap.write_bytes(whole[:start + cut] if cut < 60 else whole[:end - cut])
    with BagReader(bag) as reader:
        (info,) = reader.files
        assert info.cut and 'bytes cut' in info.cut
        commands = [m.data for _, m in reader.decoded({COMMAND_TOPIC})]
    assert commands == [float(k) for k in range(len(commands))]
    assert len(commands) == (40 if cut == 'zeros' else 30)
    assert 'torn record cut' in capsys.readouterr().err
    reindex(bag)
    assert _commands(bag) == commands
    # mcap's own stream reader reads the reindexed file to its end.
    with open(bag / 'run_0.mcap', 'rb') as stream:
        assert sum(1 for _ in NonSeekingReader(stream).iter_messages()) == 2 * len(commands)


def test_mcaps_stream_reader_decodes_a_killed_file_up_to_its_torn_end(tmp_path):
    bag = tmp_path / 'run'
    _killed_bag(bag, 'mcap', samples=40, checkpoint_every=10)
    mcap = bag / 'run_0.mcap'
    whole = mcap.read_bytes()
    _, end = _last_chunk(whole)
    mcap.write_bytes(whole[:end - 30])
    ours = 2 * len(_commands(bag))
    seen = 0
    with open(mcap, 'rb') as stream:
        try:
            for record in StreamReader(stream).records:
                seen += isinstance(record, Message)
        except (McapError, struct.error, EOFError):
            pass  # the torn chunk: where our reader stops too
    assert seen == ours == 60


def test_a_sqlite3_killed_bag_holds_its_committed_transactions_for_plain_sqlite3(tmp_path):
    bag = tmp_path / 'run'
    saved = _killed_bag(bag, 'sqlite3', samples=43)
    db = sqlite3.connect(f'file:{bag / "run_0.db3"}?mode=ro', uri=True)
    try:
        (count,) = db.execute('SELECT COUNT(*) FROM messages').fetchone()
    finally:
        db.close()
    assert count == 2 * saved == 2 * len(_commands(bag))


# A size an empty file of the storage passes after a few messages (sqlite3 starts at 7 pages).
SPLIT_SIZE = {'mcap': 3000, 'sqlite3': 36000}


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.parametrize('split', ['max_bag_duration_s', 'max_bag_size'])
def test_a_split_bag_reads_as_one(tmp_path, storage, split):
    bag = tmp_path / 'run'
    limit = 1.0 if split == 'max_bag_duration_s' else SPLIT_SIZE[storage]
    with BagWriter(bag, storage, **{split: limit}) as writer:
        for k in range(40):
            _write(writer, k)
    meta = read_metadata(bag)
    ext = 'mcap' if storage == 'mcap' else 'db3'
    names = meta['relative_file_paths']
    assert len(names) >= 2 and names == [f'run_{k}.{ext}' for k in range(len(names))]
    if split == 'max_bag_size':
        # Each file went on until it reached the limit (rosbag2's rule), the last one aside.
        assert all((bag / name).stat().st_size >= limit for name in names[:-1])
    assert [f['path'] for f in meta['files']] == names
    assert sum(f['message_count'] for f in meta['files']) == meta['message_count'] == 80
    if split == 'max_bag_duration_s':
        assert len(names) >= 3 and all(f['duration']['nanoseconds'] < 1e9 for f in meta['files'])
    assert _commands(bag) == [float(k) for k in range(40)]
    counts, _ = read_bag(bag, storage)
    assert counts == {FORCE: 40, COMMAND_TOPIC: 40}
    with Reader(bag) as raw:
        assert raw.message_count == 80


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_killed_split_bag_loses_at_most_the_last_files_tail(tmp_path, storage):
    bag = tmp_path / 'run'
    saved = _killed_bag(bag, storage, samples=43, checkpoint_every=5, max_bag_duration_s=1.0)
    files = sorted(p.name for p in bag.glob('run_*.*') if not p.name.endswith(('wal', 'shm')))
    assert len(files) >= 4
    got = _commands(bag)
    assert got[:saved] == [float(k) for k in range(saved)]
    reindex(bag)
    assert _commands(bag) == got
    # A last split begun after the last checkpoint holds nothing on disk and is left out.
    names = read_metadata(bag)['relative_file_paths']
    assert names == files[:len(names)] and len(names) >= len(files) - 1
    assert sorted(p.name for p in bag.iterdir()) == sorted(names + ['metadata.yaml'])


def test_a_split_bag_regresses(tmp_path):
    # The pi fixture rewritten into 2 s files: every reader reads it as the one bag it was.
    bag = tmp_path / 'pi_split'
    assert len(write_split_bag(DATA / 'pi', bag, 2.0)) >= 4
    assert len(read_metadata(bag)['relative_file_paths']) >= 4
    report = regress_bag(bag)
    assert report.ok, report.text()
    whole = regress_bag(DATA / 'pi').text()
    assert report.text() == whole.replace(str(DATA / 'pi'), str(bag))


def test_bag_info_says_what_a_bag_holds_and_whether_it_was_closed(tmp_path, capsys):
    assert bag_info.main(['bag_info', str(DATA / 'pi')]) == 0
    out = capsys.readouterr().out
    for text in ('Files:', 'pi_0.mcap', 'Storage id:        mcap', 'Duration:', 'Start:',
                 'End:', f'Topic: {COMMAND_TOPIC} | Type: std_msgs/msg/Float64',
                 'QoS: reliable, volatile', 'Parameters:        snapshot of 1 controller',
                 'Closed:            yes'):
        assert text in out, text
    bag = tmp_path / 'run'
    _killed_bag(bag, 'sqlite3', max_bag_duration_s=1.0)
    assert bag_info.main(['bag_info', str(bag)]) == bag_info.EXIT_NOT_CLOSED
    out = capsys.readouterr().out
    assert 'run_0.db3' in out and 'run_3.db3' in out
    assert "Closed:            no: its metadata.yaml is a recorder's checkpoint" in out
    assert f'reindex {bag} makes it whole' in out
    reindex(bag)
    assert 'Closed:            yes' in info_text(bag)
    assert bag_info.main(['bag_info', str(tmp_path / 'none')]) == 1
    assert 'bag_info: ' in capsys.readouterr().err


def test_a_bag_without_metadata_reads_from_its_files(tmp_path, capsys):
    # A bag of `ros2 bag record` that was killed has no metadata.yaml at all.
    bag = tmp_path / 'run'
    shutil.copytree(DATA / 'tsk', bag)
    os.unlink(bag / 'metadata.yaml')
    with BagReader(bag) as reader:
        assert reader.not_closed == 'it has no metadata.yaml'
        assert reader.message_count == read_metadata(DATA / 'tsk')['message_count']
    assert 'no metadata.yaml' in capsys.readouterr().err
    reindex(bag)
    assert regress_bag(bag).ok
