"""
Child processes of the benchmarks and tests: the one way to stop one, their CPU, their domain.

Pure: no rclpy.
"""

import fcntl
import os
from pathlib import Path
import random
import signal
import subprocess
import tempfile
import time


def stop(proc, sig=signal.SIGINT, timeout_s=15.0):
    """
    Stop ``proc`` with ``sig`` (SIGINT: a node's clean exit), killing it after ``timeout_s``.

    :return: its exit status.
    """
    return stop_all([proc], sig, timeout_s)[0]


def stop_all(procs, sig=signal.SIGINT, timeout_s=15.0):
    """
    Stop several processes at once: ``sig`` to each running one, then wait for each.

    Each is signalled once only (a second SIGINT can cut a node's clean exit short) and
    killed when it has not exited ``timeout_s`` after the signal.

    :return: their exit statuses, in order.
    """
    signalled = [proc for proc in procs if proc.poll() is None]
    for proc in signalled:
        proc.send_signal(sig)
    deadline = time.monotonic() + timeout_s
    for proc in signalled:
        try:
            proc.wait(max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return [proc.returncode for proc in procs]


def thread_times(pid):
    """
    Return ``{tid: (cpu_s, sleeps)}`` of every thread of process ``pid`` (Linux).

    ``cpu_s`` is the time the scheduler has run the thread, from
    ``/proc/<pid>/task/<tid>/schedstat`` in ns (``/proc/<pid>/stat`` counts 10 ms ticks, a
    few % of an idle process's CPU over a 15 s window); ``sleeps`` its voluntary context
    switches, one per blocking wait. A thread that ends between two reads takes its time
    with it: compare reads of processes that start no threads meanwhile.
    """
    out = {}
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/schedstat') as f:
                cpu_ns = int(f.read().split()[0])
            with open(f'/proc/{pid}/task/{tid}/status') as f:
                sleeps = next(int(line.split()[1]) for line in f
                              if line.startswith('voluntary_ctxt_switches'))
        except (OSError, StopIteration):  # the thread ended meanwhile
            continue
        out[int(tid)] = (cpu_ns * 1e-9, sleeps)
    return out


def cpu_rates(before, after, pid, elapsed_s):
    """
    Return what a process did per second between two :func:`thread_times` reads.

    :return: ``{'cpu'`` (CPU s per s, every thread), ``'main_cpu'`` (its main thread's, the
        one ``pid`` names), ``'main_sleeps'`` (the main thread's blocking waits per s)``}``.
    """
    cpu = sum(c - before.get(tid, (0.0, 0))[0] for tid, (c, _) in after.items())
    main0, main1 = before.get(pid, (0.0, 0)), after.get(pid, (0.0, 0))
    return {'cpu': cpu / elapsed_s, 'main_cpu': (main1[0] - main0[0]) / elapsed_s,
            'main_sleeps': (main1[1] - main0[1]) / elapsed_s}


def reserve_domain_id(ids=range(1, 102), rng=random):
    """
    Reserve a ROS_DOMAIN_ID no other test run or bench on this host holds: ``(id, lock)``.

    The reservation is an exclusive lock on a file per id in the temp directory, held until
    the lock's file object is closed, so concurrent pytest runs and benchmarks never share a
    domain (0 is the default everyone else uses; valid ids on Linux are 0-101).
    """
    ids = list(ids)
    rng.shuffle(ids)
    for value in ids:
        path = Path(tempfile.gettempdir()) / f'tcp_muscle_control-ros-domain-{value}.lock'
        lock = open(path, 'a')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return value, lock
    raise RuntimeError('every ROS_DOMAIN_ID is held by another test run')
