"""
Lowering a grip: every controller kind stepped down, against the cooling bound.

Pure core. A TCP muscle cannot push its force down: at 0 V it cools on its own, so no
controller brings a force down faster than u = 0 until the force arrives. For each case the
**cooling bound** is that time, from the case's start to the first sample within ``+-band``
of the final target, computed on the plant the case runs on (the linear model of the hand
config, or the thermal plant calibrated to it as in :mod:`~tcp_muscle_control.bench.thermal`);
a falling reference cannot be settled on before it reaches the band itself, so a ramp's
bound is the later of the two.

Cases (noise-free, one trajectory each, every finger's set where the law has one): the
steps down 90 -> 30, 60 -> 10, 100 -> 40 and 40 -> 0 mN, a falling ramp 90 -> 30 mN over
``RAMP_S``, and a staircase 90 -> 70 -> 50 -> 30 mN, each stair judged on its own. Before a
case the controller holds its first force for ``HOLD_S`` (from rest), so its state is that of
a finger holding a grasp. Each case reports its settling time (until the force stays within
``+-band`` of the final target), the ratio to its bound and its **undershoot**, the most the
force fell below the reference.

Controllers: ``open_loop``, ``p``, ``fp``, ``pi``, ``tsk`` (every finger) and ``mpc`` (every
finger) of the shipped defaults, and ``pi`` and ``tsk`` of the paper's set (the paper file
over the defaults), whose anti-windup differs.

Beside them, the price of a law that lands in one move: the rise 30 -> 90 mN on the linear
model with every sample read, and with one sample missed (the command before it held two
periods, as when a loaded machine stalls the pipeline), the worst of the first
``MISSED_SAMPLES`` samples of the rise.
"""

from dataclasses import dataclass
import math

import numpy as np

from tcp_muscle_control.bench.report import fmt, table
from tcp_muscle_control.bench.thermal import simulate_thermal
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.simulation import SETTLING_BAND_N, simulate
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.sim.thermal_plant import ThermalMuscle, ThermalMuscleParams

STEPS_DOWN_N = ((0.090, 0.030), (0.060, 0.010), (0.100, 0.040), (0.040, 0.0))
RAMP_N = (0.090, 0.030)
RAMP_S = 6.0
STAIRS_N = (0.090, 0.070, 0.050, 0.030)
STAIR_S = 10.0
HOLD_S = 30.0
CASE_S = 30.0
RISE_N = (0.030, 0.090)
MISSED_SAMPLES = 6
RISE_HOLD_S = 10.0
RISE_S = 10.0
SETTLING_TARGET = 1.5
UNDERSHOOT_TARGET_N = 0.001
MN = 1000.0


@dataclass(frozen=True)
class Case:
    """One judged window: its reference from the case start, and where it lies in the run."""

    name: str
    start_n: float
    final_n: float
    reference_n: np.ndarray
    row: int
    offset: int


def _cases(period_s):
    """Return ``(references, cases)``: one reference row per run, and the judged windows."""
    n_hold, n_case = int(round(HOLD_S / period_s)), int(round(CASE_S / period_s))
    t = np.arange(n_case) * period_s
    runs = [(hi, np.full(n_case, lo), f'{MN * hi:g}->{MN * lo:g}') for hi, lo in STEPS_DOWN_N]
    hi, lo = RAMP_N
    runs.append((hi, hi + (lo - hi) * np.clip(t / RAMP_S, 0.0, 1.0),
                 f'ramp {MN * hi:g}->{MN * lo:g} in {RAMP_S:g} s'))
    stair = int(round(STAIR_S / period_s))
    stairs = np.concatenate([np.full(stair, s) for s in STAIRS_N[1:]])
    runs.append((STAIRS_N[0], np.pad(stairs, (0, max(n_case - stairs.size, 0)), 'edge'),
                 None))
    refs, cases = [], []
    rise = np.clip(np.arange(n_hold) * period_s, 0.0, 1.0)
    for row, (first, after, name) in enumerate(runs):
        refs.append(np.concatenate([first * rise, after[:n_case]]))
        if name is not None:
            cases.append(Case(name, first, float(after[-1]), after, row, n_hold))
            continue
        for i, (a, b) in enumerate(zip(STAIRS_N, STAIRS_N[1:])):
            cases.append(Case(f'stair {MN * a:g}->{MN * b:g}', a, b,
                              after[i * stair:(i + 1) * stair], row, n_hold + i * stair))
    return np.array(refs), cases


def linear_cooling(model, start_n, final_n, band_n=SETTLING_BAND_N, horizon_s=120.0):
    """Return the samples of u = 0 that take the linear model from ``start_n`` into the band."""
    x = model.state_for_force(start_n)
    for k in range(int(horizon_s / model.period_s) + 1):
        if float(model.c[0] @ x) <= final_n + band_n:
            return k
        x = model.a @ x
    return math.inf


def thermal_cooling(params, start_n, final_n, period_s, band_n=SETTLING_BAND_N,
                    horizon_s=120.0):
    """Return the samples of u = 0 that take the thermal muscle from ``start_n`` into the band."""
    muscle = ThermalMuscle(params)
    muscle.reset(start_n)
    for k in range(int(horizon_s / period_s) + 1):
        if float(muscle.force_n) <= final_n + band_n:
            return k
        muscle.step(0.0, period_s)
    return math.inf


def case_bound_s(case, cooling_samples, period_s, band_n=SETTLING_BAND_N):
    """Return the cooling bound of ``case``, s: the plant at u = 0, or the reference if later."""
    inside = np.nonzero(np.abs(case.reference_n - case.final_n) <= band_n)[0]
    reference = inside[0] if inside.size else math.inf
    return max(cooling_samples, reference) * period_s


def judge(case, force_n, reference_n, period_s, band_n=SETTLING_BAND_N):
    """Return ``(settling_s, undershoot_n)`` of one case's window of a run."""
    n = case.reference_n.size
    y = force_n[case.offset:case.offset + n]
    r = reference_n[case.offset:case.offset + n]
    outside = np.nonzero(np.abs(y - case.final_n) > band_n)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == n - 1:
        settling = math.inf
    else:
        settling = float(outside[-1] + 1) * period_s
    return settling, float(max(np.max(r - y), 0.0))


def rise_overshoot_n(model, controller, missed=None, hold_s=RISE_HOLD_S, rise_s=RISE_S):
    """
    Return the overshoot of the rise ``RISE_N`` on the linear model, N.

    :param missed: the sample of the rise (0: the step) that is not read: the controller is
        not stepped and its last command is held two periods; None for none.
    """
    low, high = RISE_N
    n_hold = int(round(hold_s / model.period_s))
    n = n_hold + int(round(rise_s / model.period_s))
    x = np.zeros(model.order)
    u, peak = 0.0, 0.0
    controller.reset()
    for k in range(n):
        y = float(model.c[0] @ x)
        if k >= n_hold:
            peak = max(peak, y)
        if missed is None or k != n_hold + missed:
            u = float(controller.step(low if k < n_hold else high, y))
        x = model.a @ x + model.b[:, 0] * u
    return max(peak - high, 0.0)


def controllers(config, paper):
    """
    Return ``[(label, finger, FingerConfig)]`` of every kind, defaults and paper.

    ``config`` is the shipped params file, ``paper`` the paper's file applied over it (or
    None to skip the paper's rows).
    """
    pfile = ParamFile(config)
    out = []
    first = load_finger_config(pfile, FINGERS[0])
    for kind in ('open_loop', 'p', 'fp', 'pi'):
        out.append((kind, '', first.revised({'controller': kind}, kind)))
    if paper is not None:
        both = ParamFile([config, paper])
        cfg = load_finger_config(both, FINGERS[0])
        out.append(('pi paper', '', cfg.revised({'controller': 'pi'}, 'pi')))
    for kind in ('tsk', 'mpc'):
        for finger in FINGERS:
            cfg = load_finger_config(pfile, finger)
            out.append((kind, finger, cfg.revised({'controller': kind}, kind)))
    if paper is not None:
        for finger in FINGERS:
            cfg = load_finger_config(both, finger)
            out.append(('tsk paper', finger, cfg.revised({'controller': 'tsk'}, 'tsk')))
    return out


def run_step_down(config, paper=None):
    """
    Run every case for every controller on both plants.

    :param config: the shipped params file (controllers and the muscle model).
    :param paper: the paper's params file, applied over ``config`` for its rows, or None.
    :return: a JSON-ready dict: ``bounds`` (plant -> case -> s), ``rows``, ``summary``.
    """
    model = load_model(config)
    period = model.period_s
    a_c, b_c = model.continuous()
    thermal = ThermalMuscleParams.calibrated(float(a_c[0, 0]), float(b_c[0, 0]))
    refs, cases = _cases(period)
    plants = {
        'linear': (lambda c: simulate(model, c, refs, refs.shape[0]),
                   lambda case: linear_cooling(model, case.start_n, case.final_n)),
        'thermal': (lambda c: simulate_thermal(thermal, c, refs, refs.shape[0], period_s=period),
                    lambda case: thermal_cooling(thermal, case.start_n, case.final_n, period)),
    }
    bounds, rows, rises = {}, [], []
    for label, finger, cfg in controllers(config, paper):
        over = [rise_overshoot_n(model, cfg.make_controller(), k) for k in range(MISSED_SAMPLES)]
        rises.append({'controller': label, 'finger': finger,
                      'overshoot_n': rise_overshoot_n(model, cfg.make_controller()),
                      'missed_overshoot_n': over})
    for plant, (run, cooling) in plants.items():
        bounds[plant] = {c.name: case_bound_s(c, cooling(c), period) for c in cases}
        for label, finger, cfg in controllers(config, paper):
            res = run(cfg.make_controller())
            out = {}
            for case in cases:
                settling, under = judge(case, res.force_n[case.row], refs[case.row], period)
                bound = bounds[plant][case.name]
                out[case.name] = {'settling_s': settling, 'undershoot_n': under,
                                  'ratio': settling / bound if bound > 0.0 else math.inf}
            rows.append({'plant': plant, 'controller': label, 'finger': finger,
                         'kind': cfg.kind, 'anti_windup': cfg.values['anti_windup'],
                         'cases': out})
    return {'cases': [c.name for c in cases], 'bounds': bounds, 'rows': rows, 'rises': rises,
            'targets': {'settling_ratio': SETTLING_TARGET,
                        'undershoot_n': UNDERSHOOT_TARGET_N},
            'summary': summary(rows)}


def summary(rows):
    """Per controller label: cases within both targets, worst ratio and worst undershoot."""
    out = {}
    for label in dict.fromkeys(r['controller'] for r in rows):
        cells = [c for r in rows if r['controller'] == label for c in r['cases'].values()]
        ratios = np.array([c['ratio'] for c in cells])
        unders = np.array([c['undershoot_n'] for c in cells])
        met = (ratios <= SETTLING_TARGET + 1e-9) & (unders <= UNDERSHOOT_TARGET_N + 1e-12)
        out[label] = {'cases': len(cells), 'within_targets': int(np.sum(met)),
                      'worst_ratio': float(np.max(ratios)),
                      'worst_undershoot_n': float(np.max(unders))}
    return out


def step_down_report(result):
    """Markdown tables: the bounds, then ratio (undershoot) per case and controller."""
    names = result['cases']
    lines = ['### Steps down: settling / cooling bound (undershoot mN)']
    for plant, bounds in result['bounds'].items():
        body = [['cooling bound s', ''] + [fmt(bounds[n], 1, 1) for n in names]]
        for r in (r for r in result['rows'] if r['plant'] == plant):
            body.append([r['controller'], r['finger']]
                        + [f'{fmt(r["cases"][n]["ratio"], 1, 2)} '
                           f'({MN * r["cases"][n]["undershoot_n"]:.1f})' for n in names])
        lines += [f'#### {plant} plant', table(['controller', 'finger'] + names, body)]
    lines += [f'#### The rise {MN * RISE_N[0]:g} -> {MN * RISE_N[1]:g} mN with one sample '
              'missed (linear plant): overshoot mN',
              table(['controller', 'finger', 'every sample read']
                    + [f'sample {k} missed' for k in range(MISSED_SAMPLES)],
                    [[r['controller'], r['finger'], f'{MN * r["overshoot_n"]:.1f}']
                     + [f'{MN * v:.1f}' for v in r['missed_overshoot_n']]
                     for r in result['rises']])]
    for label, s in result['summary'].items():
        lines.append(f'{label}: {s["within_targets"]}/{s["cases"]} cases within '
                     f'{SETTLING_TARGET}x the cooling bound with undershoot <= '
                     f'{MN * UNDERSHOOT_TARGET_N:g} mN (worst ratio {s["worst_ratio"]:.2f}, '
                     f'worst undershoot {MN * s["worst_undershoot_n"]:.2f} mN).')
    return '\n\n'.join(lines) + '\n'
