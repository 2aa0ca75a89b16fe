"""
A robot install without the tools' optional packages still runs the nodes.

rosbags, cma, matplotlib and psutil are extras (setup.py ``extras_require``), not
``exec_depend`` s of package.xml. A child Python with those four made unimportable (a
``sys.meta_path`` finder that refuses them) imports every node module a robot runs, and each
tool that needs one of them exits with status 2 and a line naming the package to install.
"""

import json
import subprocess
import sys

import pytest

from conftest import REPO
from tcp_muscle_control.tools.extras import OPTIONAL

pytestmark = pytest.mark.system

BLOCKER = '''
import importlib.abc, sys

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ModuleNotFoundError(f'No module named {name!r}', name=name)
        return None

BLOCKED = set(sys.argv[1].split(','))
sys.meta_path.insert(0, Refuse())
'''

NODES = ['hand', 'load_cell_driver', 'dac_driver', 'pwm_driver', 'muscle_sim',
         'force_controller', 'zero_outputs']

IMPORT_NODES = BLOCKER + '''
import importlib, json
for name in sys.argv[2:]:
    importlib.import_module(name)
print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & BLOCKED)))
'''

RUN_TOOLS = BLOCKER + '''
import contextlib, io, json, runpy
out = {}
for spec in json.loads(sys.argv[2]):
    tool, args = spec[0], spec[1:]
    sys.argv = [tool] + args
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = runpy.run_module(f'tcp_muscle_control.tools.{tool}', run_name='__main__')
            code = None
        except SystemExit as exc:
            code = exc.code
    out[' '.join(spec)] = [code, err.getvalue()]
print(json.dumps(out))
'''


def _python(code, *args):
    return subprocess.run([sys.executable, '-c', code, *args], cwd=str(REPO),
                          capture_output=True, text=True, timeout=180)


def test_the_nodes_import_without_the_tools_packages():
    modules = [f'tcp_muscle_control.nodes.{n}' for n in NODES]
    done = _python(IMPORT_NODES, ','.join(OPTIONAL), *modules)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == []


def test_the_blocker_refuses_what_it_should():
    done = _python(BLOCKER + 'import rosbags\n', 'rosbags')
    assert done.returncode != 0 and 'rosbags' in done.stderr


def test_each_tool_names_the_package_it_needs(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    cases = {
        'rosbags': [['record', '-o', str(tmp_path / 'out')], ['replay', str(bag)],
                    ['regress', str(bag)], ['identify', str(bag), '--finger', 'index']],
        'cma': [['tune', '--finger', 'index', '--output-dir', str(tmp_path / 'tuned')]],
        'matplotlib': [['demo', '--out', str(tmp_path / 'demo')],
                       ['bench', 'quality', '--out', str(tmp_path / 'bench')]],
        'psutil': [['bench', 'pipeline', '--no-plots', '--out', str(tmp_path / 'bench')]],
        'mujoco': [['demo', '--plant', 'mujoco', '--out', str(tmp_path / 'demo')],
                   ['mujoco_pictures', str(bag), '--out', str(tmp_path / 'pictures')]],
    }
    for package, specs in cases.items():
        done = _python(RUN_TOOLS, package, json.dumps(specs))
        assert done.returncode == 0, done.stderr
        for spec, (code, err) in json.loads(done.stdout).items():
            tool = spec.split()[0]
            assert code == 2, (spec, code, err)
            assert err.startswith(f'{tool}: needs the Python package {package},'), (spec, err)
            assert f'pip install {OPTIONAL[package][1]}' in err, (spec, err)
            assert 'Traceback' not in err, (spec, err)
    # Nothing was started or written before the check.
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']


RUN_MUSCLE_SIM = BLOCKER + '''
from tcp_muscle_control.nodes import muscle_sim
raise SystemExit(muscle_sim.main(sys.argv[2:]))
'''


def test_the_mujoco_plant_without_mujoco_names_the_extra(ros_env):
    """muscle_sim's plant: mujoco refuses to start (status 2) with the line to install it."""
    done = subprocess.run(
        [sys.executable, '-c', RUN_MUSCLE_SIM, 'mujoco', '--ros-args', '-p', 'plant:=mujoco',
         '-p', 'sim_bus:=test_no_mujoco'], cwd=str(REPO), capture_output=True, text=True,
        timeout=120, env=ros_env)
    out = done.stdout + done.stderr
    assert done.returncode == 2, out
    assert "parameter 'plant': mujoco needs the Python package mujoco" in out, out
    assert f'pip install {OPTIONAL["mujoco"][1]}' in out, out
    assert "pip install '.[mujoco]'" in out, out
    assert 'Traceback' not in out, out
