"""
Control quality on the simulated muscle: the paper's simulation study (Figs. 7, 8 and 9).

Pure core: numpy and the package's model, controllers and simulation only. Every run is
seeded (a case's generator is derived from the base seed and the case's name, so adding a
case never changes another's numbers) and Monte-Carlo runs use at least
``MIN_REPETITIONS`` trajectories.

Two kinds of run are made for every step case:

* ``monte_carlo``: the paper's conditions (4 mN noise, 50 mN disturbance), ``repetitions``
  trajectories; metrics are given as mean, std, median, min and max over them. Settling
  in a +-2 mN band is ill-defined here: the disturbance alone moves the force by about that
  much, so a trajectory often never stays in the band; ``settled_fraction`` says how many
  did and the statistics are over those that did.
* ``nominal``: the same case without noise or disturbance, one trajectory; its settling
  time is the well-defined one and is the one compared with the minimum-time bound
  (:func:`~tcp_muscle_control.offline.simulation.minimum_settling_time_s`).
"""

from dataclasses import dataclass, field, replace
import math
from pathlib import Path
import zlib

import numpy as np
from scipy.linalg import logm

from tcp_muscle_control.bench.claims import evaluate_claims
from tcp_muscle_control.control.factory import make_controller
from tcp_muscle_control.control.laws import TABLE6
from tcp_muscle_control.control.model import (MuscleModel, PAPER_DISTURBANCE_N, PAPER_NOISE_N,
                                              zoh_discretize)
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.simulation import (effort_statistics, error_statistics,
                                                   minimum_settling_time_s, PAPER_STEPS_N,
                                                   ramped_step, simulate, step_metrics)
from tcp_muscle_control.params.controller import (controller_values, FingerConfig,
                                                  load_finger_config)
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.muscle_sim import load_model

MIN_REPETITIONS = 20
DELTAS = (0.5, 0.75, 1.0, 1.25, 1.5)
STEP_METRICS = ('rise_time_s', 'rise_time_to_final_s', 'settling_time_s', 'overshoot_n',
                'steady_state_error_n',
                'max_abs_error_n', 'median_abs_error_n', 'mean_abs_error_n', 'std_abs_error_n',
                'effort_v2_s', 'max_voltage_v', 'median_voltage_v', 'mean_voltage_v')
TRACKING_METRICS = ('max_abs_error_n', 'median_abs_error_n', 'mean_abs_error_n',
                    'std_abs_error_n', 'effort_v2_s', 'max_voltage_v', 'median_voltage_v',
                    'mean_voltage_v', 'std_voltage_v', 'min_force_n')


@dataclass(frozen=True)
class QualitySettings:
    """
    What the control-quality benchmark runs.

    :param repetitions: Monte-Carlo trajectories per case (at least ``MIN_REPETITIONS``
        unless ``smoke`` is set).
    :param seed: base seed of every generator.
    :param step_duration_s: length of each Fig. 7 step record, s.
    :param sensitivity_duration_s: length of each Fig. 9 record, s.
    :param tracking_duration_s: length of the Fig. 8 trajectory, s.
    :param steps_n: Fig. 7 step heights, N.
    :param sweep_step_n: the step of Fig. 7's right column and Fig. 9, N.
    :param smoke: allow fewer repetitions and shorter records (tests only).
    """

    repetitions: int = 50
    seed: int = 20240607
    step_duration_s: float = 40.0
    sensitivity_duration_s: float = 60.0
    tracking_duration_s: float = 200.0
    steps_n: tuple = PAPER_STEPS_N
    sweep_step_n: float = 0.100
    noise_n: float = PAPER_NOISE_N
    disturbance_n: float = PAPER_DISTURBANCE_N
    rise_s: float = 1.0
    smoke: bool = False

    def __post_init__(self):
        if self.repetitions < (2 if self.smoke else MIN_REPETITIONS):
            raise ValueError(f'repetitions must be >= {MIN_REPETITIONS}, '
                             f'got {self.repetitions}')


@dataclass(frozen=True)
class ControllerCase:
    """
    One controller under test.

    :param label: short name used in tables and JSON.
    :param kind: a controller type of :func:`make_controller`.
    :param gains: the gain mapping :func:`make_controller` takes.
    :param description: human-readable gains.
    """

    label: str
    kind: str
    gains: dict = field(hash=False)
    description: str = ''

    @property
    def ceiling_v(self):
        """The voltage ceiling of this controller (its V_max), V."""
        if self.kind == 'tsk':
            return self.gains['tsk'].v_max_v
        if self.kind == 'mpc':
            return self.gains['mpc'].v_max_v
        return self.gains['output_limit_v']

    def build(self, period_s):
        """Return a fresh controller."""
        return make_controller(self.kind, self.gains, period_s)

    def with_gains(self, label, description, **changes):
        """Return a copy with some gains replaced."""
        gains = dict(self.gains)
        gains.update(changes)
        return ControllerCase(label, self.kind, gains, description)


def _tsk_label(params, finger):
    if params in TABLE6:
        return f'tsk_c{TABLE6.index(params) + 1}'
    return f'tsk_{finger}'


def _describe(kind, gains):
    if kind == 'open_loop':
        return f'K={gains["open_loop_gain"]:.1f}'
    if kind == 'p':
        return f'Kp={gains["p_kp"]:g}'
    if kind == 'fp':
        return f'Kf={gains["fp_kf"]:g} Kp={gains["fp_kp"]:g}'
    if kind == 'pi':
        return f'Kp={gains["pi_kp"]:g} Ki={gains["pi_ki"]:g}'
    if kind == 'mpc':
        m = gains['mpc']
        return f'Vmax={m.v_max_v:g} Np={m.horizon} Nc={m.control_moves} w={m.move_weight:g}'
    t = gains['tsk']
    return (f'Vmax={t.v_max_v:g} sS={t.sigma_s_n:g} mPB={t.m_pb_n:g} kp={t.kp:g} '
            f'ki={t.ki:g}')


def paper_controllers(config_path):
    """
    Return the controllers of the paper's simulation study, read from a params file.

    The classical laws (open-loop, P, FP, PI) take the gains the file gives every finger;
    TSK is run once per distinct gain set in the file (the hand's config holds Table 6's
    Cont. 1-5, one per finger).

    :param config_path: an rcl params file such as ``config/hbs2_hand.yaml``.
    :return: list of :class:`ControllerCase`.
    """
    pfile = ParamFile(config_path)
    configs = [load_finger_config(pfile, finger) for finger in FINGERS]
    base = configs[0].controller_gains()
    cases = [ControllerCase(kind, kind, base, _describe(kind, base))
             for kind in ('open_loop', 'p', 'fp', 'pi')]
    seen = []
    for cfg in configs:
        gains = cfg.controller_gains()
        if gains['tsk'] in seen:
            continue
        seen.append(gains['tsk'])
        cases.append(ControllerCase(_tsk_label(gains['tsk'], cfg.finger), 'tsk', gains,
                                    _describe('tsk', gains)))
    return cases


def tuned_controllers(config_path, tuned_dir):
    """
    Return a case per finger and file for tuned parameter fragments, if any exist.

    A fragment is an rcl params file (``config/tuned/*.yaml``) applied over
    ``config_path``; a finger the fragment does not mention is skipped.

    :return: list of :class:`ControllerCase` (empty when the directory does not exist).
    """
    tuned_dir = Path(tuned_dir)
    if not tuned_dir.is_dir():
        return []
    base = ParamFile(config_path)
    cases = []
    for path in sorted(tuned_dir.glob('*.yaml')):
        fragment = ParamFile(path)
        for finger in FINGERS:
            node = f'/hand/{finger}/force_controller'
            extra = fragment.node_params(node)
            if not extra:
                continue
            raw = dict(base.node_params(node))
            raw.update(extra)
            raw.setdefault('finger', finger)
            cfg = FingerConfig(finger, controller_values(raw, f'{path.name}: {node}'))
            gains = cfg.controller_gains()
            cases.append(ControllerCase(f'tuned_{path.stem}_{finger}', cfg.kind, gains,
                                        f'{cfg.kind} ' + _describe(cfg.kind, gains)))
    return cases


def case_rng(seed, *names):
    """Return a generator seeded from ``seed`` and the case's names (stable across runs)."""
    words = [zlib.crc32(str(n).encode()) for n in names]
    return np.random.default_rng(np.random.SeedSequence([seed, *words]))


def metrics_of(t_s, force_n, final_n, u_v2, tail_s=5.0):
    """
    :func:`step_metrics` plus ``rise_time_to_final_s``.

    ``rise_time_to_final_s`` is the 10 % to 90 % rise time relative to the force the
    trajectory actually ends at (mean over the last ``tail_s``): P and open-loop, which end
    short of the setpoint, never reach 90 % of it, so their ``rise_time_s`` is infinite.
    """
    out = step_metrics(t_s, force_n, final_n, u_v2, tail_s=tail_s)
    reached = float(np.mean(force_n[t_s >= t_s[-1] - tail_s]))
    out['rise_time_to_final_s'] = math.inf
    if reached > 0.0:
        lo = np.nonzero(force_n >= 0.1 * reached)[0]
        hi = np.nonzero(force_n >= 0.9 * reached)[0]
        if lo.size and hi.size:
            out['rise_time_to_final_s'] = float(t_s[hi[0]] - t_s[lo[0]])
    return out


def summarise(values):
    """
    Statistics of one metric over Monte-Carlo trajectories.

    Infinite values (a trajectory that never settled) are counted, not averaged.

    :return: ``{'mean', 'std', 'median', 'min', 'max', 'finite_fraction'}``; the first
        five are ``inf`` when no value is finite.
    """
    arr = np.asarray(values, dtype=float)
    finite = arr[np.isfinite(arr)]
    out = {'finite_fraction': float(finite.size / arr.size) if arr.size else 0.0}
    if finite.size == 0:
        out.update({k: math.inf for k in ('mean', 'std', 'median', 'min', 'max')})
    else:
        out.update({'mean': float(np.mean(finite)), 'std': float(np.std(finite)),
                    'median': float(np.median(finite)), 'min': float(np.min(finite)),
                    'max': float(np.max(finite))})
    return out


def step_case(model, case, final_n, settings, duration_s=None, seed_names=()):
    """
    Run one step case: Monte-Carlo under noise and disturbance, and the nominal run.

    :param model: the muscle model.
    :param case: the :class:`ControllerCase`.
    :param final_n: step height, N.
    :param duration_s: record length, s (default ``settings.step_duration_s``).
    :return: ``(summary, nominal_result, mc_result)`` where summary holds ``monte_carlo``
        (metric -> statistics), ``nominal`` (metric -> value), the bound and ratios.
    """
    duration = duration_s or settings.step_duration_s
    ref = ramped_step(final_n, duration, model.period_s, settings.rise_s)
    rng = case_rng(settings.seed, 'step', case.label, f'{final_n:.6f}', *seed_names)
    mc = simulate(model, case.build(model.period_s), ref, settings.repetitions,
                  settings.noise_n, settings.disturbance_n, rng)
    per_traj = [metrics_of(mc.t_s[i], mc.force_n[i], final_n, mc.u_v2[i])
                for i in range(settings.repetitions)]
    mc_summary = {k: summarise([m[k] for m in per_traj]) for k in STEP_METRICS}
    nominal = simulate(model, case.build(model.period_s), ref, 1)
    nom = metrics_of(nominal.t_s[0], nominal.force_n[0], final_n, nominal.u_v2[0])
    bound = minimum_settling_time_s(model, final_n, case.ceiling_v)
    summary = {
        'controller': case.label, 'description': case.description, 'kind': case.kind,
        'step_n': final_n, 'ceiling_v': case.ceiling_v,
        'monte_carlo': mc_summary,
        'settled_fraction': mc_summary['settling_time_s']['finite_fraction'],
        'nominal': {k: nom[k] for k in STEP_METRICS},
        'min_settling_time_s': bound,
        'nominal_settling_ratio': _ratio(nom['settling_time_s'], bound),
        'mc_median_settling_ratio': _ratio(mc_summary['settling_time_s']['median'], bound),
    }
    return summary, nominal, mc


def _ratio(value, bound):
    if not math.isfinite(value) or not math.isfinite(bound):
        return math.inf
    if bound <= 0.0:
        return math.inf if value > 0.0 else 1.0
    return value / bound


def run_fig7_steps(model, cases, settings):
    """Fig. 7 left column: every controller at every step height."""
    rows, traces = [], {}
    for case in cases:
        for final_n in settings.steps_n:
            summary, nominal, mc = step_case(model, case, final_n, settings)
            rows.append(summary)
            traces[(case.label, final_n)] = _trace(nominal, mc)
    return rows, traces


def _trace(nominal, mc):
    """Keep what the plots need: time, reference, nominal force, MC mean and spread."""
    return {'t_s': nominal.t_s[0], 'setpoint_n': nominal.setpoint_n[0],
            'nominal_force_n': nominal.force_n[0], 'nominal_voltage_v': nominal.voltage_v[0],
            'mc_mean_force_n': mc.force_n.mean(axis=0), 'mc_std_force_n': mc.force_n.std(axis=0),
            'mc_first_force_n': mc.force_n[0], 'mc_mean_voltage_v': mc.voltage_v.mean(axis=0)}


def sweep_cases(cases):
    """
    Return Fig. 7's right column: ``[(sweep_name, value, case)]``.

    Open-loop over its gain (x0.75, x1, x1.25 of the nominal inverse DC gain), P over K_p,
    FP over K_p (K_f fixed), PI over K_i (K_p fixed) and TSK over V_max (the Table 6 sets,
    whose V_max rises from 4.5 to 6.5 V).
    """
    by_label = {c.label: c for c in cases}
    out = []
    ol = by_label['open_loop']
    for factor in (0.75, 1.0, 1.25):
        k = ol.gains['open_loop_gain'] * factor
        out.append(('open_loop_gain', k, ol.with_gains(f'open_loop K={k:.1f}', f'K={k:.1f}',
                                                       open_loop_gain=k)))
    for kp in (100.0, 200.0, 300.0, 400.0, 500.0):
        out.append(('p_kp', kp, by_label['p'].with_gains(f'p Kp={kp:g}', f'Kp={kp:g}',
                                                         p_kp=kp)))
    for kp in (100.0, 200.0, 300.0, 400.0, 500.0):
        fp = by_label['fp']
        out.append(('fp_kp', kp, fp.with_gains(f'fp Kp={kp:g}',
                                               f'Kf={fp.gains["fp_kf"]:g} Kp={kp:g}',
                                               fp_kp=kp)))
    for ki in (20.0, 45.0, 70.0, 95.0, 120.0):
        pi = by_label['pi']
        out.append(('pi_ki', ki, pi.with_gains(f'pi Ki={ki:g}',
                                               f'Kp={pi.gains["pi_kp"]:g} Ki={ki:g}',
                                               pi_ki=ki)))
    tsk = sorted((c for c in cases if c.kind == 'tsk' and c.label.startswith('tsk')),
                 key=lambda c: c.ceiling_v)
    for case in tsk:
        out.append(('tsk_v_max_v', case.ceiling_v, case))
    # Table 6 changes every gain with V_max; this sweep isolates V_max on Cont. 3.
    base = by_label.get('tsk_c3') or (tsk[0] if tsk else None)
    if base is not None:
        for v_max in (4.5, 5.0, 5.5, 6.0, 6.5):
            params = replace(base.gains['tsk'], v_max_v=v_max)
            out.append(('tsk_c3_v_max_v', v_max, base.with_gains(
                f'{base.label} Vmax={v_max:g}', _describe('tsk', {'tsk': params}),
                tsk=params)))
    return out


def run_fig7_sweeps(model, cases, settings):
    """Fig. 7 right column: the gain sweeps at ``settings.sweep_step_n``."""
    rows, traces = [], {}
    for name, value, case in sweep_cases(cases):
        summary, nominal, mc = step_case(model, case, settings.sweep_step_n, settings,
                                         seed_names=('sweep', name))
        summary.update({'sweep': name, 'value': value})
        rows.append(summary)
        traces[(name, value)] = _trace(nominal, mc)
    return rows, traces


def smooth_trajectory(model, duration_s, v_max_v, seed, low_n=0.020, high_n=0.110,
                      components=6, min_period_s=25.0, max_period_s=120.0, ramp_s=10.0):
    """
    Generate Fig. 8's arbitrary smooth positive force trajectory, seeded.

    A sum of ``components`` sinusoids with random periods and phases, scaled into
    ``[low_n, high_n]`` and faded in from zero over ``ramp_s`` with a raised cosine. Its
    amplitude is then reduced until the nominal muscle can follow it: the input needed for
    a perfect track, ``u = (r[n+1] - a r[n]) / b``, must lie in ``[0, V_max**2]`` at every
    step (heating limited by V_max, cooling only passive).

    :param model: first-order model (the feasibility test inverts it).
    :return: ``(reference_n, required_u_v2)``, arrays of N samples.
    """
    rng = case_rng(seed, 'trajectory')
    n = int(round(duration_s / model.period_s))
    t = np.arange(n) * model.period_s
    periods = rng.uniform(min_period_s, max_period_s, components)
    phases = rng.uniform(0.0, 2.0 * np.pi, components)
    weights = rng.uniform(0.5, 1.0, components)
    raw = np.sum(weights[:, None] * np.sin(2.0 * np.pi * t[None, :] / periods[:, None]
                                           + phases[:, None]), axis=0)
    unit = (raw - raw.min()) / (raw.max() - raw.min())
    fade = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / ramp_s, 0.0, 1.0))
    a = float(model.a[0, 0])
    b = float(model.b[0, 0])
    scale = 1.0
    for _ in range(60):
        ref = fade * (low_n + scale * (high_n - low_n) * unit)
        u = (ref[1:] - a * ref[:-1]) / b
        if u.min() >= 0.0 and u.max() <= v_max_v ** 2:
            return ref, u
        scale *= 0.9
    raise ValueError('no feasible trajectory: lower high_n or raise v_max_v')


def run_fig8(model, cases, settings):
    """Fig. 8: every controller tracking the smooth trajectory, with noise and disturbance."""
    v_max = min(c.ceiling_v for c in cases)
    ref, required = smooth_trajectory(model, settings.tracking_duration_s, v_max,
                                      settings.seed)
    rows, traces = [], {}
    for case in cases:
        rng = case_rng(settings.seed, 'fig8', case.label)
        res = simulate(model, case.build(model.period_s), ref, settings.repetitions,
                       settings.noise_n, settings.disturbance_n, rng)
        per = []
        for i in range(settings.repetitions):
            m = error_statistics(ref, res.force_n[i])
            m.update(effort_statistics(res.u_v2[i], model.period_s))
            m['min_force_n'] = float(np.min(res.force_n[i]))
            per.append(m)
        rows.append({'controller': case.label, 'description': case.description,
                     'monte_carlo': {k: summarise([p[k] for p in per])
                                     for k in TRACKING_METRICS}})
        traces[case.label] = {'t_s': res.t_s[0], 'setpoint_n': ref,
                              'force_n': res.force_n[0], 'voltage_v': res.voltage_v[0],
                              'mc_mean_force_n': res.force_n.mean(axis=0)}
    info = {'min_n': float(ref.min()), 'max_n': float(ref.max()),
            'max_required_voltage_v': float(np.sqrt(required.max())),
            'feasible_for_v_max_v': v_max}
    return rows, traces, info


def continuous_of(model):
    """
    Recover ``(A_C, B_C)`` from a ZOH-discretised model (inverse of ``zoh_discretize``).

    :raises ValueError: when A_D has no real logarithm (a pole on the negative real axis).
    """
    a_c = logm(model.a)
    if np.max(np.abs(np.imag(a_c))) > 1e-9:
        raise ValueError('discrete model has no real continuous equivalent')
    a_c = np.real(a_c) / model.period_s
    b_c = np.linalg.solve(model.a - np.eye(model.order), a_c @ model.b)
    return a_c, b_c


def time_constant_perturbed(model, factor):
    """
    Return the model with its time constant(s) multiplied by ``factor``, DC gain kept.

    ``A_C -> A_C / factor``: ``factor > 1`` moves the discrete pole towards the unit circle
    (slower), the direction the paper describes for its Delta > 1, and stays stable for every
    positive factor.
    """
    a_c, b_c = continuous_of(model)
    a_d, b_d = zoh_discretize(a_c / factor, b_c, model.period_s)
    out = MuscleModel(a_d, b_d, model.c, model.d, model.period_s)
    scale = model.dc_gain / out.dc_gain
    return MuscleModel(a_d, b_d * scale, model.c, model.d, model.period_s)


def sensitivity_models(model, delta):
    """
    Fig. 9's perturbed models for one Delta: ``{parameter: model or error text}``.

    * ``dc_gain``: :meth:`MuscleModel.perturbed` on the DC gain (pole unchanged);
    * ``pole``: :meth:`MuscleModel.perturbed` on the pole, whatever reading the model
      implements (at present ``A_C -> A_C / Delta`` with B_C kept, so the DC gain changes by
      Delta as well);
    * ``time_constant``: :func:`time_constant_perturbed`, ``A_C -> A_C / Delta`` with the DC
      gain kept, which separates the pole's effect from the gain's.

    A perturbation the model refuses is reported by its error text.
    """
    out = {}
    for name, make in (('dc_gain', lambda: model.perturbed(dc_gain_factor=delta)),
                       ('pole', lambda: model.perturbed(pole_factor=delta)),
                       ('time_constant', lambda: time_constant_perturbed(model, delta))):
        try:
            out[name] = make()
        except ValueError as exc:
            out[name] = str(exc)
    return out


def run_fig9(model, cases, settings, tsk_label='tsk_c3'):
    """
    Fig. 9: the 100 mN step without noise or disturbance on perturbed models.

    Controllers keep their nominal gains (the open-loop gain stays 1 / nominal DC gain).
    TSK uses ``tsk_label`` (Cont. 3, V_max 5.5 V, the one the paper's simulations use).
    """
    chosen = [c for c in cases if c.kind != 'tsk' or c.label == tsk_label]
    if not any(c.kind == 'tsk' for c in chosen):
        chosen += [next(c for c in cases if c.kind == 'tsk')]
    rows, traces = [], {}
    final_n = settings.sweep_step_n
    ref = ramped_step(final_n, settings.sensitivity_duration_s, model.period_s,
                      settings.rise_s)
    for delta in DELTAS:
        for parameter, pmodel in sensitivity_models(model, delta).items():
            for case in chosen:
                row = {'parameter': parameter, 'delta': delta, 'controller': case.label}
                if isinstance(pmodel, str):
                    row['error'] = pmodel
                    rows.append(row)
                    continue
                res = simulate(pmodel, case.build(pmodel.period_s), ref, 1)
                m = metrics_of(res.t_s[0], res.force_n[0], final_n, res.u_v2[0])
                row['metrics'] = {k: m[k] for k in STEP_METRICS}
                row['discrete_pole'] = float(np.max(np.abs(pmodel.poles)))
                row['dc_gain_n_per_v2'] = pmodel.dc_gain
                rows.append(row)
                traces[(parameter, delta, case.label)] = {
                    't_s': res.t_s[0], 'setpoint_n': ref, 'force_n': res.force_n[0]}
    return rows, traces


def bound_table(model, steps_n, ceilings_v):
    """Return the minimum-time bound for every step and ceiling, as rows."""
    return [{'step_n': s, 'v_max_v': v, 'bound_s': minimum_settling_time_s(model, s, v)}
            for s in steps_n for v in sorted(set(ceilings_v))]


@dataclass
class QualityResult:
    """Everything the control-quality benchmark produced (rows for JSON, traces for plots)."""

    settings: QualitySettings
    model: dict
    controllers: list
    fig7_steps: list
    fig7_sweeps: list
    fig8: list
    fig8_trajectory: dict
    fig9: list
    bounds: list
    claims: list
    traces: dict

    def as_json(self):
        s = self.settings
        return {'settings': {k: getattr(s, k) for k in s.__dataclass_fields__},
                'model': self.model, 'controllers': self.controllers,
                'fig7_steps': self.fig7_steps, 'fig7_sweeps': self.fig7_sweeps,
                'fig8': self.fig8, 'fig8_trajectory': self.fig8_trajectory,
                'fig9': self.fig9, 'minimum_time_bounds': self.bounds, 'claims': self.claims}


def run_quality(config_path, settings=None, tuned_dir=None):
    """
    Run the whole control-quality benchmark.

    :param config_path: params file with the controllers and the muscle model.
    :param settings: :class:`QualitySettings` (defaults if None).
    :param tuned_dir: directory of tuned fragments to add as extra rows, or None.
    :return: :class:`QualityResult`.
    """
    settings = settings or QualitySettings()
    model = load_model(config_path)
    cases = paper_controllers(config_path)
    extra = tuned_controllers(config_path, tuned_dir) if tuned_dir else []
    steps, step_traces = run_fig7_steps(model, cases + extra, settings)
    sweeps, sweep_traces = run_fig7_sweeps(model, cases, settings)
    fig8, fig8_traces, traj = run_fig8(model, cases + extra, settings)
    fig9, fig9_traces = run_fig9(model, cases, settings)
    bounds = bound_table(model, settings.steps_n, [c.ceiling_v for c in cases + extra])
    model_info = {'a_d': model.a.tolist(), 'b_d': model.b.tolist(), 'period_s': model.period_s,
                  'dc_gain_n_per_v2': model.dc_gain,
                  'time_constant_s': float(-model.period_s / np.log(model.a[0, 0]))}
    result = QualityResult(
        settings, model_info,
        [{'label': c.label, 'kind': c.kind, 'description': c.description,
          'ceiling_v': c.ceiling_v} for c in cases + extra],
        steps, sweeps, fig8, traj, fig9, bounds, [],
        {'fig7_steps': step_traces, 'fig7_sweeps': sweep_traces, 'fig8': fig8_traces,
         'fig9': fig9_traces})
    result.claims = evaluate_claims(result)
    return result
