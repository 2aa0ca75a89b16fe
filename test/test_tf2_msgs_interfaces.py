"""
The tf2_msgs types the hand publishes (/tf, /tf_static) are upstream's: their RIHS01 hashes.

On the pip path they are built from ``interfaces/tf2_msgs`` into the venv (tf2_msgs is not on
PyPI); on a ROS install they are the distribution's package. The hash of each generated type
description must be the one computed from upstream Jazzy's definition, here by rosbags'
Jazzy type store (its own copy of the distribution's definitions, its own RIHS01 code), so a
TF listener built from the upstream package hears the hand.
"""

import pytest
from rosbags.typesys import get_typestore, Stores

from conftest import built_type_hash, REPO

pytestmark = pytest.mark.unit

TYPES = ('msg/TFMessage', 'msg/TF2Error')


@pytest.mark.parametrize('name', TYPES)
def test_type_hash_is_upstreams(name):
    upstream = get_typestore(Stores.ROS2_JAZZY).hash_rihs01(f'tf2_msgs/{name}')
    assert built_type_hash('tf2_msgs', name) == (f'tf2_msgs/{name}', upstream)


def test_the_message_is_transform_stamped_list():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
    msg = TFMessage(transforms=[TransformStamped(child_frame_id='index_load_cell')])
    assert msg.get_fields_and_field_types() == {
        'transforms': 'sequence<geometry_msgs/TransformStamped>'}
    assert msg.transforms[0].child_frame_id == 'index_load_cell'


def test_the_repository_copy_never_shadows_a_ros_install():
    package = REPO / 'interfaces' / 'tf2_msgs'
    assert (package / 'COLCON_IGNORE').is_file()
    assert {p.name for p in (package / 'msg').iterdir()} == {'TFMessage.msg', 'TF2Error.msg'}
    assert 'BSD 3-Clause' in (package / 'LICENSE').read_text()
