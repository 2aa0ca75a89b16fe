"""Bag I/O without ROS: the rosbag2 Jazzy layout, round trips, damaged bags."""

from pathlib import Path
import shutil
import sqlite3
import subprocess
import sys

import pytest
from rosbags.rosbag2 import Reader

from tcp_muscle_control.bag.convert import (event_changes, parameter_event, python_value,
                                            snapshot_yaml)
from tcp_muscle_control.bag.storage import (BagError, BagReader, BagWriter, QosSpec, read_metadata,
                                            typestore)
from tcp_muscle_control.bag.topics import (COMMAND, FLOAT64, LATCHED_SETPOINT, SENSOR_DATA,
                                           WRENCH_STAMPED)
from tcp_muscle_control.params.files import ParamFile

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]


def _float64(value):
    return typestore().types['std_msgs/msg/Float64'](data=value)


def _wrench(force_n, stamp_ns):
    types = typestore().types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id='index_load_cell')
    vec = types['geometry_msgs/msg/Vector3']
    wrench = types['geometry_msgs/msg/Wrench'](force=vec(x=0.0, y=0.0, z=force_n),
                                               torque=vec(x=0.0, y=0.0, z=0.0))
    return types['geometry_msgs/msg/WrenchStamped'](header=header, wrench=wrench)


def _write_sample_bag(path, storage):
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path, storage) as writer:
        writer.write_message('/hand/index/force_setpoint', t0, _float64(0.05), FLOAT64,
                             [LATCHED_SETPOINT])
        for k in range(10):
            t = t0 + (k + 1) * 200_000_000
            writer.write_message('/hand/index/force', t, _wrench(0.001 * k, t),
                                 WRENCH_STAMPED, [SENSOR_DATA])
            writer.write_message('/hand/index/voltage_squared', t + 1_000_000,
                                 _float64(2.0 * k), FLOAT64, [COMMAND])
    return t0


@pytest.mark.unit
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_in_time_order(tmp_path, storage):
    t0 = _write_sample_bag(tmp_path / 'bag', storage)
    with BagReader(tmp_path / 'bag') as bag:
        assert bag.topics['/hand/index/force'].count == 10
        assert bag.start_ns == t0
        items = list(bag.decoded())
    stamps = [item.timestamp_ns for item, _ in items]
    assert stamps == sorted(stamps)
    forces = [msg.wrench.force.z for item, msg in items if item.topic == '/hand/index/force']
    assert forces == pytest.approx([0.001 * k for k in range(10)])
    commands = [msg.data for item, msg in items if item.topic.endswith('voltage_squared')]
    assert commands == [2.0 * k for k in range(10)]


@pytest.mark.unit
@pytest.mark.parametrize('storage,ext', [('mcap', 'mcap'), ('sqlite3', 'db3')])
def test_metadata_is_what_ros2_bag_writes_on_jazzy(tmp_path, storage, ext):
    _write_sample_bag(tmp_path / 'run', storage)
    files = sorted(p.name for p in (tmp_path / 'run').iterdir())
    assert files == sorted(['metadata.yaml', f'run_0.{ext}'])
    meta = read_metadata(tmp_path / 'run')
    assert meta['version'] == 9
    assert meta['ros_distro'] == 'jazzy'
    assert meta['storage_identifier'] == storage
    assert meta['relative_file_paths'] == [f'run_0.{ext}']
    assert meta['files'][0]['message_count'] == meta['message_count'] == 21
    by_name = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    force = by_name['/hand/index/force']['topic_metadata']
    assert force['serialization_format'] == 'cdr'
    assert force['type_description_hash'] == typestore().hash_rihs01(WRENCH_STAMPED)
    assert force['type_description_hash'].startswith('RIHS01_')
    (qos,) = force['offered_qos_profiles']
    assert qos['reliability'] == 'best_effort' and qos['durability'] == 'volatile'
    assert qos['history'] == 'keep_last'
    assert qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    latched = by_name['/hand/index/force_setpoint']['topic_metadata']['offered_qos_profiles']
    assert latched[0]['durability'] == 'transient_local'


@pytest.mark.unit
def test_mcap_channels_carry_qos_and_type_hash(tmp_path):
    _write_sample_bag(tmp_path / 'run', 'mcap')
    data = (tmp_path / 'run' / 'run_0.mcap').read_bytes()
    assert data.startswith(b'\x89MCAP0\r\n') and data.endswith(b'\x89MCAP0\r\n')
    assert b'ros2' in data[:40]
    # Channel records sit in the summary; rosbag2_storage_mcap writes both keys.
    assert data.count(b'offered_qos_profiles') >= 3
    assert data.count(b'topic_type_hash') >= 3
    assert typestore().hash_rihs01(FLOAT64).encode() in data


@pytest.mark.unit
def test_sqlite3_schema_is_rosbag2_version_4(tmp_path):
    _write_sample_bag(tmp_path / 'run', 'sqlite3')
    db = sqlite3.connect(tmp_path / 'run' / 'run_0.db3')
    try:
        assert db.execute('SELECT schema_version, ros_distro FROM schema').fetchall() == [
            (4, 'jazzy')]
        columns = [r[1] for r in db.execute('PRAGMA table_info(topics)')]
        assert columns == ['id', 'name', 'type', 'serialization_format',
                           'offered_qos_profiles', 'type_description_hash']
        (qos,) = db.execute('SELECT offered_qos_profiles FROM topics WHERE name = ?',
                            ('/hand/index/force',)).fetchone()
        assert 'reliability: best_effort' in qos
        # One definition per type (Float64 serves two topics).
        assert db.execute('SELECT COUNT(*) FROM message_definitions').fetchone()[0] == 2
    finally:
        db.close()


@pytest.mark.unit
@pytest.mark.parametrize('name', ['jazzy_mcap', 'jazzy_sqlite3'])
def test_jazzy_layout_fixtures_read(name):
    # Written like `ros2 bag record` on Jazzy: also readable by rosbags' own reader.
    with Reader(DATA / name) as raw:
        assert raw.ros_distro == 'jazzy'
        assert raw.message_count > 0
    with BagReader(DATA / name) as bag:
        assert '/hand/index/force' in bag.topics
        assert '/parameter_events' not in bag.topics
        forces = [m.wrench.force.z for _, m in bag.decoded({'/hand/index/force'})]
        assert len(forces) == bag.topics['/hand/index/force'].count
    params = ParamFile(DATA / 'jazzy_params.yaml')
    assert params.node_params('/hand/index/force_controller')['controller'] == 'tsk'


@pytest.mark.unit
def test_parameter_event_round_trip():
    values = {'controller': 'pi', 'pi.kp': 300.0, 'stale_timeout_periods': 5,
              'flag': True, 'gains': [1.0, 2.5], 'names': ['a', 'b']}
    event = parameter_event('/hand/index/force_controller', values, 5_000_000_123)
    data = typestore().serialize_cdr(event, 'rcl_interfaces/msg/ParameterEvent')
    back = typestore().deserialize_cdr(data, 'rcl_interfaces/msg/ParameterEvent')
    node, got, deleted = event_changes(back)
    assert node == '/hand/index/force_controller' and deleted == []
    assert got == values
    assert python_value(back.new_parameters[0].value) == values[back.new_parameters[0].name]
    text = snapshot_yaml({node: got})
    assert '/hand/index/force_controller:' in text and 'kp: 300.0' in text


@pytest.mark.unit
def test_qos_spec_round_trip():
    for spec in (SENSOR_DATA, LATCHED_SETPOINT, COMMAND, QosSpec()):
        assert QosSpec.from_rosbags(spec.to_rosbags()) == spec


@pytest.mark.unit
def test_writer_refuses_an_existing_directory(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(BagError, match='cannot create bag'):
        BagWriter(tmp_path / 'bag')


def _damage(tmp_path, how):
    src = DATA / 'tsk'
    bag = tmp_path / 'bag'
    shutil.copytree(src, bag)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    if how == 'garbage':
        mcap.write_bytes(data[:200] + bytes(range(256)) * 8 + data[-100:])
    elif how == 'no_storage_file':
        mcap.unlink()
    elif how == 'bad_metadata':
        (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    elif how == 'not_a_bag':
        (bag / 'metadata.yaml').unlink()
        mcap.unlink()
    elif how == 'empty_file':
        mcap.write_bytes(b'')
    elif how == 'not_mcap':
        (bag / 'metadata.yaml').unlink()
        mcap.write_bytes(b'PK\x03\x04' + data[4:])
    return bag


# A truncated file is a bag whose recorder died: it reads (test_a_torn_last_chunk_...).
DAMAGES = ['garbage', 'no_storage_file', 'bad_metadata', 'not_a_bag', 'empty_file',
           'not_mcap']


@pytest.mark.unit
@pytest.mark.parametrize('how', DAMAGES)
def test_damaged_bag_raises_bag_error(tmp_path, how):
    bag = _damage(tmp_path, how)
    with pytest.raises(BagError) as info:
        with BagReader(bag) as reader:
            list(reader.decoded())
    assert str(bag) in str(info.value)


@pytest.mark.unit
def test_damaged_sqlite3_raises_bag_error(tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(DATA / 'jazzy_sqlite3', bag)
    db3 = next(bag.glob('*.db3'))
    db3.write_bytes(b'SQLite format 3\x00' + bytes(4000))
    with pytest.raises(BagError):
        with BagReader(bag) as reader:
            list(reader.decoded())


@pytest.mark.system
@pytest.mark.parametrize('tool', ['regress', 'replay'])
@pytest.mark.parametrize('how', ['garbage', 'bad_metadata', 'not_a_bag'])
def test_tools_report_damaged_bags_without_traceback(tmp_path, tool, how, ros_env):
    bag = _damage(tmp_path, how)
    proc = subprocess.run([sys.executable, '-m', f'tcp_muscle_control.tools.{tool}',
                           str(bag)], cwd=str(REPO), env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode != 0
    assert 'Traceback' not in proc.stderr + proc.stdout
    assert f'{tool}: {bag}' in proc.stderr


@pytest.mark.unit
@pytest.mark.parametrize('found', ['0.11.8', '0.12.0'])
def test_an_untested_rosbags_is_refused_at_import_naming_both_versions(monkeypatch, found):
    import importlib.metadata
    import importlib.util

    from tcp_muscle_control.bag import storage
    from tcp_muscle_control.tools.extras import missing_from
    monkeypatch.setattr(importlib.metadata, 'version',
                        lambda name: found if name == 'rosbags' else '0')
    spec = importlib.util.spec_from_file_location('storage_under_test', storage.__file__)
    # The module under test defines its own RosbagsVersionError: an ImportError of rosbags.
    with pytest.raises(ImportError) as refused:
        spec.loader.exec_module(importlib.util.module_from_spec(spec))
    assert type(refused.value).__name__ == 'RosbagsVersionError'
    assert refused.value.name == 'rosbags' and refused.value.found == found
    text = str(refused.value)
    assert f'rosbags {found} is installed' in text
    assert f'pip install rosbags=={storage.TESTED_ROSBAGS[-1]}' in text
    # A tool prints it as its one error line (and exits 2).
    assert str(missing_from(refused.value, 'regress')) == f'regress: {text}'


@pytest.mark.unit
def test_the_installed_rosbags_is_the_tested_one():
    import importlib.metadata

    from tcp_muscle_control.bag.storage import TESTED_ROSBAGS
    assert importlib.metadata.version('rosbags') in TESTED_ROSBAGS
    pins = [line for line in (REPO / 'requirements.txt').read_text().splitlines()
            if line.startswith('rosbags==')]
    assert pins == [f'rosbags=={v}' for v in TESTED_ROSBAGS[-1:]]
