"""
The description's expanded URDF (where ``urdf/`` is and its dimensions: :mod:`.dimensions`).

The expansion runs the real xacro (``xacro.process_file``), so a robot's ``$(find
tcp_muscle_control)`` include and this module read the same files.
"""

import xacro

from tcp_muscle_control.description.dimensions import (DIMENSIONS, load_dimensions, MACRO,
                                                       PACKAGE, TOP_LEVEL, urdf_dir)

#: Kept here too: the names this module has always had.
__all__ = ['DIMENSIONS', 'expand', 'load_dimensions', 'MACRO', 'PACKAGE', 'TOP_LEVEL',
           'urdf_dir']


def expand(prefix='', path=None):
    """
    Return the expanded URDF of the top-level file as XML text.

    :param prefix: starts every link and joint name (the xacro argument ``prefix``).
    :param path: the ``.urdf.xacro`` file to expand; default, the package's top-level file.
    :raises xacro.XacroException: on an error in the file.
    """
    doc = xacro.process_file(str(path or urdf_dir() / TOP_LEVEL), mappings={'prefix': prefix})
    return doc.toprettyxml(indent='  ')
