"""
``bench``: run the benchmarks, print their tables, write JSON, Markdown and PNG plots.

    python -m tcp_muscle_control.tools.bench                 # every benchmark
    python -m tcp_muscle_control.tools.bench quality         # control quality only
    python -m tcp_muscle_control.tools.bench thermal         # every controller, thermal plant
    python -m tcp_muscle_control.tools.bench step_down       # lowering a grip, every law
    python -m tcp_muscle_control.tools.bench drift           # fixed vs adaptive MPC, drift
    python -m tcp_muscle_control.tools.bench pipeline        # ROS pipeline only
    python -m tcp_muscle_control.tools.bench hosts           # command latency across a link
    python -m tcp_muscle_control.tools.bench lifecycle       # idle CPU with/without lifecycle
    python -m tcp_muscle_control.tools.bench --smoke         # seconds-long version

Outputs go to ``--out`` (default ``bench_out/``): ``control_quality.json``,
``control_quality.md``, ``thermal_plant.json``, ``thermal_plant.md``, ``step_down.json``,
``step_down.md``, ``pipeline.json``, ``pipeline.md``, ``hosts.json``, ``hosts.md``,
``lifecycle.json``, ``lifecycle.md`` and the plots. The machine the
run happened on is written into every JSON and Markdown file. The paper's tables (quality) and
the thermal plant's run the paper's controllers: ``--paper-config`` over ``--config``.
"""

import argparse
from pathlib import Path
import sys
import time

from tcp_muscle_control.bench.report import machine_info, machine_line, update_doc, write_json
from tcp_muscle_control.hand_names import check_namespace, DEFAULT_NAMESPACE, NamespaceError
from tcp_muscle_control.tools import extras


def default_config():
    """Return the hand's params file: ``config/`` of the source tree, else the installed one."""
    here = Path(__file__).resolve().parents[2] / 'config' / 'hbs2_hand.yaml'
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('tcp_muscle_control')) / 'config' / \
            'hbs2_hand.yaml'
    except (ImportError, LookupError):
        return Path('config/hbs2_hand.yaml')


def default_paper_config(config):
    """Return the paper's params file beside ``config`` (``paper_table6.yaml``)."""
    return Path(config).parent / 'paper_table6.yaml'


def paper_files(args):
    """Return the params files of the paper's controllers: the paper's over the hand's."""
    return [str(args.config), str(args.paper_config or default_paper_config(args.config))]


def run_quality_bench(args, out_dir, command):
    """Run the control-quality benchmark and write its outputs; return the result."""
    from tcp_muscle_control.bench import plots
    from tcp_muscle_control.bench.control_quality import QualitySettings, run_quality
    from tcp_muscle_control.bench.mpc_targets import mpc_report, MpcBenchSettings, run_mpc_targets
    from tcp_muscle_control.bench.quality_tables import quality_report

    kwargs = {'repetitions': args.repetitions, 'seed': args.seed}
    if args.smoke:
        kwargs.update(repetitions=min(args.repetitions, 3), step_duration_s=20.0,
                      sensitivity_duration_s=20.0, tracking_duration_s=40.0, smoke=True)
    settings = QualitySettings(**kwargs)
    start = time.perf_counter()
    tuned = Path(args.config).parent / 'tuned'
    result = run_quality(paper_files(args), settings, tuned_dir=tuned)
    mpc_settings = MpcBenchSettings(seed=args.seed, smoke=args.smoke,
                                    **({'trajectories': 4, 'duration_s': 20.0,
                                        'timing_steps': 200} if args.smoke else {}))
    mpc_result, mpc_traces = run_mpc_targets(paper_files(args), tuned, mpc_settings)
    elapsed = time.perf_counter() - start
    info = machine_info()
    data = result.as_json()
    data.update({'machine': info, 'command': command, 'elapsed_s': elapsed,
                 'mpc_targets': mpc_result})
    write_json(out_dir / 'control_quality.json', data)
    text = (f'Command: `{command}`\n\nMachine: {machine_line(info)}\n\n'
            + quality_report(result) + '\n' + mpc_report(mpc_result))
    (out_dir / 'control_quality.md').write_text(text, encoding='utf-8')
    if not args.no_plots:
        plot_dir = Path(args.plots_dir) if args.plots_dir else out_dir
        plots.plot_fig7_steps(result.traces['fig7_steps'], plot_dir, draft=args.smoke)
        plots.plot_fig7_sweeps(result.traces['fig7_sweeps'], plot_dir, draft=args.smoke)
        plots.plot_fig8(result.traces['fig8'], plot_dir, draft=args.smoke)
        plots.plot_fig9(result.traces['fig9'], plot_dir, draft=args.smoke)
        plots.plot_bound_ratio(result.fig7_steps, plot_dir, draft=args.smoke)
        plots.plot_mpc_targets(mpc_result, mpc_traces, plot_dir, draft=args.smoke)
    if args.doc:
        update_doc(args.doc, 'quality', text)
    print(text)
    print(f'control quality: {elapsed:.1f} s, outputs in {out_dir}/')
    return result


def _write_outputs(args, out_dir, command, stem, key, elapsed, result, report):
    """Write ``<stem>.json``, ``<stem>.md`` and the ``--doc`` block ``key``; return the text."""
    info = machine_info()
    write_json(out_dir / f'{stem}.json', {'machine': info, 'command': command,
                                          'elapsed_s': elapsed, **result})
    text = f'Command: `{command}`\n\nMachine: {machine_line(info)}\n\n' + report
    (out_dir / f'{stem}.md').write_text(text, encoding='utf-8')
    if args.doc:
        update_doc(args.doc, key, text)
    return text


def write_outputs(args, out_dir, command, stem, key, start, result, report):
    """
    Write ``<stem>.json`` and ``<stem>.md`` of a pure benchmark, and its ``--doc`` block.

    :param start: ``time.perf_counter()`` when the run began.
    :param result: the run's JSON-ready dict; the machine, command and time are added.
    :return: the Markdown text (also written to the block ``key`` of ``--doc``).
    """
    elapsed = time.perf_counter() - start
    text = _write_outputs(args, out_dir, command, stem, key, elapsed, result, report)
    print(f'{stem}: {elapsed:.1f} s, outputs in {out_dir}/')
    return text


def run_thermal_plant_bench(args, out_dir, command):
    """Run the thermal-plant benchmark and write its outputs; return the result."""
    from tcp_muscle_control.bench.thermal import (plot_thermal, run_thermal_bench,
                                                  thermal_report, ThermalBenchSettings)

    settings = ThermalBenchSettings(seed=args.seed, smoke=args.smoke)
    start = time.perf_counter()
    result, traces = run_thermal_bench(paper_files(args), Path(args.config).parent / 'tuned',
                                       settings)
    text = write_outputs(args, out_dir, command, 'thermal_plant', 'thermal', start, result,
                         thermal_report(result))
    if not args.no_plots:
        plot_dir = Path(args.plots_dir) if args.plots_dir else out_dir
        plot_thermal(traces, plot_dir / 'thermal_plant.png')
    print(text)
    return result


def run_step_down_bench(args, out_dir, command):
    """Run the step-down benchmark (defaults and the paper's set) and write its outputs."""
    from tcp_muscle_control.bench.step_down import run_step_down, step_down_report

    start = time.perf_counter()
    result = run_step_down(args.config, paper_files(args)[1])
    print(write_outputs(args, out_dir, command, 'step_down', 'step_down', start, result,
                        step_down_report(result)))
    return result


def run_drift_bench(args, out_dir, command):
    """Run the drift benchmark (fixed vs adaptive MPC) and write its outputs."""
    from tcp_muscle_control.bench import drift

    settings = drift.smoke_settings() if args.smoke else drift.DriftSettings()
    start = time.perf_counter()
    result = drift.run_drift_bench(args.config, settings)
    elapsed = time.perf_counter() - start
    info = machine_info()
    write_json(out_dir / 'drift.json', {'machine': info, 'command': command,
                                        'elapsed_s': elapsed, **result})
    text = (f'Command: `{command}`\n\nMachine: {machine_line(info)}\n\n'
            + drift.drift_report(result))
    (out_dir / 'drift.md').write_text(text, encoding='utf-8')
    print(text)
    print(f'drift: {elapsed:.1f} s, outputs in {out_dir}/')
    return result


def run_pipeline_bench(args, out_dir, command):
    """Run the pipeline benchmark and write its outputs; return its rows."""
    from tcp_muscle_control.bench import plots
    from tcp_muscle_control.bench.pipeline import (default_cases, pipeline_report,
                                                   PipelineSettings, run_pipeline)

    settings = PipelineSettings(duration_s=args.duration_s, warmup_s=args.warmup_s,
                                config=str(args.config), profile=args.profile,
                                log_dir=str(out_dir / 'pipeline_logs'),
                                namespace=args.namespace)
    cases = default_cases(smoke=args.smoke)
    if args.case:
        cases = [c for c in cases if any(sel in c.name for sel in args.case)]
    start = time.perf_counter()
    rows, extra = run_pipeline(cases, settings, progress=print)
    elapsed = time.perf_counter() - start
    info = machine_info()
    write_json(out_dir / 'pipeline.json', {'machine': info, 'command': command,
                                           'elapsed_s': elapsed, 'settings': vars(settings),
                                           'cases': rows, **extra})
    text = (f'Command: `{command}`\n\nMachine: {machine_line(info)}\n\n'
            + pipeline_report(rows, extra))
    (out_dir / 'pipeline.md').write_text(text, encoding='utf-8')
    if not args.no_plots and rows:
        plots.plot_latency(rows, Path(args.plots_dir) if args.plots_dir else out_dir,
                           draft=args.smoke)
    if args.doc:
        update_doc(args.doc, 'pipeline', text)
    print(text)
    print(f'pipeline: {elapsed:.1f} s, outputs in {out_dir}/')
    return rows


def _publish(args, out_dir, key, command, elapsed, report_text, data):
    """Write ``<key>.json`` and ``<key>.md``, the doc's block ``key`` if asked; print it."""
    print(_write_outputs(args, out_dir, command, key, key, elapsed, data, report_text))
    print(f'{key}: {elapsed:.1f} s, outputs in {out_dir}/')


def run_hosts_bench(args, out_dir, command):
    """Run the one-host/two-host command latency benchmark and write its outputs."""
    from tcp_muscle_control.bench.hosts import hosts_report, HostsSettings, run_hosts

    settings = HostsSettings(config=str(args.config), log_dir=str(out_dir / 'hosts_logs'),
                             **({'count': 20, 'rounds': 1} if args.smoke else {}))
    start = time.perf_counter()
    rows, ratios = run_hosts(settings, progress=print)
    elapsed = time.perf_counter() - start
    _publish(args, out_dir, 'hosts', command, elapsed, hosts_report(rows, ratios),
             {'settings': vars(settings), 'cases': rows, 'ratios': ratios})
    return rows


def run_lifecycle_bench(args, out_dir, command):
    """Run the lifecycle services' idle-CPU comparison and write its outputs."""
    from tcp_muscle_control.bench.lifecycle import report, run

    rounds, window_s = (1, 5.0) if args.smoke else (6, 10.0)
    start = time.perf_counter()
    result = run(str(args.config), rounds, window_s)
    elapsed = time.perf_counter() - start
    _publish(args, out_dir, 'lifecycle', command, elapsed, report(result), result)
    return result


def build_parser():
    parser = argparse.ArgumentParser(
        prog='bench', description='Control-quality, thermal-plant, ROS-pipeline and '
        'across-hosts benchmarks.')
    parser.add_argument('which', nargs='*',
                        choices=('quality', 'thermal', 'step_down', 'drift', 'pipeline', 'hosts',
                                 'lifecycle',
                                 []),
                        help='benchmarks to run (default: all but drift)')
    parser.add_argument('--out', default='bench_out', help='output directory')
    parser.add_argument('--config', default=str(default_config()),
                        help='hand params file (rcl --params-file form)')
    parser.add_argument('--paper-config', default=None,
                        help="the paper's controllers, applied over --config for the paper's "
                        'tables (default: paper_table6.yaml beside --config)')
    parser.add_argument('--repetitions', type=int, default=50,
                        help='Monte-Carlo trajectories per case (>= 20)')
    parser.add_argument('--seed', type=int, default=20240607, help='base random seed')
    parser.add_argument('--duration-s', type=float, default=6.0,
                        help='pipeline: measurement window per case, s')
    parser.add_argument('--warmup-s', type=float, default=1.5,
                        help='pipeline: time after start-up before measuring, s')
    parser.add_argument('--case', action='append',
                        help='pipeline: run only cases whose name contains this (repeatable)')
    parser.add_argument('--profile', action='store_true',
                        help='pipeline: also profile the composed hand with cProfile')
    parser.add_argument('--smoke', action='store_true',
                        help='a seconds-long version (few repetitions, short records)')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE, metavar='NS',
                        help="pipeline: the hand's namespace (default /hand)")
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    parser.add_argument('--doc', help='also rewrite the generated blocks of this Markdown '
                        'file (doc/performance.md)')
    parser.add_argument('--plots-dir', help='write the PNG plots here instead of --out '
                        '(doc/performance for the documentation)')
    return parser


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    try:
        args.namespace = check_namespace(args.namespace)
    except NamespaceError as exc:
        print(f'bench: {exc}', file=sys.stderr)
        return 2
    which = args.which or ['quality', 'thermal', 'step_down', 'pipeline', 'hosts', 'lifecycle']
    # Plots need matplotlib, the pipeline's CPU figures psutil (both optional packages).
    needed = [] if args.no_plots else ['matplotlib']
    if 'pipeline' in which:
        needed.append('psutil')
    try:
        extras.require('bench', *needed)
    except extras.MissingPackage as missing:
        return extras.report(missing)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    command = 'python -m tcp_muscle_control.tools.bench ' + ' '.join(argv)
    try:
        if 'quality' in which:
            run_quality_bench(args, out_dir, command.strip())
        if 'thermal' in which:
            run_thermal_plant_bench(args, out_dir, command.strip())
        if 'step_down' in which:
            run_step_down_bench(args, out_dir, command.strip())
        if 'drift' in which:
            run_drift_bench(args, out_dir, command.strip())
        if 'pipeline' in which:
            run_pipeline_bench(args, out_dir, command.strip())
        if 'hosts' in which:
            run_hosts_bench(args, out_dir, command.strip())
        if 'lifecycle' in which:
            run_lifecycle_bench(args, out_dir, command.strip())
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:
        print(f'bench: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
