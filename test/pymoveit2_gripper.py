"""
pymoveit2's ``gripper_command`` module as pymoveit2 ships it, without the package's __init__.

pymoveit2's ``__init__`` imports all of its interfaces, ``MoveIt2`` among them, which needs
most of moveit_msgs (MoveGroup, ExecuteTrajectory, the planning scene). PyPI has no
moveit_msgs; the pip path builds only the one message that ``gripper_command`` and its
private helpers import (MoveItErrorCodes, from ``interfaces/moveit_msgs``). So the package is
registered here as a module object whose ``__path__`` is the installed package folder, with
its ``__init__`` not run, and ``pymoveit2.gripper_command`` is imported from that folder
unchanged. Where the whole of pymoveit2 imports (a ROS install with the distribution's
moveit_msgs) the same module is loaded the same way.
"""

import importlib
import importlib.util
import sys

PACKAGE = 'pymoveit2'
MODULE = f'{PACKAGE}.gripper_command'


def load_gripper_command():
    """
    Import ``pymoveit2.gripper_command`` from the installed pymoveit2; return the module.

    :raises ImportError: pymoveit2 is not installed, or the module does not import here
        (then nothing of pymoveit2 stays in ``sys.modules`` that this call put there).
    """
    if PACKAGE in sys.modules:
        return importlib.import_module(MODULE)
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or spec.submodule_search_locations is None:
        raise ImportError(f'{PACKAGE} is not installed')
    # module_from_spec sets __path__, __file__ and __spec__ without executing __init__.
    sys.modules[PACKAGE] = importlib.util.module_from_spec(spec)
    try:
        return importlib.import_module(MODULE)
    except ImportError:
        for name in [n for n in sys.modules if n == PACKAGE or n.startswith(f'{PACKAGE}.')]:
            del sys.modules[name]
        raise
