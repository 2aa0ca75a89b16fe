"""
The description's files: where ``urdf/`` is, its dimensions, and the expanded URDF.

``urdf/`` sits at the top of a source tree and is installed as
``share/tcp_muscle_control/urdf`` (setup.py). The expansion runs the real xacro
(``xacro.process_file``), so a robot's ``$(find tcp_muscle_control)`` include and this
module read the same files.
"""

from pathlib import Path
import sys

import xacro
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
        # <prefix>/lib/pythonX.Y/site-packages/tcp_muscle_control/description/files.py
        candidates.append(here.parents[6] / 'share' / PACKAGE / 'urdf')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'urdf')
    for path in candidates:
        if (path / TOP_LEVEL).is_file():
            return path
    raise FileNotFoundError(f'urdf/{TOP_LEVEL} not found in {", ".join(map(str, candidates))}')


def load_dimensions(path=None):
    """Return the dimensions file as a dict (``path``: default, the package's own)."""
    with open(path or urdf_dir() / DIMENSIONS) as f:
        return yaml.safe_load(f)


def expand(prefix='', path=None):
    """
    Return the expanded URDF of the top-level file as XML text.

    :param prefix: starts every link and joint name (the xacro argument ``prefix``).
    :param path: the ``.urdf.xacro`` file to expand; default, the package's top-level file.
    :raises xacro.XacroException: on an error in the file.
    """
    doc = xacro.process_file(str(path or urdf_dir() / TOP_LEVEL), mappings={'prefix': prefix})
    return doc.toprettyxml(indent='  ')
