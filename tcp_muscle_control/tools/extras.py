"""
The tools' optional packages: what a robot install may lack, and the one line that says so.

The nodes need none of these (package.xml's ``exec_depend``). The tools that do say which
package to install and exit with status 2 instead of a traceback. setup.py's
``extras_require`` holds the same names (``pip install '.[tools]'`` installs them all).
"""

import importlib
import sys

#: import name -> (setup.py extra, what ``pip install`` takes).
OPTIONAL = {
    'rosbags': ('bags', 'rosbags==0.11.9'),
    'cma': ('tune', 'cma'),
    'matplotlib': ('plots', 'matplotlib'),
    'psutil': ('bench', 'psutil'),
    'mujoco': ('mujoco', 'mujoco-core==4.2.0'),
}
EXIT_MISSING = 2


class MissingPackage(Exception):
    """An optional package a tool needs is not installed; the message says how to get it."""

    def __init__(self, tool, name, reason=None):
        extra, pip_name = OPTIONAL[name]
        super().__init__(
            f'{tool}: {reason}' if reason else
            f'{tool}: needs the Python package {name}, which is not installed: '
            f"pip install {pip_name} (from a source checkout: pip install '.[{extra}]')")
        self.name = name


def require(tool, *names):
    """
    Import each optional package ``names`` needs, or raise :class:`MissingPackage`.

    Called before a tool starts any work, so it fails at once rather than at the end.
    """
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError:
            raise MissingPackage(tool, name) from None


def missing_from(exc, tool):
    """
    Turn an ImportError of an optional package into :class:`MissingPackage`.

    An installed package of a version the package refuses (``exc.wrong_version``, the bag
    storage's rosbags check) keeps the refusal's own message.

    :return: the :class:`MissingPackage`, or ``None`` when ``exc`` is about another module.
    """
    name = (getattr(exc, 'name', None) or '').split('.')[0]
    if name not in OPTIONAL:
        return None
    return MissingPackage(tool, name, str(exc) if getattr(exc, 'wrong_version', False) else None)


def exit_if_missing(exc, tool):
    """
    Exit with status 2 and one line when ``exc`` is a missing optional package; else re-raise.

    For a tool module whose own imports need the package: ``try`` the imports, and call this
    from ``except ImportError``.
    """
    missing = missing_from(exc, tool)
    if missing is None:
        raise exc
    print(missing, file=sys.stderr)
    raise SystemExit(EXIT_MISSING)


def report(missing):
    """Print a :class:`MissingPackage` as the tool's one error line; return the exit status."""
    print(missing, file=sys.stderr)
    return EXIT_MISSING
