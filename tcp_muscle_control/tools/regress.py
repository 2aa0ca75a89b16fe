"""
Check the controllers against recorded runs: replay a bag's inputs and compare V**2 commands.

    regress run1                                  # offline, recording-time parameters
    regress run1 --params-file config/hbs2_hand.yaml
    regress run1 --set index:tsk.kp=400           # what would this gain change do?
    regress run1 --live                           # into running force_controller nodes
    regress robot_run --namespace /left_hand      # a robot's bag with two hands

Exits 0 when every compared command is within --tolerance, 1 when one is not (printing the
first divergence: time, expected, got, and a summary per finger), 2 for a bag, parameter
file or namespace that cannot be used. Only the hand's topics are read: a robot's bag may
hold any other topics and types. See doc/bags.md for the matching rules.
"""

import argparse
import os
from pathlib import Path
import sys
import tempfile

from tcp_muscle_control.params.yaml_text import dump, load
from tcp_muscle_control.tools.bag_cli import plain_args

# rosbags is one of the tools' optional packages: without it, say which to install.
try:
    from tcp_muscle_control.bag.regression import (DEFAULT_SLACK_S, DEFAULT_TOLERANCE_V2,
                                                   hand_in_bag, regress_bag)
    from tcp_muscle_control.bag.storage import BagError, BagReader
    from tcp_muscle_control.hand_names import (check_namespace, controller_node, FINGERS,
                                               NamespaceError)
    from tcp_muscle_control.params.files import ConfigError
    from tcp_muscle_control.params.spec import ParameterError
except ImportError as exc:
    from tcp_muscle_control.tools.extras import exit_if_missing
    exit_if_missing(exc, 'regress')


def build_parser():
    parser = argparse.ArgumentParser(prog='regress', description=__doc__.split('\n\n')[0])
    parser.add_argument('bags', nargs='+', help='bag directories (or .mcap / .db3 files)')
    parser.add_argument('--params-file', help='rcl params file to use instead of the '
                        'parameters recorded in the bag')
    parser.add_argument('--set', action='append', default=[], metavar='FINGER:NAME=VALUE',
                        help='override one controller parameter (FINGER may be "*")')
    parser.add_argument('--fingers', nargs='+', choices=FINGERS, default=None)
    parser.add_argument('--tolerance', type=float, default=DEFAULT_TOLERANCE_V2,
                        metavar='V2', help='largest accepted |difference| per command, V^2 '
                        f'(default {DEFAULT_TOLERANCE_V2:g})')
    parser.add_argument('--slack', type=float, default=DEFAULT_SLACK_S, metavar='S',
                        help='transport allowance for the watchdog and the bag end, s '
                        f'(default {DEFAULT_SLACK_S:g})')
    parser.add_argument('--ignore-parameter-events', action='store_true',
                        help='do not follow run-time parameter changes recorded in the bag')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help="the hand's namespace in the bag (default: detected when the bag "
                        'holds one hand, e.g. /hand); with --live, that of the running '
                        'controllers (default: the same as in the bag)')
    parser.add_argument('--live', action='store_true',
                        help='replay into running force_controller nodes over DDS')
    parser.add_argument('--rate', type=float, default=1.0, help='live replay speed')
    parser.add_argument('--wait', type=float, default=10.0, metavar='S',
                        help='live: wait at most S seconds for the controllers (default 10)')
    parser.add_argument('-v', '--verbose', action='store_true',
                        help='print every compared command')
    return parser


def parse_sets(items):
    """``['index:tsk.kp=400']`` -> ``{finger: {name: value}}`` (values typed as rcl types them)."""
    out = {}
    for item in items:
        target, sep, value = item.partition('=')
        finger, colon, name = target.partition(':')
        if not sep or not colon or not name:
            raise ValueError(f'--set {item!r}: expected FINGER:NAME=VALUE')
        fingers = FINGERS if finger == '*' else (finger,)
        if finger != '*' and finger not in FINGERS:
            raise ValueError(f'--set {item!r}: unknown finger {finger!r}')
        for f in fingers:
            out.setdefault(f, {})[name] = load(value)
    return out


def _deep_merge(into, values):
    for key, value in values.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _deep_merge(into[key], value)
        else:
            into[key] = value


def overlay_params(base_file, bag, sets, tmp_dir, namespace):
    """
    Write a params file: ``base_file`` (or the bag's recorded parameters) plus ``sets``.

    Each change goes into the controller's own section (``<namespace>/<f>/force_controller``,
    created last if missing, so it overrides wildcard sections), with dotted names nested
    as the loader expects.

    :return: the path, or ``base_file`` when there is nothing to add.
    """
    if not sets:
        return base_file
    if base_file is None:
        from tcp_muscle_control.bag.regression import recorded_parameters
        text = recorded_parameters(bag, namespace)
    else:
        text = Path(base_file).read_text()
    tree = load(text) or {}
    for finger, values in sets.items():
        nested = {}
        for name, value in values.items():
            where = nested
            parts = name.split('.')
            for part in parts[:-1]:
                where = where.setdefault(part, {})
            where[parts[-1]] = value
        name = controller_node(namespace, finger)
        node = tree.pop(name, {})
        _deep_merge(node.setdefault('ros__parameters', {}), nested)
        tree[name] = node
    path = Path(tmp_dir) / 'params.yaml'
    path.write_text(dump(tree))
    return str(path)


def run_live(bag, params_file, opts, bag_namespace):
    import rclpy
    from tcp_muscle_control.bag.live import regress_live
    rclpy.init()
    try:
        return regress_live(bag, params_file, opts.fingers, opts.tolerance, opts.rate,
                            timeout_s=opts.wait, namespace=opts.namespace,
                            bag_namespace=bag_namespace)
    finally:
        rclpy.try_shutdown()


def bag_namespace(bag, namespace, live):
    """
    Return the hand's namespace in ``bag``: ``namespace`` or the bag's only hand.

    Live, ``namespace`` names the running controllers; the bag may hold the hand elsewhere.
    """
    with BagReader(bag) as reader:
        try:
            return hand_in_bag(reader, namespace)[0]
        except NamespaceError:
            if not live or namespace is None:
                raise
            return hand_in_bag(reader)[0]


def main(args=None):
    opts = build_parser().parse_args(plain_args(args))
    try:
        sets = parse_sets(opts.set)
        if opts.namespace is not None:
            opts.namespace = check_namespace(opts.namespace)
    except ValueError as exc:
        print(f'regress: {exc}', file=sys.stderr)
        return 2
    failed = False
    for bag in opts.bags:
        try:
            namespace = bag_namespace(bag, opts.namespace, opts.live)
            with tempfile.TemporaryDirectory() as tmp:
                params_file = overlay_params(opts.params_file, bag, sets, tmp, namespace)
                if opts.live:
                    # Detected again (and said so) unless --namespace named the bag's hand.
                    report = run_live(bag, params_file, opts,
                                      namespace if namespace == opts.namespace else None)
                else:
                    report = regress_bag(bag, params_file, opts.fingers, opts.tolerance,
                                         opts.slack, not opts.ignore_parameter_events,
                                         opts.namespace)
        except (BagError, ConfigError, ParameterError, NamespaceError, OSError) as exc:
            print(f'regress: {exc}', file=sys.stderr)
            return 2
        if opts.verbose:
            for result in report.results:
                for p in result.pairs:
                    print(f'{result.finger} {p.time_s - report.start_s:9.3f} s {p.source:14s}'
                          f' expected {p.expected:.9g} got {p.got}')
        print(report.text())
        failed = failed or not report.ok
    return 1 if failed else 0


if __name__ == '__main__':
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    sys.exit(main(sys.argv))
