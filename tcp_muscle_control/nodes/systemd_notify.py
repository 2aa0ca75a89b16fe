"""
systemd's service notifications for the composed ``hand``: READY, WATCHDOG, STOPPING.

Under a unit with ``Type=notify`` and ``WatchdogSec=``, systemd passes ``NOTIFY_SOCKET``
and ``WATCHDOG_USEC`` (and ``WATCHDOG_PID``) in the environment. :class:`ServiceNotifier`
sends through the ``sdnotify`` library (pure Python, the sd_notify protocol):

* ``READY=1`` once every node is built and added to the executor, just before it spins;
* ``WATCHDOG=1`` from a timer of the hand's executor every half ``WATCHDOG_USEC`` (systemd's
  advice), so a hung executor (a callback that never returns, a deadlock) stops the
  notifications and systemd kills the hand; ``ExecStopPost`` then zeroes the outputs;
* ``STOPPING=1`` when a signal ends the executor.

Without ``NOTIFY_SOCKET`` (a hand started by hand, by launch or by the tests) every call is
a no-op and no timer is created. A ``WATCHDOG_PID`` that is not this process (the variables
leaked to a child of the real service) disables the watchdog, as ``sd_watchdog_enabled(3)``
does.
"""

import os

#: Notify this fraction of ``WATCHDOG_USEC`` (systemd's sd_watchdog_enabled(3) advice).
WATCHDOG_FRACTION = 0.5


def watchdog_period_s(env=None, pid=None):
    """
    Return how often to send ``WATCHDOG=1``, s, or None when systemd's watchdog is off.

    :param env: the environment (default ``os.environ``).
    :param pid: this process's id (default ``os.getpid()``).
    """
    env = os.environ if env is None else env
    usec = env.get('WATCHDOG_USEC', '')
    try:
        usec = int(usec)
    except ValueError:
        return None
    if usec <= 0:
        return None
    owner = env.get('WATCHDOG_PID', '')
    if owner:
        try:
            if int(owner) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return usec * 1e-6 * WATCHDOG_FRACTION


class ServiceNotifier:
    """
    The hand's side of the sd_notify protocol; a no-op without ``NOTIFY_SOCKET``.

    :param env: the environment (default ``os.environ``).
    """

    def __init__(self, env=None):
        env = os.environ if env is None else env
        self.enabled = bool(env.get('NOTIFY_SOCKET'))
        self.period_s = watchdog_period_s(env) if self.enabled else None
        self.sent = 0
        self._notifier = None
        if self.enabled:
            # Imported only under systemd: the package is a run-time need of the service.
            import sdnotify
            self._notifier = sdnotify.SystemdNotifier()

    def _send(self, state):
        if self._notifier is not None:
            self._notifier.notify(state)
            self.sent += 1

    def ready(self, status=''):
        """Tell systemd the hand is up (``READY=1``), with an optional status line."""
        self._send('READY=1' + (f'\nSTATUS={status}' if status else ''))

    def watchdog(self):
        """Keep systemd's watchdog from firing (``WATCHDOG=1``)."""
        self._send('WATCHDOG=1')

    def stopping(self, status=''):
        """Tell systemd the hand is shutting down (``STOPPING=1``)."""
        self._send('STOPPING=1' + (f'\nSTATUS={status}' if status else ''))
