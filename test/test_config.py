"""The hand's params file: Table 6 per finger, defaults, validation messages."""

import pytest

from conftest import CONFIG, PAPER
from tcp_muscle_control.control.laws import TABLE6, TskController
from tcp_muscle_control.control.mpc import MpcController
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.controller import (CONTROLLER_PARAMS, load_finger_config,
                                                  load_hand_config)
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.params.spec import ParameterError, spec_table


@pytest.mark.unit
def test_fingers_carry_table6_in_order():
    # The paper's file: Table 6's TSK without anti-windup. The shipped file keeps the same
    # sets for `controller: tsk`, with conditional integration, and runs the MPC.
    hand = load_hand_config(ParamFile(PAPER))
    shipped = load_hand_config(CONFIG)
    assert tuple(hand) == FINGERS
    for finger, params in zip(FINGERS, TABLE6):
        cfg = hand[finger]
        assert cfg.tsk == params == shipped[finger].tsk
        assert (cfg.kind, cfg.values['anti_windup']) == ('tsk', 'none')
        assert isinstance(cfg.make_controller(), TskController)
        assert (shipped[finger].kind, shipped[finger].values['anti_windup']) == (
            'mpc', 'conditional')
        assert isinstance(shipped[finger].make_controller(), MpcController)


@pytest.mark.unit
def test_pi_defaults_period_and_model():
    cfg = load_finger_config(CONFIG, 'index')
    assert cfg.values['pi.kp'] == 300.0 and cfg.values['pi.ki'] == 70.0
    assert cfg.period_s == 0.2
    model = load_model(CONFIG)
    assert model.a[0, 0] == pytest.approx(0.9639, abs=5e-5)
    assert model.b[0, 0] == pytest.approx(0.0008469, rel=1e-3)


def _write(tmp_path, text):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    return path


@pytest.mark.unit
@pytest.mark.parametrize('body, key', [
    ('tsk: {sigma_s_n: -0.01}', 'tsk.sigma_s_n'),
    ('tsk: {v_max_v: 0.0}', 'tsk.v_max_v'),
    ('tsk: {m_nb_n: 0.05}', 'tsk.m_nb_n'),
    ('controller: pid', 'controller'),
    ('pi: {ki: .nan}', 'pi.ki'),
    ('pi: {kp: fast}', 'pi.kp'),
])
def test_loader_names_the_offending_key(tmp_path, body, key):
    path = _write(tmp_path, f'/hand/ring/force_controller:\n  ros__parameters:\n    {body}\n')
    with pytest.raises(ConfigError) as info:
        load_finger_config(path, 'ring')
    message = str(info.value)
    assert key in message
    assert '/hand/ring/force_controller' in message
    assert str(path) in message


@pytest.mark.unit
def test_loader_rejects_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match='cannot read'):
        ParamFile(tmp_path / 'missing.yaml')
    with pytest.raises(ConfigError, match='not valid YAML'):
        ParamFile(_write(tmp_path, 'a: [1, 2\n'))
    with pytest.raises(ConfigError, match='mapping'):
        ParamFile(_write(tmp_path, '- 1\n- 2\n'))


@pytest.mark.unit
def test_wildcards_and_nesting_resolve_as_rcl_does(tmp_path):
    path = _write(tmp_path, '\n'.join([
        '/**:', '  ros__parameters:', '    sample_period_s: 0.1',
        '/hand/*/force_controller:', '  ros__parameters:', '    controller: pi',
        'hand:', '  thumb:', '    force_controller:', '      ros__parameters:',
        '        controller: p', '        p: {kp: 123.0}', '']))
    thumb = load_finger_config(path, 'thumb')
    index = load_finger_config(path, 'index')
    assert (thumb.kind, thumb.values['p.kp'], thumb.period_s) == ('p', 123.0, 0.1)
    assert (index.kind, index.period_s) == ('pi', 0.1)


@pytest.mark.unit
def test_sections_apply_in_file_order_as_rclpy_does(tmp_path):
    # rclpy gives index 'pi' here: the later wildcard overrides the earlier exact name.
    path = _write(tmp_path, '\n'.join([
        '/hand/index/force_controller:', '  ros__parameters:', '    controller: fp',
        '/hand/*/force_controller:', '  ros__parameters:', '    controller: pi', '']))
    assert load_finger_config(path, 'index').kind == 'pi'


@pytest.mark.unit
def test_spec_messages_give_the_allowed_range():
    spec = spec_table(CONTROLLER_PARAMS)['tsk.sigma_s_n']
    with pytest.raises(ParameterError, match=r"'tsk.sigma_s_n'.*\(0, 10\]"):
        spec.check(0.0)


def _rclpy_overrides(path, namespace, name):
    import rclpy
    from rclpy.context import Context
    context = Context()
    files = [str(p) for p in path] if isinstance(path, (list, tuple)) else [str(path)]
    args = ['x', '--ros-args']
    for one in files:
        args += ['--params-file', one]
    rclpy.init(context=context, args=args)
    try:
        node = rclpy.create_node(name, namespace=namespace, context=context,
                                 automatically_declare_parameters_from_overrides=True)
        values = {p.name: p.value for p in node._parameters.values()}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    for builtin in ('use_sim_time', 'start_type_description_service'):
        values.pop(builtin, None)
    return values


@pytest.mark.dds
@pytest.mark.parametrize('finger', ['thumb', 'little'])
@pytest.mark.parametrize('hand', ['/hand', '/left_hand', '/robot/right_hand'])
def test_loader_resolves_the_hand_config_exactly_as_rclpy(domain_id, finger, hand):
    ours = ParamFile(CONFIG).node_params(f'{hand}/{finger}/force_controller')
    assert ours == _rclpy_overrides(CONFIG, f'{hand}/{finger}', 'force_controller')
    # The file's per-finger sections apply in any namespace: Table 6 for every hand.
    assert load_finger_config(CONFIG, finger, hand).tsk == TABLE6[FINGERS.index(finger)]


@pytest.mark.dds
def test_a_second_file_overrides_one_finger_of_one_hand(domain_id, tmp_path):
    """
    One file serves both hands; a second file names one node to change it alone.

    rcl merges the files: the second file's ``/left_hand/thumb/force_controller`` is a key
    the first does not have, so it applies after the first file's ``/**/thumb/...`` section
    and wins for that node only.
    """
    second = tmp_path / 'left_thumb.yaml'
    second.write_text('/left_hand/thumb/force_controller:\n  ros__parameters:\n'
                      '    tsk: {kp: 999.0}\n    controller: pi\n')
    files = [CONFIG, second]
    for node_ns, kp, kind in (('/left_hand/thumb', 999.0, 'pi'), ('/right_hand/thumb', 350.0,
                                                                  'mpc'),
                              ('/left_hand/index', 360.0, 'mpc')):
        ours = ParamFile(files).node_params(f'{node_ns}/force_controller')
        assert ours == _rclpy_overrides(files, node_ns, 'force_controller')
        assert (ours['tsk.kp'], ours['controller']) == (kp, kind), node_ns
    # The tools read the same result.
    left = load_finger_config(ParamFile(files), 'thumb', '/left_hand')
    assert left.kind == 'pi' and left.tsk.kp == 999.0
    assert load_finger_config(ParamFile(files), 'thumb', '/right_hand').tsk.kp == 350.0


@pytest.mark.dds
def test_loader_resolves_precedence_exactly_as_rclpy(domain_id, tmp_path):
    path = _write(tmp_path, '\n'.join([
        '/**:', '  ros__parameters:', '    sample_period_s: 0.1', '    controller: p',
        '/hand/index/force_controller:', '  ros__parameters:', '    controller: fp',
        '    p: {kp: 1.0}',
        '/hand/*/force_controller:', '  ros__parameters:', '    p: {kp: 2.0}', '']))
    for ns in ('/hand/index', '/hand/ring'):
        ours = ParamFile(path).node_params(f'{ns}/force_controller')
        assert ours == _rclpy_overrides(path, ns, 'force_controller')


@pytest.mark.unit
def test_per_finger_tables_rename_and_override_defaults_only():
    from tcp_muscle_control.params.spec import per_finger
    specs = CONTROLLER_PARAMS[:3]
    table = per_finger(specs, 'ring', {'controller': 'pi'})
    assert [s.name for s in table] == [f'ring.{s.name}' for s in specs]
    assert table[1].default == 'pi' and table[2].default == specs[2].default
    assert [s.allowed() for s in table] == [s.allowed() for s in specs]
