"""
Parameter schemas: one table per node, the single source of names, defaults, ranges and docs.

Nodes declare their ROS parameters from these tables (with a ``ParameterDescriptor`` carrying
the description and range); the YAML loader validates files against the same tables, so a
value that a node would refuse is refused by the loader with the same message.
"""

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Optional, Tuple

FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')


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


def _f(name, default, description, lo=None, hi=None, positive=False, read_only=False):
    return ParamSpec(name, float(default), description, lo, hi, None, read_only, positive)


# Table 2 of the paper: 1 / DC gain of the nominal muscle, about 42.6 V**2/N.
OPEN_LOOP_GAIN_DEFAULT = 1.0 / (0.004313 / 0.1837)

CONTROLLER_PARAMS = (
    ParamSpec('finger', 'index', 'Finger this controller drives.', choices=FINGERS,
              read_only=True),
    ParamSpec('controller', 'tsk', 'Control law: open_loop, p, fp, pi or tsk. Switching '
              'resets the integral bumplessly (the first output of the new law equals the '
              'last output of the old one).', choices=('open_loop', 'p', 'fp', 'pi', 'tsk')),
    _f('sample_period_s', 0.2, 'Nominal sample period T, s: the integral advances e*T per '
       'received sample.', 0.001, 10.0, positive=True),
    _f('max_force_n', 0.2, 'Largest setpoint accepted, N; larger setpoints are rejected.',
       0.0, 10.0, positive=True),
    _f('output_limit_v', 12.0, 'Voltage ceiling of the p, fp, pi and open-loop laws, V (the '
       'command is capped at its square). TSK is capped at tsk.v_max_v.', 0.0, 30.0,
       positive=True),
    ParamSpec('anti_windup', 'none', 'Integral anti-windup of pi and tsk: none '
              '(paper-faithful), conditional (conditional integration) or back_calculation.',
              choices=('none', 'conditional', 'back_calculation')),
    _f('tracking_time_s', 1.0, 'Back-calculation tracking time constant, s.', 0.0, 1000.0,
       positive=True),
    _f('open_loop.gain_v2_per_n', OPEN_LOOP_GAIN_DEFAULT, 'Open-loop gain K, V**2/N: u = K r '
       '(default 1 / DC gain of Table 2).', 0.0, 10000.0),
    _f('p.kp', 300.0, 'P gain K_p, V**2/N: u = K_p e.', 0.0, 10000.0),
    _f('fp.kf', 43.0, 'FP feedforward gain K_f, V**2/N.', 0.0, 10000.0),
    _f('fp.kp', 300.0, 'FP proportional gain K_p, V**2/N: u = K_f r + K_p e.', 0.0, 10000.0),
    _f('pi.kp', 300.0, 'PI proportional gain K_p, V**2/N.', 0.0, 10000.0),
    _f('pi.ki', 70.0, 'PI integral gain K_i, V**2/(N s): u = K_p e + K_i h.', 0.0, 10000.0),
    _f('tsk.v_max_v', 5.5, 'TSK Rule 3 voltage V_max, V (Table 6).', 0.0, 30.0,
       positive=True),
    _f('tsk.m_nb_n', -0.1, 'Mean of "negative large", N (< 0).', -10.0, 0.0),
    _f('tsk.sigma_nb_n', 0.010, 'Standard deviation of "negative large", N.', 0.0, 10.0,
       positive=True),
    _f('tsk.sigma_s_n', 0.020, 'Standard deviation of "small", N.', 0.0, 10.0, positive=True),
    _f('tsk.m_pb_n', 0.037, 'Mean of "positive large", N (> 0).', 0.0, 10.0, positive=True),
    _f('tsk.sigma_pb_n', 0.002, 'Standard deviation of "positive large", N.', 0.0, 10.0,
       positive=True),
    _f('tsk.kp', 375.0, 'TSK Rule 2 proportional gain k_p, V**2/N.', 0.0, 10000.0),
    _f('tsk.ki', 75.0, 'TSK Rule 2 integral gain k_i, V**2/(N s).', 0.0, 10000.0),
    ParamSpec('stale_timeout_periods', 5, 'Stale-measurement watchdog k: when no force sample '
              'has arrived for k * sample_period_s, the controller outputs 0 V**2, resets '
              'its integral and reports an ERROR until samples resume.', 1, 1000),
)

MODEL_PARAMS = (
    _f('model.a_c', -0.1837, 'Continuous pole A_C of the first-order muscle model, 1/s '
       '(Table 2).', -100.0, 0.0),
    _f('model.b_c', 0.004313, 'Continuous input gain B_C, N/(V**2 s) (Table 2).', 0.0, 10.0,
       positive=True),
)

# The drivers' and the simulator's bus: the nodes of one simulated hand share it.
SIM_BUS_PARAM = ParamSpec(
    'sim_bus', '', 'Name of the shared-memory sim bus (sim backend); empty: the one of the '
    'namespace (tcp_muscle_sim for /hand, tcp_muscle_sim_<ns> otherwise), so two simulated hands '
    'need no setting.', read_only=True)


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


def check_controller_values(values, context=''):
    """
    Cross-field rules of the controller parameters, beyond each one's own range.

    :raises ParameterError: naming the parameters involved.
    """
    prefix = f'{context}: ' if context else ''
    if not values['tsk.m_nb_n'] < 0.0 < values['tsk.m_pb_n']:
        raise ParameterError(
            f'{prefix}parameters tsk.m_nb_n and tsk.m_pb_n: need tsk.m_nb_n < 0 < tsk.m_pb_n, '
            f'got {values["tsk.m_nb_n"]!r} and {values["tsk.m_pb_n"]!r}')
