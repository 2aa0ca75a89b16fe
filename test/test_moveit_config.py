"""
The MoveIt and RViz files (config/moveit/, config/hand.rviz) against the description and the
topic contract: every joint, link, group, topic and action name they hold exists.
"""

import math
import xml.etree.ElementTree as ET

import pytest
import yaml

from conftest import REPO
from tcp_muscle_control import contract
from tcp_muscle_control.description import moveit
from tcp_muscle_control.description.files import expand
from tcp_muscle_control.description.model import HandModel
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.gripper_actions import ACTIONS
from tcp_muscle_control.tools.moveit_config import files


pytestmark = pytest.mark.unit

CONFIG = REPO / 'config'
NAMESPACE = '/hand'


@pytest.fixture(scope='module')
def model():
    return HandModel(expand(''), '')


@pytest.fixture(scope='module')
def srdf():
    return ET.parse(CONFIG / 'moveit' / 'hbs2_hand.srdf').getroot()


def test_the_files_are_the_scripts_output():
    for name, text in files().items():
        assert (CONFIG / name).read_text() == text, f'{name}: run moveit_config again'


def test_group_states_and_end_effector(model, srdf):
    joints = model.robot.joint_map
    links = set(model.links)
    group = srdf.find('group')
    assert group.get('name') == 'hand'
    members = [j.get('name') for j in group.findall('joint')]
    assert members[0] == 'hand_grip' and set(members) == set(model.joint_names)
    limit = joints['hand_grip'].limit
    states = {s.get('name'): s for s in srdf.findall('group_state')}
    assert set(states) == {'open', 'close'}
    for name, value in (('open', limit.lower), ('close', limit.upper)):
        assert states[name].get('group') == 'hand'
        (joint,) = states[name].findall('joint')
        assert joint.get('name') == 'hand_grip' and float(joint.get('value')) == value
    ee = srdf.find('end_effector')
    assert ee.get('group') == 'hand' and ee.get('parent_link') in links


def test_disabled_pairs_are_links_with_geometry_and_every_adjacent_pair(model, srdf):
    with_geometry = {link.name for link in model.robot.links if link.collision is not None}
    pairs = {}
    for entry in srdf.findall('disable_collisions'):
        a, b = entry.get('link1'), entry.get('link2')
        assert {a, b} <= with_geometry, (a, b)
        pairs[frozenset((a, b))] = entry.get('reason')
    for joint in model.robot.joints:
        if {joint.parent, joint.child} <= with_geometry:
            assert pairs[frozenset((joint.parent, joint.child))] == 'Adjacent'
    # A finger's first phalanx on the palm is adjacent; neighbouring proximal phalanges,
    # 2 mm apart, may touch and stay checked.
    assert pairs[frozenset(('palm', 'index_proximal'))] == 'Adjacent'
    assert frozenset(('index_proximal', 'middle_proximal')) not in pairs
    assert set(pairs.values()) == {'Adjacent', 'Never'}


def test_the_distances_behind_the_never_pairs():
    capsule = ('capsule', ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.1))
    parallel = ('capsule', ((1.0, 0.0, 0.0), (1.0, 0.0, 1.0), 0.2))
    crossed = ('capsule', ((-1.0, 0.5, 2.0), (1.0, 0.5, 2.0), 0.0))
    assert moveit._distance(capsule, parallel) == pytest.approx(0.7)
    # Closest points: (0, 0, 1) on the first, (0, 0.5, 2) on the second.
    assert moveit._distance(capsule, crossed) == pytest.approx(math.sqrt(1.25) - 0.1)
    box = ('box', ((0.0, 0.0, -1.0), [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)],
                   (0.5, 0.5, 0.5)))
    # The capsule's end at z = 0 is 0.5 above the box top; a lower bound never above it.
    d = moveit._distance(capsule, box)
    assert 0.4 - 1.0 / 63 <= d <= 0.4


def test_controllers_reach_the_hands_gripper_server(model):
    doc = yaml.safe_load((CONFIG / 'moveit' / 'moveit_controllers.yaml').read_text())
    manager = doc['moveit_simple_controller_manager']
    (name,) = manager['controller_names']
    controller = manager[name]
    assert controller['type'] == 'GripperCommand'
    assert ACTIONS[controller['action_ns']].__name__ == 'GripperCommand'
    # The simple controller manager calls <controller>/<action_ns>.
    assert f'/{name}/{controller["action_ns"]}' == f'{NAMESPACE}/gripper_cmd'
    assert controller['joints'] == [model.grip_joint]
    assert controller['max_effort'] > 0


def test_joint_limits_are_the_descriptions(model):
    doc = yaml.safe_load((CONFIG / 'moveit' / 'joint_limits.yaml').read_text())
    for name, limits in doc['joint_limits'].items():
        limit = model.robot.joint_map[name].limit
        assert isinstance(limits['max_velocity'], float)
        assert limits['max_velocity'] == limit.velocity
        assert limits['max_effort'] == limit.effort


def test_rviz_shows_the_contracts_topics_in_the_descriptions_frames(model):
    doc = yaml.safe_load((CONFIG / 'hand.rviz').read_text())
    manager = doc['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] in model.links
    displays = {d['Class'].split('/')[-1]: d for d in manager['Displays']}
    assert {'RobotModel', 'TF', 'Wrench'} <= set(displays)
    described = contract.endpoint('robot_description')
    topic = displays['RobotModel']['Description Topic']
    assert topic['Value'] == described.full_name(NAMESPACE)
    assert topic['Durability Policy'] == 'Transient Local'
    force = contract.endpoint('force')
    wrenches = [d for d in manager['Displays'] if d['Class'].endswith('/Wrench')]
    assert [d['Topic']['Value'] for d in wrenches] == [
        force.full_name(NAMESPACE, f) for f in FINGERS]
    assert force.writer.reliability == contract.BEST_EFFORT
    assert {d['Topic']['Reliability Policy'] for d in wrenches} == {'Best Effort'}
