"""The across-hosts benchmark's pairing of commands with DAC updates, and its report."""

import pytest

from tcp_muscle_control.bench.hosts import hosts_report, match_commands, merged

pytestmark = pytest.mark.unit

MS = 1_000_000


def test_each_command_takes_the_first_update_after_it_and_before_the_next():
    published = [0, 50 * MS, 100 * MS, 150 * MS]
    # an update before any command, one per command but the third, and a late one
    updates = [-5 * MS, 160 * MS, 2 * MS, 53 * MS]
    latencies, unanswered = match_commands(published, updates)
    assert latencies == pytest.approx([2.0, 3.0, 10.0])
    assert unanswered == 1


def test_rounds_merge_and_the_report_gives_the_ratio():
    rounds = [{'case': 'one host', 'commands': 2, 'unanswered': 0, 'lost_stamps': 0,
               'latencies_ms': [1.0, 3.0]},
              {'case': 'one host', 'commands': 2, 'unanswered': 1, 'lost_stamps': 0,
               'latencies_ms': [2.0]}]
    row = merged('one host', rounds)
    assert (row['commands'], row['unanswered'], row['count']) == (4, 1, 3)
    assert row['p50_ms'] == 2.0 and row['max_ms'] == 3.0
    text = hosts_report([row, {'case': 'two hosts', 'skipped': 'needs root'}], {})
    assert 'needs root' in text and 'one host' in text
    text = hosts_report([row, dict(row, case='two hosts')], {'p50_ms': 1.0, 'p99_ms': 1.0})
    assert 'p50 1.00x' in text
    assert merged('two hosts', [{'error': 'the driver never applied a command'}])['error']
