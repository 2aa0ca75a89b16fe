"""
The two rules of a command input (copies, reordered samples), fed the sample identities its
readers would see: the reordering they exist for, and the clocks they must never compare.
"""

import pytest

from tcp_muscle_control.control.trajectory import CLOCK_SKEW_S, start_on_this_clock
from tcp_muscle_control.input_order import (COPY, CopyFilter, drop_summary, OLDER,
                                            REORDER_WINDOW_S, SampleOrder)

pytestmark = pytest.mark.unit

S = 1_000_000_000  # ns per s
LATENCY = 200_000  # 0.2 ms


class Writer:
    """A publisher: its clock's offset from the hand's, and its sequence numbers."""

    def __init__(self, offset_s=0.0):
        self.offset_ns = int(offset_s * S)
        self.sequence = 0

    def publish(self, at_s):
        """Return (source ns, sequence, received ns) of a sample sent at hand time ``at_s``."""
        self.sequence += 1
        sent = int(at_s * S)
        return sent + self.offset_ns, self.sequence, sent + LATENCY


def test_copies_of_one_sample_through_three_readers_pass_once():
    order = SampleOrder()
    sample = Writer().publish(100.0)
    assert [order.judge(*sample, now_s=1.0) for _ in range(3)] == ['', COPY, COPY]


def test_a_sample_a_reader_delivers_after_a_later_one_of_its_writer_is_dropped():
    # The case the rule exists for: the best-effort reader lost s1 and delivers s2 first; the
    # reliable reader then delivers s1 (late) and s2 (a copy). Without the rule the hand
    # would end on s1.
    order = SampleOrder()
    planner = Writer()
    s1, s2 = planner.publish(100.00), planner.publish(100.01)
    passed = [s for s in (s2, s1, s2) if order.judge(*s, now_s=1.0) == '']
    assert passed == [s2]
    # A reliable reader that had to recover s1 by a retransmission receives it later than s2.
    order = SampleOrder()
    s3, s4 = planner.publish(101.00), planner.publish(101.02)
    late = (s3[0], s3[1], s4[2] + 50_000_000)
    assert [order.judge(*s, now_s=2.0) for s in (s4, late, s4)] == ['', OLDER, COPY]


def test_a_writer_behind_the_hand_by_30_s_is_never_ordered_against_another():
    order = SampleOrder()
    in_step, behind = Writer(), Writer(-30.0)
    for _ in range(5):
        in_step.publish(99.0)   # its sequence numbers run ahead of the other's
    assert order.judge(*in_step.publish(100.0), now_s=1.0) == ''
    assert order.judge(*behind.publish(100.1), now_s=1.1) == ''


def test_a_writer_whose_clock_is_stepped_back_is_heard_at_once():
    order = SampleOrder()
    ahead = Writer(+30.0)
    assert order.judge(*ahead.publish(100.0), now_s=1.0) == ''
    ahead.offset_ns = 0          # NTP steps its clock back 30 s
    assert order.judge(*ahead.publish(100.2), now_s=1.2) == ''


def test_samples_further_apart_than_the_window_are_not_compared():
    order = SampleOrder()
    planner = Writer()
    s1 = planner.publish(100.0)
    s2 = planner.publish(100.0 + 2 * REORDER_WINDOW_S)
    assert order.judge(*s2, now_s=1.0) == ''
    assert order.judge(*s1, now_s=1.0) == ''
    # and a later sample passed on longer ago than the window is forgotten
    s3, s4 = planner.publish(200.0), planner.publish(200.01)
    assert order.judge(*s4, now_s=10.0) == ''
    assert order.judge(*s3, now_s=10.0 + 2 * REORDER_WINDOW_S) == ''


def test_an_exempt_sample_and_a_recorder_keep_every_first_copy():
    planner = Writer()
    s1, s2 = planner.publish(100.0), planner.publish(100.01)
    order = SampleOrder()
    assert order.judge(*s2, now_s=1.0) == ''
    assert order.judge(*s1, now_s=1.0, exempt=True) == ''
    keep_all = SampleOrder(newest_only=False)
    assert [keep_all.judge(*s, now_s=1.0) for s in (s2, s1, s1)] == ['', '', COPY]


def test_without_message_info_a_copy_is_an_equal_message_from_another_reader():
    copies = CopyFilter(window_s=0.5)
    assert [copies.judge('a', r, 10.0) for r in range(3)] == ['', COPY, COPY]
    assert copies.judge('a', 0, 10.1) == '' and copies.judge('a', 1, 10.1) == COPY
    assert copies.judge('b', 1, 10.2) == ''
    assert copies.judge('a', 2, 10.7) == ''


def test_drop_summary_counts_by_reason_and_names_the_topics():
    values = drop_summary({'/hand/estop': {COPY: 2}, '/hand/index/force_setpoint':
                           {COPY: 1, OLDER: 1}, '/hand/force_setpoints': {}})
    assert values['dropped_copy'] == '3' and values['dropped_older'] == '1'
    assert values['dropped_by_topic'] == ('/hand/estop: 2 copy; '
                                          '/hand/index/force_setpoint: 1 copy, 1 older')
    assert drop_summary({})['dropped_by_topic'] == 'none'


def test_a_start_stamp_from_a_skewed_clock_is_moved_onto_this_one():
    sent_ns = 1000 * S
    # 30 s ahead: the start it stamped "now" is now here.
    start, offset = start_on_this_clock(1030.0, sent_ns + 30 * S, sent_ns + LATENCY)
    assert start == pytest.approx(1000.0, abs=1e-3) and offset == pytest.approx(-30.0, abs=1e-3)
    # In step (latency only): kept as stamped, so a replayed bag starts where it says.
    assert start_on_this_clock(1000.5, sent_ns, sent_ns + LATENCY) == (1000.5, 0.0)
    assert start_on_this_clock(1000.5, sent_ns, sent_ns + int(CLOCK_SKEW_S * S)) == \
        (1000.5, 0.0)
    assert start_on_this_clock(1000.5, 0, sent_ns) == (1000.5, 0.0)
