"""
What the lifecycle services cost the idle composed hand: CPU with them and without.

    python -m tcp_muscle_control.bench.lifecycle [--rounds 4] [--window-s 15]

The ``hand`` executable at its defaults (sim backend, a sim bus of its own, the action
servers) is run alternately as it ships and with ``--no-lifecycle-services`` (the same nodes
without their ``change_state``, ``get_state``, ``get_available_states``,
``get_available_transitions``, ``get_transition_graph`` services and ``transition_event``
publishers), round by round in one run, so the machine's load falls on both. Each round
measures the process's CPU (user + system, from /proc) over ``window_s`` once the hand is
ready and the client that waited for it is gone. Reported as the ratio of the medians and of
the means, never asserted (doc/performance.md, "The lifecycle services").
"""

import argparse
import os
import statistics
import sys

from tcp_muscle_control.bench.actions import measure_idle_cpu

VARIANTS = {'services': (), 'none': ('--no-lifecycle-services',)}


def run(config, rounds=4, window_s=15.0, domain_id=None):
    """Run the alternating rounds; return ``{'cpu': {...}, 'median_ratio', 'mean_ratio'}``."""
    domain_id = domain_id if domain_id is not None else int(os.environ.get('ROS_DOMAIN_ID',
                                                                           '42'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOCALHOST_ONLY='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    cpu = measure_idle_cpu(config, env, domain_id, window_s, rounds, VARIANTS)
    with_, without = cpu['services'], cpu['none']
    return {'rounds': rounds, 'window_s': window_s, 'cpu': cpu,
            'median_ratio': statistics.median(with_) / statistics.median(without),
            'mean_ratio': statistics.fmean(with_) / statistics.fmean(without)}


def report(result):
    """Return the result as Markdown text."""
    cpu = result['cpu']
    rows = ['| hand | CPU s per s, each round | median | mean |', '| --- | --- | --- | --- |']
    for kind, text in (('services', 'with the lifecycle services (as shipped)'),
                       ('none', '`--no-lifecycle-services`')):
        values = cpu[kind]
        rows.append(f'| {text} | {", ".join(f"{v:.4f}" for v in values)} | '
                    f'{statistics.median(values):.4f} | {statistics.fmean(values):.4f} |')
    rows.append(f'\nRatio with / without: medians {result["median_ratio"]:.3f}, means '
                f'{result["mean_ratio"]:.3f} ({result["rounds"]} alternating rounds of '
                f'{result["window_s"]:g} s each).')
    return '\n'.join(rows) + '\n'


def main(args=None):
    """Run the bench and print its table."""
    from tcp_muscle_control.nodes.dds_profile import package_file
    parser = argparse.ArgumentParser(prog='bench.lifecycle',
                                     description=__doc__.split('\n')[1])
    parser.add_argument('--config', default=str(package_file('hbs2_hand.yaml')))
    parser.add_argument('--rounds', type=int, default=4)
    parser.add_argument('--window-s', type=float, default=15.0)
    opts = parser.parse_args(args)
    print(report(run(opts.config, opts.rounds, opts.window_s)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
