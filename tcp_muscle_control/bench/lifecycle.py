"""
What the lifecycle services cost the idle composed hand: CPU with them and without.

    python -m tcp_muscle_control.bench.lifecycle [--rounds 6] [--window-s 10]

The ``hand`` executable at its defaults (sim backend, a sim bus of its own, the action
servers) is run alternately as it ships and with ``--no-lifecycle-services`` (the same nodes
without their ``change_state``, ``get_state``, ``get_available_states``,
``get_available_transitions``, ``get_transition_graph`` services and ``transition_event``
publishers), round by round in one run, the order reversed every other round, so the
machine's load falls on both, on a ROS_DOMAIN_ID no test run holds. Each round measures the
process's CPU over ``window_s`` once the hand is ready and the client that waited for it is
gone, summed over its threads in ns (``/proc/<pid>/task/*/schedstat``), and the executor's
thread apart (the main thread: its CPU and its blocking waits, at most one per executor
wake-up). Reported as the ratio of the
medians and of the means, never asserted (doc/performance.md, "The lifecycle services"),
with the number of entities the executor walks at every wake-up in each tree.
"""

import argparse
import os
import statistics
import sys
import uuid

from tcp_muscle_control.bench.actions import idle_rounds
from tcp_muscle_control.bench.procs import reserve_domain_id
from tcp_muscle_control.nodes.dds_profile import package_file

VARIANTS = {'services': (), 'none': ('--no-lifecycle-services',)}
#: Of a node, what a single-threaded executor enters into its wait set at every wake-up.
ENTITIES = ('subscriptions', 'timers', 'clients', 'services', 'guards', 'waitables')


def executor_entities(nodes):
    """Return how many entities of ``nodes`` an executor walks at every wake-up."""
    return sum(len(list(getattr(node, kind))) for node in nodes for kind in ENTITIES)


def wait_set_sizes(config, domain_id):
    """Build the hand in this process with and without the services; count its entities."""
    import rclpy
    from rclpy.context import Context

    from tcp_muscle_control.nodes.hand import Hand
    from tcp_muscle_control.sim.sim_bus import SimBus
    out = {}
    for kind, services in (('services', True), ('none', False)):
        context = Context()
        rclpy.init(context=context, domain_id=domain_id,
                   args=['bench_lifecycle', '--ros-args', '--params-file', str(config)])
        bus = f'bench_lc_{uuid.uuid4().hex[:8]}'
        try:
            hand = Hand('sim', bus, context=context, lifecycle_services=services)
            try:
                out[kind] = executor_entities(hand.nodes)
            finally:
                hand.shutdown()
        finally:
            rclpy.try_shutdown(context=context)
            SimBus.unlink(bus)
    return out


def _ratios(values):
    with_, without = values['services'], values['none']
    return {'median_ratio': statistics.median(with_) / statistics.median(without),
            'mean_ratio': statistics.fmean(with_) / statistics.fmean(without)}


def run(config, rounds=6, window_s=10.0, domain_id=None):
    """
    Run the alternating rounds.

    :return: ``{'cpu': {variant: [CPU s / s]}, 'median_ratio', 'mean_ratio', 'executor':
        {'cpu': {...}, 'sleeps': {...}, 'median_ratio', 'mean_ratio'}, 'entities':
        {variant: count}, 'rounds', 'window_s'}``.
    """
    lock = None
    if domain_id is None:
        # A domain no test run holds: a test's nodes on it would wake the idle hands.
        domain_id, lock = reserve_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOCALHOST_ONLY='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    try:
        measured = idle_rounds(config, env, domain_id, window_s, rounds, VARIANTS)
        entities = wait_set_sizes(config, domain_id)
    finally:
        if lock is not None:
            lock.close()
    cpu = {kind: [r['cpu'] for r in values] for kind, values in measured.items()}
    executor = {kind: [r['main_cpu'] for r in values] for kind, values in measured.items()}
    sleeps = {kind: [r['main_sleeps'] for r in values] for kind, values in measured.items()}
    return {'rounds': rounds, 'window_s': window_s, 'cpu': cpu, **_ratios(cpu),
            'executor': {'cpu': executor, 'sleeps': sleeps, **_ratios(executor)},
            'domain_id': domain_id, 'entities': entities}


def report(result):
    """Return the result as Markdown text."""
    cpu = result['cpu']
    texts = (('services', 'with the lifecycle services (as shipped)'),
             ('none', '`--no-lifecycle-services`'))
    rows = ['| hand | CPU s per s, each round | median | mean |', '| --- | --- | --- | --- |']
    for kind, text in texts:
        values = cpu[kind]
        rows.append(f'| {text} | {", ".join(f"{v:.4f}" for v in values)} | '
                    f'{statistics.median(values):.4f} | {statistics.fmean(values):.4f} |')
    rows.append(f'\nRatio with / without: medians {result["median_ratio"]:.3f}, means '
                f'{result["mean_ratio"]:.3f} ({result["rounds"]} alternating rounds of '
                f'{result["window_s"]:g} s each).')
    executor = result.get('executor')
    if executor:
        rows += ['', '| hand | executor thread: CPU ms per s, median (mean) | its blocking '
                 'waits per s, median | entities walked per wake-up |',
                 '| --- | --- | --- | --- |']
        for kind, text in texts:
            values = executor['cpu'][kind]
            rows.append(f'| {text} | {statistics.median(values) * 1e3:.2f} '
                        f'({statistics.fmean(values) * 1e3:.2f}) | '
                        f'{statistics.median(executor["sleeps"][kind]):.2f} | '
                        f'{result["entities"][kind]} |')
        rows.append(f'\nExecutor thread with / without: medians '
                    f'{executor["median_ratio"]:.3f}, means {executor["mean_ratio"]:.3f}.')
    return '\n'.join(rows) + '\n'


def main(args=None):
    """Run the bench and print its table."""
    parser = argparse.ArgumentParser(prog='bench.lifecycle',
                                     description=__doc__.split('\n')[1])
    parser.add_argument('--config', default=str(package_file('hbs2_hand.yaml')))
    parser.add_argument('--rounds', type=int, default=6)
    parser.add_argument('--window-s', type=float, default=10.0)
    opts = parser.parse_args(args)
    print(report(run(opts.config, opts.rounds, opts.window_s)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
