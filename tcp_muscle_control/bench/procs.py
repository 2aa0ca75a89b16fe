"""Child processes of the benchmarks and tests: the one way to stop one. Pure: no rclpy."""

import signal
import subprocess


def stop(proc, sig=signal.SIGINT, timeout_s=15.0):
    """
    Stop ``proc`` with ``sig`` (SIGINT: a node's clean exit), killing it after ``timeout_s``.

    :return: its exit status.
    """
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode
