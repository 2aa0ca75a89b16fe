"""The grip rule (control.grip) and the description's kinematics (description.model)."""

import math

import pytest
from urdf_parser_py.urdf import URDF

from tcp_muscle_control.control.grip import GripRule
from tcp_muscle_control.control.trajectory import ESTOP, IDLE, SETTLED, TRACKING
from tcp_muscle_control.description.files import expand, load_dimensions
from tcp_muscle_control.description.model import HandModel, link_poses
from tcp_muscle_control.hand_names import FINGERS


pytestmark = pytest.mark.unit

OPEN_TOLERANCE = 0.1   # pymoveit2's: open within 10 % of the span from the open position


def _close(rule, target_n, fingers=FINGERS):
    for f in fingers:
        rule.on_status(f, target_n, TRACKING)


def test_a_hand_at_rest_is_open():
    rule = GripRule()
    assert rule.position() == 0.0
    for f in FINGERS:
        rule.on_status(f, 0.0, IDLE)
    rule.on_forces({f: 0.003 for f in FINGERS})
    assert rule.position() == 0.0
    assert rule.effort_n() == pytest.approx(0.015)


def test_closing_rises_with_the_force_and_a_held_close_is_one():
    rule = GripRule()
    _close(rule, 0.05)
    seen = []
    for force in (0.0, 0.01, 0.02, 0.035, 0.047):
        rule.on_forces({f: force for f in FINGERS})
        seen.append(rule.position())
    assert seen == sorted(seen) and seen[0] == 0.0 and seen[-1] < 1.0
    assert seen[2] == pytest.approx(0.4)
    rule.on_forces({f: 0.0485 for f in FINGERS})       # within the hold band
    assert rule.position() == 1.0
    # Noise below the target while the target stands keeps the grip closed.
    rule.on_forces({f: 0.043 for f in FINGERS})
    assert rule.position() == 1.0
    assert rule.position() > OPEN_TOLERANCE


def test_the_settled_flag_holds_too():
    rule = GripRule()
    rule.on_status('index', 0.08, TRACKING)
    rule.on_forces({'index': 0.06})
    assert rule.position() == pytest.approx(0.75)
    rule.on_status('index', 0.08, SETTLED, settled=True)
    assert rule.position() == 1.0


def test_a_release_opens_at_once_whatever_the_passive_force():
    rule = GripRule()
    _close(rule, 0.05)
    rule.on_forces({f: 0.05 for f in FINGERS})
    assert rule.position() == 1.0
    # The controllers took the 0 N target: the muscles are unpowered, as a GripperCommand
    # open waits for; the cooling muscles' force still shows.
    _close(rule, 0.0)
    assert rule.position() == 0.0
    rule.on_forces({f: 0.04 for f in FINGERS})
    assert rule.position() == 0.0
    assert rule.effort_n() == pytest.approx(0.2)


def test_the_grip_is_the_mean_of_the_engaged_fingers():
    rule = GripRule()
    _close(rule, 0.05, ('thumb', 'index'))
    rule.on_forces({'thumb': 0.05, 'index': 0.025, 'ring': 0.0})
    assert rule.position() == pytest.approx(0.75)


def test_a_finger_that_stops_following_loses_its_hold():
    rule = GripRule()
    _close(rule, 0.05, ('index',))
    rule.on_forces({'index': 0.05})
    assert rule.position() == 1.0
    rule.on_status('index', 0.05, ESTOP)
    rule.on_forces({'index': 0.02})
    assert rule.position() == pytest.approx(0.4)


def test_a_new_target_ends_the_hold():
    rule = GripRule()
    _close(rule, 0.05, ('index',))
    rule.on_forces({'index': 0.05})
    rule.on_status('index', 0.1, TRACKING)
    assert rule.position() == pytest.approx(0.5)


def test_bad_inputs_are_ignored_or_refused():
    rule = GripRule()
    rule.on_status('pinky', 0.05, TRACKING)
    rule.on_status('index', None, TRACKING)
    rule.on_status('index', math.nan, TRACKING)
    rule.on_forces({'index': math.nan, 'pinky': 1.0})
    assert rule.position() == 0.0
    with pytest.raises(ValueError):
        GripRule(hold_band_n=-1.0)


@pytest.fixture(scope='module')
def model():
    return HandModel(expand('l_'), 'l_')


def test_joint_names_are_the_grip_and_every_mimic(model):
    robot = URDF.from_xml_string(expand('l_'))
    movable = [j.name for j in robot.joints if j.type != 'fixed']
    assert model.joint_names[0] == 'l_hand_grip'
    assert sorted(model.joint_names) == sorted(movable)
    dims = load_dimensions()
    for f in FINGERS:
        assert model.finger_joints[f] == tuple(
            f'l_{f}_{ph["name"]}_joint' for ph in dims['fingers'][f]['phalanges'])


def test_positions_follow_the_mimics(model):
    dims = load_dimensions()
    at = model.positions(0.5)
    assert at['l_hand_grip'] == 0.5
    for f in FINGERS:
        for ph in dims['fingers'][f]['phalanges']:
            assert at[f'l_{f}_{ph["name"]}_joint'] == pytest.approx(0.5 * ph['travel'])


def test_efforts_are_the_measured_forces(model):
    forces = {'thumb': 0.01, 'index': 0.02, 'middle': 0.0, 'ring': 0.03, 'little': 0.04}
    efforts = model.efforts(forces)
    assert efforts['l_hand_grip'] == pytest.approx(0.1)
    assert efforts['l_ring_middle_joint'] == 0.03


def test_fingertips_at_rest_and_flexed(model):
    dims = load_dimensions()
    fixed = model.fixed_transforms()
    assert {t.child for t in fixed} >= {f'l_{f}_load_cell' for f in FINGERS}
    # At rest the index lies straight along the palm's +z from its base.
    rest = fixed + model.moving_transforms(model.positions(0.0))
    index = dims['fingers']['index']
    length = sum(ph['length'] for ph in index['phalanges'])
    tip, _ = link_poses(rest)['l_index_tip']
    base = index['base_xyz']
    assert tip == pytest.approx((base[0], base[1], base[2] + length))
    # Closed, every joint at its travel: the tip has moved towards the palm's +y side, and
    # its distance from the first joint is that of the planar chain.
    closed = fixed + model.moving_transforms(model.positions(1.0))
    tip, _ = link_poses(closed)['l_index_tip']
    angle, x, y = 0.0, 0.0, 0.0
    for ph in index['phalanges']:
        angle += ph['travel']
        y += ph['length'] * math.sin(angle)
        x += ph['length'] * math.cos(angle)
    assert tip[1] - base[1] == pytest.approx(y)
    assert tip[2] - base[2] == pytest.approx(x)
    assert tip[1] > 0
    # Each moving transform is a unit quaternion.
    for t in closed:
        assert sum(q * q for q in t.rotation) == pytest.approx(1.0)


def test_a_description_without_the_grip_is_refused():
    with pytest.raises(ValueError, match='r_hand_grip'):
        HandModel(expand('l_'), 'r_')
