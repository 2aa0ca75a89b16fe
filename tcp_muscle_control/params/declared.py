"""
Which parameter names the package's nodes declare, and the check of the names a node is given.

A params file or a ``-p`` override that names a parameter no node declares (``tsk.kpp`` for
``tsk.kp``, ``controler`` for ``controller``) would leave the node on a value its user did not
mean, silently. :func:`undeclared` compares the names given to one node with the names it
declares:

* a name the node declares is in use;
* a name another node of the package declares is not a typo: a ``/**:`` section sets
  ``sample_period_s`` or ``sim_bus`` for every node, and the nodes that do not have it ignore
  it quietly;
* any other name is reported as an :class:`Undeclared`, with the nearest names the node does
  declare.

The set of every node's names is derived from the nodes' tables in this package
(:func:`node_tables`), never written out by hand, plus the two parameters rclpy itself
declares on every node, :data:`~tcp_muscle_control.params.spec.STRICT_PARAM` and
:data:`~tcp_muscle_control.params.spec.AUTOSTART_PARAM`. The nodes run
the check at start-up (:mod:`tcp_muscle_control.nodes.parameters`), the params-file loaders
and the tools on every file they read or write (:func:`check_section`). Nothing here imports
ROS.
"""

from dataclasses import dataclass
import difflib
import functools
import logging
from typing import Any, Tuple

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.spec import AUTOSTART_PARAM, ParameterError, STRICT_PARAM

#: Parameters rclpy declares on every node (its time source and type description service).
RCLPY_NODE_PARAMS = ('use_sim_time', 'start_type_description_service')
#: How many of the nearest declared names a report lists.
NEAREST_COUNT = 3

_log = logging.getLogger(__name__)


def node_tables():
    """
    Return ``{node name: specs}``: every node of the package and the parameters it declares.

    The tables are imported here, on a call only: a controller's process, whose given names
    are all its own in the usual case, never loads the drivers' tables.
    """
    from tcp_muscle_control.params import dac, load_cell, muscle_sim, pwm
    from tcp_muscle_control.params.controller_table import CONTROLLER_PARAMS
    model = {s.name: s.default for s in muscle_sim.MODEL_PARAMS}
    sim = list(muscle_sim.MUSCLE_SIM_PARAMS)
    for finger in FINGERS:
        sim.extend(muscle_sim.finger_specs(finger, model))
    return {'force_controller': CONTROLLER_PARAMS, 'dac_driver': dac.all_specs(),
            'pwm_driver': pwm.all_specs(), 'load_cell_driver': load_cell.all_specs(),
            'muscle_sim': tuple(sim)}


def own_names(specs):
    """Return the names a node with the table ``specs`` declares, rclpy's and strict's too."""
    return (frozenset(s.name for s in specs) | frozenset(RCLPY_NODE_PARAMS)
            | {STRICT_PARAM.name, AUTOSTART_PARAM.name})


@functools.lru_cache(maxsize=1)
def package_names():
    """Return every name some node of the package declares."""
    names = set()
    for specs in node_tables().values():
        names |= own_names(specs)
    return frozenset(names)


@dataclass(frozen=True)
class Undeclared:
    """
    One given name that no node of the package declares.

    :param node: the node it was given to (fully qualified), or its section in a file.
    :param name: the parameter name as given (a file's nested keys joined by dots).
    :param value: the value given.
    :param nearest: the node's declared names nearest to it, nearest first.
    """

    node: str
    name: str
    value: Any
    nearest: Tuple[str, ...]

    def message(self):
        """Return the one-line report: the key, the node and the nearest declared names."""
        near = (f'nearest declared: {", ".join(self.nearest)}' if self.nearest
                else 'no declared name is near it')
        return (f'{self.node}: parameter {self.name!r} (given {self.value!r}) is declared by '
                f'no node of tcp_muscle_control and has no effect; {near}')


def nearest(name, declared, count=NEAREST_COUNT):
    """Return up to ``count`` of ``declared`` nearest to ``name``, nearest first."""
    return tuple(difflib.get_close_matches(name, sorted(declared), n=count, cutoff=0.6))


def undeclared(given, declared, node):
    """
    Return an :class:`Undeclared` for each name in ``given`` that no node of the package declares.

    :param given: ``{name: value}`` given to the node (params files, ``-p``).
    :param declared: the names the node declares.
    :param node: the node's fully qualified name, for the reports.
    """
    declared = frozenset(declared)
    foreign = [n for n in given if n not in declared]
    if not foreign:
        return []
    known = package_names()
    return [Undeclared(node, name, given[name], nearest(name, declared))
            for name in sorted(foreign) if name not in known]


def refusal(found, why=f'{STRICT_PARAM.name} is true'):
    """Return the ParameterError that refuses ``found`` (non-empty), ``why`` in brackets."""
    return ParameterError('; '.join(u.message() for u in found) + (f' ({why})' if why else ''))


def check_section(pfile, node_name, specs, strict=False, warn=None):
    """
    Check the names a params file gives the node ``node_name`` against its table ``specs``.

    :param pfile: a :class:`~tcp_muscle_control.params.files.ParamFile`.
    :param strict: raise instead of warning.
    :param warn: called with each report's text (default: a warning on this module's logger,
        which prints on stderr when logging is not configured).
    :return: the :class:`Undeclared` found (empty when strict, or it raises).
    :raises ConfigError: when ``strict`` and a name is undeclared, naming the file.
    """
    from tcp_muscle_control.params.files import ConfigError
    found = undeclared(pfile.node_params(node_name), own_names(specs), node_name)
    if found and strict:
        raise ConfigError(f'{pfile.path}: {refusal(found, "")}')
    for item in found:
        (warn or _log.warning)(f'{pfile.path}: {item.message()}')
    return found
