"""
The force controller's parameters: its table, its cross-field rules, and :class:`FingerConfig`.

``CONTROLLER_PARAMS`` (:mod:`~tcp_muscle_control.params.controller_table`, re-exported here)
is what every controller node declares and what the params-file loader checks files against;
:func:`controller_values` validates a raw mapping, and :class:`FingerConfig` turns validated
values into the control law
(:mod:`tcp_muscle_control.control.factory`). A finger loop revises its configuration through
:meth:`FingerConfig.revised`, so the loop itself needs no schema.
"""

from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from tcp_muscle_control.control.factory import make_controller
from tcp_muscle_control.control.finger_loop import FingerLoop
from tcp_muscle_control.control.laws import TskParams
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.control.mpc import MpcParams, resample
from tcp_muscle_control.hand_names import controller_node, DEFAULT_NAMESPACE, FINGERS
from tcp_muscle_control.params.controller_table import CONTROLLER_PARAMS, MPC_MAX_ORDER
from tcp_muscle_control.params.declared import check_section
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import ParameterError, validate_values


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
    if values['mpc.horizon'] < values['mpc.control_moves']:
        raise ParameterError(
            f'{prefix}parameters mpc.horizon and mpc.control_moves: need mpc.horizon >= '
            f'mpc.control_moves, got {values["mpc.horizon"]!r} and '
            f'{values["mpc.control_moves"]!r}')
    check_mpc_model(values, prefix)
    if values['mpc.adapt'] and len(values['mpc.model.b_d']) != 1:
        raise ParameterError(
            f'{prefix}parameter mpc.adapt: needs a first-order mpc.model (1 value in '
            f'mpc.model.b_d), got order {len(values["mpc.model.b_d"])}')


def check_mpc_model(values, prefix=''):
    """
    Check the shapes of ``mpc.model.*``: n*n, n and n finite numbers, 1 <= n <= 5.

    :raises ParameterError: naming the parameters.
    """
    names = ('mpc.model.a_d', 'mpc.model.b_d', 'mpc.model.c_d')
    try:
        a, b, c = ([float(x) for x in values[name]] for name in names)
    except (TypeError, ValueError):
        raise ParameterError(f'{prefix}parameters {", ".join(names)} must be lists of '
                             'numbers') from None
    n = len(b)
    if not (1 <= n <= MPC_MAX_ORDER and len(a) == n * n and len(c) == n):
        raise ParameterError(
            f'{prefix}parameters {", ".join(names)}: need n*n, n and n values with 1 <= n <= '
            f'{MPC_MAX_ORDER}, got {len(a)}, {n} and {len(c)}')
    if not all(math.isfinite(x) for x in a + b + c):
        raise ParameterError(f'{prefix}parameters {", ".join(names)} must be finite')


def controller_node_name(finger, namespace=DEFAULT_NAMESPACE):
    """Fully qualified name of a finger's force controller node in the hand ``namespace``."""
    return controller_node(namespace, finger)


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

    @property
    def mpc(self):
        v = self.values
        return MpcParams(v['mpc.v_max_v'], v['mpc.horizon'], v['mpc.control_moves'],
                         v['mpc.move_weight'], v['mpc.rate_limit_v2_per_s'],
                         v['mpc.measurement_noise_n'], v['mpc.process_noise_n'],
                         v['mpc.disturbance_drift_n'], v['mpc.gain_uncertainty'],
                         v['mpc.gain_drift'], v['mpc.adapt'], v['mpc.adapt_forgetting'],
                         v['mpc.adapt_threshold'], v['mpc.adapt_gain_drift'])

    @property
    def mpc_model(self):
        """The MPC's prediction model (``mpc.model.*``), at its own period."""
        return mpc_model_of(self.values)

    def controller_gains(self):
        v = self.values
        return {'mpc': self.mpc, 'mpc_model': self.mpc_model,
                'open_loop_gain': v['open_loop.gain_v2_per_n'], 'p_kp': v['p.kp'],
                'fp_kf': v['fp.kf'], 'fp_kp': v['fp.kp'], 'pi_kp': v['pi.kp'],
                'pi_ki': v['pi.ki'], 'tsk': self.tsk, 'output_limit_v': v['output_limit_v'],
                'anti_windup': v['anti_windup'], 'tracking_time_s': v['tracking_time_s']}

    def make_controller(self, kind=None):
        """Build the configured controller (or another ``kind`` with the same gains)."""
        return make_controller(kind or self.kind, self.controller_gains(), self.period_s)

    def revised(self, changes, context, highest_target_n=None):
        """
        Return this configuration with ``changes`` applied, validated whole.

        :param changes: ``{name: value}`` for the parameters that change.
        :param context: the controller node's name, for messages.
        :param highest_target_n: the highest target still to come, N; ``max_force_n`` may not
            drop below it.
        :raises ParameterError: naming the parameter and its allowed range.
        """
        unknown = sorted(set(changes) - set(self.values))
        if unknown:
            raise ParameterError(f'{context}: unknown parameter(s) {", ".join(unknown)}')
        merged = dict(self.values)
        merged.update(changes)
        new = controller_values(merged, context)
        if new['finger'] != self.values['finger']:
            raise ParameterError(f"{context}: parameter 'finger' is read-only")
        if highest_target_n is not None and highest_target_n > new['max_force_n']:
            raise ParameterError(
                f"{context}: parameter 'max_force_n': got {new['max_force_n']!r}, below the "
                f'active setpoint {highest_target_n!r} N; send a lower setpoint first')
        return FingerConfig(self.finger, new)


def mpc_model_of(values):
    """Return the MuscleModel of the ``mpc.model.*`` values (shapes already checked)."""
    n = len(values['mpc.model.b_d'])
    return MuscleModel(np.asarray(values['mpc.model.a_d'], dtype=float).reshape(n, n),
                       values['mpc.model.b_d'], values['mpc.model.c_d'], 0.0,
                       values['mpc.model.period_s'])


def mpc_model_values(model):
    """Return the ``mpc.model.*`` parameter values that name ``model`` (D must be 0)."""
    return {'mpc.model.a_d': [float(x) for x in model.a.reshape(-1)],
            'mpc.model.b_d': [float(x) for x in model.b.reshape(-1)],
            'mpc.model.c_d': [float(x) for x in model.c.reshape(-1)],
            'mpc.model.period_s': float(model.period_s)}


def _check_mpc_model_dynamics(values, context):
    prefix = f'{context}: ' if context else ''
    try:
        model = resample(mpc_model_of(values), values['sample_period_s'])
    except ValueError as exc:
        raise ParameterError(f'{prefix}parameters mpc.model.*: {exc}') from None
    cb = float(model.c[0] @ model.b[:, 0])
    if not (np.max(np.abs(model.poles)) < 1.0 and model.dc_gain > 0.0 and cb > 0.0):
        raise ParameterError(f'{prefix}parameters mpc.model.*: the model must be stable with '
                             f'a positive DC gain and C B > 0 (poles {model.poles}, DC gain '
                             f'{model.dc_gain:.6g}, C B {cb:.6g})')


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
    _check_mpc_model_dynamics(values, context)
    return values


def finger_config(finger, raw, node_name=None):
    """
    Build a finger's configuration from raw parameter values (missing ones take defaults).

    :param node_name: the controller's fully qualified name, for messages (default: the
        finger's controller in the default namespace).
    :raises ParameterError: naming the parameter and its allowed range.
    """
    raw = dict(raw)
    raw.setdefault('finger', finger)
    node_name = node_name or controller_node(DEFAULT_NAMESPACE, finger)
    values = controller_values(raw, node_name)
    if values['finger'] != finger:
        raise ParameterError(f"parameter 'finger' is {values['finger']!r}, not {finger!r}")
    return FingerConfig(finger, values)


def make_finger_loop(finger, raw, node_name=None):
    """
    Build a :class:`~tcp_muscle_control.control.finger_loop.FingerLoop` from raw values.

    :raises ParameterError: naming the parameter and its allowed range.
    """
    node_name = node_name or controller_node(DEFAULT_NAMESPACE, finger)
    return FingerLoop(finger_config(finger, raw, node_name), node_name)


def load_finger_config(path, finger, namespace=DEFAULT_NAMESPACE, strict=False):
    """
    Read one finger's controller configuration from a params file.

    A name the file gives the controller that no node of the package declares is a warning
    (:func:`~tcp_muscle_control.params.declared.check_section`), as the node would log it.

    :param path: a params file path or a :class:`ParamFile`.
    :param finger: the finger.
    :param namespace: the hand's namespace: the sections that apply are those a controller
        ``<namespace>/<finger>/force_controller`` would receive.
    :param strict: refuse such a name, as the node with ``strict_parameters`` true would.
    :raises ConfigError: naming the file, the node and the offending parameter.
    """
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    node = controller_node_name(finger, namespace)
    check_section(pfile, node, CONTROLLER_PARAMS, strict)
    raw = dict(pfile.node_params(node))
    raw.setdefault('finger', finger)
    try:
        values = controller_values(raw, node)
        if values['finger'] != finger:
            raise ParameterError(f'{node}: parameter \'finger\' is {values["finger"]!r}')
    except ParameterError as exc:
        raise ConfigError(f'{pfile.path}: {exc}') from None
    return FingerConfig(finger, values)


def write_finger_fragment(path, text, finger, namespace=DEFAULT_NAMESPACE):
    """
    Write a params-file fragment of one finger's controller, read back strictly first.

    The text is read as the file would be, and refused, with nothing written, when it names
    a parameter no node of the package declares or a value the controller refuses; the file
    written is then read back the same way.

    :return: the finger's :class:`FingerConfig` from the file.
    :raises ConfigError: naming the file, the node and the parameter.
    :raises OSError: when the file cannot be written.
    """
    load_finger_config(ParamFile.from_text(text, path), finger, namespace, strict=True)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(text)
    return load_finger_config(path, finger, namespace, strict=True)


def load_hand_config(path, namespace=DEFAULT_NAMESPACE, strict=False):
    """Return ``{finger: FingerConfig}`` for the five fingers of the hand in ``namespace``."""
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    return {finger: load_finger_config(pfile, finger, namespace, strict) for finger in FINGERS}


def estimate_fragment(controller, finger):
    """
    Return the params-file YAML text that makes the MPC start from its online estimate.

    The ``mpc.model.*`` of the model an adaptive MPC (``mpc.adapt``) predicts with now, in
    a ``/**/<finger>/force_controller`` section as ``identify`` writes its model; write it
    with :func:`write_finger_fragment` (read back strictly) and give it after the hand's
    config.
    """
    values = mpc_model_values(controller.model)
    est = controller.estimator.estimate

    def numbers(name):
        return '[' + ', '.join(f'{v:.10g}' for v in values[name]) + ']'

    return '\n'.join([
        f'# Online estimate of the {finger} muscle (mpc.adapt): time constant '
        f'{est.tau_s:.4g} s, DC gain {est.dc_gain_at(0.0):.6g} N/V^2, '
        f'{controller.estimator.updates} updates, {controller.estimator.fallbacks} fallbacks.',
        f'/**/{finger}/force_controller:', '  ros__parameters:', '    mpc:', '      model:',
        f'        a_d: {numbers("mpc.model.a_d")}', f'        b_d: {numbers("mpc.model.b_d")}',
        f'        c_d: {numbers("mpc.model.c_d")}',
        f'        period_s: {values["mpc.model.period_s"]:.10g}']) + '\n'


def save_estimate(controller, finger, directory):
    """
    Write an adaptive MPC's model to ``<directory>/<finger>.yaml`` (``~/save_estimate``).

    :return: ``(success, message)``: the path written, or why nothing was.
    """
    if getattr(controller, 'estimator', None) is None:
        return False, f'{finger}: the controller does not adapt (mpc.adapt); nothing saved'
    if not directory:
        return False, f'{finger}: estimate_dir is not set; nothing saved'
    path = Path(directory) / f'{finger}.yaml'
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_finger_fragment(path, estimate_fragment(controller, finger), finger)
    except (OSError, ConfigError) as exc:
        return False, f'{finger}: cannot write {path}: {exc}'
    return True, f'{finger}: estimate written to {path}'
