"""
One parameter binding for every node: spec tables in, ROS parameters out, changes whole.

The tables are :class:`~tcp_muscle_control.params.spec.ParamSpec` tuples of
:mod:`tcp_muscle_control.params`; this module is the only place that turns them into ROS
parameters, and it uses rclpy's public API only.

* :func:`declare_parameters` declares a table at start-up. Each parameter is first declared
  with a permissive descriptor, which lets rclpy hand over whatever ``--params-file`` or
  ``-p`` gave (an integer for a float, a value out of range); the pure spec then checks it,
  so a bad value raises ``ParameterError`` with the same message the params-file loader gives
  (naming the parameter, the value and its range), and an integer given for a float is the
  float it means. The parameter is then declared again with its real descriptor
  (description, range, read-only flag) and the checked value.
* :class:`ParameterBinding` guards run-time changes in rclpy's three stages (ros2/demos
  ``set_parameters_callback.py``): the pre-set callback turns an integer for a float
  parameter into the float (``ros2 param set ... pi.kp 300``); the on-set callback only
  validates, with the pure checks, every changed value against its spec and then the node's
  cross-field rule on the complete candidate; the post-set callback applies what was
  validated. A change is applied whole or refused whole.
* The binding also checks, once per node, the names the process's params files and ``-p``
  overrides give the node (:func:`given_parameters`) against those it declares
  (:func:`check_given`, :mod:`tcp_muscle_control.params.declared`): a name no node of the
  package declares is logged as a WARN with the nearest declared names, or, with the
  node's ``strict_parameters`` true, refuses the start (``ParameterError``, exit status 2).
* :func:`check_sections` does the same for whole sections of the hand's params files that
  name none of its nodes (:func:`~tcp_muscle_control.params.declared.section_reports`).
"""

import sys

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from tcp_muscle_control.params.declared import refusal, section_reports, undeclared
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.spec import ParameterError, STRICT_PARAM

_INT_MAX = 2 ** 63 - 1
_FLOAT_MAX = sys.float_info.max


def _param_type(spec):
    kind = spec.kind
    if kind is bool:
        return ParameterType.PARAMETER_BOOL
    if kind is int:
        return ParameterType.PARAMETER_INTEGER
    if kind is float:
        return ParameterType.PARAMETER_DOUBLE
    if kind is str:
        return ParameterType.PARAMETER_STRING
    first = spec.default[0] if spec.default else ''
    if isinstance(first, bool):
        return ParameterType.PARAMETER_BOOL_ARRAY
    if isinstance(first, int):
        return ParameterType.PARAMETER_INTEGER_ARRAY
    if isinstance(first, float):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    return ParameterType.PARAMETER_STRING_ARRAY


def descriptor(spec):
    """
    Build the ``ParameterDescriptor`` of one spec.

    The range is inclusive, as ROS ranges are; an exclusive minimum is enforced by the spec's
    own check and stated in the description.
    """
    desc = ParameterDescriptor(
        name=spec.name, type=_param_type(spec), read_only=spec.read_only,
        description=f'{spec.description} Allowed: {spec.allowed()}.')
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.kind is float and (spec.minimum is not None or spec.maximum is not None):
        desc.floating_point_range = [FloatingPointRange(
            from_value=-_FLOAT_MAX if spec.minimum is None else float(spec.minimum),
            to_value=_FLOAT_MAX if spec.maximum is None else float(spec.maximum), step=0.0)]
    elif spec.kind is int and (spec.minimum is not None or spec.maximum is not None):
        desc.integer_range = [IntegerRange(
            from_value=-_INT_MAX if spec.minimum is None else int(spec.minimum),
            to_value=_INT_MAX if spec.maximum is None else int(spec.maximum), step=1)]
    return desc


def given_value(node, name, default):
    """
    Return the start-up value of parameter ``name`` (``default`` when none was given), as is.

    The parameter is declared with a permissive descriptor and withdrawn again: rclpy's
    public way to read what ``--params-file`` or ``-p`` gave, before any type or range check.
    """
    value = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    return value


def start_up_values(node, specs, defaults=None, context=''):
    """
    Return ``{name: value}`` of ``specs`` as given at start-up, checked; declare nothing.

    Every value is read through a permissive declaration that is withdrawn again, so the
    caller can run its cross-field rules before anything is declared for good.

    :param defaults: ``{name: value}`` replacing a spec's default when nothing is given (a
        default derived at run time, such as the sim bus of the namespace).
    :param context: prefix of error messages (the node's name), or '' for none.
    :raises ParameterError: naming the parameter, the value given and its allowed range.
    """
    defaults = defaults or {}
    prefix = f'{context}: ' if context else ''
    values = {}
    for spec in specs:
        given = given_value(node, spec.name, defaults.get(spec.name, spec.default))
        try:
            values[spec.name] = spec.check(given)
        except ParameterError as exc:
            raise ParameterError(prefix + str(exc)) from None
    return values


def declare_checked(node, specs, values):
    """Declare every spec with its descriptor and the checked ``values[name]``."""
    for spec in specs:
        node.declare_parameter(spec.name, values[spec.name], descriptor(spec),
                               ignore_override=True)
    return values


def declare_parameters(node, specs, defaults=None, context=''):
    """
    Declare every spec as a parameter of ``node``; return ``{name: value}``.

    :param node: an ``rclpy.node.Node`` (constructed with its parameter overrides).
    :param specs: a tuple of ParamSpec (per-finger tables: ``params.spec.per_finger``).
    :param defaults: optional ``{name: value}`` replacing a spec's default when nothing is
        given.
    :param context: prefix of error messages, or '' for none.
    :raises ParameterError: naming the parameter, the value given and its allowed range.
    """
    return declare_checked(node, specs, start_up_values(node, specs, defaults, context))


def given_parameters(node):
    """
    Return ``{name: value}``: what the process's params files and ``-p`` give ``node``.

    rclpy parses them, with rcl's node-name matching, for every node it builds, but declares
    only what a node asks for. A short-lived probe node of the same name and namespace in the
    same context declares them all (``automatically_declare_parameters_from_overrides``) and
    they are read back with ``get_parameters_by_prefix``: rclpy's public API only, and the
    node itself is left as it is. The probe has no rosout publisher and no parameter or type
    description services; it is destroyed at once. Its declarations are announced on
    ``/parameter_events`` under the node's name, as the node's own are.
    """
    probe = Node(node.get_name(), namespace=node.get_namespace(), context=node.context,
                 enable_rosout=False, start_parameter_services=False,
                 parameter_overrides=[Parameter('start_type_description_service', value=False)],
                 automatically_declare_parameters_from_overrides=True)
    try:
        return {name: param.value for name, param in probe.get_parameters_by_prefix('').items()}
    finally:
        probe.destroy_node()


def check_given(node, strict):
    """
    Report the names given to ``node`` that no node of the package declares; return them.

    Call it once every parameter of the node is declared. Each is logged as a WARN naming
    the key, the node and the nearest declared names.

    :param strict: refuse instead: raise with the same reports.
    :return: the :class:`~tcp_muscle_control.params.declared.Undeclared` found.
    :raises ParameterError: when ``strict`` and a name is undeclared.
    """
    here = node.get_fully_qualified_name()
    try:
        given = given_parameters(node)
    except ValueError as exc:
        # rclpy declares no override without a type: an empty list in a params file.
        text = (f'{here}: the parameters given to this node cannot be listed ({exc}; an '
                'empty list in a params file has no type), so their names are not checked')
        if strict:
            raise ParameterError(f'{text} ({STRICT_PARAM.name} is true)') from None
        node.get_logger().warning(text)
        return []
    found = undeclared(given, node.get_parameters_by_prefix(''), here)
    if found and strict:
        raise refusal(found)
    for item in found:
        node.get_logger().warning(item.message())
    return found


def params_files(ros_args):
    """Return the paths given as ``--params-file PATH`` in rcl arguments, in order."""
    return [ros_args[i + 1] for i, arg in enumerate(ros_args[:-1]) if arg == '--params-file']


def check_sections(paths, namespace, nodes, logger, also=()):
    """
    Report the sections of the params files that name none of a hand's nodes.

    One WARN per such section, with the nearest node names; one INFO per section for a node
    of the hand that is not started (or the hand's nodes in another namespace). Strict
    when any of ``nodes`` has ``strict_parameters`` true.

    :param paths: the params files, in order.
    :param nodes: the hand's started nodes.
    :param also: full names of further started nodes (spun elsewhere).
    :param logger: an rclpy logger.
    :return: the texts of the sections that match no node.
    :raises ParameterError: when strict and a section matches no node.
    """
    started = [node.get_fully_qualified_name() for node in nodes] + list(also)
    strict = any(node.has_parameter(STRICT_PARAM.name)
                 and node.get_parameter(STRICT_PARAM.name).value for node in nodes)
    found = []
    for path in paths:
        unmatched, idle = section_reports(ParamFile(path), namespace, started)
        for text in idle:
            logger.info(text)
        found += unmatched
    if found and strict:
        raise ParameterError('; '.join(found) + f' ({STRICT_PARAM.name} is true)')
    for text in found:
        logger.warning(text)
    return found


class ParameterBinding:
    """
    Validate run-time changes in the on-set callback, apply them in the post-set callback.

    :param node: the node whose parameters are bound (declared already).
    :param specs: the ParamSpec tables the node declared.
    :param values: the current ``{name: value}``.
    :param check: optional cross-field rule ``check(candidate, changes)`` with the complete
        candidate configuration and the changed values; it raises ParameterError to refuse,
        changes nothing, and may return a validated object for ``apply``.
    :param apply: optional ``apply(changes, candidate, validated)``, called after a change
        was accepted, with what ``check`` returned.
    :raises ParameterError: when a name given to the node is declared by no node of the
        package and the node's ``strict_parameters`` is true (:func:`check_given`).
    """

    def __init__(self, node, specs, values, check=None, apply=None):
        here = node.get_fully_qualified_name()
        if node.has_parameter(STRICT_PARAM.name):
            # A managed node configured again: checked when it was first bound.
            self.undeclared = []
        else:
            strict = declare_parameters(node, (STRICT_PARAM,), context=here)
            #: The given names no node of the package declares (logged at start-up).
            self.undeclared = check_given(node, strict[STRICT_PARAM.name])
        # strict_parameters stays out of the table: read-only, rclpy refuses any change.
        self.table = {s.name: s for s in specs}
        self.values = dict(values)
        self._check = check
        self._apply = apply
        self._validated = None
        self._node = node
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def close(self):
        """Remove the callbacks (a managed node's cleanup; its next configure binds anew)."""
        self._node.remove_pre_set_parameters_callback(self._pre_set)
        self._node.remove_on_set_parameters_callback(self._on_set)
        self._node.remove_post_set_parameters_callback(self._post_set)

    def validate(self, params):
        """
        Return ``(candidate, changes, validated)`` for ``params``, or raise; change nothing.

        :raises ParameterError: on a read-only, out-of-range or inconsistent value.
        """
        candidate = dict(self.values)
        changes = {}
        for param in params:
            spec = self.table.get(param.name)
            if spec is None:
                continue
            if spec.read_only:
                raise ParameterError(f'parameter {param.name!r} is read-only (wiring); '
                                     'restart the node to change it')
            changes[param.name] = candidate[param.name] = spec.check(param.value)
        validated = None
        if self._check is not None and changes:
            validated = self._check(candidate, changes)
        return candidate, changes, validated

    def _pre_set(self, params):
        out = []
        for param in params:
            spec = self.table.get(param.name)
            if (spec is not None and spec.kind is float
                    and param.type_ == Parameter.Type.INTEGER):
                param = Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
            out.append(param)
        return out

    def _on_set(self, params):
        try:
            self._validated = (tuple(params), self.validate(params))
        except ParameterError as exc:
            self._validated = None
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        staged, self._validated = self._validated, None
        if staged is not None and staged[0] == tuple(params):
            candidate, changes, validated = staged[1]
        else:
            candidate, changes, validated = self.validate(params)
        changes = {n: v for n, v in changes.items() if self.values.get(n) != v}
        self.values = candidate
        if changes and self._apply is not None:
            self._apply(changes, candidate, validated)
