"""The diagnostics thread's scheduler (nodes/control_loop.Periodic), without ROS."""

import threading

import pytest

from tcp_muscle_control.nodes.control_loop import Periodic


class _Logger:
    def __init__(self):
        self.errors = []

    def error(self, text):
        self.errors.append(text)


@pytest.mark.unit
def test_runs_every_period_on_whole_periods_and_survives_a_failing_run():
    times, done = [], threading.Event()

    def run():
        times.append(len(times))
        if len(times) == 2:
            raise RuntimeError('boom')
        if len(times) == 4:
            done.set()

    logger = _Logger()
    job = Periodic('diagnostics', 0.005, run, logger=logger)
    job.start()
    try:
        assert done.wait(10.0)
    finally:
        assert job.stop()
    assert not job.alive
    assert len(times) >= 4
    # The failing run is counted and logged once; the thread went on after it.
    assert job.errors == 1
    assert job.last_error == 'run: RuntimeError: boom'
    assert logger.errors == ['diagnostics: run: RuntimeError: boom']


@pytest.mark.unit
def test_the_runs_a_stall_missed_are_not_made_up_and_the_phase_is_kept():
    now = {'t': 0.0}
    ran = []

    job = Periodic('tick', 1.0, lambda: ran.append(now['t']), clock=lambda: now['t'])

    # Drive _run by hand: each wait advances the fake clock by the delay it asks for, or a
    # stall of 3.5 s once.
    stalls = iter([0.0, 0.0, 3.5, 0.0, 0.0])

    def wait(delay):
        if len(ran) == 5:
            return True
        now['t'] += delay + next(stalls)
        return False
    job._stop.wait = wait
    job._run()
    # 1, 2, then the run due at 3 comes 3.5 s late (at 6.5): 4, 5 and 6 are skipped, and
    # the next runs at 7, on the phase.
    assert ran == [1.0, 2.0, 6.5, 7.0, 8.0]
