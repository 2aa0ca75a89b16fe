"""
Numbers stay numbers: every YAML the package writes or ships, read by PyYAML and by rcl.

PyYAML (YAML 1.1) reads ``3e-06`` as a str, rcl's parser as a double. Each writer's output
(the helper itself with tiny and huge values, the calibration fragment, ``identify``'s and
``tune``'s fragments, parameter snapshots and ``regress``'s overlay, the benchmarks'
overlays) and every params file of ``config/`` are read by both, and every value must come
back with the same type and value; the other YAML files there (MoveIt's, RViz's) must type
every plain scalar under YAML 1.1 as rcl's rules type it. rcl's own parser is called through
ctypes (test/rcl_yaml.py).
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from rcl_yaml import rcl_params
import yaml

from tcp_muscle_control.bag.convert import snapshot_yaml
from tcp_muscle_control.bench.guardian import driver_command
from tcp_muscle_control.bench.pipeline import _common_args, default_cases, PipelineSettings
from tcp_muscle_control.control.laws import TABLE6
from tcp_muscle_control.control.model import MuscleModel, MuscleSimulator
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.identify import identify, IoData, model_fragment
from tcp_muscle_control.offline.tuning import fragment_lines
from tcp_muscle_control.params.calibration import fragment_text
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.yaml_text import dump, load, scalar
from tcp_muscle_control.tools.regress import overlay_params

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
TINY_AND_HUGE = [1.0000001e-307, 1e-300, 3e-06, 1.5e-07, -2.5e-12, 0.0,
                 1e16, 1e20, -3.4e38, 1.7976931348623157e308, math.inf, -math.inf, math.nan]
# Strings that one reader or the other would take for a number or a boolean.
NUMBER_LIKE = ['3e-06', '1e5', 'inf', 'nan', '0x10', 'yes', 'On', '360', '.inf', 'tsk']


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def read_alike(path):
    """
    Read ``path`` with PyYAML and with rcl; assert both give every value the same type.

    :return: ``{node: {name: value}}`` as rcl read it.
    """
    with open(path, encoding='utf-8') as stream:
        tree = yaml.safe_load(stream)
    pyyaml = {}
    for section, params in ParamFile._sections(tree, path):
        pyyaml.setdefault(section.lstrip('/'), {}).update(params)
    rcl = rcl_params(path)
    assert {n.lstrip('/') for n in rcl} == set(pyyaml), path
    for node, values in rcl.items():
        mine = pyyaml[node.lstrip('/')]
        assert set(mine) == set(values), (path, node)
        for name, value in values.items():
            assert _same(mine[name], value), (path, node, name, mine[name], value)
    return rcl


def _write(path, text):
    path.write_text(text, encoding='utf-8')
    return path


def _pyyaml_sees_a_string_in_the_old_format():
    return isinstance(yaml.safe_load(f'x: {3e-06!r}')['x'], str)


def test_tiny_and_huge_values_read_back_alike_from_the_helper(tmp_path):
    assert _pyyaml_sees_a_string_in_the_old_format()  # the problem this module solves
    values = {f'f{i}': v for i, v in enumerate(TINY_AND_HUGE)}
    values.update({f's{i}': v for i, v in enumerate(NUMBER_LIKE)})
    values.update(i0=0, i1=-7, i2=2 ** 62, b0=True, b1=False, npf=np.float64(4e-9),
                  npi=np.int64(12), floats=[1e-9, 2.0, 3e300], ints=[1, 2], names=['a', '1e3'])
    tree = {'/**/x': {'ros__parameters': values}}
    rcl = read_alike(_write(tmp_path / 'tree.yaml', dump(tree)))['/**/x']
    for i, v in enumerate(TINY_AND_HUGE):
        assert _same(rcl[f'f{i}'], v)
    assert rcl['s0'] == '3e-06' and rcl['npf'] == 4e-9 and rcl['i2'] == 2 ** 62
    # Below the normal range rcl's strtod reports a range error: refused, not written.
    with pytest.raises(ValueError, match='subnormal'):
        dump({'x': 5e-324})
    # One value per line, at full precision and at 6 and 10 significant digits.
    for digits in (None, 6, 10):
        lines = ['/**/x:', '  ros__parameters:'] + [
            f'    f{i}: {scalar(v, digits)}' for i, v in enumerate(TINY_AND_HUGE)]
        rcl = read_alike(_write(tmp_path / f'lines_{digits}.yaml', '\n'.join(lines) + '\n'))
        assert all(isinstance(v, float) for v in rcl['/**/x'].values())
    assert rcl['/**/x'][f'f{TINY_AND_HUGE.index(3e-06)}'] == 3e-06


def test_the_package_reads_numbers_as_rcl_does(tmp_path):
    # A hand-written file in rcl's spelling: the tools get the types the nodes get.
    path = _write(tmp_path / 'hand_written.yaml',
                  '/**/x:\n  ros__parameters:\n    a: 3e-06\n    b: 1e5\n    c: tsk\n'
                  "    d: '3e-06'\n    e: 7\n")
    assert ParamFile(path).node_params('/hand/x') == rcl_params(path)['/**/x']
    assert load('a: 1.5E+3') == {'a': 1500.0}


def _same_tree(a, b):
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_tree(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_tree(x, y) for x, y in zip(a, b))
    return _same(a, b)


SHIPPED = sorted([*(REPO / 'config').rglob('*.yaml'), *(REPO / 'config').rglob('*.rviz')])


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_every_shipped_yaml_file_reads_back_alike(path):
    text = path.read_text(encoding='utf-8')
    if 'ros__parameters' in text:
        assert read_alike(path)
    else:
        # Not a params file (MoveIt's, RViz's): every plain scalar typed by YAML 1.1 as
        # rcl's rules type it.
        assert _same_tree(yaml.safe_load(text), load(text)), path


def test_the_calibration_fragment(tmp_path):
    cells = {f: (8388607.0 - i, 3e-06 * 10 ** -i) for i, f in enumerate(FINGERS)}
    text = fragment_text('/hand/load_cell_driver', cells)
    rcl = read_alike(_write(tmp_path / 'calibration.yaml', text))['/hand/load_cell_driver']
    assert rcl['little.scale_n_per_count'] == cells['little'][1] < 1e-9
    assert rcl['thumb.offset_counts'] == 8388607.0


def test_identify_and_tune_fragments(tmp_path):
    # Commands in the millions of V^2 make a model with tiny input gains.
    model = MuscleModel.table2()
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(0.0, 30.0, 40), 15)
    sim = MuscleSimulator(model, 0.0, 0.0, rng)
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = sim.output(uk)[1]
        sim.step(uk)
    result = identify(IoData(u * 1e6, y, 0.2, 'scaled'), orders=[1])
    rcl = read_alike(_write(tmp_path / 'model.yaml', model_fragment(result, 'index')))
    b_d = rcl['/**/index/identified_model']['b_d']
    assert all(isinstance(b, float) for b in b_d) and 0.0 < abs(b_d[0]) < 1e-5
    params = dataclasses.replace(TABLE6[1], kp=1.5e-07, ki=3.0e20)
    lines = fragment_lines('index', params, 'clamp', 2e-05)
    rcl = read_alike(_write(tmp_path / 'tuned.yaml', '\n'.join(lines) + '\n'))
    values = rcl['/**/index/force_controller']
    assert values['tsk.kp'] == 1.5e-07 and values['tsk.ki'] == 3e20
    assert values['tracking_time_s'] == 2e-05


def test_parameter_dumps_and_overlays(tmp_path):
    values = {'tsk.kp': 3e-06, 'tsk.ki': 1e20, 'finger': 'index', 'controller': 'tsk',
              'sample_period_s': 0.2, 'extra': [1e-9, 2.0], 'label': '1e5'}
    read_alike(_write(tmp_path / 'snapshot.yaml',
                      snapshot_yaml({'/hand/index/force_controller': values})))
    # regress --set over the hand's file, and over a snapshot (the recorded parameters).
    out = overlay_params(str(CONFIG), None, {'index': {'tsk.kp': 3e-06, 'pi.ki': 1e-30}},
                         tmp_path, '/hand')
    rcl = read_alike(out)
    assert rcl['/hand/index/force_controller']['tsk.kp'] == 3e-06
    # The benchmarks' overlays: the pipeline's cases and the guardian's driver overlay.
    settings = PipelineSettings(config=str(CONFIG), log_dir=str(tmp_path))
    for n, case in enumerate(default_cases(smoke=True)):
        overlay = tmp_path / f'case_{n}.yaml'
        _common_args(case, settings, 'bus_1e5', overlay)
        assert read_alike(overlay)
    command = driver_command('dac', '1e5', tmp_path)
    (bus,) = read_alike(command[-1]).values()
    assert bus['sim_bus'] == '1e5'
