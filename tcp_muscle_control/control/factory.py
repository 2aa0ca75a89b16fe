"""
Building a control law from its kind and a flat gain mapping.

Apart from :mod:`~tcp_muscle_control.control.laws` so that the MPC (which is a law too) and
the classic laws import one way: ``factory`` -> ``laws``, ``mpc`` -> ``laws``.
"""

from tcp_muscle_control.control.laws import (FeedforwardPController, OpenLoopController,
                                             PController, PIController, TskController)
from tcp_muscle_control.control.mpc import MpcController

CONTROLLER_TYPES = ('open_loop', 'p', 'fp', 'pi', 'tsk', 'mpc')


def make_controller(kind, gains, period_s=0.2):
    """
    Build a controller from a kind name and a flat gain mapping.

    :param kind: one of ``CONTROLLER_TYPES``.
    :param gains: mapping with the keys of ``FingerConfig.controller_gains()``
        (:mod:`tcp_muscle_control.params.controller`): ``open_loop_gain``, ``p_kp``,
        ``fp_kf``, ``fp_kp``, ``pi_kp``, ``pi_ki``, ``tsk`` (a :class:`TskParams`),
        ``output_limit_v``, ``anti_windup``,
        ``tracking_time_s``, ``mpc`` (a :class:`~tcp_muscle_control.control.mpc.MpcParams`),
        ``mpc_model`` (a MuscleModel, or None for Table 2).
    :raises ValueError: for an unknown kind or invalid gains.
    """
    limit = gains.get('output_limit_v')
    aw = gains.get('anti_windup', 'none')
    tt = gains.get('tracking_time_s', 1.0)
    if kind == 'open_loop':
        return OpenLoopController(gains['open_loop_gain'], period_s, limit)
    if kind == 'p':
        return PController(gains['p_kp'], period_s, limit)
    if kind == 'fp':
        return FeedforwardPController(gains['fp_kf'], gains['fp_kp'], period_s, limit)
    if kind == 'pi':
        return PIController(gains['pi_kp'], gains['pi_ki'], period_s, limit, aw, tt)
    if kind == 'tsk':
        return TskController(gains['tsk'], period_s, aw, tt)
    if kind == 'mpc':
        return MpcController(gains['mpc'], gains.get('mpc_model'), period_s)
    raise ValueError(f'controller must be one of {CONTROLLER_TYPES}, got {kind!r}')
