"""
The moveit_msgs message pymoveit2's GripperCommand imports is upstream's: hash and constants.

pymoveit2's ``gripper_command`` imports ``moveit_msgs.msg.MoveItErrorCodes`` (to describe a
failure). PyPI has no moveit_msgs, so on the pip path that one message is built from
``interfaces/moveit_msgs`` into the venv; on a ROS install it is the distribution's package.
rosbags has no copy of moveit_msgs, so the expected RIHS01 hash is computed by rosbags' own
parser and hash code from upstream Jazzy's text (moveit_msgs 2.6.0, kept with its source in
``test/data/upstream``). A type hash covers the fields, not the constants: those are compared
one by one with upstream's.
"""

import pytest
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from conftest import built_type_hash, REPO

pytestmark = pytest.mark.unit

NAME = 'moveit_msgs/msg/MoveItErrorCodes'
UPSTREAM = REPO / 'test' / 'data' / 'upstream' / f'{NAME}.msg'


@pytest.fixture(scope='module')
def upstream():
    """rosbags' Jazzy store with upstream's MoveItErrorCodes; its constants and fields."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = get_types_from_msg(UPSTREAM.read_text(), NAME)
    store.register(types)
    return store, types[NAME]


def test_type_hash_is_upstreams(upstream):
    store, _ = upstream
    assert built_type_hash('moveit_msgs', 'msg/MoveItErrorCodes') == (
        NAME, store.hash_rihs01(NAME))


def test_fields_and_constants_are_upstreams(upstream):
    from moveit_msgs.msg import MoveItErrorCodes
    _, (constants, fields) = upstream
    # In order, with their types (every one a base type: int32, string).
    assert list(MoveItErrorCodes.get_fields_and_field_types().items()) == [
        (name, kind) for name, (_, (kind, _)) in fields]
    assert len(constants) == 31  # upstream 2.6.0's, every one read from its text
    for name, kind, value in constants:
        assert kind == 'int32'
        assert getattr(MoveItErrorCodes, name) == value, name
    # No constant of its own beyond upstream's (what pymoveit2's enum_to_str lists).
    own = {n for n in dir(MoveItErrorCodes)
           if n.isupper() and isinstance(getattr(MoveItErrorCodes, n), int)}
    assert own == {n for n, _, _ in constants}


def test_the_repository_copy_never_shadows_a_ros_install():
    package = REPO / 'interfaces' / 'moveit_msgs'
    assert (package / 'COLCON_IGNORE').is_file()
    assert [p.name for p in (package / 'msg').iterdir()] == ['MoveItErrorCodes.msg']
    assert 'Redistribution and use in source and binary forms' in (package / 'LICENSE').read_text()
