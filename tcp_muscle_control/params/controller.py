"""
The force controller's parameters: its table, its cross-field rules, and :class:`FingerConfig`.

``CONTROLLER_PARAMS`` is what every controller node declares and what the params-file loader
checks files against; :func:`controller_values` validates a raw mapping, and
:class:`FingerConfig` turns validated values into the control law
(:mod:`tcp_muscle_control.control.factory`). A finger loop revises its configuration through
:meth:`FingerConfig.revised`, so the loop itself needs no schema.
"""

from dataclasses import dataclass
import math

import numpy as np

from tcp_muscle_control.control.factory import make_controller
from tcp_muscle_control.control.finger_loop import FingerLoop
from tcp_muscle_control.control.laws import TskParams
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.control.mpc import MpcParams, resample
from tcp_muscle_control.hand_names import controller_node, DEFAULT_NAMESPACE, FINGERS
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import (float_param as _f, ParameterError, ParamSpec,
                                            validate_values)

# Table 2 of the paper: 1 / DC gain of the nominal muscle, about 42.6 V**2/N.
OPEN_LOOP_GAIN_DEFAULT = 1.0 / (0.004313 / 0.1837)

# The MPC observer's defaults: the paper's noise (4 mN uniform) and disturbance (50 mN
# uniform) as standard deviations.
MPC_MEASUREMENT_NOISE_N = 0.004 / math.sqrt(12.0)
MPC_PROCESS_NOISE_N = 0.05 / math.sqrt(12.0)
# Table 2 discretised (ZOH) at T = 0.2 s, the MPC's default prediction model.
MPC_MODEL_DEFAULT = {'a_d': (0.9639267237193206,), 'b_d': (0.0008469463287891665,),
                     'c_d': (1.0,), 'period_s': 0.2}
MPC_MAX_ORDER = 5

CONTROLLER_PARAMS = (
    ParamSpec('finger', 'index', 'Finger this controller drives.', choices=FINGERS,
              read_only=True),
    ParamSpec('controller', 'tsk', 'Control law: open_loop, p, fp, pi, tsk or mpc. Switching '
              'resets the integral (the MPC estimate) bumplessly (the first output of the new '
              'law equals the last output of the old one).',
              choices=('open_loop', 'p', 'fp', 'pi', 'tsk', 'mpc')),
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
    _f('mpc.v_max_v', 5.5, 'MPC voltage ceiling V_max, V: the input constraint is 0 <= u <= '
       'V_max**2.', 0.0, 30.0, positive=True),
    ParamSpec('mpc.horizon', 20, 'MPC prediction horizon N_p, samples.', 1, 200),
    ParamSpec('mpc.control_moves', 3, 'MPC free moves N_c (the last one held to the end of '
              'the horizon); the solver enumerates 3**N_c active sets.', 1, 6),
    _f('mpc.move_weight', 0.0, 'MPC weight of a V**2 move relative to the squared force it '
       'makes in one sample, (C B du)**2; 0 for none (time-optimal).', 0.0, 1.0e6),
    _f('mpc.rate_limit_v2_per_s', 0.0, 'MPC limit on the change of V**2, V**2/s (for muscle '
       'life); 0 for none.', 0.0, 1.0e6),
    _f('mpc.measurement_noise_n', MPC_MEASUREMENT_NOISE_N, 'MPC observer: standard deviation '
       'of the force measurement noise, N (paper: 4 mN peak to peak uniform).', 0.0, 1.0,
       positive=True),
    _f('mpc.process_noise_n', MPC_PROCESS_NOISE_N, 'MPC observer: standard deviation of the '
       'white force disturbance entering through the input path, N (paper: uniform on '
       '[-50 mN, 0]).', 0.0, 10.0),
    _f('mpc.disturbance_drift_n', 0.0003, 'MPC observer: standard deviation of the '
       'per-sample change of the slow (offset) disturbance, N; larger is faster and noisier.',
       0.0, 10.0, positive=True),
    _f('mpc.gain_uncertainty', 0.25, 'MPC observer: prior standard deviation of the '
       "muscle's relative gain error at start, dimensionless; 0 trusts the model's gain.",
       0.0, 2.0),
    _f('mpc.gain_drift', 0.03, 'MPC observer: standard deviation of the per-sample change of '
       'the relative gain error, dimensionless.', 0.0, 1.0),
    ParamSpec('mpc.model.a_d', list(MPC_MODEL_DEFAULT['a_d']), 'MPC prediction model A_D, '
              'row-major n*n (n <= 5; default Table 2 at 0.2 s; identify writes an identified '
              'model here).'),
    ParamSpec('mpc.model.b_d', list(MPC_MODEL_DEFAULT['b_d']), 'MPC prediction model B_D, '
              'N/V**2, n values.'),
    ParamSpec('mpc.model.c_d', list(MPC_MODEL_DEFAULT['c_d']), 'MPC prediction model C_D, '
              'n values (D_D = 0).'),
    _f('mpc.model.period_s', MPC_MODEL_DEFAULT['period_s'], 'Sample period of the MPC model, '
       's; resampled (through its continuous equivalent) when it differs from '
       'sample_period_s.', 0.0, 10.0, positive=True),
    ParamSpec('stale_timeout_periods', 5, 'Stale-measurement watchdog k: when no force sample '
              'has arrived for k * sample_period_s, the controller outputs 0 V**2, resets '
              'its integral and reports an ERROR until samples resume.', 1, 1000),
    _f('settle_band_n', 0.002, 'Settling band, N: the finger is settled once |target - '
       'force| has stayed within it for settle_dwell_s with a still target.', 0.0, 10.0,
       positive=True),
    _f('settle_dwell_s', 0.6, 'Settling dwell, s of sample time: how long the error must '
       'stay within settle_band_n before the finger reports settled.', 0.0, 60.0),
    _f('status_period_s', 0.1, 'Period of the force_status message, s of sample time (0: at '
       'every sample); a change of mode or target is published at once whatever it is.',
       0.0, 10.0),
)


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
                         v['mpc.gain_drift'])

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
