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
and the tools on every file they read or write (:func:`check_section`).

A whole section can miss too: ``/**/indx/force_controller:`` or ``/hand/load_cel_driver:``
names no node, so none of its values applies. :func:`section_reports` sorts a file's sections
for one hand: a section that matches none of the hand's nodes is reported with the nearest
node names (a WARN; ``strict_parameters`` refuses it); one that matches only nodes of the
hand it does not start (a finger left out, the other muscle driver, the simulator on
hardware), or the hand's nodes in another namespace (a file shared by two hands), is said at
INFO. The hand runs it at start-up, composed (:mod:`tcp_muscle_control.nodes.hand`) and under
launch (``launch/hand.launch.py``). Nothing here imports ROS.
"""

from dataclasses import dataclass
import difflib
import functools
import logging
from typing import Any, Tuple

from tcp_muscle_control.hand_names import FINGERS, join
from tcp_muscle_control.params.files import ConfigError, pattern_matches
from tcp_muscle_control.params.spec import AUTOSTART_PARAM, ParameterError, STRICT_PARAM

#: Parameters rclpy declares on every node (its time source and type description service).
RCLPY_NODE_PARAMS = ('use_sim_time', 'start_type_description_service')
#: How many of the nearest declared names a report lists.
NEAREST_COUNT = 3
#: Every node of one hand, relative to its namespace (which of them run depends on options).
HAND_NODES = (('dac_driver', 'pwm_driver', 'muscle_sim', 'load_cell_driver', 'gripper_actions',
               'hand_state', 'robot_state_publisher')
              + tuple(f'{finger}/force_controller' for finger in FINGERS))
#: Sections no node reads but the tools do (``identify``'s model, given with the hand's file).
TOOL_SECTIONS = tuple(f'{finger}/identified_model' for finger in FINGERS)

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
    found = undeclared(pfile.node_params(node_name), own_names(specs), node_name)
    if found and strict:
        raise ConfigError(f'{pfile.path}: {refusal(found, "")}')
    for item in found:
        (warn or _log.warning)(f'{pfile.path}: {item.message()}')
    return found


def hand_nodes(namespace):
    """Return the full names of every node a hand in ``namespace`` can run."""
    return [join(namespace, *relative.split('/')) for relative in HAND_NODES]


def _token_matches(token, name):
    return token == '**' or pattern_matches('/' + token, '/' + name)


def _another_hands(section):
    """Say whether ``section`` ends in a hand node's relative name (another namespace's)."""
    tokens = section.strip('/').split('/')
    for relative in HAND_NODES:
        want = relative.split('/')
        if len(tokens) >= len(want) and all(
                _token_matches(t, w) for t, w in zip(tokens[-len(want):], want)):
            return True
    return False


def section_reports(pfile, namespace, started):
    """
    Sort the sections of a params file that apply to none of a hand's started nodes.

    :param pfile: a :class:`~tcp_muscle_control.params.files.ParamFile` (one file, so the
        reports name it).
    :param namespace: the hand's namespace.
    :param started: the full names of the nodes the hand starts.
    :return: ``(unmatched, idle)``, one text per section: ``unmatched`` for each section
        that matches none of the hand's nodes, with the nearest node names (its values
        apply to nothing: a WARN, or a refusal in strict mode); ``idle`` for each that
        matches only nodes of the hand it does not start, or hand nodes of another
        namespace (INFO).
    """
    every = hand_nodes(namespace)
    unmatched, idle = [], []
    for section, _ in pfile.sections:
        if any(pattern_matches(section, node) for node in started):
            continue
        if any(pattern_matches(section, join(namespace, *relative.split('/')))
               for relative in TOOL_SECTIONS):
            idle.append(f'{pfile.path}: section {section!r} is read by the tools (the model '
                        'identify writes), by no node')
            continue
        absent = [node for node in every if pattern_matches(section, node)]
        if absent:
            idle.append(f'{pfile.path}: section {section!r} is for {", ".join(absent)}, '
                        'which this hand does not start; its values are not used')
        elif _another_hands(section):
            idle.append(f'{pfile.path}: section {section!r} is for a hand in another '
                        f'namespace than {namespace}; not used here')
        else:
            # Wildcards read as this hand's namespace for the comparison.
            near = difflib.get_close_matches(section.replace('/**', namespace, 1),
                                             sorted(every), n=NEAREST_COUNT, cutoff=0.6)
            unmatched.append(
                f'{pfile.path}: section {section!r} matches none of the nodes of the hand '
                f'in {namespace}, so none of its values applies; '
                + (f'nearest node names: {", ".join(near)}' if near
                   else 'no node name is near it'))
    return unmatched, idle
