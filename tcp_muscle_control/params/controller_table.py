"""
The force controller's parameter table: ``CONTROLLER_PARAMS`` and the defaults it is built on.

A module of its own, below :mod:`tcp_muscle_control.params.controller` (the cross-field rules,
the loaders and :class:`~tcp_muscle_control.params.controller.FingerConfig`, which re-exports
the table), so that :mod:`tcp_muscle_control.params.declared` can list every node's names
without importing the loaders that use it.
"""

import math

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.spec import float_param as _f, ParamSpec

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
    ParamSpec('mpc.adapt', False, "MPC: estimate the muscle's first-order model online "
              '(recursive least squares on a, b, a force-dependent gain and an offset) and '
              'predict with it; an implausible estimate falls back to mpc.model.*. Needs a '
              'first-order mpc.model.'),
    _f('mpc.adapt_forgetting', 0.998, 'MPC online estimator: forgetting factor lambda (the '
       'memory is about 1 / (1 - lambda) excited samples).', 0.5, 1.0, positive=True),
    _f('mpc.adapt_threshold', 0.03, 'MPC online estimator: relative change of the '
       "estimate's time constant or gain that moves the prediction model.", 0.0, 1.0,
       positive=True),
    _f('mpc.adapt_gain_drift', 0.1, 'MPC observer with mpc.adapt: standard deviation of the '
       'per-sample change of the relative gain error (mpc.gain_drift without it): the '
       "estimate's gain is a fit the error follows within a rise.", 0.0, 1.0),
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
    ParamSpec('estimate_dir', '', 'Where ~/save_estimate writes <finger>.yaml, the model the '
              'adaptive MPC (mpc.adapt) predicts with, as a params-file fragment; relative to '
              "the node's working directory ('': saving refused).", read_only=True),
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
