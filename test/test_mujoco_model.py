"""
The MuJoCo hand: its MJCF agrees with the expanded URDF, and its muscles are the thermal ones.

The model is generated from the description's dimensions file at run time; these tests load
it into MuJoCo and compare it with the URDF that xacro expands from the same file, read by an
independent parser (urdf_parser_py): joint names, limits, axes and frames, link names. The
muscle is the thermal plant's heat model with a spring along the tendon.
"""

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from tcp_muscle_control.description.files import expand, load_dimensions
from tcp_muscle_control.hand_names import FINGERS, GRIP_JOINT
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.sim import mujoco_model
from tcp_muscle_control.sim.mujoco_plant import (build_model, DEFAULTS, MujocoHandPlant,
                                                 muscle_spring, object_spec, pose_scene)
from tcp_muscle_control.sim.muscle_plant import FingerPlant
from tcp_muscle_control.sim.thermal_plant import ThermalHandPlant
from tcp_muscle_control.tools import mjcf

mujoco = pytest.importorskip('mujoco')

pytestmark = pytest.mark.unit

STEP_S = DEFAULTS['mujoco.timestep_s']


@pytest.fixture(scope='module')
def urdf():
    return URDF.from_xml_string(expand())


@pytest.fixture(scope='module')
def model():
    return build_model(object_spec(DEFAULTS), STEP_S)


def fingers():
    return {f: FingerPlant(i, AmplifierCalibration(4.0, 0.0), -0.1837, 0.004313)
            for i, f in enumerate(FINGERS)}


def names(model, kind, count):
    return {mujoco.mj_id2name(model, kind, i) for i in range(count)}


def urdf_transform(joint):
    """The 4x4 transform of a URDF joint's origin."""
    out = np.eye(4)
    out[:3, :3] = mujoco_model.rpy_matrix(joint.origin.rpy)
    out[:3, 3] = joint.origin.xyz
    return out


def urdf_world(urdf, link):
    """A link's frame in the palm frame, every joint at 0."""
    parents = {j.child: j for j in urdf.joints}
    out = np.eye(4)
    while link != 'palm':
        joint = parents[link]
        out = urdf_transform(joint) @ out
        link = joint.parent
    return out


def test_the_joints_and_their_limits_are_the_urdfs(urdf, model):
    revolute = {j.name: j for j in urdf.joints if j.type == 'revolute' and j.name != GRIP_JOINT}
    hinges = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): j
              for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE}
    assert set(hinges) == set(revolute)
    assert len(hinges) == sum(len(names) for names in mujoco_model.finger_joints().values())
    for name, joint in revolute.items():
        lower, upper = model.jnt_range[hinges[name]]
        assert (lower, upper) == pytest.approx((joint.limit.lower, joint.limit.upper))
        assert model.jnt_limited[hinges[name]]


def test_the_links_are_the_urdfs(urdf, model):
    bodies = names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
    sites = names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)
    links = {link.name for link in urdf.links}
    # The top-level file's root and the synergy joint's frame are no bodies of the hand: the
    # palm is fixed in the scene's world, and hand_grip is derived (joint_states).
    frames = links - {'hand_mount', 'hand_grip_link'}
    massive = {link.name for link in urdf.links if link.inertial is not None}
    assert massive <= bodies
    assert frames - massive <= sites
    assert massive - {'palm'} == bodies - {'world', 'palm', 'object', 'pedestal'}


def test_joint_frames_and_axes_are_the_urdfs(urdf, model):
    """At every joint 0, each joint sits where the URDF puts it, turning about the same axis."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    palm = model.body('palm').id
    rot, origin = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    for joint in urdf.joints:
        if joint.type != 'revolute' or joint.name == GRIP_JOINT:
            continue
        frame = urdf_world(urdf, joint.child)
        j = model.joint(joint.name).id
        anchor = rot.T @ (data.xanchor[j] - origin)
        axis = rot.T @ data.xaxis[j]
        assert anchor == pytest.approx(frame[:3, 3], abs=1e-9), joint.name
        assert axis == pytest.approx(frame[:3, :3] @ np.array(joint.axis), abs=1e-9), joint.name


def test_masses_come_from_the_dimensions(model):
    dims = load_dimensions()
    for finger in FINGERS:
        for ph in dims['fingers'][finger]['phalanges']:
            assert model.body(f'{finger}_{ph["name"]}').mass[0] == pytest.approx(ph['mass'])


def test_one_tendon_per_finger_over_all_its_joints_pulled_by_its_muscle(model):
    dims = load_dimensions()
    joints = mujoco_model.finger_joints(dims)
    for finger in FINGERS:
        tendon = model.tendon(f'{finger}_tendon')
        adr, num = model.tendon_adr[tendon.id], model.tendon_num[tendon.id]
        wrapped = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.wrap_objid[k])
                   for k in range(adr, adr + num)}
        assert wrapped == set(joints[finger])
        assert set(model.wrap_prm[adr:adr + num]) == {dims['tendon']['moment_arm']}
        muscle = model.actuator(f'{finger}_muscle')
        assert muscle.trntype[0] == mujoco.mjtTrn.mjTRN_TENDON
        assert muscle.trnid[0] == tendon.id
        sensor = model.sensor(f'{finger}_load_cell_force')
        assert sensor.type[0] == mujoco.mjtSensor.mjSENS_ACTUATORFRC
        assert sensor.objid[0] == muscle.id


def test_no_position_servo(model):
    """Every actuator is a force on its tendon: gain 1 on ctrl, no gain on a position."""
    assert model.nu == len(FINGERS)
    assert np.all(model.actuator_gainprm[:, 0] == 1.0)
    assert np.all(model.actuator_gainprm[:, 1:3] == 0.0)
    assert np.all(model.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE)
    assert not mujoco_model.hand_mjcf().count('<position')


def test_the_free_finger_closes_in_the_mimic_shape():
    """A free finger at close_force_n stands at every joint's travel (the return springs)."""
    dims = load_dimensions()
    none = object_spec(dict(DEFAULTS, **{'mujoco.object': 'none'}))
    model = build_model(none, STEP_S)
    data = mujoco.MjData(model)
    data.ctrl[:] = dims['tendon']['close_force_n']
    for _ in range(int(10.0 / STEP_S)):
        mujoco.mj_step(model, data)
    for finger, joints in mujoco_model.finger_joints(dims).items():
        for name, ph in zip(joints, dims['fingers'][finger]['phalanges']):
            q = data.qpos[model.jnt_qposadr[model.joint(name).id]]
            assert q == pytest.approx(ph['travel'], rel=0.02), name


def test_the_muscle_is_the_thermal_plants_with_a_spring_in_series():
    """The same heat (temperatures) as the thermal plant, and F = F_iso - k(theta) s."""
    volts = [1.5, 1.8, 2.0, 2.2, 2.4, 0.0, 0.0, 0.0]
    plant = MujocoHandPlant(fingers(), STEP_S)
    thermal = ThermalHandPlant(fingers(), STEP_S)
    spring = muscle_spring(DEFAULTS)
    for _ in range(40):
        plant.advance(0.05, volts)
        for _ in range(25):
            thermal.step(volts)
    for finger in FINGERS:
        theta = plant.temperature_rise_k(finger)
        assert theta == pytest.approx(thermal.temperature_rise_k(finger), rel=1e-9)
        assert theta > 5.0
        iso = float(plant.muscles[finger].params.force(theta))
        s = plant.muscle_excursion_m(finger)
        assert s > 0.002, finger   # the finger moved: the muscle is not isometric
        # The sensor reads the force of the step just taken, before theta's last change.
        expected = iso - float(spring.stiffness(theta)) * s
        assert plant.true_force(finger) == pytest.approx(expected, abs=2e-4), finger
        assert plant.true_force(finger) < iso - 0.005


def test_pose_scene_puts_the_object_where_the_palm_frame_says(model):
    data = mujoco.MjData(model)
    plant = MujocoHandPlant(fingers(), STEP_S)
    plant.advance(0.5, [2.0] * 5 + [0.0] * 3)
    xyz, quat = plant.object_in_palm()
    pose_scene(model, data, plant.joint_positions(), xyz, quat)
    assert data.xpos[model.body('object').id] == pytest.approx(
        plant.data.xpos[plant.model.body('object').id], abs=1e-9)
    assert data.qpos[:plant.model.nq - 7] == pytest.approx(plant.data.qpos[:-7], abs=1e-12)


def test_the_object_shapes_load():
    for shape in mujoco_model.OBJECT_SHAPES:
        model = build_model(object_spec(dict(DEFAULTS, **{'mujoco.object': shape})), STEP_S)
        assert (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, 'object') >= 0) \
            == (shape != 'none')


def test_a_stiffness_that_would_vanish_is_refused():
    values = dict(DEFAULTS, **{'mujoco.stiffness_tempco_per_k': -0.02})
    with pytest.raises(ValueError, match='mujoco.stiffness_tempco_per_k'):
        muscle_spring(values)


def test_grip_inverts_the_mimic_rule():
    plant = MujocoHandPlant(fingers(), STEP_S)
    dims = load_dimensions()
    positions = {name: 0.4 * ph['travel']
                 for finger, joints in mujoco_model.finger_joints(dims).items()
                 for name, ph in zip(joints, dims['fingers'][finger]['phalanges'])}
    assert plant.grip(positions) == pytest.approx(0.4)


def test_the_written_files_are_the_plants_model(tmp_path):
    """``mjcf --out`` writes the menagerie pair; MuJoCo loads the scene from disk as the same."""
    hand, scene = mjcf.write(tmp_path)
    assert hand.name == 'hbs2_hand.xml' and scene.name == 'scene.xml'
    assert f'<include file="{hand.name}"/>' in scene.read_text()
    loaded = mujoco.MjModel.from_xml_path(str(scene))
    built = build_model(object_spec(DEFAULTS), STEP_S)
    for count in ('nbody', 'njnt', 'ngeom', 'ntendon', 'nu', 'nsensor', 'nsite'):
        assert getattr(loaded, count) == getattr(built, count), count
    assert loaded.body_mass == pytest.approx(built.body_mass)
    assert loaded.jnt_range == pytest.approx(built.jnt_range)


def test_the_force_slope_follows_heat_and_motion():
    """The slope the HX711 emulator extrapolates with predicts the next step's force."""
    plant = MujocoHandPlant(fingers(), STEP_S)
    volts = [2.0] * 5 + [0.0] * 3
    plant.advance(1.0, volts)
    before = {f: plant.true_force(f) for f in FINGERS}
    slopes = plant.force_slopes(0.01, volts)
    plant.advance(0.01, volts)
    for f in FINGERS:
        change = plant.true_force(f) - before[f]
        assert abs(change) > 1e-4, f
        assert slopes[f] * 0.01 == pytest.approx(change, rel=0.3, abs=2e-5), f
