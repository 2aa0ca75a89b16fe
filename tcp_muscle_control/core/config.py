"""
Load and validate rcl ``--params-file`` YAML (node-name keys, ``ros__parameters``).

The same file a node receives through ``--ros-args --params-file`` is read here without ROS,
so tools, tests and the tuner build exactly the controllers the nodes would. Node-name keys
may be fully qualified (``/hand/index/force_controller``), nested
(``hand: {index: {force_controller: {ros__parameters: ...}}}``) or use rcl's wildcards
(``/**`` for any namespace, ``*`` for one name). Sections apply in file order, a later match
overriding an earlier one, as rclpy applies them. With several ``--params-file`` arguments
rcl merges the files first: a node-name key keeps the place where it first appeared and a
later file only updates its values, so a wildcard section repeated in a second file still
applies before an exact-name section of the first. ``-p name:=value`` is filed under
``/**`` and so loses to any section naming the node. Parameters nested under
``ros__parameters`` become dotted names (``tsk: {kp: 375}`` is ``tsk.kp``).
"""

from dataclasses import dataclass
import re

import yaml

from tcp_muscle_control.core.controllers import make_controller, TskParams
from tcp_muscle_control.core.model import MuscleModel
from tcp_muscle_control.core.names import controller_node, DEFAULT_NAMESPACE
from tcp_muscle_control.core.params import (check_controller_values, CONTROLLER_PARAMS,
                                            FINGERS, MODEL_PARAMS, ParameterError,
                                            validate_values)


class ConfigError(ValueError):
    """A parameter file is unreadable or invalid; the message names the file and the key."""


def controller_node_name(finger, namespace=DEFAULT_NAMESPACE):
    """Fully qualified name of a finger's force controller node in the hand ``namespace``."""
    return controller_node(namespace, finger)


def _flatten_params(tree, prefix=''):
    out = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(_flatten_params(value, name + '.'))
        else:
            out[name] = value
    return out


def _node_sections(tree, path=''):
    """Yield ``(node_pattern, params)`` in file order."""
    for key, value in tree.items():
        if key == 'ros__parameters':
            if not isinstance(value, dict):
                raise ConfigError(f'{path or "/"}: ros__parameters must be a mapping')
            yield path or '/**', _flatten_params(value)
        elif isinstance(value, dict):
            key = str(key)
            sub = key if key.startswith('/') else f'{path}/{key}'
            yield from _node_sections(value, sub)
        else:
            raise ConfigError(f'{path}/{key}: expected a node name mapping with '
                              'ros__parameters, got a value')


def _pattern_matches(pattern, node_name):
    """Match rcl's node-name wildcards: ``/**`` any namespaces, ``*`` one token."""
    if pattern in ('/**', '**'):
        return True
    regex = ''
    for part in re.split(r'(/\*\*|\*)', pattern):
        if part == '/**':
            regex += '(/[^/]+)*'
        elif part == '*':
            regex += '[^/]+'
        else:
            regex += re.escape(part)
    return re.fullmatch(regex, node_name) is not None


class ParamFile:
    """
    Parsed ``--params-file`` argument(s): the parameters each node would receive.

    :param path: a file to read, or a sequence of files given in that order (``--params-file
        a.yaml --params-file b.yaml``), merged as rcl merges them: a node-name key keeps the
        place where it first appeared and a later file only updates its values.
    :raises ConfigError: when a file cannot be read or is not a params file.
    """

    def __init__(self, path):
        paths = [str(p) for p in path] if isinstance(path, (list, tuple)) else [str(path)]
        if not paths:
            raise ConfigError('no parameter file given')
        self.path = ', '.join(paths)
        merged = {}
        for one in paths:
            for pattern, params in self._read(one):
                merged.setdefault(pattern, {}).update(params)
        self.sections = list(merged.items())

    @staticmethod
    def _read(path):
        try:
            with open(path, encoding='utf-8') as stream:
                tree = yaml.safe_load(stream)
        except OSError as exc:
            raise ConfigError(f'{path}: cannot read: {exc.strerror}') from None
        except yaml.YAMLError as exc:
            raise ConfigError(f'{path}: not valid YAML: {exc}') from None
        if not isinstance(tree, dict):
            raise ConfigError(f'{path}: expected a mapping of node names')
        try:
            return list(_node_sections(tree))
        except ConfigError as exc:
            raise ConfigError(f'{path}: {exc}') from None

    def node_params(self, node_name):
        """Return the parameters that apply to ``node_name`` (fully qualified)."""
        out = {}
        for pattern, params in self.sections:
            if _pattern_matches(pattern, node_name):
                out.update(params)
        return out


@dataclass(frozen=True)
class FingerConfig:
    """Validated controller settings of one finger (parameter name -> value)."""

    finger: str
    values: dict

    @property
    def kind(self):
        return self.values['controller']

    @property
    def period_s(self):
        return self.values['sample_period_s']

    @property
    def max_force_n(self):
        return self.values['max_force_n']

    @property
    def tsk(self):
        v = self.values
        return TskParams(v['tsk.v_max_v'], v['tsk.m_nb_n'], v['tsk.sigma_nb_n'],
                         v['tsk.sigma_s_n'], v['tsk.m_pb_n'], v['tsk.sigma_pb_n'],
                         v['tsk.kp'], v['tsk.ki'])

    def controller_gains(self):
        v = self.values
        return {'open_loop_gain': v['open_loop.gain_v2_per_n'], 'p_kp': v['p.kp'],
                'fp_kf': v['fp.kf'], 'fp_kp': v['fp.kp'], 'pi_kp': v['pi.kp'],
                'pi_ki': v['pi.ki'], 'tsk': self.tsk, 'output_limit_v': v['output_limit_v'],
                'anti_windup': v['anti_windup'], 'tracking_time_s': v['tracking_time_s']}

    def make_controller(self, kind=None):
        """Build the configured controller (or another ``kind`` with the same gains)."""
        return make_controller(kind or self.kind, self.controller_gains(), self.period_s)


def controller_values(raw, context=''):
    """
    Validate a controller node's raw parameter mapping.

    Keys that are not controller parameters (``use_sim_time``, other nodes' settings shared
    through ``/**``) are ignored here; the node itself rejects unknown ones it is given.

    :raises ParameterError: naming the parameter and its allowed range.
    """
    names = {s.name for s in CONTROLLER_PARAMS}
    values = validate_values(CONTROLLER_PARAMS, {k: v for k, v in raw.items() if k in names},
                             context)
    check_controller_values(values, context)
    return values


def load_finger_config(path, finger, namespace=DEFAULT_NAMESPACE):
    """
    Read one finger's controller configuration from a params file.

    :param path: a params file path or a :class:`ParamFile`.
    :param finger: the finger.
    :param namespace: the hand's namespace: the sections that apply are those a controller
        ``<namespace>/<finger>/force_controller`` would receive.
    :raises ConfigError: naming the file, the node and the offending parameter.
    """
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    node = controller_node_name(finger, namespace)
    raw = dict(pfile.node_params(node))
    raw.setdefault('finger', finger)
    try:
        values = controller_values(raw, node)
        if values['finger'] != finger:
            raise ParameterError(f'{node}: parameter \'finger\' is {values["finger"]!r}')
    except ParameterError as exc:
        raise ConfigError(f'{pfile.path}: {exc}') from None
    return FingerConfig(finger, values)


def load_hand_config(path, namespace=DEFAULT_NAMESPACE):
    """Return ``{finger: FingerConfig}`` for the five fingers of the hand in ``namespace``."""
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    return {finger: load_finger_config(pfile, finger, namespace) for finger in FINGERS}


def load_model(path, node_name='/hand/muscle_sim', finger=None):
    """
    Read the muscle model from a params file.

    ``model.a_c``/``model.b_c`` apply to every finger; ``<finger>.model.a_c`` overrides them
    for one finger.

    :raises ConfigError: naming the offending parameter.
    """
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    raw = pfile.node_params(node_name)
    values = {}
    for spec in MODEL_PARAMS:
        key = f'{finger}.{spec.name}' if finger and f'{finger}.{spec.name}' in raw else spec.name
        try:
            values[spec.name] = spec.check(raw[key]) if key in raw else spec.default
        except ParameterError as exc:
            raise ConfigError(f'{pfile.path}: {node_name}: {exc}') from None
    period = raw.get('sample_period_s', 0.2)
    return MuscleModel.from_continuous(values['model.a_c'], values['model.b_c'], 1.0, 0.0,
                                       float(period))
