"""
Command line: identify a finger's muscle model from a bag or a CSV.

    identify RECORDING [--finger index] [--input applied|command|auto] [--orders 1-5]
             [--holdout 0.3] [--period-s T] [--output FILE] [--namespace NS]

Prints each order's fitness (MATLAB ``compare``) on the estimation and the held-out data,
the recommended order, and the YAML fragment (also written to ``--output``).

Only the finger's two topics are read from a bag, under the hand's namespace (``--namespace``,
default: detected when the bag holds one hand, e.g. ``/hand``); a robot's bag may hold any
other topics and types.

Exit codes: 0 done; 1 the data cannot give a model; 2 bad arguments (an invalid namespace,
or one the bag holds no hand in); 3 the input does not excite the muscle (e.g. constant V^2).
"""

import argparse
import sys

from tcp_muscle_control.hand_names import check_namespace, FINGERS, NamespaceError
from tcp_muscle_control.offline.identify import (IdentificationError, identify, load_data,
                                                 MAX_ORDER, model_fragment, NotExcitingError)
from tcp_muscle_control.tools import extras

EXIT_NO_MODEL = 1
EXIT_USAGE = 2
EXIT_NOT_EXCITING = 3


def parse_orders(text):
    """Parse ``'1-5'`` or ``'1,2,4'`` into a list of orders."""
    out = set()
    for part in text.split(','):
        if '-' in part:
            lo, hi = part.split('-', 1)
            out.update(range(int(lo), int(hi) + 1))
        elif part.strip():
            out.add(int(part))
    if not out or min(out) < 1 or max(out) > MAX_ORDER:
        raise argparse.ArgumentTypeError(f'orders must be within 1..{MAX_ORDER}')
    return sorted(out)


def build_parser():
    parser = argparse.ArgumentParser(
        prog='identify', description='Fit discrete state-space muscle models (orders 1-5) '
        'by the prediction error method to a rosbag2 (MCAP or sqlite3) or a CSV '
        '(columns t_s, voltage_squared, force_n).')
    parser.add_argument('recording', help='bag directory/file, or a .csv file')
    parser.add_argument('--finger', choices=FINGERS, default='index',
                        help='finger whose topics to read and whose YAML keys to write')
    parser.add_argument('--input', choices=('applied', 'command', 'auto'), default='auto',
                        help='input topic: applied_voltage_squared, voltage_squared, or '
                        'applied if recorded (default)')
    parser.add_argument('--orders', type=parse_orders, default=list(range(1, MAX_ORDER + 1)),
                        help='orders to fit, e.g. 1-5 or 1,2 (default 1-5)')
    parser.add_argument('--holdout', type=float, default=0.3,
                        help='trailing fraction held out for validation (default 0.3)')
    parser.add_argument('--tolerance-pct', type=float, default=1.0,
                        help='recommend the lowest order within this much held-out fitness '
                        'of the best (default 1.0)')
    parser.add_argument('--period-s', type=float, default=None,
                        help='sample period, s (default: from the time stamps)')
    parser.add_argument('--output', default=None, help='write the YAML fragment here')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help="the hand's namespace in the bag (default: detected when the bag "
                        'holds one hand, e.g. /hand)')
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.namespace is not None:
            check_namespace(args.namespace)
        data = load_data(args.recording, args.finger, args.input, args.period_s,
                         args.namespace)
        result = identify(data, args.orders, args.holdout, args.tolerance_pct)
    except NamespaceError as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except NotExcitingError as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_NOT_EXCITING
    except IdentificationError as exc:
        print(f'identify: {exc}', file=sys.stderr)
        return EXIT_NO_MODEL
    except ImportError as exc:
        # Reading a bag needs rosbags, one of the tools' optional packages; a CSV does not.
        missing = extras.missing_from(exc, 'identify')
        if missing is None:
            raise
        return extras.report(missing)
    print(f'{len(data)} samples at T = {data.period_s:.6g} s from {data.source}')
    print('order  fitness est. %  fitness held-out %  DC gain N/V^2  poles')
    for m in result.models:
        poles = ', '.join(f'{p:.5g}' for p in m.poles)
        flag = '  <- recommended' if m is result.recommended else ''
        print(f'{m.order:5d}  {m.fitness_estimation_pct:14.3f}  '
              f'{m.fitness_validation_pct:18.3f}  {m.dc_gain:13.6g}  {poles}'
              f'{"  (" + "; ".join(m.notes) + ")" if m.notes else ""}{flag}')
    text = model_fragment(result, args.finger)
    if args.output:
        with open(args.output, 'w', encoding='utf-8') as stream:
            stream.write(text)
        print(f'wrote {args.output}')
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
