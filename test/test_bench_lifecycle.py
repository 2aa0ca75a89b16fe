"""bench lifecycle: the hand without its lifecycle services, and the report of a run."""

import signal
import subprocess
import sys
import time

import pytest

from conftest import wait_until
from tcp_muscle_control.bench.lifecycle import executor_entities, report, VARIANTS
from tcp_muscle_control.bench.procs import cpu_rates, stop, thread_times
from tcp_muscle_control.nodes.hand import Hand, parse_args


@pytest.mark.unit
def test_the_report_gives_both_ratios():
    result = {'rounds': 2, 'window_s': 10.0, 'median_ratio': 1.2, 'mean_ratio': 1.25,
              'cpu': {'services': [0.05, 0.07], 'none': [0.05, 0.05]},
              'executor': {'cpu': {'services': [0.002, 0.004], 'none': [0.003, 0.003]},
                           'sleeps': {'services': [0.1, 0.3], 'none': [0.2, 0.2]},
                           'median_ratio': 1.0, 'mean_ratio': 1.0},
              'entities': {'services': 180, 'none': 140}}
    text = report(result)
    assert '0.0500, 0.0700 | 0.0600 | 0.0600' in text
    assert 'medians 1.200, means 1.250 (2 alternating rounds of 10 s each)' in text
    assert '| with the lifecycle services (as shipped) | 3.00 (3.00) | 0.20 | 180 |' in text
    assert '| `--no-lifecycle-services` | 3.00 (3.00) | 0.20 | 140 |' in text


@pytest.mark.unit
def test_thread_times_in_ns_and_the_rates_between_two_reads():
    busy = subprocess.Popen([sys.executable, '-c', 'import time\nwhile True: time.sleep(0.001)'])
    try:
        before, t0 = thread_times(busy.pid), time.monotonic()
        # Wait for work done, not for a time: a hundred blocking waits of its main thread.
        assert wait_until(lambda: thread_times(busy.pid)[busy.pid][1]
                          >= before[busy.pid][1] + 100, 10.0)
        after, t1 = thread_times(busy.pid), time.monotonic()
    finally:
        stop(busy, signal.SIGKILL)
    rates = cpu_rates(before, after, busy.pid, t1 - t0)
    assert 0.0 < rates['main_cpu'] <= rates['cpu']
    assert round(rates['main_sleeps'] * (t1 - t0)) >= 100
    # Finer than /proc/<pid>/stat's ticks: the main thread's time is not a multiple of 10 ms.
    assert any(round(cpu * 1e9) % 10_000_000 for cpu, _ in after.values())
    # The variant the bench starts is an option the hand takes.
    opts, _ = parse_args(list(VARIANTS['none']))
    assert opts.no_lifecycle_services


@pytest.mark.dds
def test_a_hand_without_lifecycle_services_is_the_same_tree_less_them(rclpy_context, bus):
    names, entities = {}, {}
    for with_services in (True, False):
        hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index',),
                    action_servers=False, lifecycle_services=with_services)
        try:
            names[with_services] = {
                node.get_fully_qualified_name(): {s.service_name for s in node.services}
                for node in hand.nodes}
            entities[with_services] = executor_entities(hand.nodes)
            assert all(node.active for node in hand.nodes if hasattr(node, 'active'))
        finally:
            hand.make_safe()
            hand.shutdown()
    assert set(names[True]) == set(names[False])
    for node, services in names[True].items():
        lifecycle = {s for s in services if s.rsplit('/', 1)[1] in (
            'change_state', 'get_state', 'get_available_states', 'get_available_transitions',
            'get_transition_graph')}
        managed = node != '/hand/muscle_sim'
        assert len(lifecycle) == (5 if managed else 0), node
        assert names[False][node] == services - lifecycle
    # What the executor walks at every wake-up: the same less the services (the
    # transition_event publishers are no entity of a wait set).
    assert entities[True] - entities[False] == sum(
        len(s) for s in names[True].values()) - sum(len(s) for s in names[False].values())
