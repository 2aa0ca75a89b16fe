"""Child processes of the benchmarks and tests: the one way to stop one. Pure: no rclpy."""

import os
import signal
import subprocess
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
