"""
Parameter schemas: the :class:`ParamSpec` every node's table is made of, and its checks.

Each node's table lives beside this module (``controller``, ``dac``, ``load_cell``, ``pwm``,
``muscle_sim``): the single source of names, defaults, ranges and docs. Nodes declare their
ROS parameters from these tables (with a ``ParameterDescriptor`` carrying the description
and range); the YAML loader validates files against the same tables, so a
value that a node would refuse is refused by the loader with the same message.
"""

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Optional, Tuple

from tcp_muscle_control.hand_names import FINGERS


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the parameter and its allowed range."""


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default, allowed range or choices, and a description.

    ``minimum``/``maximum`` are inclusive bounds for numbers; ``choices`` lists the allowed
    strings; ``read_only`` marks wiring that cannot change at run time.
    """

    name: str
    default: Any
    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    choices: Optional[Tuple[str, ...]] = None
    read_only: bool = False
    exclusive_minimum: bool = False

    @property
    def kind(self):
        """The Python type of the value: bool, int, float, str, or list."""
        return type(self.default)

    def allowed(self):
        """Return the allowed range as text, for error messages."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind is bool:
            return 'true or false'
        if self.kind in (int, float):
            lo = '-inf' if self.minimum is None else f'{self.minimum:g}'
            hi = 'inf' if self.maximum is None else f'{self.maximum:g}'
            return f'{"(" if self.exclusive_minimum else "["}{lo}, {hi}]'
        return f'a {self.kind.__name__}'

    def check(self, value):
        """
        Return ``value`` converted to the parameter's type, or raise.

        :raises ParameterError: naming the parameter and its allowed range.
        """
        kind = self.kind
        try:
            if kind is bool:
                if not isinstance(value, bool):
                    raise TypeError
                out = value
            elif kind is int:
                if isinstance(value, bool) or not float(value).is_integer():
                    raise TypeError
                out = int(value)
            elif kind is float:
                if isinstance(value, bool):
                    raise TypeError
                out = float(value)
                if not math.isfinite(out):
                    raise ValueError
            elif kind is str:
                if not isinstance(value, str):
                    raise TypeError
                out = value
            else:
                out = list(value)
        except (TypeError, ValueError):
            raise ParameterError(
                f'parameter {self.name!r}: got {value!r}, expected {self.allowed()}') from None
        if self.choices and out not in self.choices:
            raise ParameterError(
                f'parameter {self.name!r}: got {out!r}, expected {self.allowed()}')
        if kind in (int, float):
            low_bad = self.minimum is not None and (
                out <= self.minimum if self.exclusive_minimum else out < self.minimum)
            if low_bad or (self.maximum is not None and out > self.maximum):
                raise ParameterError(
                    f'parameter {self.name!r}: got {out!r}, expected {self.allowed()}')
        return out


def float_param(name, default, description, lo=None, hi=None, positive=False,
                read_only=False):
    """Return a float parameter in ``[lo, hi]`` (``(lo, hi]`` when ``positive``)."""
    return ParamSpec(name, float(default), description, lo, hi, None, read_only, positive)


def int_param(name, default, description, lo, hi, read_only=False):
    """Return an integer parameter in ``[lo, hi]``; wiring passes ``read_only=True``."""
    return ParamSpec(name, int(default), description, lo, hi, None, read_only)


# The drivers' and the simulator's bus: the nodes of one simulated hand share it.
SIM_BUS_PARAM = ParamSpec(
    'sim_bus', '', 'Name of the shared-memory sim bus (sim backend); empty: the one of the '
    'namespace (tcp_muscle_sim for /hand, tcp_muscle_sim_<ns> otherwise), so two simulated hands '
    'need no setting.', read_only=True)

#: Every node declares it (nodes.parameters): a given name no node of the package declares
#: refuses the start instead of being logged (params.declared).
STRICT_PARAM = ParamSpec(
    'strict_parameters', False, 'Refuse to start (exit status 2) when a params file or -p '
    'gives this node a parameter that no node of the package declares (a misspelled name); '
    'false: log it as a WARN and run.', read_only=True)


#: Every managed node (drivers and controllers, nodes.lifecycle) declares it.
AUTOSTART_PARAM = ParamSpec(
    'autostart', True, 'Configure and activate this node as it starts; false: it waits '
    'unconfigured, no output driven, for a lifecycle manager or ros2 lifecycle set.',
    read_only=True)


def per_finger(specs, finger, defaults=None):
    """
    Return ``specs`` renamed ``<finger>.<name>``, for a node that declares one table per finger.

    :param defaults: ``{name: default}`` replacing some defaults for this finger (e.g. its
        channel or SPI device), by the unprefixed name.
    """
    defaults = defaults or {}
    return tuple(dataclasses.replace(s, name=f'{finger}.{s.name}',
                                     default=defaults.get(s.name, s.default)) for s in specs)


def with_fingers(node_specs, finger_specs):
    """Return ``node_specs`` followed by ``finger_specs(finger)`` for every finger."""
    out = list(node_specs)
    for finger in FINGERS:
        out.extend(finger_specs(finger))
    return tuple(out)


def check_own_per_finger(values, name, context='', what='channel'):
    """
    Refuse two fingers with the same ``<finger>.<name>`` (wiring each finger needs alone).

    :raises ParameterError: naming both parameters.
    """
    prefix = f'{context}: ' if context else ''
    seen = {}
    for finger in FINGERS:
        value = values[f'{finger}.{name}']
        if value in seen:
            raise ParameterError(f'{prefix}parameters {seen[value]}.{name} and '
                                 f'{finger}.{name}: both are {value}; each finger needs its '
                                 f'own {what}')
        seen[value] = finger


def node_values(specs, raw, context, check):
    """
    Validate a node's raw parameters against ``specs``, fill in defaults, apply ``check``.

    Unrelated keys (``sample_period_s`` from a ``/**`` section) are ignored.

    :param check: the node's cross-field rule ``check(values, context)``.
    :raises ParameterError: naming the parameter and its allowed range.
    """
    names = {s.name for s in specs}
    values = validate_values(specs, {k: v for k, v in raw.items() if k in names}, context)
    check(values, context)
    return values


def spec_table(specs):
    """Return ``{name: spec}`` for a tuple of specs."""
    return {s.name: s for s in specs}


def validate_values(specs, values, context=''):
    """
    Check a mapping of parameter values against ``specs``; fill in defaults.

    :param values: ``{name: value}``; unknown names are an error.
    :param context: a prefix for messages, e.g. the node name.
    :return: a complete ``{name: value}`` with every value converted.
    :raises ParameterError: on an unknown name or an invalid value.
    """
    table = spec_table(specs)
    prefix = f'{context}: ' if context else ''
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParameterError(f'{prefix}unknown parameter(s) {", ".join(unknown)}')
    out = {}
    for name, spec in table.items():
        try:
            out[name] = spec.check(values[name]) if name in values else spec.default
        except ParameterError as exc:
            raise ParameterError(prefix + str(exc)) from None
    return out
