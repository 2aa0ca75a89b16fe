"""
The composed hand's control loop: sample -> control -> output in a thread of its own.

As ros2_control's controller manager runs its update loop apart from the ROS executor, the
``hand`` (``--control-loop thread``, its default) runs every periodic job of the control path
in one plain thread that sleeps until the next job is due:

* the load-cell driver's sampling rounds, every ``sample_period_s``, and the 1 ms data-ready
  re-probes of cells not ready yet (:meth:`LoadCellDriver.start_round` and
  :meth:`~LoadCellDriver.poll_round`); each sample goes on to its controller and the
  controller's command to the muscle driver by the direct path, in this thread;
* the muscle driver's watchdog and thermal-guard tick, every ``watchdog_period_s``;
* the controllers' stale-measurement watchdog;
* the in-process muscle simulator's ``true_force`` publishes (the simulator itself advances
  when it is read or written, see :meth:`MuscleSim.advance`).

The executor then wakes only for what comes from outside (setpoints, the e-stop, commands of
other publishers, services, parameters); the hand's diagnostics run in a :class:`Periodic`
thread of their own, which watches this one. Every callback
that changes what a step uses takes the same node lock the step holds, so a parameter change,
an e-stop or a setpoint is applied between two steps, never during one.

**A blocked executor** (a slow service callback) does not stop the loop: samples keep being
read, stepped and answered. **A late loop** (the thread descheduled, a long pause) is
counted: a round that begins more than half a period after it was due, or that runs past the
next round's time, is an overrun (``overruns``, ``missed_rounds``, ``late_max_ms`` on
``/diagnostics``, status ``<ns>/control_loop``); the rounds it missed are not made up, and
the next one reads the conversion the chip holds then, stamped with its own read time, so no
sample is ever published as fresher than it is.

This module never touches rclpy itself; it calls the nodes' methods.
"""

import math
import threading
import time

#: How long :meth:`ControlLoop.stop` waits for the thread, s.
JOIN_S = 2.0
#: A round that begins later than this fraction of the sample period is an overrun.
LATE_FRACTION = 0.5
#: The loop logs an exception of a job at most this often, s.
ERROR_LOG_S = 5.0


class Job:
    """
    A periodic job of the loop: ``run()`` every ``period_s()`` seconds.

    :param name: for diagnostics and logs.
    :param period_s: callable returning the current period, s (read at every run).
    :param run: the job.
    """

    def __init__(self, name, period_s, run):
        self.name = name
        self.period_s = period_s
        self.run = run
        self.due_s = None


class JobThread:
    """
    A daemon thread that runs jobs, never ended by one of them: the base of the hand's loops.

    An exception of a job is counted (``errors``, ``last_error``) and logged at most every
    :data:`ERROR_LOG_S`; the thread goes on. Subclasses give ``_run``, which ends when
    ``self._stop`` is set.

    :param name: the thread's name, and the prefix of its log lines.
    :param logger: an rclpy logger for the exceptions of a job (or None).
    :param clock: monotonic time source, s.
    """

    def __init__(self, name, logger=None, clock=time.monotonic):
        self.name = name
        self.logger = logger
        self.clock = clock
        self.errors = 0
        self.last_error = None
        self._last_log_s = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        """Start the thread (once)."""
        self._thread.start()

    def stop(self, timeout_s=JOIN_S):
        """Stop the thread and wait for it; return True when it has ended."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    @property
    def alive(self):
        """True while the thread runs."""
        return self._thread.is_alive()

    def _run(self):
        raise NotImplementedError

    def _guarded(self, name, run):
        try:
            return run()
        except Exception as exc:  # a failing job must not end the thread
            self.errors += 1
            self.last_error = f'{name}: {type(exc).__name__}: {exc}'
            now = self.clock()
            if self.logger is not None and (self._last_log_s is None
                                            or now - self._last_log_s >= ERROR_LOG_S):
                self._last_log_s = now
                self.logger.error(f'{self.name.replace("_", " ")}: {self.last_error}')
            return None


class Periodic(JobThread):
    """
    Run ``run()`` every ``period_s`` in a thread of its own (the hand's diagnostics).

    The first run is one period after :meth:`start`; due times advance by whole periods, as
    an rclpy timer's do: the runs a stall missed are not made up, and the next keeps the
    phase.
    """

    def __init__(self, name, period_s, run, logger=None, clock=time.monotonic):
        super().__init__(name, logger, clock)
        self.period_s = period_s
        self.run = run

    def _run(self):
        due = self.clock() + self.period_s
        while not self._stop.wait(max(due - self.clock(), 0.0)):
            self._guarded('run', self.run)
            due += self.period_s
            late = self.clock() - due
            if late >= 0.0:
                due += (math.floor(late / self.period_s) + 1) * self.period_s


class ControlLoop(JobThread):
    """
    Run the hand's sampling rounds and periodic jobs in one thread.

    :param load_cell: the :class:`~tcp_muscle_control.nodes.load_cell_driver.LoadCellDriver`
        whose rounds the loop runs (its own timers released).
    :param jobs: further :class:`Job` objects (watchdogs, the simulator's publishes).
    :param logger: an rclpy logger for the exceptions of a job.
    :param before_read: optional callable run before every round and re-probe (the
        in-process simulator advances its plant to the moment of the read).
    :param clock: monotonic time source, s.
    """

    def __init__(self, load_cell, jobs=(), logger=None, before_read=None,
                 clock=time.monotonic):
        self.load_cell = load_cell
        self.before_read = before_read
        self.jobs = list(jobs)
        self.rounds = 0
        self.overruns = 0
        self.missed_rounds = 0
        self.late_max_s = 0.0
        self.last_late_s = 0.0
        self.work_max_s = 0.0
        self.last_run_s = None
        super().__init__('control_loop', logger, clock)

    # -- the loop -----------------------------------------------------------------------

    @property
    def sample_period_s(self):
        """The load-cell driver's current sampling period, s."""
        return self.load_cell.values['sample_period_s']

    def _run(self):
        now = self.clock()
        round_due = now
        retry_due = None
        for job in self.jobs:
            job.due_s = now + job.period_s()
        while not self._stop.is_set():
            due = min([round_due] + ([retry_due] if retry_due is not None else [])
                      + [job.due_s for job in self.jobs])
            delay = due - self.clock()
            if delay > 0.0 and self._stop.wait(delay):
                break
            now = self.clock()
            self.last_run_s = now
            if retry_due is not None and now >= retry_due:
                rephase = self._guarded('retry', self._poll_round)
                if rephase is None and self.load_cell.round_pending:
                    retry_due = now + self.load_cell.retry_period_s
                else:
                    retry_due = None
                    if rephase:
                        # The round began just before the chips were ready: begin the next
                        # ones just after, so they find every cell ready at the first probe.
                        round_due = now + self.sample_period_s
            if now >= round_due:
                period = self.sample_period_s
                late = now - round_due
                start = self.clock()
                pending = self._guarded('round', self._start_round)
                end = self.clock()
                self.work_max_s = max(self.work_max_s, end - start)
                self.rounds += 1
                retry_due = start + self.load_cell.retry_period_s if pending else None
                round_due += period
                missed = 0
                if round_due <= end:
                    # The round ran past the next one's time (a stall): the missed rounds
                    # are not made up, the next one keeps the phase.
                    missed = int((end - round_due) / period) + 1
                    round_due += missed * period
                    late = max(late, end - start)
                self.last_late_s = late
                self.late_max_s = max(self.late_max_s, late)
                if missed or late > LATE_FRACTION * period:
                    self.overruns += 1
                    self.missed_rounds += missed
            for job in self.jobs:
                if now >= job.due_s:
                    self._guarded(job.name, job.run)
                    job.due_s = max(job.due_s + job.period_s(), now)

    def _start_round(self):
        if self.before_read is not None:
            self.before_read()
        return self.load_cell.start_round()

    def _poll_round(self):
        if self.before_read is not None:
            self.before_read()
        return self.load_cell.poll_round()

    # -- diagnostics --------------------------------------------------------------------

    def status_values(self):
        """Return the loop's ``{key: text}`` for ``/diagnostics``."""
        age = None if self.last_run_s is None else self.clock() - self.last_run_s
        return {
            'alive': str(self.alive).lower(),
            'rounds': str(self.rounds),
            'overruns': str(self.overruns),
            'missed_rounds': str(self.missed_rounds),
            'late_max_ms': f'{self.late_max_s * 1e3:.3f}',
            'last_late_ms': f'{self.last_late_s * 1e3:.3f}',
            'work_max_ms': f'{self.work_max_s * 1e3:.3f}',
            'sample_period_s': f'{self.sample_period_s:g}',
            'errors': str(self.errors),
            'last_error': self.last_error or 'none',
            'since_last_run_s': 'never' if age is None else f'{age:.3f}',
        }
