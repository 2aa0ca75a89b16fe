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


def urdf_dir():
    """
    Return the directory holding the description (source tree or installed share).

    :raises FileNotFoundError: when neither holds ``urdf/hbs2_hand.urdf.xacro``.
    """
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / 'urdf']
    if len(here.parents) > 6:
        # <prefix>/lib/pythonX.Y/site-packages/tcp_muscle_control/description/dimensions.py
        candidates.append(here.parents[6] / 'share' / PACKAGE / 'urdf')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'urdf')
    for path in candidates:
        if (path / TOP_LEVEL).is_file():
            return path
    raise FileNotFoundError(f'urdf/{TOP_LEVEL} not found in {", ".join(map(str, candidates))}')


def load_dimensions(path=None):
    """Return the dimensions file as a dict (``path``: default, the package's own)."""
    with open(path or urdf_dir() / DIMENSIONS) as f:
        # libyaml where PyYAML has it: a seventh of the Python parser's CPU, the same tree.
        return yaml.load(f, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
