"""
Small helpers shared by the nodes: QoS, quiet QoS events, the sim bus default, main().

* Parameters: :mod:`tcp_muscle_control.nodes.parameters` (one binding for every node).
* :class:`QuietEvents` makes a node's publishers and subscriptions skip rclpy's default QoS
  event handlers (see there for why).
* :func:`run` is Jazzy's ``main()`` body, with the signal handling of :class:`StopSignals`:
  SIGINT and SIGTERM end the spin loop, and the ``finally`` branch runs ``destroy_node()``,
  where a hardware node makes its hardware safe.
* :class:`StopSignals` and :func:`spin_until_stopped`: SIGINT and SIGTERM only set a flag
  that a loop of bounded ``spin_once`` waits looks at; the context is shut down afterwards,
  by the program. rclpy's own handlers shut the context down from the signal, concurrently
  with the program: a node being built or a last publish then fails (exit 1), and once in
  the stress loop the hand did not exit at all (doc/safety.md).
"""

import faulthandler
import functools
import os
import signal
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from tcp_muscle_control import contract
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.hand_names import default_sim_bus
from tcp_muscle_control.nodes import dds_profile
from tcp_muscle_control.params.spec import ParameterError

_INT_MAX = 2 ** 63 - 1
_FLOAT_MAX = sys.float_info.max


def sim_bus_default(node):
    """
    Return ``{'sim_bus': name}``: the sim bus of the hand whose namespace the node is in.

    An empty ``sim_bus`` parameter means this default too (see :func:`resolve_sim_bus`).
    """
    return {'sim_bus': default_sim_bus(node.get_namespace())}


def resolve_sim_bus(node, values):
    """Replace an empty ``sim_bus`` value by the namespace's default bus, in place."""
    if not values.get('sim_bus'):
        values['sim_bus'] = default_sim_bus(node.get_namespace())
    return values


class QuietEvents:
    """
    Mixin (before ``Node`` in the bases): no default QoS event handlers on pubs and subs.

    rclpy gives every publisher and subscription a QoS event handler by default (it logs an
    incompatible-QoS warning), and the single-threaded executor adds each one to its wait set
    on every wait: in the composed hand about a hundred handlers, the largest share of the
    executor's per-wake-up bookkeeping after the services. The warning is still logged on the
    other side of a mismatch (any node with the defaults, e.g. ``ros2 topic echo``), so little
    is lost. An explicit ``event_callbacks=`` is kept.
    """

    def create_publisher(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks',
                          PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks',
                          SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(*args, **kwargs)


#: Longest wait of one ``spin_once`` in :func:`spin_until_stopped`, s. A signal wakes the
#: wait at once (:class:`StopSignals`), and so does a context shut down elsewhere (the
#: executor's shutdown hook); the bound is only a safety net, long so that an idle process
#: does not rebuild its wait set ten times a second.
SPIN_ONCE_S = 1.0


#: A process still alive this long after its first SIGINT or SIGTERM prints the stack of
#: every thread to stderr and exits with 1, s (a hung start-up or teardown; launch would
#: escalate to SIGKILL only after 15 s). The muscle driver zeroes its outputs long before.
EXIT_DEADLINE_S = 8.0


class StopSignals:
    """
    SIGINT and SIGTERM set :attr:`received` (the signal number) instead of raising.

    Python runs the handler in the main thread between two bytecodes, so it never interrupts
    a callback or a hardware write. A main thread blocked in the executor's wait runs no
    bytecode, so the signal also reaches a small relay thread through
    ``signal.set_wakeup_fd`` (written by the C-level handler at once): it sets
    :attr:`received` and calls every function given to :meth:`wake_on_signal`, which
    :func:`spin_until_stopped` uses to end its wait. Use with
    ``rclpy.init(signal_handler_options=SignalHandlerOptions.NO)``. The first signal also
    arms :data:`EXIT_DEADLINE_S` (``faulthandler``, whose own thread works while the main
    thread is blocked in C).
    """

    def __init__(self, deadline_s=EXIT_DEADLINE_S):
        self.received = None
        self.deadline_s = deadline_s
        self._armed = False
        self._wakers = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        if threading.current_thread() is threading.main_thread():
            read_fd, write_fd = os.pipe()
            os.set_blocking(write_fd, False)
            signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
            threading.Thread(target=self._relay, args=(read_fd,), name='stop_signals',
                             daemon=True).start()

    def _on_signal(self, signum, frame):
        if not self._armed and self.deadline_s is not None:
            self._armed = True
            faulthandler.dump_traceback_later(self.deadline_s, exit=True)
        self.received = signum

    def _relay(self, read_fd):
        while True:
            try:
                data = os.read(read_fd, 16)
            except OSError:
                return
            if not data:
                return
            for signum in data:
                if signum in (signal.SIGINT, signal.SIGTERM) and self.received is None:
                    self.received = signum
            self._wake_all()

    def wake_on_signal(self, wake):
        """Call ``wake()`` from the relay thread when a signal arrives."""
        self._wakers.append(wake)

    def forget(self, wake):
        """Stop calling ``wake``."""
        if wake in self._wakers:
            self._wakers.remove(wake)

    def request(self):
        """Stop as SIGTERM would, from any thread (a driver that lost its guardian)."""
        self._on_signal(signal.SIGTERM, None)
        self._wake_all()

    def _wake_all(self):
        for wake in list(self._wakers):
            try:
                wake()
            except Exception:  # a waker of a torn-down executor: nothing left to wake
                pass

    @staticmethod
    def ignore():
        """Ignore SIGINT and SIGTERM from now on (while the outputs are being zeroed)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


#: The wait bound for an executor that cannot wait on a guard condition (rclpy's
#: EventsExecutor): a signal ends its loop within this time.
POLL_SPIN_ONCE_S = 0.1


def spin_until_stopped(executor, stop, context=None, bound_s=SPIN_ONCE_S):
    """
    Spin ``executor`` until ``stop`` has a signal or the context ends.

    A signal ends the current wait at once: a guard condition on the executor's first node
    is triggered from :class:`StopSignals`'s relay thread. An executor that supports no
    guard conditions (the EventsExecutor) waits at most :data:`POLL_SPIN_ONCE_S` at a time.

    :param bound_s: the longest wait of one ``spin_once`` otherwise, s.
    """
    nodes = executor.get_nodes() if isinstance(executor, Executor) else []
    guard = nodes[0].create_guard_condition(lambda: None) if nodes else None
    timeout_s = bound_s if guard is not None else POLL_SPIN_ONCE_S
    if guard is not None:
        stop.wake_on_signal(guard.trigger)
    try:
        while stop.received is None and rclpy.ok(context=context):
            executor.spin_once(timeout_sec=timeout_s)
    finally:
        if guard is not None:
            # The guard goes with its node.
            stop.forget(guard.trigger)


def run(make_node, args=None, executor=None, on_stop=None):
    """
    Run a node in Jazzy's ``main()`` form; return the process exit code.

    :param make_node: callable returning the node (its class, usually).
    :param args: command-line arguments for ``rclpy.init``.
    :param executor: optional callable returning the executor to spin with.
    :param on_stop: optional callable taking the node, run once the spin loop has ended and
        while the context is still valid (a controller's last 0 V**2 command goes out there).
    :return: 0 on a normal or signalled exit, 1 when its hardware (SPI or I2C device, sim bus)
        cannot be opened or a muscle driver lost its output guardian, 2 when the node refused
        its parameters or its output guardian could not be armed.
    """
    chip = getattr(getattr(make_node, 'CHIP', None), 'guardian', None)
    if chip is not None:
        # A muscle driver: its output guardian's Python start overlaps this one's.
        from tcp_muscle_control.backends.guardian import prestart
        prestart(chip)
    dds_profile.prepare()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignals()
    node = None
    spinner = None
    code = 0
    try:
        node = make_node()
        if hasattr(node, 'stop_request'):
            node.stop_request = stop.request
        spinner = executor() if executor is not None else SingleThreadedExecutor()
        spinner.add_node(node)
        spin_until_stopped(spinner, stop)
    except ParameterError as exc:
        rclpy.logging.get_logger(getattr(make_node, '__name__', 'node')).fatal(
            f'refusing to start: {exc}')
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        refused = _refused_start(exc)
        if refused is not None:
            code, text = refused
            rclpy.logging.get_logger(getattr(make_node, '__name__', 'node')).fatal(text)
        # A callback that was running when a signal shut the context down fails on its next
        # publish, and a signal between two waits makes rclpy raise RCLError (no valid
        # context for the wait set): that is the shutdown arriving, not a fault of the node.
        elif rclpy.ok():
            raise
    finally:
        StopSignals.ignore()
        if node is not None and on_stop is not None and rclpy.ok():
            on_stop(node)
        if spinner is not None:
            spinner.shutdown(timeout_sec=5.0)
        if node is not None:
            node.destroy_node()
        del spinner
        rclpy.try_shutdown()
    return getattr(node, 'exit_code', 0) or code


def _refused_start(exc):
    """
    Return ``(exit code, message)`` when ``exc`` refuses a node's start, else None.

    2: its output guardian could not be armed; 1: its hardware (SPI or I2C device, sim bus)
    cannot be opened. The modules that define these errors are imported here, on a failure
    only: a controller's process never loads the drivers' backends.
    """
    from tcp_muscle_control.backends.guardian import GuardianError
    from tcp_muscle_control.backends.pwm import I2cError
    from tcp_muscle_control.hw.spi import SpiError
    from tcp_muscle_control.sim.sim_bus import SimBusError
    if isinstance(exc, GuardianError):
        return 2, f'refusing to start without an output guardian: {exc}'
    if isinstance(exc, (SpiError, I2cError, SimBusError)):
        return 1, f'cannot open the hardware: {exc}'
    return None


def locked(method):
    """Run a callback under the node's ``_lock`` (direct calls come from other threads)."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with self._lock:
            return method(self, *args, **kwargs)
    return wrapper


# The hand's QoS profiles as rclpy objects, from the contract (samples use rclpy's
# qos_profile_sensor_data). Readers of command inputs: contract_ros.CommandInput.
LATCHED_QOS = profile(contract.LATCHED)
COMMAND_QOS = profile(contract.COMMAND)
STATUS_QOS = profile(contract.STATUS)
STATUS_SUB_QOS = profile(contract.STATUS_READER)


def publish_statuses(node, publisher, statuses):
    """Publish ``statuses`` as one ``DiagnosticArray`` stamped with ``node``'s clock."""
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(msg)
