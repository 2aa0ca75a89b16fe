"""
An executor spun in a thread of its own until closed, as ``hand`` spins its executor.

For a benchmark's or a test's subscriptions that must keep up while the calling thread
waits on something else (a window of measurement, a bus poll). rclpy is imported when a
spinner is made, so the benchmarks' pure parts stay importable without it.
"""

import threading


class ThreadSpinner:
    """
    Spin a single-threaded executor of ``nodes`` in a daemon thread.

    :param context: the rclpy context of the nodes.
    :param nodes: the nodes to spin.
    :param period_s: the longest one spin waits for work, s (how soon :meth:`close` ends it).
    """

    def __init__(self, context, nodes, period_s=0.05):
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            self.executor.add_node(node)
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=self._period_s)

    def close(self, timeout_s=5.0):
        """Stop spinning (within ``timeout_s``) and shut the executor down."""
        self._stop.set()
        self._thread.join(timeout_s)
        self.executor.shutdown()
