"""
Where the description's files are, and its dimensions file: the one source of both models.

``urdf/`` sits at the top of a source tree and is installed as
``share/tcp_muscle_control/urdf`` (setup.py). The macro reads :data:`DIMENSIONS` with
``xacro.load_yaml``; :mod:`.joints` reads the same file without xacro, so the hand's start
expands nothing unless it publishes the description.
"""

from pathlib import Path
import sys

import yaml

PACKAGE = 'tcp_muscle_control'
#: The thin top-level file: the hand alone on a root link ``<prefix>hand_mount``.
TOP_LEVEL = 'hbs2_hand.urdf.xacro'
#: The macro robots include (``hbs2_hand`` with ``prefix``, ``parent`` and an origin block).
MACRO = 'hbs2_hand_macro.urdf.xacro'
#: The dimensions the macro and any physics model read.
DIMENSIONS = 'hbs2_hand_dimensions.yaml'


def package_path(*parts, here=None):
    """
    Return ``<root>/<parts>`` where it exists: the source tree first, then an installed share.

    The roots are the source tree's top (``urdf/``, ``config/``, ``systemd/``), the
    ``share/tcp_muscle_control`` of the prefix this package is installed in (colcon's
    ``<prefix>/lib/pythonX.Y/site-packages/tcp_muscle_control/<layer>/<module>.py``) and the
    one of ``sys.prefix`` (a pip venv).

    :param here: a module of the package two levels down (default, this one).
    :return: ``(path, candidates)``: the path (None when no root holds it) and every one tried.
    """
    here = Path(here or __file__).resolve()
    roots = [here.parents[2]]
    if len(here.parents) > 5:
        roots.append(here.parents[5] / 'share' / PACKAGE)
    roots.append(Path(sys.prefix) / 'share' / PACKAGE)
    candidates = [root.joinpath(*parts) for root in roots]
    return next((path for path in candidates if path.exists()), None), candidates


def urdf_dir():
    """
    Return the directory holding the description (source tree or installed share).

    :raises FileNotFoundError: when neither holds ``urdf/hbs2_hand.urdf.xacro``.
    """
    path, candidates = package_path('urdf', TOP_LEVEL)
    if path is None:
        raise FileNotFoundError(f'urdf/{TOP_LEVEL} not found in '
                                f'{", ".join(str(c.parent) for c in candidates)}')
    return path.parent


def load_dimensions(path=None):
    """Return the dimensions file as a dict (``path``: default, the package's own)."""
    with open(path or urdf_dir() / DIMENSIONS) as f:
        # libyaml where PyYAML has it: a seventh of the Python parser's CPU, the same tree.
        return yaml.load(f, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
