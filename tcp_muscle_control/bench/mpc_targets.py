"""
The MPC's targets beside TSK and PI: time-optimal steps, the Delta family, Monte Carlo, cost.

Pure core. For each finger at its V_max (``mpc.v_max_v`` of the hand config) and on the
nominal model of the config:

* **plain steps** from rest to 40 ... 100 mN, noise-free: settling (+-2 mN, from the step)
  against the minimum-time bound, and overshoot (targets: ratio <= 1.1, overshoot <= 1 mN);
* **the Delta family** (DC gain and pole x {0.75, 1, 1.25}, ``MuscleModel.perturbed``): the
  same steps with the controller tuned for the nominal model; settling over the nominal
  settling (target <= 1.5), next to the same ratio of the minimum-time bounds, which no
  controller limited to V_max can beat;
* **Monte Carlo**: Eq. 11 and the mean absolute error on the tuner's draw
  (:func:`~tcp_muscle_control.offline.tuning.make_scenario`: physically possible references,
  the paper's noise and disturbance), the same draw for every controller;
* **cost a sample**: wall time of one ``step`` on scalars, the mean of the fastest of five
  blocks of steps (and the median block), and its ratio to TSK's in the same run.

Controllers: ``mpc`` (the config's ``mpc.*``), ``tsk_tuned`` (``config/tuned/<finger>.yaml``
when present), ``tsk_table6`` (the config's set) and ``pi`` (the config's gains, capped at
the finger's V_max).
"""

from dataclasses import dataclass
import math
from pathlib import Path
import time

import numpy as np

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.robust_pi import family
from tcp_muscle_control.offline.simulation import (minimum_settling_time_s, PAPER_STEPS_N,
                                                   SETTLING_BAND_N, simulate)
from tcp_muscle_control.offline.tuning import make_scenario, settling_times
from tcp_muscle_control.params.controller import (controller_node_name, controller_values,
                                                  FingerConfig)
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.muscle_sim import load_model

SETTLING_TARGET = 1.1
OVERSHOOT_TARGET_N = 0.001
DELTA_TARGET = 1.5
STEP_SAMPLES = 150


@dataclass(frozen=True)
class FingerBenchSettings:
    """
    What a benchmark of every finger on a Monte-Carlo scenario runs.

    ``smoke`` is a short version for tests: two fingers. Each finger's draws are seeded
    from ``seed`` and its place in the hand.
    """

    seed: int
    trajectories: int
    duration_s: float = 60.0
    smoke: bool = False

    def fingers(self):
        """Return the fingers the run covers."""
        return FINGERS[:2] if self.smoke else FINGERS

    def finger_seed(self, finger):
        """Return the seed of ``finger``'s draws."""
        return self.seed + FINGERS.index(finger)

    def scenario(self, model, v_max, finger):
        """Return ``finger``'s references and noise (:func:`~.tuning.make_scenario`)."""
        return make_scenario(model, v_max, self.finger_seed(finger), self.trajectories,
                             self.duration_s)


@dataclass(frozen=True)
class MpcBenchSettings(FingerBenchSettings):
    """What the MPC-targets benchmark runs."""

    seed: int = 20240607
    trajectories: int = 24
    timing_steps: int = 3000


def run_fingers(config_path, tuned_dir, settings, finger_rows):
    """
    Run ``finger_rows(model, finger, configs, settings)`` for every finger of the run.

    :return: ``(rows, traces)``: every finger's rows in one list, its traces by finger.
    """
    model = load_model(config_path)
    rows, traces = [], {}
    for finger in settings.fingers():
        frows, traces[finger] = finger_rows(
            model, finger, finger_configs(config_path, finger, tuned_dir), settings)
        rows.extend(frows.values())
    return rows, traces


def finger_configs(config_path, finger, tuned_dir=None):
    """
    Return ``{label: FingerConfig}`` of the controllers compared for one finger.

    The tuned fragment ``<tuned_dir>/<finger>.yaml`` is applied over the hand config when it
    exists.
    """
    base = ParamFile(config_path)
    node = controller_node_name(finger)
    raw = dict(base.node_params(node))
    raw.setdefault('finger', finger)
    cfg = FingerConfig(finger, controller_values(raw, node))
    v_max = cfg.values['mpc.v_max_v']
    out = {'mpc': FingerConfig(finger, {**cfg.values, 'controller': 'mpc'})}
    path = Path(tuned_dir) / f'{finger}.yaml' if tuned_dir else None
    if path is not None and path.is_file():
        extra = ParamFile(path).node_params(node)
        tuned = controller_values({**raw, **extra}, f'{path.name}: {node}')
        out['tsk_tuned'] = FingerConfig(finger, tuned)
    out['tsk_table6'] = FingerConfig(finger, {**cfg.values, 'controller': 'tsk'})
    out['pi'] = FingerConfig(finger, {**cfg.values, 'controller': 'pi',
                                      'output_limit_v': v_max})
    return out


def ceiling_v(cfg):
    """Return the voltage ceiling of a configured controller, V."""
    kind = cfg.kind
    if kind == 'mpc':
        return cfg.values['mpc.v_max_v']
    if kind == 'tsk':
        return cfg.values['tsk.v_max_v']
    return cfg.values['output_limit_v']


def plain_steps(model, cfg, samples=STEP_SAMPLES):
    """Run the five plain steps at once on ``model``; return the result."""
    steps = np.asarray(PAPER_STEPS_N)
    refs = np.repeat(steps[:, None], samples, axis=1)
    return simulate(model, cfg.make_controller(), refs, steps.size)


def time_per_sample_s(cfg, model, steps, seed, blocks=5):
    """
    Return the wall time of one scalar ``step`` against ``model``, s: ``(best, median)``.

    The steps run in ``blocks`` blocks; ``best`` is the mean of the fastest block (the cost
    when the process is not preempted, on a machine shared with other work), ``median`` the
    median of the block means.
    """
    ctrl = cfg.make_controller()
    rng = np.random.default_rng(seed)
    x = model.state_for_force(0.0)
    noise = rng.uniform(-0.002, 0.002, steps)
    setpoints = np.where((np.arange(steps) // 50) % 2 == 0, 0.05, 0.09)
    means = []
    for block in np.array_split(np.arange(steps), blocks):
        elapsed = 0.0
        for k in block:
            y = float(model.c[0] @ x) + noise[k]
            start = time.perf_counter()
            u = ctrl.step(float(setpoints[k]), y)
            elapsed += time.perf_counter() - start
            x = model.a @ x + model.b[:, 0] * float(u)
        means.append(elapsed / max(block.size, 1))
    return float(min(means)), float(np.median(means))


def finger_rows(model, finger, configs, settings):
    """Every measurement of one finger: ``{label: row}`` and the step traces."""
    steps = np.asarray(PAPER_STEPS_N)
    v_max = ceiling_v(configs['mpc'])
    bounds = np.array([minimum_settling_time_s(model, s, v_max) for s in steps])
    fam = family(model)
    phys = []
    for _, _, pm in fam:
        pb = np.array([minimum_settling_time_s(pm, s, v_max) for s in steps])
        phys.append(pb / np.maximum(bounds, model.period_s))
    phys = np.array(phys)
    scenario = settings.scenario(model, v_max, finger)
    rows, traces = {}, {}
    for label, cfg in configs.items():
        res = plain_steps(model, cfg)
        settle = settling_times(res.force_n, steps, model.period_s)
        overshoot = np.maximum(np.max(res.force_n, axis=1) - steps, 0.0)
        ratio = settle / np.maximum(bounds, model.period_s)
        robust, first, landing, delta_over = [], [], [], []
        for _, _, pm in fam:
            pres = plain_steps(pm, cfg)
            psettle = settling_times(pres.force_n, steps, model.period_s)
            robust.append(psettle / np.maximum(settle, model.period_s))
            first.append(np.maximum(pres.force_n[:, 1] - steps, 0.0))
            landing.append(landing_overshoot(pres.force_n, steps))
            delta_over.append(np.maximum(np.max(pres.force_n, axis=1) - steps, 0.0))
        robust = np.array(robust)
        mc = simulate(model, cfg.make_controller(), scenario.refs, scenario.refs.shape[0],
                      noise_samples_n=scenario.noise, disturbance_samples_n=scenario.disturbance)
        err = scenario.refs[:, 1:] - mc.force_n[:, 1:]
        rows[label] = {
            'finger': finger, 'controller': label, 'kind': cfg.kind, 'v_max_v': v_max,
            'ceiling_v': ceiling_v(cfg),
            'settling_s': settle.tolist(), 'bound_s': bounds.tolist(),
            'settling_ratio': ratio.tolist(), 'overshoot_n': overshoot.tolist(),
            'delta_ratio': robust.tolist(), 'delta_bound_ratio': phys.tolist(),
            'delta_max': float(np.max(robust)),
            'delta_within_target': int(np.sum(robust <= DELTA_TARGET + 1e-9)),
            'delta_cases': int(robust.size),
            'delta_stable': bool(np.all(np.isfinite(robust))),
            'delta_first_move_overshoot_n': float(np.max(first)),
            'delta_landing_overshoot_n': float(np.max(landing)),
            'delta_overshoot_n': float(np.max(delta_over)),
            'eq11_n2': float(np.mean(np.square(err))),
            'mean_abs_error_n': float(np.mean(np.abs(err))),
        }
        rows[label]['time_per_sample_s'], rows[label]['time_per_sample_median_s'] = \
            time_per_sample_s(cfg, model, settings.timing_steps, settings.seed)
        traces[label] = {'t_s': res.t_s[0], 'force_n': res.force_n, 'u_v2': res.u_v2}
    return rows, traces


def landing_overshoot(force, final, band_n=SETTLING_BAND_N):
    """
    Overshoot on the sample where each step first reaches its band, N, shape (R,).

    The move that lands on the setpoint comes before the muscle's gain error shows in the
    force, so this is the overshoot the first moves cause (0 where a step never gets there).
    """
    reached = force >= final[:, None] - band_n
    first = np.argmax(reached, axis=1)
    at = force[np.arange(force.shape[0]), first] - final
    return np.where(reached.any(axis=1), np.maximum(at, 0.0), 0.0)


def run_mpc_targets(config_path, tuned_dir=None, settings=None):
    """
    Run the MPC-targets benchmark for the five fingers.

    :return: ``(result, traces)``: ``result`` is JSON-ready (rows per finger and
        controller, the targets, and a summary of which hold); ``traces`` the step responses
        for the plot.
    """
    settings = settings or MpcBenchSettings()
    rows, traces = run_fingers(config_path, tuned_dir, settings, finger_rows)
    return {'settings': settings.__dict__, 'targets': {
        'settling_ratio': SETTLING_TARGET, 'overshoot_n': OVERSHOOT_TARGET_N,
        'delta_ratio': DELTA_TARGET}, 'rows': rows, 'summary': summary(rows)}, traces


def summary(rows):
    """Which targets the MPC meets, over all fingers, with the worst values."""
    mpc = [r for r in rows if r['controller'] == 'mpc']
    ratios = np.array([r['settling_ratio'] for r in mpc])
    over = np.array([r['overshoot_n'] for r in mpc])
    out = {'step_cases': int(ratios.size),
           'steps_within_settling_target': int(np.sum(ratios <= SETTLING_TARGET + 1e-9)),
           'steps_within_overshoot_target': int(np.sum(over <= OVERSHOOT_TARGET_N + 1e-12)),
           'worst_settling_ratio': float(np.max(ratios)),
           'worst_overshoot_n': float(np.max(over)),
           'delta_cases': int(sum(r['delta_cases'] for r in mpc)),
           'delta_within_target': int(sum(r['delta_within_target'] for r in mpc)),
           'delta_worst': float(max(r['delta_max'] for r in mpc)),
           'delta_stable': bool(all(r['delta_stable'] for r in mpc)),
           'delta_worst_first_move_overshoot_n': float(max(
               r['delta_first_move_overshoot_n'] for r in mpc)),
           'delta_worst_landing_overshoot_n': float(max(r['delta_landing_overshoot_n']
                                                        for r in mpc)),
           'delta_worst_overshoot_n': float(max(r['delta_overshoot_n'] for r in mpc))}
    versus = []
    for r in mpc:
        tsk = next((t for t in rows if t['finger'] == r['finger']
                    and t['controller'] == 'tsk_tuned'), None)
        if tsk is not None:
            versus.append({'finger': r['finger'],
                           'eq11_ratio': r['eq11_n2'] / tsk['eq11_n2'],
                           'mean_abs_error_ratio': r['mean_abs_error_n']
                           / tsk['mean_abs_error_n']})
    out['versus_tuned_tsk'] = versus
    out['max_time_per_sample_s'] = float(max(r['time_per_sample_s'] for r in mpc))
    out['max_time_per_sample_median_s'] = float(max(r['time_per_sample_median_s']
                                                    for r in mpc))
    return out


def _ratio_text(values):
    return ' '.join('inf' if not math.isfinite(v) else f'{v:.2f}' for v in values)


def mpc_report(result):
    """Markdown tables of the MPC-targets benchmark."""
    from tcp_muscle_control.bench.report import table

    rows = result['rows']
    tsk_time = {r['finger']: r['time_per_sample_s'] for r in rows
                if r['controller'] == 'tsk_table6'}
    tuned = {(r['finger']): r for r in rows if r['controller'] == 'tsk_tuned'}
    body = []
    for r in rows:
        ref = tuned.get(r['finger'])
        body.append([
            r['finger'], r['controller'], f'{r["ceiling_v"]:g}',
            _ratio_text(r['settling_ratio']),
            f'{1000 * max(r["overshoot_n"]):.2f}',
            f'{r["delta_max"]:.2f}' if math.isfinite(r['delta_max']) else 'unstable',
            f'{r["delta_within_target"]}/{r["delta_cases"]}',
            f'{1e6 * r["eq11_n2"]:.3f}',
            '' if ref is None else f'{r["eq11_n2"] / ref["eq11_n2"]:.3f}',
            f'{1000 * r["mean_abs_error_n"]:.3f}',
            '' if ref is None else f'{r["mean_abs_error_n"] / ref["mean_abs_error_n"]:.3f}',
            f'{1e6 * r["time_per_sample_s"]:.1f} ({1e6 * r["time_per_sample_median_s"]:.0f})',
            f'{r["time_per_sample_s"] / tsk_time[r["finger"]]:.2f}'])
    headers = ['finger', 'controller', 'V_max', 'settling / bound (40 55 70 85 100 mN)',
               'max os mN', 'Delta max', 'Delta <= 1.5', 'Eq. 11 1e-6 N2',
               'vs tuned TSK', 'mean|e| mN', 'vs tuned TSK', 'us/sample (median)', 'vs TSK']
    mpc = [r for r in rows if r['controller'] == 'mpc']
    phys = [[r['finger'], _ratio_text(np.max(np.array(r['delta_bound_ratio']), axis=0)),
             _ratio_text(np.max(np.array(r['delta_ratio']), axis=0))] for r in mpc]
    s = result['summary']
    lines = [
        '### MPC beside TSK and PI: plain steps, the Delta family, Monte Carlo, cost',
        table(headers, body),
        f'MPC: {s["steps_within_settling_target"]}/{s["step_cases"]} steps within '
        f'{SETTLING_TARGET}x the bound (worst {s["worst_settling_ratio"]:.2f}), '
        f'{s["steps_within_overshoot_target"]}/{s["step_cases"]} with overshoot <= 1 mN '
        f'(worst {1000 * s["worst_overshoot_n"]:.2f} mN); Delta family '
        f'{"stable" if s["delta_stable"] else "NOT stable"}, {s["delta_within_target"]}/'
        f'{s["delta_cases"]} cases within {DELTA_TARGET}x nominal (worst '
        f'{s["delta_worst"]:.2f}), overshoot after the first move at most '
        f'{1000 * s["delta_worst_first_move_overshoot_n"]:.2f} mN, on landing at most '
        f'{1000 * s["delta_worst_landing_overshoot_n"]:.2f} mN and anywhere at most '
        f'{1000 * s["delta_worst_overshoot_n"]:.2f} mN over the family; cost a sample at '
        f'most {1e6 * s["max_time_per_sample_s"]:.1f} us (fastest block), '
        f'{1e6 * s["max_time_per_sample_median_s"]:.1f} us (median block).',
        '### Delta family: the best possible (ratio of minimum-time bounds) against the MPC, '
        'worst member per step',
        table(['finger', 'bound ratio (40 55 70 85 100 mN)', 'MPC settling ratio'], phys)]
    return '\n\n'.join(lines) + '\n'
