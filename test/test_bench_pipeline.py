"""
Smoke tests of the pipeline benchmark: the sim-bus probe on its own, then a short real run.

The probe tests drive a real sim bus segment by hand, with an injected clock, so the
latency matching and jitter statistics are checked against stamps the test chose. The
end-to-end test starts the real executables for a couple of seconds and checks the shape
and sanity of what the benchmark reports, never its speed.
"""

from dataclasses import asdict
import json

import pytest

from conftest import CONFIG
from tcp_muscle_control.bench.bus_probe import (BusProbe, latency_stats, match_latencies,
                                                match_tagged, period_jitter, read_stamps)
from tcp_muscle_control.bench.pipeline import (default_cases, floor_case, floor_ratios,
                                               PipelineCase, ratios)
from tcp_muscle_control.hw.hx711 import Hx711
from tcp_muscle_control.hw.tlv5628 import Tlv5628
from tcp_muscle_control.sim.hx711_emulator import Hx711Emulator
from tcp_muscle_control.sim.stamp_ring import DEPTH, StampRing
from tcp_muscle_control.sim.tlv5628_emulator import Tlv5628Emulator
from tcp_muscle_control.tools import bench


class FakeClock:
    def __init__(self):
        self.now_ns = 0

    def __call__(self):
        return self.now_ns


@pytest.fixture
def stamps(bus):
    ring = StampRing(bus.name, create=True)
    yield ring
    ring.close()
    StampRing.unlink(bus.name)


@pytest.mark.unit
def test_emulators_stamp_each_read_and_each_update_with_the_sample_it_answers(bus, stamps):
    clock = FakeClock()
    t = [50.0]
    adc = Hx711Emulator(bus, 'middle', scale_n_per_count=1e-5, rate_sps=80,
                        clock=lambda: t[0], stamps=stamps, clock_ns=clock)
    chip = Hx711(adc, rate_sps=80, clock=lambda: t[0])
    emu = Tlv5628Emulator(bus, stamps=StampRing.attach(bus.name), answers={6: 2},
                          clock_ns=clock)
    dac = Tlv5628(emu)
    expected_lat = []
    for k in range(5):
        t[0] += 1.0 / 80
        clock.now_ns = 1_000_000 * k
        assert chip.ready()
        chip.read()
        clock.now_ns += 300_000 + 1000 * k
        dac.write({6: 10 * k + 1}, 0)
        expected_lat.append(300_000 + 1000 * k)
    # An update of a channel that no finger drives carries no sample.
    dac.write({7: 3}, 0)
    conv, writes, lost = read_stamps(stamps, [2], [6, 7], 0, 10 ** 12)
    assert lost == 0
    assert [q for q, _ in conv[2]] == list(range(1, 6))
    assert [tag for _, _, tag in writes[6]] == list(range(1, 6))
    assert [tag for _, _, tag in writes[7]] == [0]
    answered, unanswered, late, every = match_tagged(conv[2], writes[6])
    assert answered == expected_lat == every
    assert unanswered == late == 0
    emu.close()


@pytest.mark.unit
def test_tagged_matching_tells_late_answers_from_lost_ones():
    conv = [(1, 0), (2, 100), (3, 200), (4, 300)]
    # Sample 2 is answered after sample 3 was read, so two updates carry the tag 3.
    writes = [(1, 10, 1), (2, 230, 3), (3, 240, 3), (4, 310, 4)]
    answered, unanswered, late, every = match_tagged(conv, writes)
    assert answered == [10, 30, 10]
    assert unanswered == 1 and late == 1
    assert every == [10, 130, 30, 10]
    # Without the second update tagged 3, sample 2 was lost, not late.
    answered, unanswered, late, _ = match_tagged(conv, [writes[0], writes[2], writes[3]])
    assert unanswered == 1 and late == 0


@pytest.mark.unit
def test_stamp_ring_reports_overwritten_entries(bus, stamps):
    for seq in range(1, DEPTH + 11):
        stamps.record(0, seq, seq * 10)
    entries, lost = stamps.read_since(0, 0)
    assert lost == 10 and len(entries) == DEPTH
    assert entries[0][0] == 11 and entries[-1][0] == DEPTH + 10
    assert StampRing.attach('no_such_bus_' + bus.name[:40]) is None


@pytest.mark.unit
def test_probe_stamps_conversions_and_writes(bus):
    clock = FakeClock()
    probe = BusProbe(bus, [1], [1], clock_ns=clock)
    period_ns, delay_ns = 12_500_000, 700_000
    expected = []
    for k in range(10):
        clock.now_ns = k * period_ns
        bus.count_conversion(1)
        probe.poll()
        clock.now_ns += delay_ns + 1000 * k
        bus.set_dac_voltage(1, 0.1 * k)
        probe.poll()
        expected.append(delay_ns + 1000 * k)
    lat, unanswered, every = match_latencies(probe.conversions[1], probe.writes[1])
    assert lat == expected == every
    assert unanswered == 0
    assert probe.skipped == 0
    stats = latency_stats(lat)
    assert stats['count'] == 10
    assert stats['p50_ms'] <= stats['p99_ms'] <= stats['max_ms'] == max(expected) / 1e6
    jit = period_jitter(probe.conversions[1], period_ns / 1e9)
    assert jit['count'] == 9
    assert jit['max_abs_dev_ms'] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.unit
def test_unanswered_and_skipped_are_counted(bus):
    clock = FakeClock()
    probe = BusProbe(bus, [0], [0], clock_ns=clock)
    for k in range(4):
        clock.now_ns = k * 1000
        bus.count_conversion(0)
        if k != 1:
            bus.set_dac_voltage(0, 1.0)
        clock.now_ns += 100
        probe.poll()
    clock.now_ns = 10_000
    bus.count_conversion(0)
    bus.count_conversion(0)
    probe.poll()
    within, unanswered, every = match_latencies(probe.conversions[0], probe.writes[0])
    assert unanswered == 1
    # The unanswered conversion at 1100 ns is counted at the next update (2100 ns).
    assert len(every) == len(within) + 1
    assert 1000 in every
    assert probe.skipped == 1


@pytest.mark.unit
def test_probe_run_is_bounded_in_time(bus):
    probe = BusProbe(bus, [0, 1], [0, 1])
    probe.run(0.05, interval_s=0.001)
    assert probe.poll_intervals_ns
    assert all(v == [] for v in probe.conversions.values())


@pytest.mark.unit
def test_cases_cover_the_matrix():
    cases = default_cases()
    names = {c.name for c in cases}
    assert len(names) == len(cases)
    assert {c.executor for c in cases if c.composition == 'hand'} == {'single', 'events',
                                                                      'multi'}
    assert {c.composition for c in cases} == {'hand', 'separate', 'floor'}
    assert {c.control_loop for c in cases if c.composition == 'hand'} == {'thread', 'executor'}
    # Every case has its floor in the run.
    assert {floor_case(asdict(c)).name for c in cases} <= names
    assert {c.simulator for c in cases} == {'inprocess', 'process'}
    assert {c.wiring for c in cases if c.composition == 'hand'} == {'direct', 'topics'}
    assert {len(c.fingers) for c in cases} == {1, 5}
    assert {c.rate_sps for c in cases} == {10, 80}


@pytest.mark.unit
def test_ratios_are_relative_to_the_single_threaded_hand():
    def row(case, p99, cpu):
        return {'case': case.name, 'fingers': list(case.fingers), 'rate_sps': case.rate_sps,
                'latency': {'count': 10, 'p50_ms': p99 / 2, 'p99_ms': p99},
                'cpu': {'total_percent': cpu}}
    base = PipelineCase('hand', ('index',), 80, 'single')
    other = PipelineCase('hand', ('index',), 80, 'events')
    out = ratios([row(base, 2.0, 10.0), row(other, 1.0, 5.0)])
    assert out == [{'case': other.name, 'reference': base.name, 'p99_ratio': 0.5,
                    'p50_ratio': 0.5, 'cpu_ratio': 0.5}]
    json.dumps(out)


@pytest.mark.system
def test_pipeline_smoke_run(domain_id, tmp_path):
    # domain_id puts this test's ROS_DOMAIN_ID in the environment the benchmark passes on.
    code = bench.main(['pipeline', '--smoke', '--duration-s', '1.5', '--warmup-s', '0.5',
                       '--out', str(tmp_path), '--config', str(CONFIG), '--no-plots'])
    assert code == 0
    data = json.loads((tmp_path / 'pipeline.json').read_text())
    assert data['machine']['nproc'] >= 1
    rows = {r['case']: r for r in data['cases']}
    assert set(rows) == {c.name for c in default_cases(smoke=True)}
    for name, row in rows.items():
        assert 'error' not in row, (name, row.get('error'))
        lat = row['latency']
        # At 80 samples/s for 1.5 s the chain answers some samples, each after its read.
        assert lat['count'] > 0
        assert 0.0 < lat['p50_ms'] <= lat['p99_ms'] <= lat['max_ms']
        assert row['latency_answered']['count'] > 0
        assert row['conversions'] >= lat['count']
        assert row['cpu']['total_percent'] > 0.0
        assert set(row['cpu']['per_process_percent']) >= {
            'hand': {'hand'}, 'floor': {'floor'}}.get(
            row['composition'], {'load_cell_driver', 'dac_driver', 'force_controller_index'})
    assert (tmp_path / 'pipeline.md').read_text().count('|') > 10
    # Every case is also a ratio to the floor of the same run.
    assert {x['case'] for x in data['floor_ratios']} == set(rows) - {
        PipelineCase('floor', ('index',), 80).name}
    assert all(x['cpu_ratio'] > 0.0 for x in data['floor_ratios'])
    # The planner case measured the delay of force_states (its value is not asserted).
    planner = next(r for r in rows.values() if r['planner'])
    assert planner['force_states']['count'] > 0
    assert planner['force_states']['p50_ms'] > 0.0
    assert planner['force_status_per_s'] > 0.0


@pytest.mark.unit
def test_floor_ratios_compare_the_control_path_without_its_simulator():
    def row(case, cpu, control, p99=1.0):
        return {'case': case.name, **asdict(case), 'fingers': list(case.fingers),
                'latency': {'count': 10, 'p99_ms': p99}, 'conversions': 100,
                'cpu': {'total_percent': cpu, 'control_percent': control}}
    five = ('thumb', 'index', 'middle', 'ring', 'little')
    floor = PipelineCase('floor', five, 80)
    apart = PipelineCase('floor', five, 80, simulator='process')
    hand = PipelineCase('hand', five, 80)
    alone = PipelineCase('hand', five, 80, simulator='process')
    out = {x['case']: x for x in floor_ratios([
        row(floor, 10.0, 10.0), row(apart, 12.0, 8.0), row(hand, 15.0, 15.0, 2.0),
        row(alone, 14.0, 12.0)])}
    assert set(out) == {hand.name, alone.name}
    assert out[hand.name]['reference'] == floor.name
    assert out[hand.name]['cpu_ratio'] == pytest.approx(1.5)
    assert out[hand.name]['p99_ratio'] == pytest.approx(2.0)
    assert out[alone.name]['reference'] == apart.name
    assert out[alone.name]['cpu_ratio'] == pytest.approx(1.5)
    assert out[alone.name]['cpu_per_sample_ratio'] == pytest.approx(1.5)


@pytest.mark.unit
def test_state_topics_summary_is_a_ratio_within_the_run():
    from tcp_muscle_control.bench.pipeline import state_topics_summary
    from tcp_muscle_control.hand_names import FINGERS
    on = PipelineCase('hand', FINGERS, 80, 'single', planner=True)
    off = PipelineCase('hand', FINGERS, 80, 'single', state_topics=False, planner=True)
    rows = [{'case': on.name, 'cpu': {'total_percent': 12.0},
             'force_states': {'count': 3, 'p50_ms': 1.0}, 'force_status_per_s': 50.0},
            {'case': off.name, 'cpu': {'total_percent': 10.0}}]
    out = state_topics_summary(rows)
    assert out['cpu_ratio'] == pytest.approx(1.2)
    assert out['reference'] == off.name
    assert state_topics_summary(rows[1:]) is None
