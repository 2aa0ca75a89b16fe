"""
Run ``launch/hand.launch.py`` from this source tree under the real ``launch`` and ``launch_ros``.

Neither is on PyPI, so a pip environment has no ament prefix for the package. This builds a
small one whose executables run this tree's modules with the current interpreter
(:func:`make_prefix`), and :data:`RUNNER` is a script that evaluates the launch file in a
``LaunchService`` of its own process. The launch tests and the start-up benchmark use both.
"""

import ast
from pathlib import Path
import sys

PACKAGE = 'tcp_muscle_control'
REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILE = REPO / 'launch' / 'hand.launch.py'
RUNNER = '''\\
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
path, args = sys.argv[1], [tuple(a.split(':=', 1)) for a in sys.argv[2:]]
service = LaunchService(argv=sys.argv[2:])
service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(path), launch_arguments=args)]))
sys.exit(service.run())
'''


def console_scripts(setup_py=REPO / 'setup.py'):
    """Return ``{name: 'module:function'}`` from setup.py's entry points."""
    tree = ast.parse(Path(setup_py).read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = [e.value for e in value.elts]
                    return dict((p.strip() for p in e.split('=', 1)) for e in entries)
    raise ValueError(f'{setup_py} declares no console_scripts')


def make_prefix(root, config):
    """Build an ament prefix at ``root`` whose executables run this tree's modules."""
    root = Path(root)
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).touch()
    (root / 'share' / PACKAGE / 'config').mkdir(parents=True)
    (root / 'share' / PACKAGE / 'config' / Path(config).name).write_bytes(
        Path(config).read_bytes())
    lib = root / 'lib' / PACKAGE
    lib.mkdir(parents=True)
    for name, target in console_scripts().items():
        module, func = target.split(':')
        script = lib / name
        script.write_text(f'#!{sys.executable}\nimport sys\nfrom {module} import {func}\n'
                          f'sys.exit({func}())\n')
        script.chmod(0o755)
    return root
