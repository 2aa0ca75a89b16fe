"""
Everything one finger's control step decides, without ROS: the pure core of force_controller.

The ``force_controller`` node is a thin shell over :class:`FingerLoop`, and the offline
regression replays recorded topics through the same class, so a bag replayed here gives the
commands the node gave. Time is injected: every method that needs it takes seconds as a float
(ROS time in the node, the recorded stamps in a replay).

API (all a finger needs)::

    loop = FingerLoop(load_finger_config('config/hbs2_hand.yaml', 'index'))
    loop.set_setpoint(0.07)              # raises SetpointError with the reason
    loop.follow(profile, start_s)        # a ForceProfile (control.trajectory) from start_s on
    u_v2 = loop.on_sample(measured_n, stamp_s, received_s)   # one step per sample
    loop.set_enabled(False)              # -> 0.0: publish it now; later steps give 0
    loop.set_estop(True)                 # -> 0.0; latched, setpoint forgotten
    loop.reset_integral()
    loop.reconfigure({'pi.ki': 60.0})    # raises ParameterError; applied at the next step
    reason = loop.check_stale(now_s)     # not None -> publish 0 and report the reason
    st = loop.status(now_s)              # level, message, key/values for diagnostics

Rules the loop enforces (the node documents them to users):

* **Sample-synchronous.** :meth:`on_sample` takes exactly one controller step per sample and
  the integral advances ``e[n] T`` with the *nominal* ``T`` (``sample_period_s``), as in the
  paper, whatever the actual interval was. A sample that arrives late is used when it arrives.
  A gap in the sample stamps longer than 1.5 T counts ``round(gap / T) - 1`` missed samples
  (reported, level WARN for :data:`RECENT_S`); nothing is extrapolated for them. A sample
  whose stamp is not newer than the previous one (duplicate or out of order) is dropped:
  :meth:`on_sample` returns None and no command is due.
* **Output.** 0 V**2 whenever there is no setpoint, the finger is disabled, the e-stop is
  latched, or the measurement is not finite; the integral is held at zero meanwhile so that
  nothing winds up. A target of 0 N releases the muscle: 0 V**2, and the law is reset at
  every such sample (its integral, the MPC's estimate), as when idle, while the target
  still counts for the settled rule. No command can pull a muscle below its passive force, so a
  law driven to 0 N by a loaded muscle only integrates its cooling: with the paper's PI
  integral (no anti-windup) a 0 N hold of some seconds after a 15 mN grasp left the next
  ramp's output at 0 for more than 3 s. Otherwise the configured law's output, in
  ``[0, ceiling]``.
* **Setpoints** hold until replaced. NaN, +-inf, negative values and values above
  ``max_force_n`` are refused, and so is any setpoint while the e-stop is latched.
* **Trajectories** (:meth:`follow`, a :class:`~tcp_muscle_control.control.trajectory.
  ForceProfile`): from its start time the target is the profile interpolated at each
  sample's stamp, then its last point, held. A setpoint or a newer trajectory replaces it.
  The checks of setpoints apply to every point, and the whole profile is refused or kept.
* **Target and settled.** The target of a step is the setpoint or the trajectory's value at
  the sample stamp (:attr:`setpoint_n` holds it). The finger is settled when the error has
  stayed within ``settle_band_n`` for ``settle_dwell_s`` of sample time while the target
  stood still (:class:`~tcp_muscle_control.control.trajectory.SettleMonitor`); every accepted
  target clears it, and it is never set while stale, faulted, disabled or e-stopped.
  :meth:`mode` names the state (:data:`~tcp_muscle_control.control.trajectory.MODES`).
* **E-stop.** :meth:`set_estop` (True) latches 0 V**2 and forgets the setpoint; releasing
  does not restore it: a new setpoint must be sent.
* **Stale measurement.** :meth:`check_stale` reports a fault when no sample was received for
  ``stale_timeout_periods * sample_period_s`` (counted from the first call when no sample has
  arrived yet); the loop then outputs 0 and resets its integral. The setpoint is kept; control
  resumes with the next sample, bumplessly: an integrating law (pi, tsk) is preset
  (``bumpless_transfer``) so that its first output, for the setpoint and the fresh
  measurement, is the last command that drove the finger before the samples stopped. An
  e-stop, a disable or an integral reset during the outage cancels that (the law starts from
  zero); a law without state (open_loop, p, fp) and a TSK law whose small-error rule has no
  weight at the fresh error cannot be preset.
* **Sample intervals.** Before each step the law is told the time since the previous
  sample's stamp (``ForceController.sample_interval``): the last command was held that long.
  The MPC's estimator predicts over it; the other laws ignore it.
* **Actuation delay.** A command reaches the muscle some time after its sample was taken:
  the sample's transport, the step, the command's transport and the DAC write (about 40 ms
  between processes on the benchmark machine, a fifth of a period). When the actuator's
  reports carry their arrival time (:meth:`on_applied`), the time from the last sample's stamp
  to the first report after its command is passed on with the interval, and the MPC predicts
  the command before it held until then. A replay without reports passes none.
* **Reconfiguration** is validated in full (:func:`~tcp_muscle_control.params.files.
  controller_values`, plus: ``finger`` is read-only and ``max_force_n`` may not drop below the
  active setpoint) and refused as a whole or accepted as a whole; an accepted change takes
  effect at the next sample. The controller is then rebuilt, which resets the integral, and
  preset bumplessly (``ForceController.bumpless_transfer``): a law with state (pi, tsk, mpc) starts
  where, given the last sample's setpoint and measurement, it reproduces the last output.
  A law without state (open_loop, p, fp) cannot be preset and may step. When the finger was
  not being driven at the last sample the new law simply starts from zero.
"""

import collections
from dataclasses import dataclass, field
import math
from typing import Dict, Optional

from tcp_muscle_control.control.trajectory import (DISABLED, ESTOP, FAULT, force_problem, IDLE,
                                                   names_problem, SETTLED, SettleMonitor, STALE,
                                                   Track, TRACKING, TrajectoryError)
from tcp_muscle_control.hand_names import controller_node, DEFAULT_NAMESPACE

# Diagnostic levels, numerically those of diagnostic_msgs/DiagnosticStatus.
OK = 0
WARN = 1
ERROR = 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}

# How long a missed sample or a bad measurement keeps the status at WARN/ERROR, s.
RECENT_S = 2.0
# Window over which the sample rate is measured, s.
RATE_WINDOW_S = 2.0
# A stamp gap above this many nominal periods counts missed samples.
GAP_PERIODS = 1.5
#: A report of the applied V**2 this far below the command means the command was not
#: applied (ceiling, thermal guard, the driver's own zeroing): the larger of the share of
#: the command and the absolute V**2 (quantisation stays well inside both).
APPLIED_REL_TOL = 0.1
APPLIED_ABS_TOL_V2 = 0.2
#: Consecutive steps without a report after which the actuator counts as lost (a dead or
#: restarting driver, an e-stop latched at the driver), not merely late.
LOST_STEPS = 2
#: Re-acquisition after a loss ends once the error is within this share of
#: ``settle_band_n`` (the integral then takes up the last of it), or changes sign, or after
#: :data:`REACQUIRE_MAX_S` of sample time.
REACQUIRE_BAND_SHARE = 0.25
REACQUIRE_MAX_S = 5.0


class SetpointError(ValueError):
    """A setpoint was refused; ``reason`` says why (the same text as the message)."""

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


def joint_setpoints_problem(names, efforts, limits_n=None):
    """
    Return why a hand-level ``<ns>/force_setpoints`` message must be refused, or None.

    The whole message is refused (by every finger) when a name is not a finger, a name
    repeats, ``efforts`` does not match ``names`` in length, or any effort is NaN, infinite,
    negative or above the ``max_force_n`` of its finger where that is known (``limits_n``):
    a grasp is never half applied for those. Each finger checks its own value against its
    own ``max_force_n`` in :meth:`FingerLoop.set_setpoint` in any case.

    :param names: the JointState's ``name``.
    :param efforts: the JointState's ``effort``, N.
    :param limits_n: ``{finger: max_force_n}`` of the fingers whose limit is known.
    """
    names = list(names)
    efforts = list(efforts)
    limits_n = limits_n or {}
    problem = names_problem(names)
    if problem:
        return problem
    if len(efforts) != len(names):
        return f'{len(names)} names but {len(efforts)} efforts'
    for name, value in zip(names, efforts):
        problem = force_problem(name, value, limits_n.get(name))
        if problem:
            return problem.replace('force ', 'effort ', 1)
    return None


@dataclass
class LoopStatus:
    """
    One finger's state for diagnostics.

    ``level`` is :data:`OK`, :data:`WARN` or :data:`ERROR`; ``message`` is the reason (the
    most severe condition); ``values`` are key/value strings for a DiagnosticStatus.
    """

    level: int
    message: str
    values: Dict[str, str] = field(default_factory=dict)


def estimate_values(controller):
    """Return the online estimate of an adaptive MPC (``mpc.adapt``) as diagnostic values."""
    est = controller.estimator
    e = est.estimate
    return {'estimate_tau_s': f'{e.tau_s:.4g}',
            'estimate_dc_gain_n_per_v2': f'{e.dc_gain_at(0.0):.6g}',
            'estimate_offset_n': f'{e.offset_n:.5f}',
            'estimate_updates': str(est.updates),
            'estimate_model_moves': str(controller.adaptations),
            'estimate_fallbacks': str(est.fallbacks),
            'estimate_last_fallback': est.last_fallback,
            'force_ceiling_n': f'{controller.force_ceiling_n:.4f}'}


class FingerLoop:
    """
    The control decisions of one finger: setpoint, enable, e-stop, steps and the watchdog.

    :param config: a validated :class:`~tcp_muscle_control.params.controller.FingerConfig`
        (``load_finger_config``, ``finger_config``
        or ``make_finger_loop`` of :mod:`tcp_muscle_control.params.controller`).
    :param node_name: the controller node's fully qualified name, for messages.
    """

    def __init__(self, config, node_name=None):
        self._config = config
        #: The controller node's fully qualified name, for messages.
        self.node_name = node_name or controller_node(DEFAULT_NAMESPACE, config.finger)
        self._pending = None
        self.controller = config.make_controller()
        self.setpoint_n: Optional[float] = None
        # The running trajectory (None: the setpoint holds), what set the target and when.
        self.track: Optional[Track] = None
        self.target_source = 'none'
        self.target_stamp_s: Optional[float] = None
        self.settle = SettleMonitor(config.values['settle_band_n'],
                                    config.values['settle_dwell_s'])
        self._last_bad_output_s: Optional[float] = None
        self._status_key = None
        self._status_s: Optional[float] = None
        self.enabled = True
        self.estopped = False
        self.stale = False
        self.last_u_v2 = 0.0
        # The command before the last one: a report may still answer it (see _check_actuator).
        self._previous_u_v2 = 0.0
        self.last_measured_n: Optional[float] = None
        self.last_stamp_s: Optional[float] = None
        self.last_received_s: Optional[float] = None
        self.last_fault = ''
        self.last_fault_s: Optional[float] = None
        self.counts = collections.Counter()
        self._watch_from_s: Optional[float] = None
        self._last_gap_s: Optional[float] = None
        self._last_bad_measure_s: Optional[float] = None
        # (setpoint, measured, u) of the last step that drove the muscle, for bumpless
        # transfer; None when the last step output 0 for a reason other than the law.
        self._active: Optional[tuple] = None
        # The last _active before a stale measurement: where control resumes from.
        self._resume: Optional[tuple] = None
        self._received = collections.deque()
        # The actuator's reports (on_applied): None until the first one arrives.
        self.applied_v2: Optional[float] = None
        self._reported = False
        self._lost_steps = 0
        self.actuator_lost = False
        # Sample time since which the integral is held while control is re-acquired.
        self._reacquire_s: Optional[float] = None
        self._reacquire_error: Optional[float] = None
        # Stale with a reporting actuator: the law kept its state through the outage.
        self._stale_hold = False
        # Paused (lifecycle inactive): the next sample re-acquires control (see pause).
        self._paused = False
        # When the first report after the last step's command arrived (received clock).
        self._applied_at_s: Optional[float] = None

    # ----------------------------------------------------------------- configuration

    @property
    def config(self):
        """The latest accepted configuration (pending until the next sample)."""
        return self._pending[0] if self._pending is not None else self._config

    @property
    def finger(self):
        return self._config.finger

    def reconfigure(self, values):
        """
        Validate a change of some parameters; apply it at the next sample.

        :param values: ``{name: value}`` for the parameters that change.
        :return: the new :class:`FingerConfig`.
        :raises ParameterError: naming the parameter and its allowed range; nothing changes.
        """
        return self.install(self.config.revised(values, self.node_name,
                                                self.highest_target_n()))

    def install(self, config, controller=None):
        """
        Take a configuration already validated (``FingerConfig.revised``) at the next sample.

        The new law is built here, in the caller's thread, not at the sample boundary: an MPC
        solves its Riccati equation and builds its prediction matrices (and imports scipy the
        first time), which took over a second of a loaded machine, a second the control loop
        would not have sampled. The sample only swaps it in.

        :param controller: the law of ``config``, built already (default: built here).
        :return: ``config``.
        """
        if controller is None:
            controller = config.make_controller()
        self._pending = (config, controller)
        return config

    def _apply_pending(self):
        if self._pending is None:
            return
        (self._config, self.controller), self._pending = self._pending, None
        self.settle.band_n = self._config.values['settle_band_n']
        self.settle.dwell_s = self._config.values['settle_dwell_s']
        if self._active is not None:
            self.controller.bumpless_transfer(self._active[2], self._active[0],
                                              self._active[1])

    # ----------------------------------------------------------------- commands

    def highest_target_n(self):
        """Return the highest target still to come (setpoint, or the trajectory's), N."""
        values = [] if self.setpoint_n is None else [self.setpoint_n]
        if self.track is not None:
            values += list(self.track.values_n)
        return max(values) if values else None

    def set_setpoint(self, force_n, stamp_s=None):
        """
        Accept a setpoint, held until replaced; it ends a running trajectory.

        :param force_n: desired force, N.
        :param stamp_s: what identifies the command (its header stamp or receive time), s;
            reported as ``target_stamp``.
        :return: the setpoint as a float.
        :raises SetpointError: for NaN, +-inf, negative, above ``max_force_n``, or while the
            e-stop is latched; the current setpoint is kept.
        """
        try:
            value = float(force_n)
        except (TypeError, ValueError):
            return self._refuse(f'setpoint {force_n!r} is not a number')
        if math.isnan(value):
            return self._refuse('setpoint is NaN')
        if math.isinf(value):
            return self._refuse(f'setpoint is {value!r}')
        if value < 0.0:
            return self._refuse(f'setpoint {value:g} N is negative')
        limit = self.config.max_force_n
        if value > limit:
            return self._refuse(f'setpoint {value:g} N is above max_force_n = {limit:g} N')
        if self.estopped:
            return self._refuse('e-stop latched: setpoint refused until released')
        self.setpoint_n = value
        self.counts['setpoints'] += 1
        self._new_target(None, 'setpoint', stamp_s)
        return value

    def follow(self, profile, start_s, stamp_s=None):
        """
        Follow this finger's part of a :class:`~.trajectory.ForceProfile`.

        The caller has run the whole-message check (``parse_profile``); here the finger's
        own limit and the e-stop are checked, on every point.

        :param profile: the profile; a profile without this finger changes nothing.
        :param start_s: absolute start time, s, on the clock of the sample stamps.
        :param stamp_s: what identifies the command (default ``start_s``), s.
        :return: the :class:`~tcp_muscle_control.control.trajectory.Track`, or None when the
            profile does not list this finger.
        :raises TrajectoryError: above ``max_force_n`` or while the e-stop is latched; the
            current target is kept.
        """
        if self.finger not in profile.fingers:
            return None
        values = profile.values(self.finger)
        limit = self.config.max_force_n
        for i, value in enumerate(values):
            reason = force_problem(self.finger, value, limit)
            if reason:
                return self._refuse(f'trajectory point {i}: {reason}', TrajectoryError)
        if self.estopped:
            return self._refuse('e-stop latched: trajectory refused until released',
                                TrajectoryError)
        prior = self.setpoint_n
        if prior is not None:
            start_n = prior
        elif self.last_measured_n is not None:
            start_n = min(max(self.last_measured_n, 0.0), limit)
        else:
            start_n = 0.0
        track = Track(start_s, profile.times_s, values, prior_n=prior, from_n=start_n)
        self.counts['trajectories'] += 1
        self._new_target(track, 'trajectory', start_s if stamp_s is None else stamp_s)
        return track

    def _new_target(self, track, source, stamp_s):
        self.track = track
        self.target_source = source
        self.target_stamp_s = None if stamp_s is None else float(stamp_s)
        self.counts['targets'] += 1
        self.settle.reset()
        self._reacquire_s = None
        self._reacquire_error = None

    def _refuse(self, reason, error=SetpointError):
        self.counts['rejected_trajectories' if error is TrajectoryError
                    else 'rejected_setpoints'] += 1
        self.last_fault = reason
        raise error(reason)

    def set_enabled(self, enabled):
        """
        Enable or disable the finger; disabled means 0 V**2 and a zero integral.

        :return: 0.0 when disabling (a command to publish at once), else None.
        """
        self.enabled = bool(enabled)
        if self.enabled:
            return None
        self._zero()
        return 0.0

    def set_estop(self, engaged):
        """
        Latch (True) or release (False) the e-stop.

        Latching outputs 0, forgets the setpoint and resets the integral; releasing leaves
        the finger idle until a new setpoint is sent.

        :return: 0.0 when latching (a command to publish at once), else None.
        """
        self.estopped = bool(engaged)
        if not self.estopped:
            return None
        self.setpoint_n = None
        self.track = None
        self.target_source = 'none'
        self._zero()
        return 0.0

    def pause(self):
        """
        Stop driving until the next sample (the node's lifecycle deactivate): 0 V**2.

        The next sample re-acquires control from the fresh force: the integral of pi and tsk
        (the command that held the target) stays held until the error is within the
        re-acquisition band (see :meth:`_check_actuator`), and the MPC starts afresh at the
        measured force (:meth:`_restart_model`). Stepped on from where it stopped, a law
        first answered the force it last saw, not the one the cooled muscle has now (the
        MPC came back 6-7 mN over, pi and tsk 1-2 mN).

        :return: 0.0, the command to publish at once.
        """
        resume = self._active
        self.last_u_v2 = self._previous_u_v2 = 0.0
        self._active = None
        self.settle.reset()
        if not self._restart_model() and resume is not None:
            self._stale_hold = True
            self._resume = resume
        self._paused = True
        return 0.0

    def _restart_model(self):
        """
        Start a model-based law (the MPC) afresh, from the next sample's force; return True.

        After a pause or an actuator outage its estimate is stale, and so is what it learnt
        of the muscle while holding: at a constant command the gain and the disturbance
        trade off unobserved, and the return move, sized with the pair it drifted to, came
        back up to 2.4 mN over on the composed hand (over 1 mN in 4 of about 25 returns);
        started afresh (at rest at the measured force, the gain's prior, a cautious first
        move), over 1 mN in 6 of about 165, at most 2.0 mN, on a machine loaded 6 to 7 times
        over. A law whose state is an integral keeps it: the command that held the target.
        Return False for those.
        """
        if self.controller.kind != 'mpc':
            return False
        self.controller.reset()
        return True

    def reset_integral(self):
        """Clear the controller's integral (and any other state of the law)."""
        self.controller.reset()
        self._active = None
        self._resume = None
        self.counts['integral_resets'] += 1

    def preset(self, u_v2, setpoint_n, measured_n):
        """
        Preset the law so that its next output for these inputs is ``u_v2`` (bumpless start).

        A pending reconfiguration is applied first, so the preset survives the next sample.
        Used when a recording starts mid-run and the integral before it is unknown.

        :return: True when the law has state to preset (pi, tsk, mpc), else False.
        """
        self._apply_pending()
        if not self.controller.integrates:
            return False
        self.controller.bumpless_transfer(float(u_v2), setpoint_n, measured_n)
        return True

    def _zero(self):
        self.controller.reset()
        self._active = None
        self._resume = None
        self.last_u_v2 = self._previous_u_v2 = 0.0
        self.settle.reset()
        self._stale_hold = False
        self._reacquire_s = None
        self._reacquire_error = None

    # ----------------------------------------------------------------- the actuator

    def on_applied(self, voltage_squared, received_s=None):
        """
        Take the driver's report of what it applied to this finger, V**2.

        From the first report on, :meth:`on_sample` checks at every step that the previous
        command was applied (see :meth:`_check_actuator`); a loop that never gets a report
        (an offline replay, a driver that does not report) runs its law as before.

        :param received_s: when the report arrived, s, on the clock of ``on_sample``'s
            ``received_s``. The first report after a command tells when it reached the
            muscle (see *Actuation delay*); None for unknown.
        """
        try:
            value = float(voltage_squared)
        except (TypeError, ValueError):
            return
        if not math.isfinite(value):
            return
        self.applied_v2 = value
        self._reported = True
        if received_s is not None and self._applied_at_s is None:
            self._applied_at_s = float(received_s)

    def _check_actuator(self, stamp_s):
        """
        Decide whether the last command was applied; hold the law where it was not.

        Not applied: no report since the command for :data:`LOST_STEPS` steps (lost: a dead
        or restarting driver, or an e-stop latched there), or a report below the command by
        more than the tolerance (a ceiling, the thermal guard, the driver's watchdog zero).
        Then the integral of an integrating law (pi, tsk) does not advance at this step,
        and the MPC's estimator predicts with what was applied (0 when nothing was
        reported). After a loss the integral stays held until the error is within
        :data:`REACQUIRE_BAND_SHARE` of ``settle_band_n`` (or changes sign, or
        :data:`REACQUIRE_MAX_S` passes, or a new target arrives): it still holds the command
        that kept the finger at its target, and the proportional part brings the force back
        without winding it up.
        """
        if self.applied_v2 is None:
            return
        commanded = self.last_u_v2
        if self._reported:
            self._lost_steps = 0
            applied = self.applied_v2
        else:
            self._lost_steps += 1
            applied = 0.0 if self._lost_steps >= LOST_STEPS else commanded
            if self._lost_steps < LOST_STEPS:
                # Not confirmed (yet): judged applied, but a model-based law predicts with
                # what was last reported. A restarting driver reports its start-up zero
                # before it hears commands; taken as applied, an unheard V_max**2 move read
                # as a muscle with no gain, and the next moves overshot by 9 mN live.
                self.controller.actuator_applied(self.applied_v2)
        self._reported = False
        lost = self._lost_steps >= LOST_STEPS
        # A report on its way may still answer the command before the last one (it crossed
        # this sample): short only when below both, so a rising command is not mistaken
        # for one the driver cut.
        expected = min(commanded, self._previous_u_v2)
        short = applied < expected - max(APPLIED_REL_TOL * expected, APPLIED_ABS_TOL_V2)
        if lost and not self.actuator_lost:
            self.counts['actuator_losses'] += 1
            self._fault('actuator lost: no applied_voltage_squared report for '
                        f'{self._lost_steps} steps: integral held', stamp_s)
        if self.actuator_lost and not lost:
            # Back: the loop commanded 0 meanwhile, the MPC starts afresh from this sample.
            self._restart_model()
        self.actuator_lost = lost
        if lost:
            self._reacquire_s = stamp_s
        if lost or short:
            self.counts['not_applied_steps'] += 1
            if lost:
                # Nothing reached the muscle: a model-based law predicts with 0. A command the
                # driver cut (ceiling, guard) is left to the law's own estimate: fed the cut
                # value, the MPC's estimator overshot a live step (test_tune_live).
                self.controller.actuator_applied(applied)
            self.controller.hold_integral()

    def _reacquiring(self, measured_n, stamp_s):
        """Return True (and hold the integral) while control is re-acquired after a loss."""
        if self._reacquire_s is None or self.actuator_lost:
            return False
        error = None if self.setpoint_n is None else self.setpoint_n - float(measured_n)
        if (error is None or not math.isfinite(error)
                or abs(error) <= REACQUIRE_BAND_SHARE * self.config.values['settle_band_n']
                or stamp_s - self._reacquire_s > REACQUIRE_MAX_S
                or (self._reacquire_error is not None
                    and (error > 0.0) != (self._reacquire_error > 0.0))):
            self._reacquire_s = None
            self._reacquire_error = None
            return False
        if self._reacquire_error is None:
            self._reacquire_error = error
        self.controller.hold_integral()
        return True

    # ----------------------------------------------------------------- the step

    def on_sample(self, measured_n, stamp_s, received_s=None):
        """
        Take one control step for a force sample.

        :param measured_n: measured force y[n], N.
        :param stamp_s: the sample's time stamp, s (used for gaps and ordering).
        :param received_s: when it arrived, s (for the watchdog and the rate); defaults to
            ``stamp_s``.
        :return: the command u[n] in V**2, or None for a dropped (not newer) sample.
        """
        stamp = float(stamp_s)
        received = stamp if received_s is None else float(received_s)
        if self.last_stamp_s is not None and not stamp > self.last_stamp_s:
            self.counts['dropped_samples'] += 1
            self._fault(f'sample stamped {stamp:.3f} s is not newer than '
                        f'{self.last_stamp_s:.3f} s: dropped', received)
            return None
        period = self._config.period_s
        interval = None
        delay = self._actuation_delay(period)
        if self.last_stamp_s is not None:
            gap = interval = stamp - self.last_stamp_s
            if gap > GAP_PERIODS * period and not self._paused:
                missed = max(int(round(gap / period)) - 1, 1)
                self.counts['missed_samples'] += missed
                self._last_gap_s = received
                self._fault(f'{missed} sample(s) missed ({gap:.3f} s gap)', received)
        self.last_stamp_s = stamp
        self.last_received_s = received
        self._received.append(received)
        self.counts['samples'] += 1
        resume = None
        if self.stale or self._paused:
            if self.stale:
                self.stale = False
                self.counts['stale_recoveries'] += 1
            self._paused = False
            resume, self._resume = self._resume, None
        self._apply_pending()
        if self.track is not None:
            self.setpoint_n = self.track.value(stamp)
        if resume is not None:
            if self._stale_hold:
                self._resume_held(measured_n, stamp)
            else:
                self._preset_resume(resume[2], measured_n)
        self._check_actuator(stamp)
        self._reacquiring(measured_n, stamp)
        if interval is not None:
            # The last command was held this long, from when it reached the muscle (a
            # model-based law predicts over it).
            self.controller.sample_interval(interval, delay)
        u = self._step(measured_n, received)
        if self.actuator_lost and u > 0.0:
            # Nothing reaches the muscle, and a driver that comes back would apply the last
            # command it gets, made for a force it could not drive (held a whole start-up,
            # it overshot by 20 mN live): 0 until a report shows the actuator back. The law
            # was stepped, so its estimate follows the samples; it is told it output 0.
            self.controller.actuator_applied(0.0)
            u = 0.0
        self._applied_at_s = None
        self._previous_u_v2, self.last_u_v2 = self.last_u_v2, u
        self._update_settle(stamp)
        return u

    def _actuation_delay(self, period_s):
        """
        Return when the last command reached the muscle, s after its sample, or None.

        The time from the last sample's arrival to the first report after its command, plus
        that sample's own transport (arrival - stamp, when between 0 and one period: the
        two clocks may differ).
        """
        if self._applied_at_s is None or self.last_received_s is None:
            return None
        delay = self._applied_at_s - self.last_received_s
        transport = self.last_received_s - self.last_stamp_s
        if 0.0 <= transport <= period_s:
            delay += transport
        return delay if delay >= 0.0 else None

    def _update_settle(self, stamp_s):
        driven = (self.setpoint_n is not None and self.enabled and not self.estopped
                  and self._active is not None)
        still = self.track is None or self.track.stationary(stamp_s)
        error = (math.nan if not driven or self.last_measured_n is None
                 else self.setpoint_n - self.last_measured_n)
        self.settle.update(stamp_s, error, still, driven)

    def _resume_held(self, measured_n, stamp_s):
        """After a stale period with the law held: re-anchor it and re-acquire control."""
        self._stale_hold = False
        try:
            measured = float(measured_n)
        except (TypeError, ValueError):
            return
        if not math.isfinite(measured) or self.setpoint_n is None:
            return
        self.controller.resume(measured)
        self._reacquire_s = stamp_s
        self._reacquire_error = None
        self.counts['held_resumes'] += 1

    def _preset_resume(self, u_v2, measured_n):
        """
        Preset the law so the first step after a stale period outputs ``u_v2`` (bumpless).

        ``u_v2`` is the last command that drove the finger before the samples stopped; the
        preset is made for the setpoint and the first fresh measurement, so the output
        resumes at that command, without the step a zero integral or the error that grew
        during the outage would give.
        """
        try:
            measured = float(measured_n)
        except (TypeError, ValueError):
            return
        if (not math.isfinite(measured) or self.setpoint_n is None or self.estopped
                or not self.enabled or not self.controller.integrates):
            return
        self.controller.bumpless_transfer(float(u_v2), self.setpoint_n, measured)
        self.counts['bumpless_resumes'] += 1

    def _step(self, measured_n, now_s):
        try:
            measured = float(measured_n)
        except (TypeError, ValueError):
            measured = math.nan
        if not math.isfinite(measured):
            self.counts['bad_measurements'] += 1
            self._last_bad_measure_s = now_s
            self._fault(f'measurement {measured_n!r} is not finite: output 0', now_s)
            self._zero()
            return 0.0
        self.last_measured_n = measured
        if self.estopped or not self.enabled or self.setpoint_n is None:
            self._zero()
            return 0.0
        if self.setpoint_n <= 0.0:
            # Released: see the module docstring's output rule.
            self.controller.reset()
            self._active = (self.setpoint_n, measured, 0.0)
            return 0.0
        u = float(self.controller.step(self.setpoint_n, measured))
        if not (math.isfinite(u) and u >= 0.0):
            self._last_bad_output_s = now_s
            self._fault(f'controller output {u!r} is invalid: output 0', now_s)
            self._zero()
            return 0.0
        self._active = (self.setpoint_n, measured, u)
        return u

    def _fault(self, reason, now_s):
        self.last_fault = reason
        self.last_fault_s = now_s

    # ----------------------------------------------------------------- watchdog

    @property
    def stale_timeout_s(self):
        """No sample for this long is a stale measurement, s."""
        cfg = self.config
        return cfg.values['stale_timeout_periods'] * cfg.period_s

    def restart_watch(self, now_s):
        """
        Watch for samples from ``now_s`` on, as at the start (the node's lifecycle activate).

        A paused loop takes no samples, so the time since the last one says nothing about the
        load cell; the stale timeout runs again from the activation.
        """
        self._watch_from_s = float(now_s)

    def check_stale(self, now_s):
        """
        Run the stale-measurement watchdog.

        :param now_s: the current time, s, on the clock of ``received_s``.
        :return: the reason when stale (publish 0 V**2), else None.
        """
        now = float(now_s)
        if self.last_received_s is None and self._watch_from_s is None:
            self._watch_from_s = now
        since = max(t for t in (self.last_received_s, self._watch_from_s) if t is not None)
        age = now - since
        if age <= self.stale_timeout_s:
            return None
        reason = (f'stale measurement: no force sample for {age:.2f} s '
                  f'(limit {self.stale_timeout_s:.2f} s): output 0')
        if not self.stale:
            self.stale = True
            self.counts['stale_events'] += 1
            self._fault(reason, now)
            resume = self._active
            if self.applied_v2 is not None and resume is not None:
                # The actuator reports what it applies: the law keeps its state (held, as
                # the muscle gets 0 now) and re-acquires control with the next sample.
                self.last_u_v2 = self._previous_u_v2 = 0.0
                self._active = None
                self.settle.reset()
                self._stale_hold = True
            else:
                self._zero()
            self._resume = resume
        return reason

    # ----------------------------------------------------------------- diagnostics

    def sample_rate_hz(self, now_s):
        """Return the samples received per second over the last :data:`RATE_WINDOW_S`."""
        while self._received and self._received[0] < now_s - RATE_WINDOW_S:
            self._received.popleft()
        return len(self._received) / RATE_WINDOW_S

    def status(self, now_s):
        """
        Return a :class:`LoopStatus` for diagnostics at time ``now_s``.

        ERROR: stale measurement, or a non-finite measurement in the last :data:`RECENT_S`.
        WARN: e-stop latched, disabled, or samples missed in the last :data:`RECENT_S`.
        OK otherwise (``idle`` without a setpoint).
        """
        now = float(now_s)
        rate = self.sample_rate_hz(now)

        def recent(t):
            return t is not None and now - t <= RECENT_S

        if self.stale:
            level, message = ERROR, 'stale measurement: output 0'
        elif recent(self._last_bad_measure_s):
            level, message = ERROR, 'non-finite measurement: output 0'
        elif self.estopped:
            level, message = WARN, 'e-stop latched: output 0'
        elif not self.enabled:
            level, message = WARN, 'disabled: output 0'
        elif recent(self._last_gap_s):
            level, message = WARN, 'samples missed'
        elif self.setpoint_n is None:
            level, message = OK, 'idle: no setpoint'
        else:
            level, message = OK, 'regulating'
        cfg = self._config
        values = {
            'controller': cfg.kind,
            'setpoint_n': 'none' if self.setpoint_n is None else f'{self.setpoint_n:.4f}',
            'measured_n': ('none' if self.last_measured_n is None
                           else f'{self.last_measured_n:.4f}'),
            'voltage_squared': f'{self.last_u_v2:.3f}',
            'integral_n_s': f'{float(getattr(self.controller, "integral_n_s", 0.0)):.5f}',
            'enabled': str(self.enabled).lower(),
            'estop': str(self.estopped).lower(),
            'stale': str(self.stale).lower(),
            'sample_rate_hz': f'{rate:.2f}',
            'nominal_rate_hz': f'{1.0 / cfg.period_s:.2f}',
            'last_fault': self.last_fault or 'none',
            'mode': self.mode(now),
            'source': self.target_source,
        }
        for key in ('samples', 'missed_samples', 'dropped_samples', 'bad_measurements',
                    'rejected_setpoints', 'rejected_trajectories', 'stale_events',
                    'actuator_losses', 'not_applied_steps'):
            values[key] = str(self.counts[key])
        estimator = getattr(self.controller, 'estimator', None)
        if estimator is not None:
            values.update(estimate_values(self.controller))
            if estimator.fallbacks and level == OK:
                level = WARN
                message = f'{message}; estimate fell back to the configured model'
        return LoopStatus(level, message, values)

    # ----------------------------------------------------------------- planner status

    def mode(self, now_s):
        """
        Return the finger's mode at ``now_s``: one of ``control.trajectory.MODES``.

        ``estop``, then ``stale`` (no sample within the stale timeout), ``fault`` (a
        non-finite measurement or controller output in the last :data:`RECENT_S`),
        ``disabled``, ``idle`` (no target: 0 V**2), ``settled``, else ``tracking``.
        """
        now = float(now_s)

        def recent(t):
            return t is not None and now - t <= RECENT_S

        if self.estopped:
            return ESTOP
        if self.stale:
            return STALE
        if recent(self._last_bad_measure_s) or recent(self._last_bad_output_s):
            return FAULT
        if not self.enabled:
            return DISABLED
        if self.setpoint_n is None:
            return IDLE
        return SETTLED if self.settle.settled else TRACKING

    def planner_status(self, now_s):
        """
        Return the ``<ns>/force_status`` content of this finger as a :class:`LoopStatus`.

        ``message`` is the mode; ``level`` OK (idle, tracking, settled), WARN (disabled,
        estop) or ERROR (stale, fault). The keys are documented in doc/planner_interface.md.
        """
        mode = self.mode(now_s)
        level = {ESTOP: WARN, DISABLED: WARN, STALE: ERROR, FAULT: ERROR}.get(mode, OK)
        target = self.setpoint_n
        measured = self.last_measured_n
        settled = mode == SETTLED

        def num(value, digits=6):
            return 'none' if value is None else f'{value:.{digits}f}'

        final = None
        if self.track is not None:
            final = self.track.values_n[-1]
        elif target is not None:
            final = target
        values = {
            'mode': mode,
            'target_n': num(target),
            'final_target_n': num(final),
            'force_n': num(measured),
            'error_n': num(None if target is None or measured is None else target - measured),
            'settled': str(settled).lower(),
            'settled_for_s': f'{self.settle.settled_for_s if settled else 0.0:.3f}',
            'source': self.target_source if target is not None or self.track else 'none',
            'target_stamp': num(self.target_stamp_s, 9),
            'trajectory_end': num(None if self.track is None else self.track.end_s, 9),
            'max_force_n': f'{self.config.max_force_n:.6f}',
            'stamp': num(self.last_stamp_s, 9),
        }
        return LoopStatus(level, mode, values)

    def status_due(self, now_s, sample_s=None):
        """
        Say whether ``<ns>/force_status`` is due now, and if so count it as published.

        Due when the mode, the target command or the settled flag changed since the last one,
        or ``status_period_s`` of sample time has passed (every sample when it is 0).

        :param now_s: the current time, s (for the mode).
        :param sample_s: the stamp of the sample just handled, s; None for a change between
            samples (a command, the watchdog).
        """
        key = (self.mode(now_s), self.counts['targets'], self.settle.settled)
        period = self.config.values['status_period_s']
        due = key != self._status_key
        if not due and sample_s is not None:
            due = self._status_s is None or sample_s - self._status_s >= period - 1e-6
        if due:
            self._status_key = key
            if sample_s is not None or self._status_s is None:
                self._status_s = sample_s if sample_s is not None else self.last_stamp_s
        return due
