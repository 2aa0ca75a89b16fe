"""The package builds as a ROS package: ``colcon build`` and the installed tree `ros2` expects."""

import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from conftest import REPO

IGNORE = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', 'bench_out',
                                'demo_out', '__pycache__', '*.egg-info', '.pytest_cache')


def _console_scripts():
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return [elt.value.split('=')[0].strip() for elt in value.elts]
    raise AssertionError('setup.py declares no console_scripts')


@pytest.mark.system
def test_colcon_build_installs_a_ros_package(tmp_path):
    src = tmp_path / 'src' / 'tcp_muscle_control'
    shutil.copytree(REPO, src, ignore=IGNORE)
    colcon = Path(sys.executable).with_name('colcon')
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'))
    result = subprocess.run(
        [str(colcon), '--log-base', 'log', 'build', '--base-paths', 'src',
         '--build-base', 'build', '--install-base', 'install', '--event-handlers',
         'console_direct-'], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    prefix = tmp_path / 'install' / 'tcp_muscle_control'
    share = prefix / 'share' / 'tcp_muscle_control'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'tcp_muscle_control').is_file()
    assert (share / 'package.xml').is_file()
    assert sorted(p.name for p in (share / 'config').iterdir()) == sorted(
        p.name for p in [*(REPO / 'config').glob('*.yaml'), *(REPO / 'config').glob('*.xml'),
                         *(REPO / 'config').glob('*.rviz'), REPO / 'config' / 'moveit'])
    assert sorted(p.name for p in (share / 'config' / 'moveit').iterdir()) == sorted(
        p.name for p in (REPO / 'config' / 'moveit').iterdir())
    assert sorted(p.name for p in (share / 'launch').iterdir()) == sorted(
        p.name for p in (REPO / 'launch').glob('*.launch.py'))
    scripts = prefix / 'lib' / 'tcp_muscle_control'
    for name in _console_scripts():
        assert os.access(scripts / name, os.X_OK), f'{name} not installed in lib/'
    assert sorted(p.name for p in (share / 'urdf').iterdir()) == sorted(
        p.name for p in (REPO / 'urdf').iterdir())
    # A robot's description includes the macro by $(find), which the install resolves.
    robot = tmp_path / 'robot.urdf.xacro'
    robot.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                     '<xacro:include filename="$(find tcp_muscle_control)/urdf/'
                     'hbs2_hand_macro.urdf.xacro"/><link name="flange"/>'
                     '<xacro:hbs2_hand prefix="r_" parent="flange"><origin xyz="0 0 0"/>'
                     '</xacro:hbs2_hand></robot>')
    expanded = subprocess.run(
        [str(Path(sys.executable).with_name('xacro')), str(robot)], capture_output=True,
        text=True, timeout=60, env=dict(os.environ, AMENT_PREFIX_PATH=str(prefix)))
    assert expanded.returncode == 0, expanded.stderr
    assert '<link name="r_index_load_cell">' in expanded.stdout


@pytest.mark.unit
def test_package_xml_is_format3_ament_python():
    import xml.etree.ElementTree as ET
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'tcp_muscle_control'
    assert root.find('export').findtext('build_type') == 'ament_python'
    deps = {e.text for e in root if e.tag.endswith('depend')}
    for dep in ('rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'diagnostic_msgs',
                'std_srvs', 'python3-numpy', 'python3-scipy'):
        assert dep in deps
