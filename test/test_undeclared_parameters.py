"""
A params file or ``-p`` that names no declared parameter: reported, or fatal when strict.

The issue's case: ``config/hbs2_hand.yaml`` and a second file that says, for
``/**/index/force_controller``, ``tsk.kpp: 300.0`` and ``controler: pi``. Pure checks of the
name sets and of every tool's output; in-process controllers on a context given the files
(and ``-p``); the ``force_controller`` and ``hand`` executables, WARN and strict exit 2.
"""

import importlib
import logging
from pathlib import Path
import pkgutil
import subprocess
import sys
import time
import uuid

import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
import yaml

from tcp_muscle_control import params as params_package
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.live_tuning import params_from_values
from tcp_muscle_control.params.calibration import fragment_text
from tcp_muscle_control.params.controller import (CONTROLLER_PARAMS, load_finger_config,
                                                  write_finger_fragment)
from tcp_muscle_control.params.declared import (check_section, hand_nodes, node_tables,
                                                own_names, package_names, section_reports,
                                                undeclared)
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import ParameterError, ParamSpec, STRICT_PARAM
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.tools.tune_live import live_fragment

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
#: The law the shipped file gives every finger (a misspelt name leaves it so).
SHIPPED_LAW = load_finger_config(CONFIG, 'index').kind
TUNED = sorted((REPO / 'config' / 'tuned').glob('*.yaml'))
INDEX = '/hand/index/force_controller'
TYPOS = {'/**/index/force_controller': {
    'ros__parameters': {'tsk.kpp': 300.0, 'controler': 'pi'}}}
# Two sections that name no node: a finger misspelled, a driver misspelled.
MISNAMED = {'/**/indx/force_controller': {'ros__parameters': {'tsk': {'kp': 300.0}}},
            '/hand/load_cel_driver': {'ros__parameters': {'rate_sps': 10}}}
# Names other nodes of the package declare, for every node: not typos.
OTHERS = {'/**': {'ros__parameters': {'sim_bus': 'x_bus', 'frame_prefix': 'left_',
                                      'index': {'offset_counts': 12.0}, 'seed': 3,
                                      'supply_v': 12.0}}}


def write(path, doc):
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return str(path)


def names_of(found):
    return sorted(item.name for item in found)


@pytest.mark.unit
def test_the_two_typos_are_found_with_their_nearest_names():
    given = {'tsk.kpp': 300.0, 'controler': 'pi', 'tsk.kp': 360.0, 'sim_bus': 'b',
             'backend': 'sim', 'use_sim_time': False, STRICT_PARAM.name: True}
    found = undeclared(given, own_names(CONTROLLER_PARAMS), INDEX)
    assert names_of(found) == ['controler', 'tsk.kpp']
    by_name = {item.name: item for item in found}
    assert by_name['tsk.kpp'].nearest[0] == 'tsk.kp'
    assert by_name['controler'].nearest[0] == 'controller'
    text = by_name['tsk.kpp'].message()
    assert INDEX in text and "'tsk.kpp'" in text and 'nearest declared: tsk.kp' in text


@pytest.mark.unit
def test_the_package_names_are_every_table_of_every_node():
    tables = node_tables()
    assert set(tables) == {'force_controller', 'dac_driver', 'pwm_driver', 'load_cell_driver',
                           'muscle_sim'}
    every = package_names()
    for specs in tables.values():
        assert {s.name for s in specs} <= every
    # Names of one node only, from its per-finger table, and rclpy's own.
    assert {'little.scale_n_per_count', 'i2c_address', 'ring.pole_factor', 'tsk.ki',
            'use_sim_time', STRICT_PARAM.name} <= every
    assert 'tsk.kpp' not in every and 'controler' not in every


@pytest.mark.unit
def test_every_table_of_the_params_package_is_in_the_package_names():
    # A new node's table left out of node_tables() would make its names typos elsewhere.
    every = package_names()
    for info in pkgutil.iter_modules(params_package.__path__):
        module = importlib.import_module(f'{params_package.__name__}.{info.name}')
        for attr, value in vars(module).items():
            if not (isinstance(value, tuple) and value
                    and all(isinstance(s, ParamSpec) for s in value)):
                continue
            for spec in value:
                per_finger = all(f'{f}.{spec.name}' in every for f in FINGERS)
                assert spec.name in every or per_finger, f'{info.name}.{attr}: {spec.name}'


@pytest.mark.unit
@pytest.mark.parametrize('namespace', ['/hand', '/left_hand', '/robot/right_hand'])
def test_every_node_is_quiet_on_the_shipped_files(namespace):
    pfile = ParamFile([CONFIG, *TUNED])
    nodes = {f'{namespace}/{f}/force_controller': CONTROLLER_PARAMS for f in FINGERS}
    nodes.update({f'{namespace}/{n}': specs for n, specs in node_tables().items()
                  if n != 'force_controller'})
    for node, specs in nodes.items():
        assert check_section(pfile, node, specs, strict=True) == [], node


@pytest.mark.unit
def test_sections_that_name_no_node_are_told_from_nodes_not_started(tmp_path):
    doc = dict(MISNAMED, **{'/left_hand/load_cell_driver': {'ros__parameters': {'seed': 1}},
                            '/**/index/identified_model': {'ros__parameters': {'order': 1}}})
    pfile = ParamFile([CONFIG, write(tmp_path / 'sections.yaml', doc)])
    no_thumb = [n for n in hand_nodes('/hand') if '/thumb/' not in n and 'pwm' not in n]
    unmatched, idle = section_reports(pfile, '/hand', no_thumb)
    assert len(unmatched) == 2, unmatched
    indx, cel = unmatched
    assert "'/**/indx/force_controller'" in indx
    assert 'nearest node names: /hand/index/force_controller' in indx
    assert "'/hand/load_cel_driver'" in cel and 'nearest node names: /hand/load_cell_driver' in cel
    # Left out (the thumb, the PWM driver) or another hand's: no error.
    assert len(idle) == 4 and "'/**/thumb/force_controller'" in idle[0], idle
    assert "'/**/pwm_driver'" in idle[1]
    # identify's model, given after the hand's file, is for the tools.
    assert any("'/**/index/identified_model'" in t and 'read by the tools' in t for t in idle)
    assert any("'/left_hand/load_cell_driver'" in t and 'another namespace' in t for t in idle)
    # The shipped files name nodes only, in any namespace.
    every = hand_nodes('/robot/left_hand')
    assert section_reports(ParamFile([CONFIG, *TUNED]), '/robot/left_hand', every) == ([], [])


@pytest.mark.unit
def test_a_tool_reading_the_file_warns_and_strict_refuses(tmp_path, caplog):
    typos = write(tmp_path / 'typos.yaml', TYPOS)
    pfile = ParamFile([CONFIG, typos])
    with caplog.at_level(logging.WARNING, logger='tcp_muscle_control.params.declared'):
        cfg = load_finger_config(pfile, 'index')
    # The misspelt 'controler: pi' has no effect: the law stays the shipped one.
    assert cfg.kind == SHIPPED_LAW != 'pi'
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2 and all(typos in w for w in warned)
    assert any("'controler'" in w and 'nearest declared: controller' in w for w in warned)
    # The other fingers' controllers are not given the names.
    caplog.clear()
    load_finger_config(pfile, 'thumb', strict=True)
    assert not caplog.records
    with pytest.raises(ConfigError) as info:
        load_finger_config(pfile, 'index', strict=True)
    assert "'tsk.kpp'" in str(info.value) and INDEX in str(info.value)


@pytest.mark.unit
def test_the_calibration_fragment_reads_back_strictly():
    node = '/left_hand/load_cell_driver'
    text = fragment_text(node, {f: (100.0 + i, 3.45e-6) for i, f in enumerate(FINGERS)})
    assert check_section(ParamFile.from_text(text, 'calibration.yaml'), node,
                         node_tables()['load_cell_driver'], strict=True) == []
    # A cell the driver has no parameters for is refused, not written.
    with pytest.raises(ConfigError) as info:
        fragment_text(node, {'pinky': (1.0, 3.45e-6)})
    assert "'pinky.offset_counts'" in str(info.value)


@pytest.mark.unit
def test_tuned_fragments_are_read_back_strictly_before_they_are_written(tmp_path):
    for path in TUNED:
        load_finger_config(path, path.stem, strict=True)
    values = load_finger_config(TUNED[0], TUNED[0].stem).values
    params, anti_windup, tt = params_from_values(values)
    text = live_fragment('index', 'start.yaml', params, anti_windup, tt, 2e-5, 1e-5, 7,
                         {'start set': [], 'this set': []}, 'tune --live --finger index')
    out = tmp_path / 'index.yaml'
    cfg = write_finger_fragment(out, text, 'index')
    assert out.read_text() == text and cfg.tsk == params
    bad = tmp_path / 'bad.yaml'
    with pytest.raises(ConfigError) as info:
        write_finger_fragment(bad, text.replace('      kp:', '      kpp:'), 'index')
    assert "'tsk.kpp'" in str(info.value) and not bad.exists()


@pytest.fixture
def context_with_args(domain_id):
    """Return ``start(*ros_args)``: a fresh Context initialised with those arguments."""
    contexts = []

    def start(*ros_args):
        context = Context()
        rclpy.init(args=['test', '--ros-args', *map(str, ros_args)], context=context,
                   domain_id=domain_id)
        contexts.append(context)
        return context
    yield start
    for context in contexts:
        rclpy.try_shutdown(context=context)


def _controller(context, finger='index', hand=None):
    """A controller of ``finger`` in ``/hand`` (or in ``hand``, a namespace of its own)."""
    from tcp_muscle_control.nodes.force_controller import ForceControllerNode
    if hand is None:
        return ForceControllerNode(finger=finger, context=context)
    return ForceControllerNode(finger=finger, context=context, namespace=f'{hand}/{finger}')


@pytest.mark.dds
def test_a_controller_reports_the_files_typos_and_runs_the_files_gains(context_with_args,
                                                                       tmp_path):
    typos = write(tmp_path / 'typos.yaml', TYPOS)
    others = write(tmp_path / 'others.yaml', OTHERS)
    context = context_with_args('--params-file', CONFIG, '--params-file', others,
                                '--params-file', typos, '-p', 'tsk.kii:=80.0')
    # In a hand no other test has used: rclpy's lifecycle state machine keeps a destroyed
    # node's rcl node until the garbage collector frees it, and finalised after this one was
    # made, an earlier node of the same name would take this one's /rosout publisher (rcl
    # keys them by node name).
    hand = f'/hand_{uuid.uuid4().hex[:8]}'
    index = _controller(context, hand=hand)
    middle = _controller(context, 'middle', hand=hand)
    try:
        assert names_of(index.parameters.undeclared) == ['controler', 'tsk.kii', 'tsk.kpp']
        assert index.loop.config.kind == SHIPPED_LAW and index.loop.config.tsk.kp == 360.0
        # -p applies to every node; the /** names of other nodes are quiet everywhere.
        assert names_of(middle.parameters.undeclared) == ['tsk.kii']
        assert index.get_parameter(STRICT_PARAM.name).value is False
        # The probe of the same name left the node's own rosout publisher in place.
        observer = Node('rosout_observer', context=context)
        heard = []
        observer.create_subscription(Log, '/rosout', lambda m: heard.append(m), 50)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(observer)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not any(
                m.name == index.get_logger().name and m.msg == 'after the probe'
                for m in heard):
            index.get_logger().info('after the probe')
            executor.spin_once(timeout_sec=0.1)
        assert any(m.msg == 'after the probe' for m in heard)
        executor.shutdown()
        observer.destroy_node()
    finally:
        index.destroy_node()
        middle.destroy_node()


@pytest.mark.dds
def test_strict_parameters_refuses_the_controller(context_with_args, tmp_path):
    typos = write(tmp_path / 'typos.yaml', TYPOS)
    context = context_with_args('--params-file', CONFIG, '--params-file', typos, '-p',
                                'strict_parameters:=true')
    with pytest.raises(ParameterError) as info:
        _controller(context)
    assert "'tsk.kpp'" in str(info.value) and "'controler'" in str(info.value)
    assert 'strict_parameters is true' in str(info.value)
    # The same file with strict mode on: a finger it gives no typo starts.
    _controller(context, 'thumb').destroy_node()


@pytest.mark.dds
def test_the_tools_fragments_start_their_nodes_in_strict_mode(context_with_args, tmp_path,
                                                              bus):
    from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
    calibration = tmp_path / 'calibration.yaml'
    calibration.write_text(fragment_text('/hand/load_cell_driver', {
        f: (1000.0 + i, 3.0e-6 + i * 1e-8) for i, f in enumerate(FINGERS)}), encoding='utf-8')
    context = context_with_args('--params-file', CONFIG, *[
        arg for path in TUNED for arg in ('--params-file', path)], '--params-file', calibration,
        '-p', 'strict_parameters:=true', '-p', f'sim_bus:={bus.name}')
    driver = LoadCellDriver(context=context)
    index = _controller(context)
    try:
        assert driver.parameters.undeclared == [] and index.parameters.undeclared == []
        assert driver.get_parameter(STRICT_PARAM.name).value is True
        assert driver.cells['ring'].calibration.offset_counts == 1003.0
        tuned = load_finger_config(REPO / 'config' / 'tuned' / 'index.yaml', 'index')
        assert index.loop.config.tsk == tuned.tsk
    finally:
        index.destroy_node()
        driver.destroy_node()


@pytest.mark.dds
def test_an_empty_list_cannot_be_listed_a_warning_or_in_strict_mode_a_refusal(
        context_with_args, tmp_path):
    empty = write(tmp_path / 'empty.yaml', {'/**': {'ros__parameters': {'extra_gains': []}}})
    context = context_with_args('--params-file', CONFIG, '--params-file', empty)
    node = _controller(context)
    try:
        assert node.parameters.undeclared == [] and node.loop.config.kind == SHIPPED_LAW
    finally:
        node.destroy_node()
    strict = context_with_args('--params-file', CONFIG, '--params-file', empty, '-p',
                               'strict_parameters:=true')
    with pytest.raises(ParameterError) as info:
        _controller(strict)
    assert 'cannot be listed' in str(info.value) and 'empty list' in str(info.value)


def _wait_output(processes, proc, words, timeout_s=60.0):
    """Wait until the process's output holds every one of ``words``; return the output."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = processes.output(proc)
        if all(w in text for w in words) or proc.poll() is not None:
            return text
        if time.monotonic() > deadline:
            return text
        time.sleep(0.1)


def _warnings(text):
    return [line for line in text.splitlines()
            if 'is declared by no node of tcp_muscle_control' in line]


@pytest.mark.system
def test_force_controller_executable_warns_and_strict_exits_2(processes, tmp_path):
    typos = write(tmp_path / 'typos.yaml', TYPOS)
    args = ('-r', '__ns:=/hand/index', '--params-file', CONFIG, '--params-file', typos)
    strict = processes.start('tcp_muscle_control.nodes.force_controller', *args, '-p',
                             'strict_parameters:=true', name='fc_strict')
    proc = processes.start('tcp_muscle_control.nodes.force_controller', *args, name='fc')
    assert strict.wait(60.0) == 2, processes.output(strict)
    refused = processes.output(strict)
    assert 'FATAL' in refused and "'tsk.kpp'" in refused and "'controler'" in refused
    # Its start-up line names the law it built, whichever the shipped file gives.
    text = _wait_output(processes, proc, ['index: controller '])
    assert 'index: controller ' in text and proc.poll() is None, text
    lines = _warnings(text)
    assert len(lines) == 2 and all('WARN' in line and INDEX in line for line in lines), text
    assert any("'tsk.kpp'" in line and 'nearest declared: tsk.kp' in line for line in lines)
    assert processes.stop(proc) == 0


@pytest.fixture
def bus_name(domain_id):
    name = f'test_undecl_{domain_id}_{uuid.uuid4().hex[:8]}'
    yield name
    SimBus.unlink(name)


def _start_hand(processes, bus_name, name, *options, ros_args=()):
    log = open(processes.log_dir / f'{name}.log', 'w+b')
    cmd = [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--backend', 'sim',
           '--sim-bus', bus_name, '--params-file', str(CONFIG), *options, '--ros-args',
           *map(str, ros_args)]
    proc = subprocess.Popen(cmd, env=processes.env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO))
    proc.log = log
    proc.name = name
    processes.procs.append(proc)
    return proc


def _strict_and_lenient(processes, bus_name, files, *options):
    """
    Start the hand with ``files`` strictly and not; return (refusal, hand, its start-up).

    The strict one must exit 2 saying it refuses; the other must come up.
    """
    strict = _start_hand(processes, bus_name + 's', 'hand_strict', '--strict-parameters',
                         *options, ros_args=files)
    proc = _start_hand(processes, bus_name, 'hand', *options, ros_args=files)
    try:
        assert strict.wait(60.0) == 2, processes.output(strict)
    finally:
        SimBus.unlink(bus_name + 's')
    refused = processes.output(strict)
    assert 'refusing to start' in refused, refused
    text = _wait_output(processes, proc, ['hand up in /hand'])
    assert 'hand up in /hand' in text, text
    return refused, proc, text


@pytest.mark.system
def test_hand_warns_once_per_typo_and_strict_exits_2(processes, tmp_path, bus_name):
    typos = write(tmp_path / 'typos.yaml', TYPOS)
    others = write(tmp_path / 'others.yaml', OTHERS)
    files = ('--params-file', others, '--params-file', typos)
    refused, proc, text = _strict_and_lenient(processes, bus_name, files)
    assert "'tsk.kpp'" in refused, refused
    # Eight nodes, one /** section of other nodes' names: only index's two typos.
    lines = _warnings(text)
    assert len(lines) == 2 and all(INDEX in line for line in lines), text
    assert processes.stop(proc) == 0


def _section_warnings(text):
    return [line for line in text.splitlines() if 'matches none of the nodes' in line]


@pytest.mark.system
def test_hand_names_each_section_of_no_node_once_and_strict_exits_2(
        processes, tmp_path, bus_name):
    files = ('--params-file', write(tmp_path / 'sections.yaml', MISNAMED))
    # The thumb left out: its section of the hand config is not an error.
    refused, proc, text = _strict_and_lenient(processes, bus_name, files, '--fingers',
                                              *[f for f in FINGERS if f != 'thumb'])
    assert "'/hand/load_cel_driver'" in refused, refused
    assert "'/**/indx/force_controller'" in refused
    lines = _section_warnings(text)
    assert len(lines) == 2 and all('WARN' in line for line in lines), text
    assert any("'/**/indx/force_controller'" in line
               and 'nearest node names: /hand/index/force_controller' in line for line in lines)
    assert any("'/hand/load_cel_driver'" in line
               and 'nearest node names: /hand/load_cell_driver' in line for line in lines)
    # Within the start-up, before the hand says it is up.
    assert text.index(lines[-1]) < text.index('hand up in /hand')
    (thumb,) = [line for line in text.splitlines() if "'/**/thumb/force_controller'" in line]
    assert 'INFO' in thumb and 'does not start' in thumb
    assert processes.stop(proc) == 0
