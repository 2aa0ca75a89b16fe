"""
The description (urdf/): the real xacro expands it with any prefix, an independent parser
(urdf_parser_py) loads it as one tree, and its names and numbers are the hand's.
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest
from urdf_parser_py.urdf import URDF
import yaml

from conftest import CONFIG, REPO
from tcp_muscle_control.description.dimensions import package_path
from tcp_muscle_control.description.files import DIMENSIONS, expand, MACRO, TOP_LEVEL
from tcp_muscle_control.description.joints import from_dimensions
from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT, load_cell_frame


pytestmark = pytest.mark.unit

URDF_DIR = REPO / 'urdf'
XACRO = Path(sys.executable).with_name('xacro')
PREFIXES = ('', 'left_', 'right_hand_')


def _dims():
    return yaml.safe_load((URDF_DIR / DIMENSIONS).read_text())


def _xacro(path, *args):
    """Expand ``path`` with the real xacro executable and return the URDF text."""
    result = subprocess.run([str(XACRO), str(path), *args], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout


@pytest.fixture(scope='module', params=PREFIXES)
def robot(request):
    text = _xacro(URDF_DIR / TOP_LEVEL, f'prefix:={request.param}')
    return request.param, URDF.from_xml_string(text)


def _single_tree(robot):
    """Assert one root and every link reachable from it; return the root."""
    children = {j.child for j in robot.joints}
    roots = [link.name for link in robot.links if link.name not in children]
    assert len(roots) == 1, roots
    assert len(robot.links) == len(robot.joints) + 1
    assert len({j.child for j in robot.joints}) == len(robot.joints), 'a link with two parents'
    reached, todo = {roots[0]}, [roots[0]]
    while todo:
        parent = todo.pop()
        for joint in robot.joints:
            if joint.parent == parent:
                reached.add(joint.child)
                todo.append(joint.child)
    assert reached == {link.name for link in robot.links}
    return roots[0]


def test_expands_with_any_prefix_as_one_tree(robot):
    prefix, model = robot
    assert _single_tree(model) == f'{prefix}hand_mount'
    for item in [*model.links, *model.joints]:
        assert item.name.startswith(prefix), item.name
    for material in model.materials:
        assert material.name.startswith(prefix), material.name


def test_the_load_cell_frames_are_links(robot):
    prefix, model = robot
    links = {link.name for link in model.links}
    for finger in FINGERS:
        assert load_cell_frame(prefix, finger) in links
        joint = model.joint_map[f'{prefix}{finger}_load_cell_joint']
        assert (joint.type, joint.parent) == ('fixed', f'{prefix}palm')


def test_the_grip_joint_and_its_limits(robot):
    prefix, model = robot
    grip = model.joint_map[f'{prefix}{GRIP_JOINT}']
    assert grip.mimic is None
    assert (grip.limit.lower, grip.limit.upper) == (0.0, 1.0)
    # Its effort is the five fingers' summed force: five times the largest setpoint.
    params = yaml.safe_load(CONFIG.read_text())
    max_force_n = next(v['ros__parameters']['max_force_n'] for k, v in params.items()
                       if 'force_controller' in k)
    assert grip.limit.effort == pytest.approx(len(FINGERS) * max_force_n)
    actuated = [j.name for j in model.joints if j.type != 'fixed' and j.mimic is None]
    assert actuated == [grip.name]


def test_every_finger_joint_mimics_the_grip_by_its_travel(robot):
    prefix, model = robot
    dims = _dims()
    span = dims['grip']['upper'] - dims['grip']['lower']
    for finger in FINGERS:
        phalanges = dims['fingers'][finger]['phalanges']
        parent = f'{prefix}palm'
        for ph in phalanges:
            joint = model.joint_map[f'{prefix}{finger}_{ph["name"]}_joint']
            assert joint.type == 'revolute'
            assert joint.parent == parent
            assert joint.mimic.joint == f'{prefix}{GRIP_JOINT}'
            assert joint.mimic.multiplier == pytest.approx(ph['travel'] / span)
            assert (joint.limit.lower, joint.limit.upper) == (0.0, pytest.approx(ph['travel']))
            parent = joint.child
        tip = model.joint_map[f'{prefix}{finger}_tip_joint']
        assert tip.parent == parent
        assert tip.origin.xyz == pytest.approx([0, 0, phalanges[-1]['length']])


def test_dimensions_reach_the_links(robot):
    prefix, model = robot
    dims = _dims()
    palm = model.link_map[f'{prefix}palm']
    assert palm.collision.geometry.size == pytest.approx(dims['palm']['size'])
    assert palm.inertial.mass == pytest.approx(dims['palm']['mass'])
    for finger in FINGERS:
        spec = dims['fingers'][finger]
        first = model.joint_map[f'{prefix}{finger}_{spec["phalanges"][0]["name"]}_joint']
        assert first.origin.xyz == pytest.approx(spec['base_xyz'])
        assert first.origin.rpy == pytest.approx(spec['base_rpy'])
        for ph in spec['phalanges']:
            link = model.link_map[f'{prefix}{finger}_{ph["name"]}']
            assert link.collision.geometry.radius == pytest.approx(ph['radius'])
            assert link.collision.geometry.length == pytest.approx(ph['length'])
            assert link.inertial.mass == pytest.approx(ph['mass'])


def test_every_link_with_mass_has_a_positive_inertia_and_primitive_geometry(robot):
    _, model = robot
    massive = [link for link in model.links if link.inertial is not None]
    assert len(massive) == 1 + sum(len(_dims()['fingers'][f]['phalanges']) + 1 for f in FINGERS)
    for link in massive:
        i = link.inertial.inertia
        assert link.inertial.mass > 0
        # A diagonal inertia is positive definite and physical when its terms pass the
        # triangle inequality.
        d = sorted([i.ixx, i.iyy, i.izz])
        assert d[0] > 0 and d[0] + d[1] >= d[2], link.name
        assert link.visual is not None, link.name
        for geometry in [v.geometry for v in link.visuals + link.collisions]:
            assert type(geometry).__name__ in ('Box', 'Cylinder', 'Sphere'), link.name


def test_two_hands_fit_one_urdf(tmp_path):
    robot = tmp_path / 'two_hands.urdf.xacro'
    robot.write_text(f'''<?xml version="1.0"?>
<robot name="two_hands" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="{URDF_DIR / MACRO}"/>
  <link name="torso"/>
  <xacro:hbs2_hand prefix="left_" parent="torso">
    <origin xyz="0 0.3 0" rpy="0 0 1.5707963"/>
  </xacro:hbs2_hand>
  <xacro:hbs2_hand prefix="right_" parent="torso">
    <origin xyz="0 -0.3 0" rpy="0 0 -1.5707963"/>
  </xacro:hbs2_hand>
</robot>
''')
    model = URDF.from_xml_string(_xacro(robot))
    assert _single_tree(model) == 'torso'
    one = URDF.from_xml_string(_xacro(URDF_DIR / TOP_LEVEL))
    assert len(model.links) == 1 + 2 * (len(one.links) - 1)
    mounts = [j for j in model.joints if j.parent == 'torso']
    assert sorted(j.child for j in mounts) == ['left_palm', 'right_palm']
    assert model.joint_map['left_palm_mount_joint'].origin.xyz == pytest.approx([0, 0.3, 0])


def test_the_joints_read_without_xacro_are_the_expanded_descriptions(robot):
    """The hand's start reads its joints from the dimensions file: they are the URDF's."""
    prefix, model = robot
    grip = f'{prefix}{GRIP_JOINT}'
    expanded = {j.name: (j.mimic.multiplier, j.mimic.offset) for j in model.joints
                if j.mimic is not None and j.mimic.joint == grip}
    cheap = from_dimensions(prefix)
    # The same joints in the same order, and the same numbers the xacro wrote.
    assert cheap.joint_names == (grip, *expanded)
    assert cheap.mimics == expanded
    movable = [j.name for j in model.joints if j.type != 'fixed']
    assert sorted(cheap.joint_names) == sorted(movable)


def test_the_python_expansion_is_the_executables():
    for prefix in PREFIXES:
        ours = URDF.from_xml_string(expand(prefix))
        theirs = URDF.from_xml_string(_xacro(URDF_DIR / TOP_LEVEL, f'prefix:={prefix}'))
        assert ours.to_xml_string() == theirs.to_xml_string()


def test_every_value_of_the_dimensions_file_is_marked_or_exact():
    """Values that are estimates say so on their line (the file's header explains it)."""
    text = (URDF_DIR / DIMENSIONS).read_text()
    assert 'APPROXIMATE' in text
    for line in text.splitlines():
        if 'length:' in line or 'radius:' in line or line.strip().startswith('base_xyz'):
            assert 'approx.' in line, line


def test_hand_states_parameters_are_documented():
    """Every parameter nodes/hand_state.py declares is in doc/description.md's table."""
    source = (REPO / 'tcp_muscle_control' / 'nodes' / 'hand_state.py').read_text()
    tree = ast.parse(source)
    names = {node.args[0].value for node in ast.walk(tree)
             if isinstance(node, ast.Call) and node.args
             and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
             and getattr(node.func, 'id', getattr(node.func, 'attr', '')) in (
                 'number', 'declare_parameter')}
    assert {'frame_prefix', 'description', 'publish_rate_hz', 'hold_band_n'} <= names
    page = (REPO / 'doc' / 'description.md').read_text()
    for name in names:
        assert f'| `{name}` |' in page, name


def test_package_files_are_found_in_a_colcon_install_prefix(tmp_path):
    # colcon's isolated layout: <install>/<pkg>/lib/python3.11/site-packages/<pkg>/... and
    # <install>/<pkg>/share/<pkg>/{urdf,config,systemd}; hand_state, the Fast DDS profile and
    # install_service all read from the share.
    prefix = tmp_path / 'install' / 'tcp_muscle_control'
    module = (prefix / 'lib' / 'python3.11' / 'site-packages' / 'tcp_muscle_control' /
              'description' / 'dimensions.py')
    module.parent.mkdir(parents=True)
    module.write_text('')
    share = prefix / 'share' / 'tcp_muscle_control'
    for parts in (('urdf', TOP_LEVEL), ('config', 'fastdds_profile.xml'),
                  ('systemd', 'tcp_muscle_hand.service.in')):
        share.joinpath(*parts).parent.mkdir(parents=True, exist_ok=True)
        share.joinpath(*parts).write_text('x')
        found, tried = package_path(*parts, here=module)
        assert found == share.joinpath(*parts), tried
    missing, tried = package_path('urdf', 'nothing.xacro', here=module)
    assert missing is None
    assert share / 'urdf' / 'nothing.xacro' in tried
