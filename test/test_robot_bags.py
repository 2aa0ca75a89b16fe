"""
Robot bags and namespaces without DDS: regress and identify on bags a robot records.

A robot's bag holds the hand's topics among others of any type (a custom message type stored
with its own definition, ``/tf``), in MCAP or sqlite3, and the hand may run in any
namespace. The bags are made from the fixtures of test/data by robot_bags.py.
"""

import dataclasses
import os
from pathlib import Path
import subprocess
import sys

import pytest
from robot_bags import (drop_definition, GRIPPER_MSG, GRIPPER_TOPIC, GRIPPER_TYPE,
                        write_robot_bag)

from tcp_muscle_control.bag.convert import installed_definition
from tcp_muscle_control.bag.regression import recorded_parameters, regress_bag
from tcp_muscle_control.bag.storage import BagReader, BagWriter
from tcp_muscle_control.hand_names import NamespaceError
from tcp_muscle_control.tools import bench, demo, identify, record, regress, replay, tune

DATA = Path(__file__).resolve().parent / 'data'
REPO = DATA.parents[1]
STORAGES = ['mcap', 'sqlite3']


def _cli(tool, *args):
    return subprocess.run([sys.executable, '-m', f'tcp_muscle_control.tools.{tool}',
                           *map(str, args)], cwd=str(REPO), capture_output=True, text=True,
                          timeout=120)


def _regress(capsys, *args):
    """Run regress's main in this process (cheaper than a process); return (code, out, err)."""
    code = regress.main(['regress', *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """The robot bags, written once: {(storage, name): path}."""
    root = tmp_path_factory.mktemp('robot_bags')
    out = {}
    for storage in STORAGES:
        out[storage, 'robot'] = root / f'robot_{storage}'
        write_robot_bag(DATA / 'pi', out[storage, 'robot'], storage)
        out[storage, 'left'] = root / f'left_{storage}'
        write_robot_bag(DATA / 'pi', out[storage, 'left'], storage, ('/left_hand',))
    out['mcap', 'two'] = root / 'two_hands'
    write_robot_bag(DATA / 'pi', out['mcap', 'two'], 'mcap', ('/left_hand', '/right_hand'))
    return out


@pytest.mark.system
@pytest.mark.parametrize('storage', STORAGES)
def test_a_robot_bag_regresses(bags, storage, capsys):
    bag = bags[storage, 'robot']
    with BagReader(bag) as reader:
        assert {GRIPPER_TOPIC, '/tf'} <= set(reader.topics)
    proc = _cli('regress', bag)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f'namespace /hand (detected from {bag})' in proc.stdout
    assert 'index   ok' in proc.stdout and 'PASS' in proc.stdout
    # The hand's commands are still compared: a changed gain fails.
    code, out, err = _regress(capsys, bag, '--set', 'index:pi.ki=72.0')
    assert code == 1 and 'index: first divergence' in out, out + err


@pytest.mark.unit
@pytest.mark.parametrize('storage', STORAGES)
def test_a_robot_bag_identifies(bags, storage, capsys):
    assert identify.main([str(bags[storage, 'robot']), '--orders', '1-2']) == 0
    out = capsys.readouterr().out
    assert '(/hand/index/force, /hand/index/applied_voltage_squared)' in out
    assert 'recommended' in out


@pytest.mark.system
@pytest.mark.parametrize('storage', STORAGES)
def test_a_custom_type_decodes_from_the_bags_own_definition(bags, storage, tmp_path):
    # A fresh process: its Jazzy typestore has never seen acme_msgs.
    code = ('import sys\n'
            'from tcp_muscle_control.bag.storage import BagReader, typestore\n'
            f'assert {GRIPPER_TYPE!r} not in typestore().types\n'
            f'with BagReader(sys.argv[1]) as bag:\n'
            f'    msgs = [m for _, m in bag.decoded({{{GRIPPER_TOPIC!r}}})]\n'
            '    assert not bag.skipped, bag.skipped\n'
            'print(len(msgs), msgs[3].effort_n, msgs[3].grasped, msgs[3].mode,\n'
            '      msgs[3].header.frame_id)\n')
    proc = subprocess.run([sys.executable, '-c', code, str(bags[storage, 'robot'])],
                          cwd=str(REPO), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    count, effort, grasped, mode, frame = proc.stdout.split()
    with BagReader(DATA / 'pi') as source:
        assert int(count) == source.topics['/hand/index/force'].count
    assert (float(effort), grasped, mode, frame) == (1.5, 'True', 'hold', 'gripper')
    # A robot bag copies with its stored definitions (the other layout, too).
    other = 'sqlite3' if storage == 'mcap' else 'mcap'
    with BagReader(bags[storage, 'robot']) as bag, BagWriter(tmp_path / 'copy', other) as out:
        for name, info in bag.topics.items():
            out.add_topic(name, info.msgtype, info.offered_qos, info.msgdef)
        for item in bag.messages():
            out.write(item.topic, item.timestamp_ns, item.data)
    proc = subprocess.run([sys.executable, '-c', code, str(tmp_path / 'copy')],
                          cwd=str(REPO), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[1:] == [effort, grasped, mode, frame]


@pytest.mark.unit
def test_a_type_without_a_definition_is_skipped_with_one_line(tmp_path):
    bag = tmp_path / 'old'
    write_robot_bag(DATA / 'pi', bag, 'sqlite3')
    drop_definition(bag, GRIPPER_TYPE)
    with BagReader(bag) as reader:
        got = {item.topic for item, _ in reader.decoded()}
        lines = reader.skipped_lines()
    assert GRIPPER_TOPIC not in got and {'/tf', '/hand/index/force'} <= got
    assert lines == [f'skipped {GRIPPER_TOPIC} ({GRIPPER_TYPE}): cannot decode it: no '
                     'message definition stored for it']
    assert regress_bag(bag).ok
    assert identify.main([str(bag), '--orders', '1']) == 0


@pytest.mark.unit
def test_an_installed_definition_is_stored_with_its_topic(tmp_path, monkeypatch):
    share = tmp_path / 'prefix' / 'share' / 'acme_msgs' / 'msg'
    share.mkdir(parents=True)
    (share / 'GripperState.msg').write_text(GRIPPER_MSG + 'Finger[] fingers\n')
    (share / 'Finger.msg').write_text('string name\nfloat64 force_n\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    text = installed_definition(GRIPPER_TYPE)
    assert 'MSG: acme_msgs/msg/Finger' in text and 'MSG: std_msgs' not in text
    with pytest.raises(ValueError, match='acme_msgs/msg/Other'):
        installed_definition('acme_msgs/msg/Other')
    for storage in STORAGES:
        with BagWriter(tmp_path / storage, storage) as writer:
            writer.add_topic('/g', GRIPPER_TYPE, msgdef=text)
            types = writer.types()
            msg = types[GRIPPER_TYPE](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](sec=1, nanosec=2),
                    frame_id='g'),
                position_m=0.01, effort_n=2.0, grasped=True, mode='hold',
                fingers=[types['acme_msgs/msg/Finger'](name='index', force_n=0.05)])
            writer.write_message('/g', 10, msg, GRIPPER_TYPE)
        with BagReader(tmp_path / storage) as reader:
            ((_, back),) = list(reader.decoded())
        assert back.fingers[0].name == 'index' and back.fingers[0].force_n == 0.05


@pytest.mark.unit
@pytest.mark.parametrize('storage', STORAGES)
def test_a_namespaced_bag_regresses_with_namespace(bags, storage, capsys):
    bag = bags[storage, 'left']
    code, out, err = _regress(capsys, bag, '--namespace', '/left_hand')
    assert code == 0, out + err
    assert 'namespace /left_hand (--namespace)' in out and 'index   ok' in out
    detected = regress_bag(bag)
    assert detected.ok and f'namespace /left_hand (detected from {bag})' in detected.notes
    assert '/left_hand/index/force_controller:' in recorded_parameters(bag)
    # --set goes into the namespaced controller's section.
    code, out, err = _regress(capsys, bag, '--set', 'index:pi.ki=72.0')
    assert code == 1 and 'index: first divergence' in out, out + err
    code, out, err = _regress(capsys, bag, '--namespace', '/hand')
    assert code == 2
    assert "namespace '/hand'" in err and 'hands found: /left_hand' in err


@pytest.mark.unit
def test_a_bag_of_two_hands_needs_a_namespace(bags, capsys):
    bag = bags['mcap', 'two']
    with pytest.raises(NamespaceError, match='/left_hand, /right_hand'):
        regress_bag(bag)
    for hand in ('/left_hand', '/right_hand'):
        assert regress_bag(bag, namespace=hand).ok
    assert identify.main([str(bag), '--orders', '1']) == 2
    assert 'several hands' in capsys.readouterr().err
    assert identify.main([str(bag), '--orders', '1', '--namespace', 'right_hand']) == 0
    assert '/right_hand/index/force' in capsys.readouterr().out


@pytest.mark.unit
def test_a_hand_topic_recorded_without_qos_replays_with_the_apis(tmp_path):
    from tcp_muscle_control.bag.player import playback_qos
    from tcp_muscle_control.bag.topics import COMMAND, LATCHED_SETPOINT, SENSOR_DATA
    write_robot_bag(DATA / 'pi', tmp_path / 'left', 'mcap', ('/left_hand',))
    with BagReader(tmp_path / 'left') as bag:
        topics = bag.topics
    setpoint = topics['/left_hand/index/force_setpoint']
    # As recorded (the publisher's offered profile, latched).
    assert playback_qos(setpoint).durability == 'transient_local'
    bare = dataclasses.replace(setpoint, offered_qos=())
    assert playback_qos(bare, ['/left_hand']) == LATCHED_SETPOINT
    assert playback_qos(bare, ['/hand']) == COMMAND == playback_qos(bare)
    force = dataclasses.replace(topics['/left_hand/index/force'], offered_qos=())
    assert playback_qos(force, ['/right_hand', '/left_hand']) == SENSOR_DATA


BAG = str(DATA / 'pi')
# Each tool's arguments besides --namespace, so that only the namespace is wrong.
TOOLS = {'demo': (demo.main, []), 'record': (record.main, ['record']),
         'replay': (replay.main, ['replay', BAG]), 'regress': (regress.main, ['regress', BAG]),
         'regress --live': (regress.main, ['regress', BAG, '--live']),
         'identify': (identify.main, [BAG]), 'tune': (tune.main, []),
         'bench': (bench.main, ['pipeline'])}


@pytest.mark.unit
@pytest.mark.parametrize('bad', ['a b', '', 'hand/', '/2hand'])
@pytest.mark.parametrize('tool', sorted(TOOLS))
def test_an_invalid_namespace_exits_2_naming_it(tool, bad, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    main, args = TOOLS[tool]
    assert main(args + ['--namespace', bad]) == 2
    err = capsys.readouterr().err
    assert f'namespace {bad!r}' in err
    # Nothing was started or written before the check.
    assert os.listdir(tmp_path) == []
