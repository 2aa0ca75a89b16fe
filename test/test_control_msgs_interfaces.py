"""
The control_msgs types the hand serves are upstream's: their RIHS01 type hashes.

On the pip path they are built from ``interfaces/control_msgs`` into the venv; on a ROS
install they are the distribution's package. Either way the hash of each generated type
description must be upstream's (control_msgs 5.x for Jazzy), so a client built from the
upstream package talks to the hand's servers.
"""

import pytest

from conftest import built_type_hash, REPO

pytestmark = pytest.mark.unit

UPSTREAM_RIHS01 = {
    'action/GripperCommand':
        'e17c0e644eccf14bea84a0a93e0977182872c2eb7873ca6694900059b46dbc84',
    'action/ParallelGripperCommand':
        'adfd3c1ebe8abc38ebcc0e454b6423d291d4010dd5697d14eca5b9be4726ae18',
    'action/FollowJointTrajectory':
        '738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6',
    'msg/GripperCommand':
        '57eb8f326c9889ca8bb34ead82cc94cc09bf6bc5c3b6c09546dca3a00b589890',
    'msg/JointTolerance':
        'c254f9cece0f3b733017b6990fd46d1326e25242d6b8844398c97d9a88e7d648',
    'msg/JointComponentTolerance':
        '739ea7566931944d33830fa10f1bf5e7a7fbdc3172bce7a7eaac642bd6e3ffa4',
}


@pytest.mark.parametrize('name', sorted(UPSTREAM_RIHS01))
def test_type_hash_is_upstreams(name):
    assert built_type_hash('control_msgs', name) == (
        f'control_msgs/{name}', f'RIHS01_{UPSTREAM_RIHS01[name]}')


def test_the_served_types_import():
    from control_msgs.action import FollowJointTrajectory, GripperCommand
    from control_msgs.action import ParallelGripperCommand
    from control_msgs.msg import JointTolerance
    assert FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED == -4
    assert FollowJointTrajectory.Result.INVALID_JOINTS == -2
    assert hasattr(GripperCommand.Goal(), 'command')
    assert hasattr(ParallelGripperCommand.Result(), 'reached_goal')
    assert JointTolerance().name == ''


def test_the_repository_copy_never_shadows_a_ros_install():
    package = REPO / 'interfaces' / 'control_msgs'
    assert (package / 'COLCON_IGNORE').is_file()
    assert {p.name for p in package.rglob('*.action')} == {
        'GripperCommand.action', 'ParallelGripperCommand.action',
        'FollowJointTrajectory.action'}


def test_readme_names_every_action_server_with_its_type():
    from tcp_muscle_control.nodes.gripper_actions import ACTIONS
    readme = (REPO / 'README.md').read_text()
    start = readme.index('| action | type | meaning |')
    rows = {}
    for line in readme[start:].splitlines()[2:]:
        if not line.startswith('|'):
            break
        cells = [c.strip() for c in line.strip('|').split('|')]
        rows[cells[0].strip('`')] = cells[1]
    assert rows == {f'<ns>/{name}': f'control_msgs/action/{action.__name__}'
                    for name, action in ACTIONS.items()}
    page = (REPO / 'doc' / 'planner_interface.md').read_text()
    for parameter in ('gripper_fingers', 'default_effort_n', 'close_position_threshold',
                      'goal_timeout_s', 'state_timeout_s'):
        assert f'`{parameter}`' in page, parameter
