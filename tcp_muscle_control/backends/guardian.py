"""
The output guardian: a tiny child process that zeroes the muscle outputs when its driver dies.

A muscle driver (``dac_driver``, ``pwm_driver``, the composed ``hand``) starts one guardian
when it opens its chip, and runs only while the guardian is armed. The guardian

* opens the same chip itself, from the driver's own parameter values and with the driver's
  own code (:mod:`~tcp_muscle_control.backends.dac`, :mod:`~tcp_muscle_control.backends.pwm`:
  the spidev device and its GPIO lines, the I2C bus, or the sim bus with an emulator), so the
  zeroing code is imported before it is needed, and writes the safe state once to prove it
  can (code 0 to all eight TLV5628 channels, ALL_LED_OFF on the PCA9685);
* then blocks in ``poll()`` on two things: a pidfd of the driver (readable when the driver
  process has exited, whatever killed it, SIGKILL included) and its end of a socket pair
  with the driver (end of file when the driver is gone);
* when the driver dies, writes the safe state at once and exits. When the driver exits
  cleanly it sends ``Q`` first (it zeroed the chip itself) and the guardian exits without
  writing; ``Z`` asks it to zero on the way out (the driver's own last write failed).

It never drives anything but the safe state. It starts in a session of its own (``setsid``,
done by :class:`Guardian` before the interpreter runs, and checked by the guardian before it
arms), so a signal to its driver's process group (``kill -9 -PGID``, a script's cleanup of
its job, a terminal's Ctrl-C, quit key or Ctrl-Z, the hang-up of the terminal) does not
reach it, and it has no controlling terminal to be stopped by. It ignores the terminal
signals and SIGTERM, SIGABRT, SIGUSR1 and SIGUSR2 besides (:data:`IGNORED_SIGNALS`), so a
signal to the whole cgroup (``systemctl kill``), or one sent to it by pid, leaves it to see
its driver out. It still ends with its driver: at the driver's death, once the safe state is
written, or at its clean exit, and never stays behind otherwise. Under systemd it stays in
the unit's cgroup, so a stop of the unit that ends in SIGKILL takes both, and the unit's
``ExecStopPost`` (``zero_outputs``) zeroes after them. A guardian that cannot leave its
driver's session refuses to arm, and the driver refuses to start. It depends on no launch
file, unit or ``ros2 run``, and imports no ROS.

``PR_SET_PDEATHSIG`` is not used: it fires when the *thread* that started the child ends,
not the process (prctl(2)), and a driver may be built from any thread. The pidfd is tied to
the process; the socket pair covers a kernel without ``pidfd_open``.

The driver's side is :class:`Guardian`: :meth:`Guardian.start` spawns it (``python -S -m
tcp_muscle_control.backends.guardian``, with the driver's ``sys.path``, so no site hooks run),
:meth:`Guardian.wait_ready` waits for the armed report or raises :class:`GuardianError` with
the guardian's own message (the driver then refuses to start, exit status 2),
:meth:`Guardian.watch` calls back when the guardian dies while the driver runs (the driver
then zeroes, reports ERROR on ``/diagnostics`` and exits), :meth:`Guardian.release` is the
clean exit.

Once armed, the guardian asks for ``SCHED_FIFO`` priority :data:`RT_PRIORITY` (it sleeps all
its life, so this costs nothing): on a loaded board it then runs at its driver's death
before the normal-priority processes. Without ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``
(systemd's ``LimitRTPRIO=``) it stays at normal priority; the driver logs which.

Nothing here imports rclpy.
"""

import argparse
import json
import os
from pathlib import Path
import select
import signal
import socket
import subprocess
import sys
import threading
import time

#: How long a driver waits for its guardian to report armed, s (a cold Python start on a
#: loaded board).
READY_TIMEOUT_S = 10.0
#: The directory the package is imported from (its parent: a source tree or site-packages).
PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])
#: How often the guardian retries a failed zeroing write before giving up.
ZERO_ATTEMPTS = 3
#: SCHED_FIFO priority the guardian asks for (it sleeps in poll() all its life, so this costs
#: nothing, and at its driver's death it runs before the busy normal-priority processes).
RT_PRIORITY = 10

#: Signals the guardian ignores: those a terminal sends (SIGINT Ctrl-C, SIGQUIT Ctrl-\,
#: SIGTSTP Ctrl-Z, SIGHUP at hang-up, SIGTTIN and SIGTTOU to a background job), SIGTERM (a
#: stop sent to every process of a unit), and SIGABRT, SIGUSR1 and SIGUSR2 (``systemctl
#: kill`` sends its signal to every process of the unit too). Its driver's death or exit ends
#: it instead; SIGKILL still does.
IGNORED_SIGNALS = (signal.SIGINT, signal.SIGQUIT, signal.SIGTSTP, signal.SIGHUP,
                   signal.SIGTTIN, signal.SIGTTOU, signal.SIGTERM, signal.SIGABRT,
                   signal.SIGUSR1, signal.SIGUSR2)

_READY, _ERROR, _QUIT, _ZERO, _VALUES = b'R', b'E', b'Q', b'Z', b'V'


class GuardianError(RuntimeError):
    """The guardian could not be started or armed; the message says why."""


# -- the chips ---------------------------------------------------------------------------


def _open_tlv5628(values):
    """Return ``(zero, close, label)`` for the TLV5628 the DAC driver's ``values`` describe."""
    from tcp_muscle_control.backends.dac import open_backend
    from tcp_muscle_control.params.dac import build_config
    rng = build_config(values).rng
    # The driver's own opening code: the same device, lines and (sim) emulator.
    device, _emulator, bus = open_backend(values, stamps=False)

    def close():
        device.close()
        if bus is not None:
            bus.close()

    where = (f'sim bus {values["sim_bus"]}' if values['backend'] == 'sim'
             else f'/dev/spidev{values["spi_bus"]}.{values["spi_device"]}')
    return (lambda: device.zero_all(rng)), close, f'TLV5628 on {where}'


def _open_pca9685(values):
    """Return ``(zero, close, label)`` for the PCA9685 the PWM driver's ``values`` describe."""
    from tcp_muscle_control.backends.pwm import open_pwm_backend
    from tcp_muscle_control.hw.pca9685 import Pca9685
    from tcp_muscle_control.sim.pca9685_emulator import Pca9685Emulator
    address = values['i2c_address']
    device, _emulator, bus = open_pwm_backend(values)
    if bus is None:
        return (device.all_off, device.close,
                f'PCA9685 at 0x{address:02X} on /dev/i2c-{values["i2c_bus"]}')

    def zero():
        # The emulated chip's registers live in the driver's process, its outputs on the
        # bus: a fresh emulator takes them from there, as the chip would hold them.
        Pca9685(Pca9685Emulator(bus, address), address).all_off()

    return zero, bus.close, f'PCA9685 on sim bus {values["sim_bus"]}'


#: Chip kind -> opener ``open(values) -> (zero, close, label)``, from the driver's values.
CHIPS = {'tlv5628': _open_tlv5628, 'pca9685': _open_pca9685}


def _preload(chip):
    """Import what the chip's opener and zeroing need, before the values arrive."""
    if chip == 'tlv5628':
        import tcp_muscle_control.backends.dac  # noqa: F401
        import tcp_muscle_control.params.dac  # noqa: F401
    else:
        import tcp_muscle_control.backends.pwm  # noqa: F401
        import tcp_muscle_control.sim.pca9685_emulator  # noqa: F401


# -- the driver's side -------------------------------------------------------------------


class Guardian:
    """
    The driver's handle on its guardian process.

    The process starts at once and imports its chip's code; :meth:`arm` hands it the
    driver's parameter values, and it then opens and zeroes the chip. A driver process starts
    one early (:func:`prestart`, before ``rclpy.init``), so the guardian's own Python start
    overlaps the driver's.

    :param chip: ``tlv5628`` or ``pca9685``.
    :param values: the driver's parameter values (``{name: value}``, JSON-able), or None to
        :meth:`arm` later: the guardian opens the chip they describe with the driver's own
        code.
    :param python: the interpreter to run it with (default: the driver's).
    """

    def __init__(self, chip, values=None, python=None):
        if chip not in CHIPS:
            raise GuardianError(f'no guardian for chip {chip!r}')
        self.chip = chip
        self.label = chip
        self.released = False
        self.ready = False
        #: The values it was armed with (None: not yet).
        self.values = None
        self._watcher = None
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock = ours
        env = dict(os.environ)
        # -S: no site hooks at start (a tenth of a second on a busy board); the driver's
        # own path finds the optional hardware modules, and the package's own root goes
        # first: an editable install is found by a site hook alone, so without it a driver
        # started outside the source tree had a guardian that could not import the package.
        env['PYTHONPATH'] = os.pathsep.join(
            dict.fromkeys([PACKAGE_ROOT] + [p for p in sys.path if p]))
        argv = [python or sys.executable, '-S', '-m', __name__, '--parent', str(os.getpid()),
                '--fd', str(theirs.fileno()), '--chip', chip]
        try:
            # A session of its own from the start: no signal to the driver's process group
            # or terminal reaches it (the guardian checks it before it arms).
            self.process = subprocess.Popen(argv, pass_fds=[theirs.fileno()], env=env,
                                            stdin=subprocess.DEVNULL, close_fds=True,
                                            start_new_session=True)
        except OSError as exc:
            ours.close()
            raise GuardianError(f'cannot start the output guardian ({argv[0]}): '
                                f'{exc}') from None
        finally:
            theirs.close()
        if values is not None:
            self.arm(values)

    def arm(self, values):
        """Hand the guardian the driver's parameter values: it opens and zeroes the chip."""
        self.values = dict(values)
        try:
            self._sock.sendall(_VALUES + json.dumps(values, sort_keys=True).encode() + b'\n')
        except OSError as exc:
            raise GuardianError(f'the output guardian is gone before it was armed: '
                                f'{exc}') from None

    @property
    def pid(self):
        """The guardian's process id."""
        return self.process.pid

    @classmethod
    def start(cls, chip, values, timeout_s=None, python=None):
        """Spawn a guardian and wait until it is armed; return it (see :meth:`wait_ready`)."""
        guardian = cls(chip, values, python)
        guardian.wait_ready(READY_TIMEOUT_S if timeout_s is None else timeout_s)
        return guardian

    def wait_ready(self, timeout_s=READY_TIMEOUT_S):
        """
        Wait until the guardian holds the chip, has zeroed it once and watches the driver.

        :raises GuardianError: with the guardian's message when it could not open or write
            the chip, exited, or did not report within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        data = b''
        while b'\n' not in data:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._sock], [], [], max(left, 0.0))
            if not ready:
                self._abandon()
                raise GuardianError(f'the output guardian did not report armed within '
                                    f'{timeout_s:g} s')
            try:
                chunk = self._sock.recv(4096)
            except ConnectionResetError:
                # It exited with the driver's values unread (a reset, not an end of file).
                chunk = b''
            if not chunk:
                code = self.process.wait()
                raise GuardianError(f'the output guardian exited (status {code}) before '
                                    'it was armed')
            data += chunk
        if not data.startswith(_READY):
            self.process.wait()
            raise GuardianError(data[1:].decode(errors='replace').strip())
        self.label = data[1:].decode(errors='replace').strip() or self.chip
        self.ready = True

    def watch(self, on_lost):
        """
        Call ``on_lost(reason)`` from a daemon thread if the guardian dies before release.

        :param on_lost: callable taking a one-line reason.
        """
        def run():
            try:
                data = self._sock.recv(64)
            except OSError:
                data = b''
            if self.released:
                return
            code = self.process.wait()
            on_lost(f'the output guardian (pid {self.pid}) exited with status {code}'
                    + (f' ({data.decode(errors="replace").strip()})' if data else '')
                    + ' while the driver ran')

        self._watcher = threading.Thread(target=run, name='guardian-watch', daemon=True)
        self._watcher.start()

    @property
    def alive(self):
        """True while the guardian process runs."""
        return self.process.poll() is None

    def release(self, zeroed=True, timeout_s=2.0):
        """
        Let the guardian go (the driver's clean exit); return its exit status or None.

        :param zeroed: True when the driver's own last write of the safe state succeeded;
            False makes the guardian write it on the way out.
        """
        if self.released:
            return self.process.returncode
        self.released = True
        try:
            self._sock.sendall(_QUIT if zeroed else _ZERO)
        except OSError:
            pass
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def _abandon(self):
        self.released = True
        self._sock.close()
        self.process.kill()
        self.process.wait()


# -- the guardian process ----------------------------------------------------------------


def _report(sock, tag, text):
    try:
        sock.sendall(tag + text.encode() + b'\n')
    except OSError:
        pass


def _zero(zero, label, parent, why, t_event):
    error = None
    for _ in range(ZERO_ATTEMPTS):
        try:
            zero()
            error = None
            break
        except OSError as exc:
            error = exc
    took_ms = (time.monotonic() - t_event) * 1e3
    if error is None:
        _say(f'{label}: driver pid {parent} {why}; safe state written {took_ms:.1f} ms later')
        return 0
    _say(f'{label}: driver pid {parent} {why}; CANNOT write the safe state: {error}')
    return 1


def _say(text):
    # After the write: a terminal that hung up (EIO) or a log pipe whose reader died with
    # the driver's group (EPIPE) must not turn a zeroed chip into a traceback.
    try:
        print(f'[output guardian] {text}', file=sys.stderr, flush=True)
    except OSError:
        pass


def _raise_priority():
    """Ask for SCHED_FIFO :data:`RT_PRIORITY`; return the scheduling obtained, as text."""
    try:
        if (os.sched_getscheduler(0) == os.SCHED_FIFO
                and os.sched_getparam(0).sched_priority >= RT_PRIORITY):
            # Inherited from a driver that runs at real-time priority itself: keep it.
            return f'SCHED_FIFO {os.sched_getparam(0).sched_priority}'
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        return f'SCHED_FIFO {RT_PRIORITY}'
    except (AttributeError, OSError):
        # No CAP_SYS_NICE and no RLIMIT_RTPRIO (systemd: LimitRTPRIO=): normal priority.
        return 'normal priority'


def _receive_values(sock):
    """Return the driver's values, or None when it went (or quit) before sending them."""
    data = b''
    while b'\n' not in data:
        try:
            chunk = sock.recv(65536)
        except OSError:
            return None
        if not chunk or (not data and not chunk.startswith(_VALUES)):
            return None
        data += chunk
    return json.loads(data[1:data.index(b'\n')])


def leave_session(parent):
    """
    Make this process a session of its own, apart from process ``parent``'s; return why not.

    :class:`Guardian` starts the guardian with ``setsid`` already done; this checks it (and
    does it when an interpreter wrapper did not keep it). A session leader is in no process
    group of its driver's and has no controlling terminal, so neither a signal to the
    driver's group nor one from the driver's terminal reaches it.

    :param parent: the driver's process id.
    :return: None when this process leads its own session, else the reason, one line.
    """
    if os.getsid(0) != os.getpid():
        try:
            os.setsid()
        except OSError as exc:
            return (f"the output guardian cannot leave its driver's process group "
                    f'(setsid: {exc.strerror}); a signal to the group would kill it too')
    try:
        shared = os.getpgid(parent) == os.getpgid(0) or os.getsid(parent) == os.getsid(0)
    except OSError:
        # The driver is gone already: nothing shares anything with it.
        shared = False
    if shared:
        return ("the output guardian is still in its driver's process group or session; "
                'a signal to the group would kill it too')
    return None


def guard(parent, sock, chip, values=None):
    """
    Be the guardian of process ``parent``: arm, then wait for its end; return the exit code.

    :param parent: the driver's process id.
    :param sock: this end of the socket pair with the driver.
    :param chip: a key of :data:`CHIPS`.
    :param values: the driver's parameter values (None: read from ``sock`` first).
    """
    for sig in IGNORED_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    problem = leave_session(parent)
    try:
        pidfd = os.pidfd_open(parent)
    except ProcessLookupError:
        pidfd = None
    except (AttributeError, OSError):
        # No pidfd (kernel < 5.3): the socket's end of file alone tells the driver's end.
        pidfd = -1
    if values is None:
        try:
            _preload(chip)
        except Exception as exc:  # noqa: B902 - reported when the driver arms it
            problem = problem or (f'the output guardian cannot import its chip code '
                                  f'({chip}): {type(exc).__name__}: {exc}')
        # Nothing was opened yet: a driver gone before arming leaves nothing to zero.
        values = _receive_values(sock)
        if values is None:
            return 0 if problem is None else 2
    if problem is not None:
        # Reported when the driver arms it: the driver then refuses to start.
        _report(sock, _ERROR, problem)
        return 2
    try:
        zero, close, label = CHIPS[chip](values)
        zero()
    except Exception as exc:  # noqa: B902 - any failure means: not armed, say why
        _report(sock, _ERROR, f'the output guardian cannot open and zero the chip '
                f'({chip}, backend {values.get("backend")}): {type(exc).__name__}: {exc}')
        return 2
    if pidfd is None or os.getppid() != parent:
        # The driver is already gone: nothing to arm, only the safe state to keep.
        return _zero(zero, label, parent, 'was gone before the guardian armed',
                     time.monotonic())
    _report(sock, _READY, f'{label}, {_raise_priority()}')
    poller = select.poll()
    poller.register(sock.fileno(), select.POLLIN | select.POLLHUP | select.POLLERR)
    if pidfd >= 0:
        poller.register(pidfd, select.POLLIN)
    try:
        while True:
            events = poller.poll()
            t_event = time.monotonic()
            # The socket first: a clean exit's Q arrives together with the pidfd's event.
            for fd, _ in sorted(events, key=lambda e: e[0] == pidfd):
                if fd == pidfd:
                    return _zero(zero, label, parent, 'died', t_event)
                try:
                    data = sock.recv(64)
                except OSError:
                    data = b''
                if not data:
                    return _zero(zero, label, parent, 'closed the guardian socket', t_event)
                if data.startswith(_QUIT):
                    return 0
                if data.startswith(_ZERO):
                    return _zero(zero, label, parent, 'exited without its last zero',
                                 t_event)
    finally:
        try:
            close()
        except OSError:
            pass


def main(argv=None):
    """Entry of the guardian process (see the module doc); not a console script."""
    parser = argparse.ArgumentParser(prog='tcp_muscle_control output guardian')
    parser.add_argument('--parent', type=int, required=True)
    parser.add_argument('--fd', type=int, required=True)
    parser.add_argument('--chip', choices=sorted(CHIPS), required=True)
    opts = parser.parse_args(argv)
    sock = socket.socket(fileno=opts.fd)
    return guard(opts.parent, sock, opts.chip)


if __name__ == '__main__':
    sys.exit(main())


#: Guardians started early in this process, waiting for their driver (see :func:`prestart`).
_SPARE = {}


#: The terminal's stop signals (Ctrl-Z, a background job's terminal read or write): a
#: muscle driver's process ignores them, since a stopped driver would hold its outputs as
#: they are, with its guards stopped too, and its guardian sees no death to zero at.
TERMINAL_STOPS = (signal.SIGTSTP, signal.SIGTTIN, signal.SIGTTOU)


def prestart(chip, values=None):
    """
    Start a guardian for a ``chip`` driver that this process is about to build.

    Called from the main thread before ``rclpy.init`` by ``run()`` and the hand, so that the
    guardian's Python start overlaps the driver's; the driver then :func:`take` s it. The
    process ignores :data:`TERMINAL_STOPS` from then on: no terminal stops a muscle driver.

    :param values: the driver's parameter values, when known already (the ``dac_driver``
        executable's first stage): the guardian is armed with them at once.
    """
    for sig in TERMINAL_STOPS:
        signal.signal(sig, signal.SIG_IGN)
    if chip in CHIPS and chip not in _SPARE:
        _SPARE[chip] = Guardian(chip)
    if values is not None and chip in _SPARE and _SPARE[chip].values is None:
        _SPARE[chip].arm(values)


def take(chip, values):
    """
    Return an armed-to-be guardian for ``chip`` (the prestarted one, else a new one).

    A prestarted guardian armed already with other values is let go (it zeroes the chip it
    holds on its way out) and a new one is started for ``values``.
    """
    guardian = _SPARE.pop(chip, None)
    if guardian is None or not guardian.alive:
        return Guardian(chip, values)
    if guardian.values is None:
        guardian.arm(values)
    elif guardian.values != dict(values):
        guardian.release(zeroed=False)
        return Guardian(chip, values)
    return guardian
