"""
The dac_driver executable's first stage: the parameters without ROS, the chip at 0 V first.

The command-line reader is checked against rcl itself (a node built in a Context initialised
with the same arguments), the first stage in a child process that has not imported rclpy,
and the hand-over of the open chip to the node in this process. The executable as a whole
(its first word before rclpy is imported, then the node as usual) is in test_dac_driver.py.
"""

import json
import subprocess
import sys

import pytest

from conftest import CONFIG, REPO
from tcp_muscle_control.backends import dac as dac_backend
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.nodes.dac_driver_entry import first_values
from tcp_muscle_control.params.rcl_args import node_parameters, RclArgs, UnsupportedArgs


def _params_file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.unit
def test_files_and_p_merge_in_command_line_order(tmp_path):
    first = _params_file(tmp_path, 'a.yaml', '/**:\n  ros__parameters:\n    x: 1\n    y: a\n'
                         '/hand/dac_driver:\n  ros__parameters:\n    y: own\n')
    second = _params_file(tmp_path, 'b.yaml', '/hand/dac_driver:\n  ros__parameters:\n'
                          '    z: 3e-06\n/**:\n  ros__parameters:\n    x: 2\n')
    _, fqn, given = node_parameters(
        ['prog', '--ros-args', '--params-file', first, '-p', 'x:=5', '--params-file', second,
         '--log-level', 'warn'], 'dac_driver', '/hand')
    assert fqn == '/hand/dac_driver'
    # /** kept its first place (before the node's own section); the second file updated it.
    assert given == {'x': 2, 'y': 'own', 'z': 3e-06}
    _, _, given = node_parameters(['prog', '--ros-args', '--params-file', first, '-p', 'x:=5'],
                                  'dac_driver', '/hand')
    assert given['x'] == 5


@pytest.mark.unit
def test_name_and_namespace_remaps():
    args = RclArgs(['p', '--ros-args', '-r', 'other:__ns:=/no', '-r', 'dac_driver:__ns:=/left',
                    '-r', '__ns:=/later', '-r', 'chatter:=talk', '--', 'own'])
    assert args.node_name('dac_driver', '/hand') == ('/left', 'dac_driver')
    args = RclArgs(['p', '--ros-args', '--remap', '__node:=dac2', '-r', '__ns:=/a/b'])
    assert args.node_name('dac_driver', '/hand') == ('/a/b', 'dac2')
    assert RclArgs(['p', 'no', 'ros', 'args']).node_name('dac_driver', '/hand') == (
        '/hand', 'dac_driver')


@pytest.mark.unit
@pytest.mark.parametrize('argv', [
    ['--ros-args', '--unknown-option', 'x'],
    ['--ros-args', '-p', 'node:name:=1'],
    ['--ros-args', '-p', 'no_value'],
    ['--ros-args', '-p', 'empty:='],
    ['--ros-args', '-r', '__ns:=relative'],
    ['--ros-args', '--params-file'],
])
def test_what_it_does_not_follow_is_refused_not_guessed(argv):
    with pytest.raises(UnsupportedArgs):
        node_parameters(['prog'] + argv, 'dac_driver', '/hand')


@pytest.mark.unit
def test_no_first_word_where_the_node_would_write_none(tmp_path):
    base = ['prog', '--ros-args', '--params-file', str(CONFIG)]
    assert first_values(base)[1]['sim_bus'] == 'tcp_muscle_sim'
    assert first_values(base + ['-r', '__ns:=/left_hand'])[1]['sim_bus'] == (
        'tcp_muscle_sim_left_hand')
    for extra, why in ((['-p', 'autostart:=false'], 'autostart'),
                       (['-p', 'backend:=usb'], 'backend'),
                       (['-p', 'strict_parameters:=true', '-p', 'no_such:=1'], 'strict'),
                       (['--enclave'], 'enclave')):
        _, values, reason = first_values(base + extra)
        assert values is None and why in reason


ARGVS = [
    ['--params-file', str(CONFIG)],
    ['--params-file', str(CONFIG), '-r', '__ns:=/left_hand', '-p', 'sim_bus:=elsewhere'],
    ['-p', 'index.channel:=7', '-p', 'little.channel:=1', '--params-file', str(CONFIG),
     '-r', 'dac_driver:__ns:=/robot/hand', '-p', 'command_timeout_s:=3'],
    ['--params-file', str(CONFIG), '--params-file', str(REPO / 'config' / 'paper_table6.yaml'),
     '-p', "sim_bus:=''", '-r', '__node:=dac_b'],
]


@pytest.mark.dds
@pytest.mark.parametrize('ros_args', ARGVS, ids=['file', 'ns_p', 'p_first_node_ns', 'node'])
def test_the_values_are_those_rcl_gives_the_node(domain_id, ros_args):
    _check_against_rcl(domain_id, ros_args)


@pytest.mark.dds
def test_launch_ros_command_line_reads_as_rcl_reads_it(domain_id, tmp_path):
    # What launch_ros gave dac_driver (from its /proc/<pid>/cmdline) for hand.launch.py
    # included under PushRosNamespace('robot1'): the name and namespace remaps, the hand
    # config, then the file launch_ros writes for the launch file's dict, under the full name.
    written = _params_file(tmp_path, 'launch_params_x1y2z3w4',
                           '/robot1/hand/dac_driver:\n  ros__parameters:\n    autostart: true\n'
                           '    backend: sim\n    sim_bus: bus_l\n    strict_parameters: false\n')
    fqn, values = _check_against_rcl(domain_id, [
        '-r', '__node:=dac_driver', '-r', '__ns:=/robot1/hand', '--params-file', str(CONFIG),
        '--params-file', written])
    assert fqn == '/robot1/hand/dac_driver' and values['sim_bus'] == 'bus_l'


def _check_against_rcl(domain_id, ros_args):
    """Assert the first stage reads ``ros_args`` as rcl does; return ``(fqn, values)``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from tcp_muscle_control.nodes.common import resolve_sim_bus, sim_bus_default
    from tcp_muscle_control.nodes.parameters import start_up_values
    from tcp_muscle_control.params.dac import all_specs
    argv = ['dac_driver', '--ros-args'] + ros_args
    fqn, values, why = first_values(argv)
    assert values is not None, why
    context = Context()
    rclpy.init(args=argv, context=context, domain_id=domain_id)
    try:
        node = Node('dac_driver', namespace='/hand', context=context,
                    start_parameter_services=False, enable_rosout=False)
        expected = resolve_sim_bus(node, start_up_values(node, all_specs(),
                                                         sim_bus_default(node)))
        assert fqn == node.get_fully_qualified_name()
        assert values == expected
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return fqn, values


# Stage 1 alone in a fresh interpreter: the words are on the bus before rclpy is imported.
_STAGE_ONE = '''
import json, sys
from tcp_muscle_control.nodes.dac_driver_entry import first_word
from tcp_muscle_control.sim.sim_bus import SimBus
values = first_word(sys.argv)
bus = SimBus(values['sim_bus'])
print(json.dumps({'rclpy': 'rclpy' in sys.modules, 'volts': bus.dac_voltages(),
                  'writes': [bus.dac_writes(c) for c in range(8)]}))
'''


@pytest.mark.system
def test_stage_one_zeroes_the_chip_without_rclpy(tmp_path, bus):
    for channel in range(CHANNELS):
        bus.set_dac_voltage(channel, 1.0)
    before = [bus.dac_writes(c) for c in range(CHANNELS)]
    result = subprocess.run(
        [sys.executable, '-c', _STAGE_ONE, '--ros-args', '--params-file', str(CONFIG), '-p',
         f'sim_bus:={bus.name}'], capture_output=True, text=True, timeout=60, cwd=str(REPO))
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout)
    assert seen['rclpy'] is False
    assert seen['volts'] == [0.0] * CHANNELS
    assert all(w > b for w, b in zip(seen['writes'], before))
    assert 'all 8 channels at code 0 before rclpy' in result.stderr


@pytest.mark.unit
def test_the_node_takes_the_held_chip_and_only_for_its_values(bus):
    values = first_values(['p', '--ros-args', '--params-file', str(CONFIG), '-p',
                           f'sim_bus:={bus.name}'])[1]
    opened = dac_backend.open_backend(values)
    dac_backend.hold(values, opened)
    assert dac_backend.take_backend(dict(values)) is opened
    # Taken once: the next configure opens its own.
    again = dac_backend.take_backend(values)
    assert again is not opened
    dac_backend.close_backend(again)
    dac_backend.hold(values, opened)
    other = dict(values, command_timeout_s=values['command_timeout_s'] + 1.0)
    fresh = dac_backend.take_backend(other)
    assert fresh is not opened
    dac_backend.close_backend(fresh)
