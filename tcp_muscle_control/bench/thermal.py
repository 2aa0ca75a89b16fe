"""
Every controller judged on a muscle that is not its model: the thermo-electric plant.

Pure core. Each finger's thermal muscle is :class:`~tcp_muscle_control.sim.thermal_plant.
ThermalMuscleParams` calibrated to the hand config's model at 70 mN (the plant
``muscle_sim`` runs with ``plant: thermal``). On it, for each finger at its V_max:

* **plain steps** from rest to 40 ... 100 mN, noise-free: settling (+-2 mN) over the thermal
  plant's own minimum-time bound (V_max**2 until the force enters the band, computed on the
  thermal plant, :func:`minimum_settling_time_s`), and overshoot;
* **Eq. 11** on the tuner's draw of references and the paper's noise, with the air-flow
  disturbance of the thermal plant (random gusts up to
  :data:`~tcp_muscle_control.sim.thermal_plant.PAPER_GUST_AIR_SPEED_M_S`, held one sample:
  about the paper's mean force loss of 25 mN at 70 mN) instead of the paper's force
  disturbance;
* **a fan step**: holding 70 mN, a fan switches on (``FAN_AIR_SPEED_M_S``) halfway; the mean
  error over the last ``FAN_TAIL_S``.

Controllers: ``tsk_table6``, ``tsk_tuned`` (``config/tuned/<finger>.yaml`` when present),
``pi``, ``mpc`` (the MPC on Table 2, the config's model) and ``mpc_identified`` (the MPC on a
first-order model identified, with :func:`~tcp_muscle_control.offline.identify.identify`, from a
recording of the thermal plant under a random multi-level excitation).
"""

from dataclasses import dataclass, replace

import numpy as np

from tcp_muscle_control.bench.mpc_targets import ceiling_v, FingerBenchSettings, run_fingers
from tcp_muscle_control.offline.identify import identify, IoData
from tcp_muscle_control.offline.simulation import PAPER_STEPS_N, SETTLING_BAND_N, SimResult
from tcp_muscle_control.offline.tuning import settling_times
from tcp_muscle_control.params.controller import FingerConfig, mpc_model_values
from tcp_muscle_control.sim.thermal_plant import (PAPER_GUST_AIR_SPEED_M_S, ThermalMuscle,
                                                  ThermalMuscleParams)

SETTLING_TARGET = 1.5
OVERSHOOT_TARGET_N = 0.001
STEP_SAMPLES = 200
FAN_AIR_SPEED_M_S = 0.1
FAN_DURATION_S = 80.0
FAN_TAIL_S = 20.0
EXCITATION_S = 400.0


@dataclass(frozen=True)
class ThermalBenchSettings(FingerBenchSettings):
    """What the thermal-plant benchmark runs."""

    seed: int = 20261217
    trajectories: int = 16


def simulate_thermal(params, controller, reference_n, trajectories=1, noise_samples_n=None,
                     gust_samples_m_s=None, fan_m_s=None, period_s=0.2):
    """
    Run ``controller`` in closed loop against thermal muscles, one step per sample.

    As :func:`~tcp_muscle_control.offline.simulation.simulate`: the controller sees the force
    plus noise, its command is held one period. The disturbance is the air: a gust speed per
    sample (``gust_samples_m_s``, shape (M, N)) plus a steady fan (``fan_m_s``, shape (N,) or
    a scalar).

    :return: :class:`~tcp_muscle_control.offline.simulation.SimResult`.
    """
    ref = np.asarray(reference_n, dtype=float)
    ref = np.broadcast_to(ref, (trajectories, ref.shape[-1]))
    m, n = ref.shape
    muscle = ThermalMuscle(params, (m,))
    force, meas, u_out = np.empty((m, n)), np.empty((m, n)), np.empty((m, n))
    fan = np.broadcast_to(np.asarray(0.0 if fan_m_s is None else fan_m_s, dtype=float), (n,))
    controller.reset()
    for k in range(n):
        y = muscle.force_n
        y_meas = y + (noise_samples_n[:, k] if noise_samples_n is not None else 0.0)
        u = np.broadcast_to(controller.step(ref[:, k], y_meas), (m,))
        force[:, k], meas[:, k], u_out[:, k] = y, y_meas, u
        air = fan[k] + (gust_samples_m_s[:, k] if gust_samples_m_s is not None else 0.0)
        muscle.step(u, period_s, air)
    t = np.arange(n) * period_s
    return SimResult(np.broadcast_to(t, (m, n)), np.array(ref), force, meas, u_out)


def minimum_settling_time_s(params, final_n, v_max_v, period_s=0.2, band_n=SETTLING_BAND_N,
                            horizon_s=120.0):
    """
    Return the thermal plant's own minimum-time bound for a step from rest to ``final_n``, s.

    V_max**2 from rest until the force first enters ``final_n +- band_n`` (held per sample,
    as a sampled controller can only hold it); ``inf`` when V_max cannot reach it.
    """
    muscle = ThermalMuscle(params)
    for k in range(int(horizon_s / period_s) + 1):
        if float(muscle.force_n) >= final_n - band_n:
            return k * period_s
        muscle.step(v_max_v ** 2, period_s)
    return float('inf')


def excitation(params, seconds, rng, period_s=0.2, level_v2=(0.0, 5.0), gust_m_s=0.0,
               noise_n=0.004):
    """
    Record the thermal muscle under a random multi-level V**2 held 1 to 10 s per level.

    :return: :class:`~tcp_muscle_control.offline.identify.IoData`.
    """
    n = int(seconds / period_s)
    u = []
    while len(u) < n:
        u += [rng.uniform(*level_v2)] * int(rng.uniform(1.0, 10.0) / period_s)
    u = np.array(u[:n])
    muscle = ThermalMuscle(params)
    y = np.empty(n)
    for k in range(n):
        y[k] = float(muscle.force_n) + rng.uniform(-0.5 * noise_n, 0.5 * noise_n)
        muscle.step(u[k], period_s, rng.uniform(0.0, gust_m_s))
    return IoData(u, y, period_s, 'thermal plant excitation')


def identified_mpc_config(cfg, params, seed, period_s=0.2):
    """Return ``cfg`` switched to an MPC on the model identified from the thermal plant."""
    data = excitation(params, EXCITATION_S, np.random.default_rng(seed), period_s)
    fitted = identify(data, orders=[1]).recommended
    values = {**cfg.values, 'controller': 'mpc', **mpc_model_values(fitted.muscle_model())}
    return FingerConfig(cfg.finger, values), fitted


def plain_steps(params, cfg, samples=STEP_SAMPLES):
    """Run the five plain steps at once on the thermal muscle."""
    steps = np.asarray(PAPER_STEPS_N)
    refs = np.repeat(steps[:, None], samples, axis=1)
    return simulate_thermal(params, cfg.make_controller(), refs, steps.size,
                            period_s=cfg.period_s)


def fan_step(params, cfg, setpoint_n=0.070):
    """Hold ``setpoint_n``; a fan switches on halfway. Return ``(result, mean tail error)``."""
    n = int(FAN_DURATION_S / cfg.period_s)
    fan = np.where(np.arange(n) >= n // 2, FAN_AIR_SPEED_M_S, 0.0)
    res = simulate_thermal(params, cfg.make_controller(), np.full(n, setpoint_n), 1,
                           fan_m_s=fan, period_s=cfg.period_s)
    tail = int(FAN_TAIL_S / cfg.period_s)
    return res, float(np.mean(setpoint_n - res.force_n[0, -tail:]))


def finger_rows(model, finger, configs, settings):
    """Every measurement of one finger on its thermal muscle: ``{label: row}``, traces."""
    a_c, b_c = model.continuous()
    params = ThermalMuscleParams.calibrated(float(a_c[0, 0]), float(b_c[0, 0]))
    steps = np.asarray(PAPER_STEPS_N)
    v_max = ceiling_v(configs['mpc'])
    period = configs['mpc'].period_s
    bounds = np.array([minimum_settling_time_s(params, s, v_max, period) for s in steps])
    configs = dict(configs)
    configs['mpc_identified'], fitted = identified_mpc_config(
        configs['mpc'], params, settings.finger_seed(finger), period)
    scenario = settings.scenario(model, v_max, finger)
    gust_rng = np.random.default_rng(settings.finger_seed(finger) + 100)
    gusts = gust_rng.uniform(0.0, PAPER_GUST_AIR_SPEED_M_S, scenario.refs.shape)
    rows, traces = {}, {}
    for label, cfg in configs.items():
        res = plain_steps(params, cfg)
        settle = settling_times(res.force_n, steps, period)
        overshoot = np.maximum(np.max(res.force_n, axis=1) - steps, 0.0)
        mc = simulate_thermal(params, cfg.make_controller(), scenario.refs,
                              scenario.refs.shape[0], noise_samples_n=scenario.noise,
                              gust_samples_m_s=gusts, period_s=period)
        err = scenario.refs[:, 1:] - mc.force_n[:, 1:]
        _, fan_error = fan_step(params, cfg)
        rows[label] = {
            'finger': finger, 'controller': label, 'kind': cfg.kind, 'v_max_v': v_max,
            'ceiling_v': ceiling_v(cfg), 'settling_s': settle.tolist(),
            'bound_s': bounds.tolist(),
            'settling_ratio': (settle / np.maximum(bounds, period)).tolist(),
            'overshoot_n': overshoot.tolist(),
            'eq11_n2': float(np.mean(np.square(err))),
            'mean_abs_error_n': float(np.mean(np.abs(err))),
            'fan_mean_error_n': fan_error,
        }
        traces[label] = {'t_s': res.t_s[0], 'force_n': res.force_n, 'u_v2': res.u_v2}
    rows['mpc_identified']['identified'] = {
        'fitness_validation_pct': fitted.fitness_validation_pct,
        'dc_gain_n_per_v2': fitted.dc_gain,
        'a_c': fitted.continuous_first_order()[0]}
    return rows, traces


def run_thermal_bench(config_path, tuned_dir=None, settings=None):
    """
    Run the thermal-plant benchmark for the five fingers.

    :return: ``(result, traces)``, as :func:`~tcp_muscle_control.bench.mpc_targets.
        run_mpc_targets`.
    """
    settings = settings or ThermalBenchSettings()
    if settings.smoke:
        settings = replace(settings, trajectories=min(settings.trajectories, 4),
                           duration_s=min(settings.duration_s, 30.0))
    rows, traces = run_fingers(config_path, tuned_dir, settings, finger_rows)
    return {'settings': settings.__dict__,
            'targets': {'settling_ratio': SETTLING_TARGET, 'overshoot_n': OVERSHOOT_TARGET_N},
            'rows': rows, 'summary': summary(rows)}, traces


def summary(rows):
    """Which targets each MPC meets over all fingers, with the worst values."""
    out = {}
    for label in ('mpc', 'mpc_identified'):
        sel = [r for r in rows if r['controller'] == label]
        ratios = np.array([r['settling_ratio'] for r in sel])
        over = np.array([r['overshoot_n'] for r in sel])
        table6 = {r['finger']: r['eq11_n2'] for r in rows if r['controller'] == 'tsk_table6'}
        out[label] = {
            'step_cases': int(ratios.size),
            'steps_within_settling_target': int(np.sum(ratios <= SETTLING_TARGET + 1e-9)),
            'steps_within_overshoot_target': int(np.sum(over <= OVERSHOOT_TARGET_N + 1e-12)),
            'worst_settling_ratio': float(np.max(ratios)),
            'worst_overshoot_n': float(np.max(over)),
            'worst_fan_mean_error_n': float(max(abs(r['fan_mean_error_n']) for r in sel)),
            'eq11_vs_table6': [r['eq11_n2'] / table6[r['finger']] for r in sel]}
    return out


def _ratios(values):
    return ' '.join('inf' if not np.isfinite(v) else f'{v:.2f}' for v in values)


def thermal_report(result):
    """Markdown tables of the thermal-plant benchmark."""
    from tcp_muscle_control.bench.report import table

    rows = result['rows']
    table6 = {r['finger']: r['eq11_n2'] for r in rows if r['controller'] == 'tsk_table6'}
    body = [[r['finger'], r['controller'], f'{r["ceiling_v"]:g}',
             _ratios(r['bound_s']), _ratios(r['settling_ratio']),
             f'{1000 * max(r["overshoot_n"]):.2f}', f'{1e6 * r["eq11_n2"]:.3f}',
             f'{r["eq11_n2"] / table6[r["finger"]]:.3f}',
             f'{1000 * r["mean_abs_error_n"]:.3f}', f'{1000 * r["fan_mean_error_n"]:+.3f}']
            for r in rows]
    headers = ['finger', 'controller', 'V_max', 'bound s (40 55 70 85 100 mN)',
               'settling / bound', 'max os mN', 'Eq. 11 1e-6 N2', 'vs Table 6',
               'mean|e| mN', 'fan step mean e mN']
    lines = ['### Thermal plant: every controller on a muscle that is not its model',
             table(headers, body)]
    for label, s in result['summary'].items():
        lines.append(
            f'{label}: {s["steps_within_settling_target"]}/{s["step_cases"]} steps within '
            f'{SETTLING_TARGET}x the thermal bound (worst {s["worst_settling_ratio"]:.2f}), '
            f'{s["steps_within_overshoot_target"]}/{s["step_cases"]} with overshoot <= 1 mN '
            f'(worst {1000 * s["worst_overshoot_n"]:.2f} mN); fan step mean error at most '
            f'{1000 * s["worst_fan_mean_error_n"]:.3f} mN; Eq. 11 / Table 6: '
            f'{_ratios(s["eq11_vs_table6"])}.')
    ident = [r for r in rows if r['controller'] == 'mpc_identified']
    lines.append('Identified from the thermal plant (first order, held-out fitness %): '
                 + ', '.join(f'{r["finger"]} {r["identified"]["fitness_validation_pct"]:.1f}'
                             for r in ident) + '.')
    return '\n\n'.join(lines) + '\n'


def plot_thermal(traces, path):
    """Plot each finger's plain steps on the thermal plant, one panel per controller."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fingers = list(traces)
    labels = list(next(iter(traces.values())))
    size = (3 * len(labels), 2.2 * len(fingers))
    fig, axes = plt.subplots(len(fingers), len(labels), figsize=size, sharex=True,
                             sharey=True, squeeze=False)
    for i, finger in enumerate(fingers):
        for j, label in enumerate(labels):
            ax = axes[i][j]
            tr = traces[finger][label]
            for force, final in zip(tr['force_n'], PAPER_STEPS_N):
                ax.plot(tr['t_s'], 1000 * force, lw=0.8)
                ax.axhline(1000 * final, color='0.8', lw=0.5)
            if i == 0:
                ax.set_title(label, fontsize=8)
            if j == 0:
                ax.set_ylabel(f'{finger} mN', fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('t s', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
