"""
Command line: tune the TSK controller of one finger (or all five) on its muscle model.

    tune [--finger index|all] [--config config/hbs2_hand.yaml] [--model-file FILE]
         [--seed 1] [--budget-s 100] [--output-dir config/tuned] [--kp K --ki K]
    tune --live --finger index [--namespace /hand] [--log FILE] [--budget-s 100]
         [--steps 0.04,0.07,0.1,0.05] [--hold-s 3] [--cooldown-s 3] [--episodes 1]
         [--repeat-best 0] [--margin-se 2]

``--live`` fine-tunes one finger on the running hand instead
(:mod:`tcp_muscle_control.tools.tune_live`).

Progress goes to stderr while the search runs; the table of the tuned set against Table 6
(Eq. 11 cost, settling ratio to the minimum-time bound, overshoot, Delta-family settling)
goes to stdout, and one ``--params-file`` fragment per finger to ``--output-dir``, read back
before it is written: it never names a parameter the controller does not declare. A name in
``--config`` or ``--model-file`` that no node of the package declares is a warning on stderr
(params.declared).
"""

import argparse
import math
from pathlib import Path
import sys

from tcp_muscle_control.control.laws import TABLE6
from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, finger_topic,
                                           FINGERS, NamespaceError, node_name)
from tcp_muscle_control.offline.identify import IdentificationError, load_identified_model
from tcp_muscle_control.offline.tuning import fragment, tune
from tcp_muscle_control.params.controller import load_finger_config, write_finger_fragment
from tcp_muscle_control.params.declared import check_section, node_tables
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.tools import extras


def reference_set(config_tsk):
    """Table 6's column with the finger's V_max, else the finger's configured set."""
    for params in TABLE6:
        if math.isclose(params.v_max_v, config_tsk.v_max_v):
            return params, 'Table 6'
    return config_tsk, 'configured'


def finger_model(model_file, finger, namespace=DEFAULT_NAMESPACE):
    """Return the finger's model: an identified section if the file has one, else muscle_sim's."""
    try:
        return load_identified_model(model_file, finger, namespace), \
            f'{Path(model_file).name} ({finger_topic(namespace, finger, "identified_model")})'
    except IdentificationError:
        sim = node_name(namespace, 'muscle_sim')
        model = load_model(model_file, sim, finger=finger)
        return model, f'{Path(model_file).name} ({sim}, A_D = ' \
            f'{model.a[0, 0]:.6g}, B_D = {model.b[0, 0]:.6g})'


def build_parser():
    parser = argparse.ArgumentParser(
        prog='tune', description='Minimise Eq. 11 over the TSK parameters of a finger: '
        'robust PI gains, cross-entropy method on the memberships, CMA-ES refinement.')
    parser.add_argument('--finger', choices=FINGERS + ('all',), default='index')
    parser.add_argument('--config', default='config/hbs2_hand.yaml',
                        help="params file giving each finger's V_max (tsk.v_max_v)")
    parser.add_argument('--model-file', default=None,
                        help='params file with the muscle model (default: --config)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--budget-s', type=float, default=100.0,
                        help='search time per finger, s (default 100)')
    parser.add_argument('--trajectories', type=int, default=24,
                        help='Monte-Carlo trajectories of 60 s (default 24)')
    parser.add_argument('--kp', type=float, default=None, help='given k_p (with --ki)')
    parser.add_argument('--ki', type=float, default=None, help='given k_i (with --kp)')
    parser.add_argument('--output-dir', default='config/tuned')
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE, metavar='NS',
                        help="the hand's namespace: whose sections of --config and "
                        '--model-file apply (default /hand)')
    live = parser.add_argument_group('live fine-tuning on the running hand (--live)')
    live.add_argument('--live', action='store_true',
                      help='CMA-ES on one finger of the running hand, from the simulation '
                      'optimum (--start, default <output-dir>/<finger>.yaml)')
    live.add_argument('--start', default=None, help='params fragment of the start set')
    live.add_argument('--log', default=None,
                      help='JSON-lines log; an existing one is resumed '
                      '(default tune_live_<finger>.jsonl)')
    live.add_argument('--steps', default='0.04,0.07,0.1,0.05',
                      help='setpoints of an episode, N, comma-separated; the first is the '
                      'unscored start level')
    live.add_argument('--hold-s', type=float, default=3.0, help='hold of each setpoint, s')
    live.add_argument('--cooldown-s', type=float, default=3.0,
                      help='setpoint 0 before each candidate, s')
    live.add_argument('--popsize', type=int, default=6, help='CMA-ES population')
    live.add_argument('--sigma0', type=float, default=0.1,
                      help='CMA-ES initial step (log scale)')
    live.add_argument('--repeat-best', type=int, default=0,
                      help='re-measure the start and the best set this many times each')
    live.add_argument('--episodes', type=int, default=1,
                      help='episodes per candidate; its score is their mean')
    live.add_argument('--skip-first', action=argparse.BooleanOptionalAction, default=False,
                      help='leave the first sample after each setpoint change out of the '
                      'score (no law can act on it)')
    live.add_argument('--margin-se', type=float, default=2.0,
                      help='with --repeat-best 2 or more, the tuned set replaces the start '
                      'set only if its re-measured mean is lower by this many standard '
                      'errors of the difference')
    live.add_argument('--stale-s', type=float, default=2.0,
                      help='abort when no force sample arrives for this long, s')
    live.add_argument('--wait-s', type=float, default=20.0,
                      help='wait for the hand this long, s')
    return parser


def _row(name, s):
    return (f'{name:9s} {s["eq11"] * 1e6:10.3f} {s["eq11_validation"] * 1e6:10.3f} '
            f'{s["max_settling_ratio"]:9.2f} {s["max_overshoot_n"] * 1e3:8.2f} '
            f'{s["max_robust_ratio"]:8.2f}')


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        extras.require('tune', 'cma')
    except extras.MissingPackage as missing:
        return extras.report(missing)
    if args.live:
        if args.finger == 'all':
            print('tune: --live tunes one finger at a time', file=sys.stderr)
            return 2
        from tcp_muscle_control.tools.tune_live import run
        return run(args, argv)
    if (args.kp is None) != (args.ki is None):
        print('tune: give both --kp and --ki, or neither', file=sys.stderr)
        return 2
    try:
        namespace = check_namespace(args.namespace)
    except NamespaceError as exc:
        print(f'tune: {exc}', file=sys.stderr)
        return 2
    fingers = FINGERS if args.finger == 'all' else (args.finger,)
    out_dir = Path(args.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    rows = []
    try:
        check_section(ParamFile(args.model_file or args.config),
                      node_name(namespace, 'muscle_sim'), node_tables()['muscle_sim'])
    except ConfigError as exc:
        print(f'tune: {exc}', file=sys.stderr)
        return 1
    for finger in fingers:
        try:
            cfg = load_finger_config(args.config, finger, namespace)
            model, source = finger_model(args.model_file or args.config, finger, namespace)
        except ConfigError as exc:
            print(f'tune: {exc}', file=sys.stderr)
            return 1
        ref, ref_name = reference_set(cfg.tsk)
        if say:
            say(f'--- {finger}: V_max {cfg.tsk.v_max_v:g} V, model {source}')
        gains = None if args.kp is None else (args.kp, args.ki)
        result = tune(model, cfg.tsk.v_max_v, ref, seed=args.seed, budget_s=args.budget_s,
                      gains=gains, trajectories=args.trajectories, progress=say)
        command = (f'tune --finger {finger} --config {args.config} --seed {args.seed} '
                   f'--budget-s {args.budget_s:g} --trajectories {args.trajectories}'
                   + (f' --model-file {args.model_file}' if args.model_file else '')
                   + (f' --kp {args.kp:g} --ki {args.ki:g}' if gains else ''))
        path = out_dir / f'{finger}.yaml'
        try:
            write_finger_fragment(path, fragment(result, finger, source, command), finger)
        except ConfigError as exc:
            print(f'tune: not written: {exc}', file=sys.stderr)
            return 1
        rows.append((finger, cfg.tsk.v_max_v, ref_name, result, path))
        if say:
            say(f'{finger}: wrote {path} after {result.elapsed_s:.1f} s, '
                f'{result.evaluations} evaluations')
    print('Eq. 11 cost in 10^-6 N^2 (tuning draw, held-out draw); settling/bound: worst over '
          'plain steps of 40-100 mN (target <= 1.3);')
    print('overshoot: worst nominal step, mN (target <= 2); Delta: worst settling on the '
          'Delta family / nominal (target <= 2).')
    print('finger    V_max set       cost     held-out  set./bnd  os mN    Delta   '
          'cost change')
    for finger, v_max, ref_name, r, _ in rows:
        change = 100.0 * (r.tuned['eq11_validation'] / r.reference['eq11_validation'] - 1.0)
        print(f'{finger:9s} {v_max:4.1f}  ' + _row(ref_name, r.reference))
        print(f'{"":9s} {"":4s}  ' + _row('tuned', r.tuned) + f'   {change:+6.1f} %  '
              f'({r.anti_windup})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
