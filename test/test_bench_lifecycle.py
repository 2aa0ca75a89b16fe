"""bench lifecycle: the hand without its lifecycle services, and the report of a run."""

import pytest

from tcp_muscle_control.bench.lifecycle import report, VARIANTS
from tcp_muscle_control.nodes.hand import Hand, parse_args


@pytest.mark.unit
def test_the_report_gives_both_ratios():
    result = {'rounds': 2, 'window_s': 10.0, 'median_ratio': 1.2, 'mean_ratio': 1.25,
              'cpu': {'services': [0.05, 0.07], 'none': [0.05, 0.05]}}
    text = report(result)
    assert '0.0500, 0.0700 | 0.0600 | 0.0600' in text
    assert 'medians 1.200, means 1.250 (2 alternating rounds of 10 s each)' in text
    # The variant the bench starts is an option the hand takes.
    opts, _ = parse_args(list(VARIANTS['none']))
    assert opts.no_lifecycle_services


@pytest.mark.dds
def test_a_hand_without_lifecycle_services_is_the_same_tree_less_them(rclpy_context, bus):
    names = {}
    for with_services in (True, False):
        hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index',),
                    action_servers=False, lifecycle_services=with_services)
        try:
            names[with_services] = {
                node.get_fully_qualified_name(): {s.service_name for s in node.services}
                for node in hand.nodes}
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
