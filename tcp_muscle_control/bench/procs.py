"""Child processes of the benchmarks and tests: the one way to stop one. Pure: no rclpy."""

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
