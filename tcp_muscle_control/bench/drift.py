"""
A muscle that changes while it works: the fixed and the adaptive MPC side by side.

Pure core, simulated time. Each finger's controllers are built as the nodes build them
(:func:`~tcp_muscle_control.params.controller.load_finger_config` on the hand config, with
``mpc.adapt`` false and true); the plant is either the thermal muscle calibrated to the
config's model (:mod:`tcp_muscle_control.bench.thermal`) or the linear model itself. Drift
scenarios:

* **step drift**: DC gain -30 % and time constant +50 % after a warm-up (the muscle's own
  parameters change at once, its state carries on);
* **slow drift**: the same change spread linearly over an hour of use;
* **swap**: a different muscle (gain +25 %, time constant -20 %) put in mid-run, cold, while
  the finger is released;
* **design**: no drift (the adaptive MPC must not lose what the fixed one has).

The use is ordinary steps (:func:`ordinary_steps`: rest or a target in 40 ... 100 mN, each
held 4 to 10 s) with HX711-level noise (:data:`HX711_NOISE_N` peak to peak, uniform), and a
0 N target releases the finger as the finger loop does (the law is reset, the output is 0).
After the use, each of the paper's plain steps runs from rest on the muscle as it is then
(the learned controller copied for each): settling (+-2 mN) over the *drifted* muscle's own
minimum-time bound (:func:`~tcp_muscle_control.bench.thermal.minimum_settling_time_s`, or
:func:`~tcp_muscle_control.offline.simulation.minimum_settling_time_s` on the linear
model), overshoot, and the time until the estimate's time constant and DC gain (at the
operating force of the calibration, :meth:`~tcp_muscle_control.control.estimator.Estimate.
linearised`) are both within 5 % of the drifted muscle's, and stay so.
"""

import copy
from dataclasses import dataclass, replace
import time

import numpy as np

from tcp_muscle_control.bench.thermal import minimum_settling_time_s as thermal_bound
from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.simulation import minimum_settling_time_s, PAPER_STEPS_N
from tcp_muscle_control.offline.tuning import settling_times
from tcp_muscle_control.params.controller import FingerConfig, load_finger_config
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.sim.thermal_plant import (OPERATING_FORCE_N, ThermalMuscle,
                                                  ThermalMuscleParams)

# The HX711 load-cell front end's noise, N peak to peak (the paper's 4 mN).
HX711_NOISE_N = 0.004
SETTLING_TARGET = 1.2
OVERSHOOT_TARGET_N = 0.001
CONVERGED_WITHIN = 0.05
STEP_SAMPLES = 200
# (gain factor, time-constant factor) of each scenario's muscle after its change.
DRIFT = (0.7, 1.5)
SWAP = (1.25, 0.8)
SCENARIOS = ('design', 'step', 'slow', 'swap')
# The finger is released this long before its muscle is swapped, s.
SWAP_RELEASE_S = 5.0
AS_CONFIGURED = 'as_configured'


@dataclass(frozen=True)
class DriftSettings:
    """
    What the drift benchmark runs.

    :param use_s: simulated seconds of ordinary steps before the plain steps (after the
        change; the slow drift is over by then).
    :param warmup_s: simulated seconds on the design muscle before the change.
    :param slow_drift_s: how long the slow drift takes, s.
    :param fingers: the fingers run.
    """

    seed: int = 20261224
    use_s: float = 180.0
    warmup_s: float = 60.0
    slow_drift_s: float = 3600.0
    fingers: tuple = FINGERS
    plants: tuple = ('thermal', 'linear')
    scenarios: tuple = SCENARIOS
    noise_n: float = HX711_NOISE_N


class Plant:
    """One muscle of either kind whose parameters can change while its state carries on."""

    def __init__(self, kind, model, factors=(1.0, 1.0), replaced_on_change=False):
        self.kind = kind
        # A change is a new muscle (cold, at rest), not the old one drifting.
        self.replaced_on_change = replaced_on_change
        self.model = model
        a_c, b_c = model.continuous()
        self._a_c, self._b_c = float(a_c[0, 0]), float(b_c[0, 0])
        self.set_factors(*factors)
        self.x = 0.0 if kind == 'linear' else None
        self.muscle = ThermalMuscle(self.params) if kind == 'thermal' else None

    def set_factors(self, gain_factor, tau_factor):
        """Make the muscle's DC gain and time constant these multiples of the design's."""
        self.factors = (gain_factor, tau_factor)
        a_c = self._a_c / tau_factor
        b_c = self._b_c * gain_factor / tau_factor
        if self.kind == 'thermal':
            self.params = ThermalMuscleParams.calibrated(a_c, b_c)
            if getattr(self, 'muscle', None) is not None:
                self.muscle.params = self.params
        else:
            self.params = MuscleModel.from_continuous(a_c, b_c, 1.0, 0.0, self.model.period_s)

    @property
    def force_n(self):
        if self.kind == 'thermal':
            return float(self.muscle.force_n)
        return float(self.params.c[0, 0] * self.x)

    def step(self, u_v2, period_s):
        if self.kind == 'thermal':
            self.muscle.step(u_v2, period_s)
        else:
            self.x = float(self.params.a[0, 0] * self.x + self.params.b[0, 0] * u_v2)

    def truth(self):
        """``(tau_s, dc_gain)`` of the muscle now (the thermal one linearised at 70 mN)."""
        if self.kind == 'thermal':
            a_c, b_c = self.params.linearised(OPERATING_FORCE_N)
            return -1.0 / a_c, -b_c / a_c
        a = float(self.params.a[0, 0])
        return -self.model.period_s / np.log(a), self.params.dc_gain

    def bound_s(self, final_n, v_max_v, period_s):
        """Return the muscle's own minimum-time bound from rest to ``final_n``, s."""
        if self.kind == 'thermal':
            return thermal_bound(self.params, final_n, v_max_v, period_s)
        return minimum_settling_time_s(self.params, final_n, v_max_v)

    def rest(self):
        """Put the muscle at rest."""
        if self.kind == 'thermal':
            self.muscle.reset()
        else:
            self.x = 0.0

    def at_rest(self):
        """Return a copy of this muscle at rest."""
        out = copy.deepcopy(self)
        out.rest()
        return out


def ordinary_steps(rng, seconds, period_s):
    """Setpoints of ordinary use: rest or a target in 40 ... 100 mN, each 4 to 10 s, N."""
    n = int(round(seconds / period_s))
    out = []
    while len(out) < n:
        level = 0.0 if rng.uniform() < 0.25 else rng.uniform(0.040, 0.100)
        out += [level] * int(rng.uniform(4.0, 10.0) / period_s)
    return np.array(out[:n])


def run_loop(ctrl, plant, refs, noise, period_s, schedule=None, watch=None, timing=None):
    """
    Run ``ctrl`` on ``plant`` over ``refs``; a 0 N target releases the finger.

    :param schedule: ``schedule(k)`` -> the plant's factors at sample k, or None.
    :param watch: ``watch(k)``, called after each sample (for the convergence time).
    :param timing: a list the wall time of every ``step`` is appended to, s, or None.
    :return: ``(force, u)``, arrays of the true force and the command.
    """
    force, command = np.empty(refs.size), np.empty(refs.size)
    for k, r in enumerate(refs):
        if schedule is not None:
            factors = schedule(k)
            if factors != plant.factors:
                plant.set_factors(*factors)
                if plant.replaced_on_change:
                    plant.rest()
        y = plant.force_n
        if r <= 0.0:
            ctrl.reset()
            u = 0.0
        else:
            began = time.perf_counter()
            u = float(ctrl.step(float(r), y + float(noise[k])))
            if timing is not None:
                timing.append(time.perf_counter() - began)
        force[k], command[k] = y, u
        plant.step(u, period_s)
        if watch is not None:
            watch(k)
    return force, command


def rising_overshoot_n(force, refs):
    """Return the largest excess of the force over a target above the force it started from, N."""
    edges = np.flatnonzero(np.diff(refs)) + 1
    worst = 0.0
    for lo, hi in zip(np.r_[0, edges], np.r_[edges, refs.size]):
        if refs[lo] > 0.0 and refs[lo] > force[lo]:
            worst = max(worst, float(np.max(force[lo:hi] - refs[lo])))
    return worst


def scenario_schedule(scenario, settings, period_s):
    """Return ``(factors at start, schedule(k))`` of one scenario over its whole run."""
    warm = int(round(settings.warmup_s / period_s))
    if scenario == 'design':
        return (1.0, 1.0), lambda k: (1.0, 1.0)
    if scenario in ('step', 'swap'):
        after = DRIFT if scenario == 'step' else SWAP
        return (1.0, 1.0), lambda k: after if k >= warm else (1.0, 1.0)
    span = int(round(settings.slow_drift_s / period_s))

    def slow(k):
        f = min(max((k - warm) / span, 0.0), 1.0)
        # Rounded so that the muscle changes every few seconds, not every sample.
        f = round(f * 200) / 200
        return (1.0 + f * (DRIFT[0] - 1.0), 1.0 + f * (DRIFT[1] - 1.0))

    return (1.0, 1.0), slow


def controller_configs(config_path, finger):
    """Return ``{'fixed': cfg, 'adaptive': cfg}``: the finger's MPC, mpc.adapt false/true."""
    cfg = load_finger_config(config_path, finger)
    base = {**cfg.values, 'controller': 'mpc'}
    return {'fixed': FingerConfig(finger, {**base, 'mpc.adapt': False}),
            'adaptive': FingerConfig(finger, {**base, 'mpc.adapt': True})}


def plain_steps(ctrl, plant, v_max_v, period_s, samples=STEP_SAMPLES):
    """Run the paper's plain steps from rest with the learned ``ctrl`` (copied for each)."""
    steps = np.asarray(PAPER_STEPS_N)
    force = np.empty((steps.size, samples))
    for i, final in enumerate(steps):
        trial = copy.deepcopy(ctrl)
        trial.reset()
        force[i], _ = run_loop(trial, plant.at_rest(), np.full(samples, final),
                               np.zeros(samples), period_s)
    bounds = np.array([plant.bound_s(s, v_max_v, period_s) for s in steps])
    settle = settling_times(force, steps, period_s)
    return {'settling_ratio': (settle / np.maximum(bounds, period_s)).tolist(),
            'bound_s': bounds.tolist(),
            'overshoot_n': np.maximum(np.max(force, axis=1) - steps, 0.0).tolist()}


def judge(config_path, finger, kind, scenario, settings, label='adaptive'):
    """
    Run one finger's controller through a scenario; return its row.

    ``label`` is ``fixed`` or ``adaptive`` (the file's MPC with ``mpc.adapt`` false or true)
    or :data:`AS_CONFIGURED`: the MPC exactly as the file configures it, built as the nodes
    build it (``load_finger_config(path, finger).make_controller('mpc')``).

    The use's overshoot is over the targets it rose to (:func:`rising_overshoot_n`).
    """
    if label == AS_CONFIGURED:
        cfg = load_finger_config(config_path, finger)
    else:
        cfg = controller_configs(config_path, finger)[label]
    period = cfg.period_s
    model = load_model(config_path)
    start, schedule = scenario_schedule(scenario, settings, period)
    plant = Plant(kind, model, start, replaced_on_change=scenario == 'swap')
    rng = np.random.default_rng(settings.seed + FINGERS.index(finger))
    total = settings.warmup_s + settings.use_s
    if scenario == 'slow':
        total = settings.warmup_s + settings.slow_drift_s + settings.use_s
    refs = ordinary_steps(rng, total, period)
    if scenario == 'swap':
        # The finger is released while its muscle is swapped.
        warm = int(round(settings.warmup_s / period))
        refs[warm - int(round(SWAP_RELEASE_S / period)):warm + 1] = 0.0
    noise = rng.uniform(-0.5 * settings.noise_n, 0.5 * settings.noise_n, refs.size)
    ctrl = cfg.make_controller('mpc')
    converged = {'k': None}

    def watch(k):
        est = getattr(ctrl, 'estimator', None)
        if est is None:
            return
        tau, gain = plant.truth()
        e_tau, e_gain = est.estimate.linearised(OPERATING_FORCE_N)
        ok = (abs(e_tau / tau - 1.0) <= CONVERGED_WITHIN
              and abs(e_gain / gain - 1.0) <= CONVERGED_WITHIN)
        if not ok:
            converged['k'] = None
        elif converged['k'] is None:
            converged['k'] = k

    steps_s = []
    force, command = run_loop(ctrl, plant, refs, noise, period, schedule, watch, steps_s)
    over = rising_overshoot_n(force, refs)
    est = getattr(ctrl, 'estimator', None)
    errors = (None, None)
    if est is not None:
        tau, gain = plant.truth()
        e_tau, e_gain = est.estimate.linearised(OPERATING_FORCE_N)
        errors = (e_tau / tau - 1.0, e_gain / gain - 1.0)
    change = int(round(settings.warmup_s / period))
    if scenario == 'slow':
        change += int(round(settings.slow_drift_s / period))
    k = converged['k']
    row = {'finger': finger, 'plant': kind, 'scenario': scenario, 'controller': label,
           'use_overshoot_n': over,
           'max_command_v2': float(np.max(command)), 'v_max_v2': cfg.values['mpc.v_max_v'] ** 2,
           'estimate_within_5pct_s': None if (k is None or scenario == 'design')
           else max(k - change, 0) * period,
           'estimate_converged': k is not None,
           'estimate_tau_error': errors[0], 'estimate_gain_error': errors[1],
           'step_s_median': float(np.median(steps_s)), 'step_s_max': float(np.max(steps_s)),
           'adaptations': getattr(ctrl, 'adaptations', 0),
           'fallbacks': ctrl.estimator.fallbacks if getattr(ctrl, 'estimator', None) else 0}
    row.update(plain_steps(ctrl, plant, cfg.values['mpc.v_max_v'], period))
    return row


def run_drift_bench(config_path, settings=None):
    """Every finger, plant, scenario and controller of ``settings``; JSON-ready."""
    settings = settings or DriftSettings()
    rows = [judge(config_path, f, kind, sc, settings, label)
            for kind in settings.plants for sc in settings.scenarios
            for f in settings.fingers for label in ('fixed', 'adaptive')]
    return {'settings': {**settings.__dict__}, 'rows': rows, 'summary': summary(rows)}


def summary(rows):
    """Worst settling ratio and overshoot per plant, scenario and controller."""
    out = {}
    for r in rows:
        key = f'{r["plant"]}/{r["scenario"]}/{r["controller"]}'
        s = out.setdefault(key, {'worst_settling_ratio': 0.0, 'worst_overshoot_n': 0.0,
                                 'worst_use_overshoot_n': 0.0, 'within_targets': True,
                                 'step_s_median': 0.0, 'step_s_max': 0.0})
        s['step_s_median'] = max(s['step_s_median'], r['step_s_median'])
        s['step_s_max'] = max(s['step_s_max'], r['step_s_max'])
        s['worst_settling_ratio'] = max(s['worst_settling_ratio'], max(r['settling_ratio']))
        s['worst_overshoot_n'] = max(s['worst_overshoot_n'], max(r['overshoot_n']))
        s['worst_use_overshoot_n'] = max(s['worst_use_overshoot_n'], r['use_overshoot_n'])
        s['within_targets'] = bool(s['within_targets'] and within_targets(r))
    return out


def within_targets(row, ratio=SETTLING_TARGET):
    """Check the criterion on one row: every plain step within ``ratio`` and 1 mN."""
    return (max(row['settling_ratio']) <= ratio + 1e-9
            and max(row['overshoot_n']) <= OVERSHOOT_TARGET_N + 1e-12)


def smoke_settings():
    """Return a short run for tests: two fingers, one plant, the step drift."""
    return replace(DriftSettings(), fingers=FINGERS[:2], plants=('thermal',),
                   scenarios=('step',))


def _fmt(values):
    return ' '.join('inf' if not np.isfinite(v) else f'{v:.2f}' for v in values)


def drift_report(result):
    """Markdown tables of the drift benchmark."""
    from tcp_muscle_control.bench.report import table

    body = []
    for r in result['rows']:
        conv = r['estimate_within_5pct_s']
        body.append([r['plant'], r['scenario'], r['finger'], r['controller'],
                     _fmt(r['settling_ratio']), f'{1000 * max(r["overshoot_n"]):.2f}',
                     f'{1000 * r["use_overshoot_n"]:.2f}',
                     '' if r['controller'] == 'fixed' else
                     ('no' if conv is None else f'{conv:.0f}'),
                     '' if r['estimate_tau_error'] is None else
                     f'{100 * r["estimate_tau_error"]:+.0f} / '
                     f'{100 * r["estimate_gain_error"]:+.0f}',
                     f'{r["max_command_v2"] / r["v_max_v2"]:.2f}', str(r['fallbacks'])])
    headers = ['plant', 'scenario', 'finger', 'MPC', 'settling / drifted bound (40 ... 100 mN)',
               'max os mN', 'use: max os mN', 'estimate within 5 % after s',
               'estimate error at the end: tau / gain %',
               'max u / V_max**2', 'fallbacks']
    lines = ['### Drifting muscles: the fixed and the adaptive MPC', table(headers, body)]
    for key, s in result['summary'].items():
        lines.append(f'{key}: worst settling ratio {s["worst_settling_ratio"]:.2f}, worst '
                     f'overshoot {1000 * s["worst_overshoot_n"]:.2f} mN (plain steps) and '
                     f'{1000 * s["worst_use_overshoot_n"]:.2f} mN (use); every plain step '
                     f'within {SETTLING_TARGET}x and 1 mN: '
                     f'{"yes" if s["within_targets"] else "no"}; a step takes at most '
                     f'{1e6 * s["step_s_median"]:.0f} us (median of a run), '
                     f'{1e3 * s["step_s_max"]:.1f} ms (slowest).')
    return '\n\n'.join(lines) + '\n'
