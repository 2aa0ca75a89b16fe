"""
Static checks of launch/hand.launch.py (launch itself is not installed on the pip path).

It must compile, start only executables that setup.py declares, name config files that exist
and are installed, and build the graph: the drivers in the ``namespace`` argument (default
``hand``, relative) and a force controller in ``<namespace>/<finger>`` for every finger.
test_launch_ros.py evaluates the same file with the real launch_ros where it is installed.
"""

import ast
from pathlib import Path
import py_compile

import pytest

from tcp_muscle_control.bench.launch_prefix import console_scripts
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.controller import load_hand_config


pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'hand.launch.py'


def launch_tree():
    return ast.parse(LAUNCH.read_text(encoding='utf-8'), str(LAUNCH))


def node_calls(tree, own=True):
    """
    Return the keyword arguments of every ``Node(...)`` call, constants only.

    :param own: only the package's own nodes (``package=PACKAGE``), not robot_state_publisher.
    """
    calls = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id == 'Node'):
            kwargs = {}
            for kw in node.keywords:
                if isinstance(kw.value, ast.Constant):
                    kwargs[kw.arg] = kw.value.value
                elif isinstance(kw.value, ast.JoinedStr):
                    kwargs[kw.arg] = ast.unparse(kw.value)
                else:
                    kwargs[kw.arg] = kw.value
            package = kwargs.get('package')
            if not own or (isinstance(package, ast.Name) and package.id == 'PACKAGE'):
                calls.append(kwargs)
    return calls


def module_constants(tree):
    consts = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            try:
                consts[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                if isinstance(node.value, ast.Call):
                    args = [ast.literal_eval(a) for a in node.value.args]
                    consts[node.targets[0].id] = str(Path(*args))
    return consts


def test_compiles(tmp_path):
    py_compile.compile(str(LAUNCH), cfile=str(tmp_path / 'hand.launch.pyc'), doraise=True)
    names = {n.name for n in launch_tree().body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names


def test_executables_are_declared():
    scripts = console_scripts()
    calls = node_calls(launch_tree())
    assert calls
    for call in calls:
        assert call['executable'] in scripts, call['executable']
        module = scripts[call['executable']].split(':')[0]
        assert (REPO / Path(*module.split('.'))).with_suffix('.py').is_file(), module


def test_graph_matches_the_public_names():
    tree = launch_tree()
    consts = module_constants(tree)
    assert tuple(consts['FINGERS']) == FINGERS
    calls = node_calls(tree)
    by_name = {c['name']: c for c in calls}
    assert {'dac_driver', 'pwm_driver', 'load_cell_driver', 'muscle_sim',
            'force_controller', 'gripper_actions', 'hand_state'} == set(by_name)
    # One setting chooses the muscle driver: each of the two is started on its value only.
    for name, value in (('dac_driver', 'dac'), ('pwm_driver', 'pwm')):
        assert (ast.unparse(by_name[name]['condition'])
                == f"IfCondition(EqualsSubstitution(muscle_driver, '{value}'))"), name
    # The drivers run in the namespace argument itself, never an absolute namespace.
    for name in ('dac_driver', 'pwm_driver', 'load_cell_driver', 'muscle_sim',
                 'gripper_actions', 'hand_state'):
        ns = by_name[name]['namespace']
        assert isinstance(ns, ast.Name) and ns.id == 'namespace', name
    controllers = [c for c in calls if c['executable'] == 'force_controller']
    assert len(controllers) == 1  # built once per finger in a loop over FINGERS
    # namespace=[namespace, '/' + finger]: <namespace>/<finger>, relative like the argument.
    assert ast.unparse(controllers[0]['namespace']) == "[namespace, '/' + finger]"
    assert controllers[0]['name'] == 'force_controller'
    # Every node gets the parameter file.
    for call in calls:
        params = call['parameters']
        assert isinstance(params, ast.List)
        assert isinstance(params.elts[0], ast.Name) and params.elts[0].id == 'config'


def test_namespace_argument_is_relative_and_checked():
    tree = launch_tree()
    args = {a.args[0].value: a for a in ast.walk(tree) if isinstance(a, ast.Call)
            and isinstance(a.func, ast.Name) and a.func.id == 'DeclareLaunchArgument'}
    default = {kw.arg: kw.value for kw in args['namespace'].keywords}['default_value']
    assert default.value == 'hand'  # relative: a PushRosNamespace goes in front
    assert "'/hand" not in LAUNCH.read_text(encoding='utf-8')
    assert any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
               and n.func.id == 'OpaqueFunction' for n in ast.walk(tree))


def test_config_files_exist_and_are_installed():
    consts = module_constants(launch_tree())
    config = REPO / consts['CONFIG_FILE']
    assert config.is_file(), config
    # setup.py installs config/*.yaml and launch/*.launch.py under share/<package>/.
    setup = (REPO / 'setup.py').read_text(encoding='utf-8')
    assert "glob('config/*.yaml')" in setup and "glob('launch/*.launch.py')" in setup
    assert config.parent.name == 'config' and config.suffix == '.yaml'
    # And the file is one every controller accepts.
    assert set(load_hand_config(config)) == set(FINGERS)


def test_backend_argument_reaches_the_drivers():
    tree = launch_tree()
    args = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == 'DeclareLaunchArgument']
    declared = {a.args[0].value for a in args}
    assert {'backend', 'params_file', 'sim_bus'} <= declared
    for call in node_calls(tree):
        if call['executable'] in ('dac_driver', 'load_cell_driver'):
            extra = call['parameters'].elts[1]
            assert isinstance(extra, ast.Name) and extra.id == 'wiring'


def test_description_argument_starts_robot_state_publisher_in_the_namespace():
    tree = launch_tree()
    args = {a.args[0].value: {kw.arg: kw.value for kw in a.keywords} for a in ast.walk(tree)
            if isinstance(a, ast.Call) and isinstance(a.func, ast.Name)
            and a.func.id == 'DeclareLaunchArgument'}
    assert args['description']['default_value'].value == 'false'
    others = [c for c in node_calls(tree, own=False) if c.get('package') != 'PACKAGE'
              and not isinstance(c.get('package'), ast.Name)]
    assert [c['executable'] for c in others] == ['robot_state_publisher']
    rsp = others[0]
    assert isinstance(rsp['namespace'], ast.Name) and rsp['namespace'].id == 'namespace'
    assert ast.unparse(rsp['condition']) == "IfCondition(LaunchConfiguration('description'))"
    text = ast.unparse(rsp['parameters'])
    assert 'DESCRIPTION_FILE' in text and "LaunchConfiguration('frame_prefix')" in text
    assert (REPO / module_constants(tree)['DESCRIPTION_FILE']).is_file()
    # The hand's own joint states feed it: hand_state gets the same frame_prefix.
    state = next(c for c in node_calls(tree) if c['name'] == 'hand_state')
    assert "LaunchConfiguration('frame_prefix')" in ast.unparse(state['parameters'])
