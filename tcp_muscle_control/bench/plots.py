"""
PNG plots of the benchmarks (matplotlib, Agg backend: no display needed).

Each function takes the traces or rows a benchmark returned and a directory, writes one PNG
and returns its path; ``draft=True`` (the benchmarks' ``--smoke``) writes the same plot
coarser and faster.
"""

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

# Files only, never a window: benchmarks run headless and in CI.
matplotlib.use('Agg')

MN = 1000.0
#: Resolution of a plot, dots per inch; a draft (``--smoke``) is coarser and skips the
#: tight layout, which together are most of the time a plot takes.
DPI = 90
DRAFT_DPI = 30


def _save(fig, out_dir, name, draft=False):
    path = Path(out_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if not draft:
        fig.tight_layout()
    fig.savefig(path, dpi=DRAFT_DPI if draft else DPI)
    plt.close(fig)
    return path


def plot_fig7_steps(traces, out_dir, draft=False):
    """Fig. 7 left: one panel per controller, the five steps (nominal and MC mean)."""
    labels = sorted({k[0] for k in traces}, key=lambda s: (s.startswith('tuned'), s))
    cols = 3
    rows = int(np.ceil(len(labels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.8 * rows), squeeze=False,
                             sharex=True, sharey=True)
    for ax, label in zip(axes.flat, labels):
        for (lab, step), tr in sorted(traces.items()):
            if lab != label:
                continue
            line, = ax.plot(tr['t_s'], tr['mc_mean_force_n'] * MN, lw=1.0)
            ax.fill_between(tr['t_s'], (tr['mc_mean_force_n'] - tr['mc_std_force_n']) * MN,
                            (tr['mc_mean_force_n'] + tr['mc_std_force_n']) * MN,
                            color=line.get_color(), alpha=0.2, lw=0)
            ax.plot(tr['t_s'], tr['nominal_force_n'] * MN, '--', color=line.get_color(),
                    lw=0.8)
            ax.plot(tr['t_s'], tr['setpoint_n'] * MN, ':', color='k', lw=0.6)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(labels):]:
        ax.axis('off')
    for ax in axes[-1]:
        ax.set_xlabel('t (s)')
    for ax in axes[:, 0]:
        ax.set_ylabel('force (mN)')
    fig.suptitle('Fig. 7 left: MC mean +- std (solid), nominal (dashed), setpoint (dotted)',
                 fontsize=10)
    return _save(fig, out_dir, 'fig7_steps.png', draft)


def plot_fig7_sweeps(traces, out_dir, draft=False):
    """Fig. 7 right: one panel per swept parameter, MC mean force at 100 mN."""
    names = list(dict.fromkeys(k[0] for k in traces))
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 2.4 * len(names)), squeeze=False,
                             sharex=True)
    for row, name in zip(axes, names):
        for (n, value), tr in traces.items():
            if n != name:
                continue
            line, = row[0].plot(tr['t_s'], tr['mc_mean_force_n'] * MN, lw=1.0,
                                label=f'{value:g}')
            row[1].plot(tr['t_s'], tr['mc_mean_voltage_v'], lw=1.0, color=line.get_color())
        row[0].set_ylabel('force (mN)')
        row[1].set_ylabel('voltage (V)')
        row[0].set_title(name, fontsize=9)
        row[0].legend(fontsize=7, ncol=3)
        for ax in row:
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('t (s)')
    fig.suptitle('Fig. 7 right: gain sweeps at 100 mN (MC mean)', fontsize=10)
    return _save(fig, out_dir, 'fig7_sweeps.png', draft)


def plot_fig8(traces, out_dir, draft=False):
    """Fig. 8: force (one MC trajectory) against the setpoint, and voltage, per controller."""
    labels = list(traces)
    fig, axes = plt.subplots(len(labels), 2, figsize=(11, 1.9 * len(labels)), squeeze=False,
                             sharex=True)
    for row, label in zip(axes, labels):
        tr = traces[label]
        row[0].plot(tr['t_s'], tr['setpoint_n'] * MN, 'k:', lw=0.8)
        row[0].plot(tr['t_s'], tr['force_n'] * MN, lw=0.8)
        row[0].set_ylabel(f'{label}\nmN', fontsize=8)
        row[1].plot(tr['t_s'], tr['voltage_v'], lw=0.6)
        row[1].set_ylabel('V')
        for ax in row:
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('t (s)')
    fig.suptitle('Fig. 8: tracking a smooth trajectory (first Monte-Carlo run)', fontsize=10)
    return _save(fig, out_dir, 'fig8_tracking.png', draft)


def plot_fig9(traces, out_dir, draft=False):
    """Fig. 9: force per controller for each Delta, one column per perturbed parameter."""
    params = list(dict.fromkeys(k[0] for k in traces))
    labels = list(dict.fromkeys(k[2] for k in traces))
    fig, axes = plt.subplots(len(labels), len(params),
                             figsize=(4.2 * len(params), 2.2 * len(labels)), squeeze=False,
                             sharex=True)
    for j, param in enumerate(params):
        for i, label in enumerate(labels):
            ax = axes[i, j]
            for (p, delta, lab), tr in traces.items():
                if p == param and lab == label:
                    ax.plot(tr['t_s'], tr['force_n'] * MN, lw=0.9, label=f'{delta:g}')
            ax.set_title(f'{label}: {param}', fontsize=8)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.legend(fontsize=6, ncol=5, title='Delta', title_fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel('t (s)')
    for ax in axes[:, 0]:
        ax.set_ylabel('force (mN)')
    fig.suptitle('Fig. 9: sensitivity, no noise or disturbance, 100 mN step', fontsize=10)
    return _save(fig, out_dir, 'fig9_sensitivity.png', draft)


def plot_bound_ratio(rows, out_dir, draft=False):
    """Nominal settling time over the minimum-time bound, per controller and step."""
    labels = list(dict.fromkeys(r['controller'] for r in rows))
    steps = sorted({r['step_n'] for r in rows})
    fig, ax = plt.subplots(figsize=(10, 3.6))
    width = 0.8 / len(steps)
    for k, step in enumerate(steps):
        vals = []
        for label in labels:
            r = next(x for x in rows if x['controller'] == label and x['step_n'] == step)
            ratio = r['nominal_settling_ratio']
            vals.append(ratio if np.isfinite(ratio) else np.nan)
        ax.bar(np.arange(len(labels)) + k * width, vals, width, label=f'{step * MN:g} mN')
    ax.set_xticks(np.arange(len(labels)) + 0.4 - width / 2)
    ax.set_xticklabels(labels, rotation=30, ha='right', fontsize=8)
    ax.set_yscale('log')
    ax.axhline(1.0, color='k', lw=0.8)
    ax.set_ylabel('settling / bound')
    ax.set_title('Nominal settling time (+-2 mN) over the minimum-time bound at the '
                 "controller's ceiling (missing bar: never settles)", fontsize=9)
    ax.legend(fontsize=7, ncol=5)
    ax.grid(alpha=0.3, axis='y')
    return _save(fig, out_dir, 'bound_ratio.png', draft)


def plot_latency(rows, out_dir, draft=False):
    """Pipeline: p50/p99/max latency per case (log scale)."""
    labels = [r['case'] for r in rows]
    fig, ax = plt.subplots(figsize=(10, 0.4 * len(labels) + 1.5))
    y = np.arange(len(labels))
    for key, marker in (('p50_ms', 'o'), ('p99_ms', 's'), ('max_ms', 'x')):
        vals = [r['latency'].get(key, np.nan) if r.get('latency') else np.nan for r in rows]
        ax.plot([v if v is not None else np.nan for v in vals], y, marker, label=key)
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_xscale('log')
    ax.axvline(1.0, color='r', lw=0.8)
    ax.set_xlabel('ADC sample -> DAC word latency (ms)')
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, 'pipeline_latency.png', draft)


def plot_mpc_targets(result, traces, out_dir, finger='middle', draft=False):
    """MPC beside TSK and PI: one finger's plain steps, settling ratios, Delta family."""
    rows = result['rows']
    fingers = [f for f in ('thumb', 'index', 'middle', 'ring', 'little') if f in traces]
    finger = finger if finger in traces else fingers[0]
    labels = [lab for lab in ('mpc', 'tsk_tuned', 'pi') if lab in traces[finger]]
    fig, axes = plt.subplots(1, 3, figsize=(14.0, 3.8))
    ax = axes[0]
    for lab, style in zip(labels, ('-', '--', ':')):
        tr = traces[finger][lab]
        keep = tr['t_s'] <= 6.0
        for i, force in enumerate(tr['force_n']):
            ax.plot(tr['t_s'][keep], force[keep] * MN, style, color=f'C{labels.index(lab)}',
                    lw=1.0, label=lab if i == 0 else None)
    ax.set_xlabel('t (s)')
    ax.set_ylabel('force (mN)')
    ax.set_title(f'{finger}: plain steps, nominal model', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    width = 0.8 / max(len(labels), 1)
    for j, lab in enumerate(labels):
        vals = [r['settling_ratio'] for f in fingers for r in rows
                if r['finger'] == f and r['controller'] == lab]
        flat = np.minimum(np.ravel(vals), 6.0)
        ax.bar(np.arange(flat.size) + j * width, flat, width, label=lab)
    ax.axhline(result['targets']['settling_ratio'], color='k', lw=0.8, ls='--')
    ax.set_xticks(np.arange(0, 5 * len(fingers), 5) + 2)
    ax.set_xticklabels(fingers, fontsize=8)
    ax.set_ylabel('settling / minimum-time bound (capped at 6)')
    ax.set_title('five steps per finger; target 1.1 (dashed)', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis='y')
    ax = axes[2]
    mpc = {r['finger']: r for r in rows if r['controller'] == 'mpc'}
    best = [float(np.max(mpc[f]['delta_bound_ratio'])) for f in fingers]
    for j, lab in enumerate(labels):
        vals = [min(next(r['delta_max'] for r in rows
                         if r['finger'] == f and r['controller'] == lab), 6.0) for f in fingers]
        ax.bar(np.arange(len(fingers)) + j * width, vals, width, label=lab)
    ax.plot(np.arange(len(fingers)) + 0.4, best, 'kx', label='bound ratio (best possible)')
    ax.axhline(result['targets']['delta_ratio'], color='k', lw=0.8, ls='--')
    ax.set_xticks(np.arange(len(fingers)) + 0.4)
    ax.set_xticklabels(fingers, fontsize=8)
    ax.set_ylabel('worst settling on the Delta family / nominal')
    ax.set_title('Delta family (9 models x 5 steps); target 1.5', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis='y')
    return _save(fig, out_dir, 'mpc_targets.png', draft)
