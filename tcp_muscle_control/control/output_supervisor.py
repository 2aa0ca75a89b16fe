"""
The muscle drivers' logic without ROS: command checks, ceiling, thermal guard, watchdog, e-stop.

:class:`DacSupervisor` owns the five muscle channels of either driver: the TLV5628 DAC
(``dac_driver``, 8-bit codes) or the PCA9685 PWM chip (``pwm_driver``, 12-bit duty counts);
each finger's ``output`` is the chip's quantiser (``ChannelOutput`` or ``PwmOutput``), both
returning a :class:`~tcp_muscle_control.hw.quantised.Quantised`. The node feeds it V**2 commands,
timer ticks and e-stop requests with the time (injected, any monotonic clock, in seconds), and
it calls the injected ``write({channel: code})`` for every change of output; ``write`` raises
``OSError`` (``SpiError``) when the hardware fails. Every method returns the writes it made,
``[(finger, Quantised)]``, so the node can publish what was actually applied.

Order of limits for one command ``u`` (V**2):

1. rejected, never applied, when not finite or negative;
2. ignored (output stays 0) while the e-stop is latched;
3. capped at ``min(v_ceiling_v, guard allowance)`` and quantised to the code nearest in
   v**2 that does not exceed the cap (the output's ``quantise``).

Diagnostics levels (:meth:`DacSupervisor.status`): ``ERROR`` for a failed write or a command
timeout, ``WARN`` for a latched e-stop, an active derating, a clamped or a recently rejected
command, ``OK`` otherwise.
"""

import collections
import dataclasses
from dataclasses import dataclass
import math

from tcp_muscle_control.control.guard import GUARD_DERATING, GUARD_LIMITED, ThermalGuard
from tcp_muscle_control.hand_names import FINGERS

OK, WARN, ERROR = 0, 1, 2
RATE_WINDOW_S = 2.0
FAULT_HOLD_S = 5.0


@dataclass(frozen=True)
class CommandResult:
    """
    Outcome of one V**2 command.

    :param applied: the :class:`Quantised` written, or None when nothing was written.
    :param rejected: why the command was refused (None when it was valid).
    :param ignored: why a valid command was not applied (e-stop, failed write), or None.
    """

    applied: object = None
    rejected: object = None
    ignored: object = None


@dataclass(frozen=True)
class ChannelStatus:
    """One finger's diagnostics: level (OK/WARN/ERROR), message, key/value pairs."""

    finger: str
    channel: int
    level: int
    message: str
    values: dict


class _Channel:
    def __init__(self, finger, dac, now_s):
        self.finger = finger
        self.dac = dac
        self.guard = ThermalGuard(dac.guard, now_s)
        self.applied = dac.output.quantise(0.0, 0.0)
        self.requested_v2 = None
        self.last_command_s = None
        self.timed_out = False
        self.clamped = False
        self.times = collections.deque()
        self.commands = 0
        self.rejected = 0
        self.last_fault = ''
        self.last_fault_s = None
        self.last_reject_s = None
        self.write_error = None

    def fault(self, text, now_s):
        self.last_fault = text
        self.last_fault_s = now_s


class DacSupervisor:
    """
    The five muscle channels of one chip.

    :param config: a :class:`~tcp_muscle_control.params.dac.DacConfig` (or any config
        with ``values`` and ``fingers`` of :class:`~tcp_muscle_control.params.dac.
        FingerDac`, as :class:`~tcp_muscle_control.params.pwm.PwmConfig`).
    :param write: ``write({channel: code})``; raises ``OSError`` on a hardware failure.
    :param now_s: the current time, s (the outputs are assumed already at code 0).
    :param zero: ``zero()`` sets every output of the chip to 0 at once (raises ``OSError``);
        default: ``write`` code 0 to all ``config.channel_count`` channels of the chip.
    """

    def __init__(self, config, write, now_s, zero=None):
        self.config = config
        self._write = write
        self._zero = zero or (lambda: write({c: 0 for c in range(config.channel_count)}))
        self.channels = {f: _Channel(f, config.fingers[f], now_s) for f in FINGERS}
        self.estop = False
        self.estop_source = ''
        self.estop_since_s = None
        self.writes = 0
        self.write_failures = 0

    # -- configuration ------------------------------------------------------------------

    def reconfigure(self, config, now_s):
        """
        Take a new configuration (the channel map is wiring and does not change).

        Outputs above the new limits are lowered at once.

        :return: the writes made.
        """
        self.config = config
        for finger, ch in self.channels.items():
            ch.guard.advance(now_s)
            ch.dac = config.fingers[finger]
            ch.guard.reconfigure(ch.dac.guard)
        return self._enforce_limits(now_s)

    # -- writes -------------------------------------------------------------------------

    def _try_write(self, codes, channels, now_s):
        try:
            if codes is None:
                self._zero()
            else:
                self._write(codes)
        except OSError as exc:
            self.write_failures += 1
            for ch in channels:
                ch.write_error = str(exc)
                ch.fault(f'write failed: {exc}', now_s)
            return False
        self.writes += 1
        for ch in channels:
            ch.write_error = None
        return True

    def _apply(self, ch, q, now_s):
        """Write ``q`` to one channel; return it, or None when the write failed."""
        if not self._try_write({ch.dac.channel: q.code}, [ch], now_s):
            return None
        ch.guard.set_applied(q.voltage_squared, now_s)
        ch.applied = q
        return q

    def allowed_v(self, finger):
        """Return the voltage ``finger`` may have now: ceiling and guard, V."""
        ch = self.channels[finger]
        return min(ch.dac.ceiling_v, ch.guard.allowed_v())

    # -- inputs -------------------------------------------------------------------------

    def command(self, finger, voltage_squared, now_s):
        """
        Handle one V**2 command for ``finger``.

        :return: a :class:`CommandResult`.
        """
        ch = self.channels[finger]
        try:
            u = float(voltage_squared)
        except (TypeError, ValueError):
            u = math.nan
        if not math.isfinite(u) or u < 0.0:
            ch.rejected += 1
            ch.last_reject_s = now_s
            reason = f'rejected V**2 command {voltage_squared!r}: must be finite and >= 0'
            ch.fault(reason, now_s)
            return CommandResult(rejected=reason)
        ch.commands += 1
        ch.times.append(now_s)
        ch.last_command_s = now_s
        ch.timed_out = False
        if self.estop:
            ch.requested_v2 = 0.0
            return CommandResult(ignored='e-stop latched')
        ch.requested_v2 = u
        ch.guard.advance(now_s)
        q = ch.dac.output.quantise(u, self.allowed_v(finger))
        ch.clamped = q.clamped
        applied = self._apply(ch, q, now_s)
        if applied is None:
            return CommandResult(ignored=ch.write_error)
        return CommandResult(applied=applied)

    def tick(self, now_s):
        """
        Run the watchdog and the thermal guard.

        A channel whose commands stopped for longer than ``command_timeout_s`` is set to 0;
        a held output above the guard's allowance is lowered.

        :return: the writes made.
        """
        timeout = self.config.values['command_timeout_s']
        writes = []
        for finger, ch in self.channels.items():
            if (ch.last_command_s is not None and not ch.timed_out
                    and now_s - ch.last_command_s > timeout):
                ch.timed_out = True
                ch.requested_v2 = 0.0
                ch.fault(f'command timeout: no V**2 command for {timeout:g} s, set to 0 V',
                         now_s)
                if ch.applied.code != 0 or ch.write_error:
                    q = self._apply(ch, _zero_of(ch), now_s)
                    if q is not None:
                        writes.append((finger, q))
        return writes + self._enforce_limits(now_s)

    def _enforce_limits(self, now_s):
        writes = []
        for finger, ch in self.channels.items():
            ch.guard.advance(now_s)
            allowed = self.allowed_v(finger)
            if ch.applied.volts <= allowed + 1e-12 or self.estop:
                continue
            q = ch.dac.output.quantise(min(ch.requested_v2 or 0.0, ch.applied.voltage_squared),
                                       allowed)
            q = dataclasses.replace(q, clamped=True)
            ch.clamped = True
            if self._apply(ch, q, now_s) is not None:
                writes.append((finger, q))
        return writes

    def set_estop(self, latched, now_s, source=''):
        """
        Latch (true) or release (false) the e-stop.

        Latching writes code 0 to every output at once; releasing leaves them at 0
        until the next command.

        :return: the writes made.
        """
        latched = bool(latched)
        if latched == self.estop:
            if latched:
                # Repeated e-stop: zero again, in case a write was lost.
                return self.zero_all(now_s, 'e-stop')
            return []
        self.estop = latched
        self.estop_source = source
        self.estop_since_s = now_s
        if latched:
            for ch in self.channels.values():
                ch.requested_v2 = 0.0
            return self.zero_all(now_s, 'e-stop')
        return []

    def zero_all(self, now_s, reason=''):
        """
        Write code 0 to every output of the chip (every finger and the unused ones).

        :return: the writes made to the fingers' channels.
        """
        chans = list(self.channels.values())
        if not self._try_write(None, chans, now_s):
            return []
        out = []
        for finger, ch in self.channels.items():
            q = _zero_of(ch)
            ch.guard.set_applied(q.voltage_squared, now_s)
            ch.applied = q
            ch.clamped = False
            out.append((finger, q))
        return out

    def restart_watch(self):
        """
        Watch every channel's commands afresh, as at the start (the lifecycle deactivate).

        A deactivated driver drops the commands it gets, so no timeout runs until the first
        command after its activation; the outputs are at 0 V until then.
        """
        for ch in self.channels.values():
            ch.last_command_s = None
            ch.timed_out = False

    # -- diagnostics --------------------------------------------------------------------

    def command_rate_hz(self, finger, now_s):
        """Return the valid commands per second for ``finger`` over the last 2 s."""
        ch = self.channels[finger]
        while ch.times and ch.times[0] < now_s - RATE_WINDOW_S:
            ch.times.popleft()
        return len(ch.times) / RATE_WINDOW_S

    def status(self, now_s):
        """Return one :class:`ChannelStatus` per finger."""
        out = []
        for finger, ch in self.channels.items():
            ch.guard.advance(now_s)
            level, reasons = OK, []
            if ch.write_error:
                level = ERROR
                reasons.append(f'write failed: {ch.write_error}')
            if ch.timed_out:
                level = ERROR
                reasons.append('command timeout: set to 0 V')
            if self.estop:
                level = max(level, WARN)
                reasons.append('e-stop latched: 0 V')
            guard_state = ch.guard.state
            allowed = self.allowed_v(finger)
            if guard_state in (GUARD_DERATING, GUARD_LIMITED) and allowed < ch.dac.ceiling_v:
                level = max(level, WARN)
                reasons.append(f'thermal guard {guard_state}: allowed {allowed:.2f} V')
            if ch.clamped and not self.estop:
                level = max(level, WARN)
                reasons.append(f'command clamped to {ch.applied.volts:.2f} V')
            if ch.last_reject_s is not None and now_s - ch.last_reject_s <= FAULT_HOLD_S:
                level = max(level, WARN)
                reasons.append('bad V**2 command rejected')
            if not reasons:
                reasons.append('ok' if ch.last_command_s is not None
                               else 'idle: no command received yet')
            age = '' if ch.last_fault_s is None else f'{now_s - ch.last_fault_s:.1f}'
            values = {
                'channel': str(ch.dac.channel),
                'code': str(ch.applied.code),
                'requested_v2': '' if ch.requested_v2 is None else f'{ch.requested_v2:.4f}',
                'applied_v2': f'{ch.applied.voltage_squared:.4f}',
                'applied_v': f'{ch.applied.volts:.4f}',
                'ceiling_v': f'{ch.dac.ceiling_v:.3f}',
                'allowed_v': f'{allowed:.3f}',
                'command_rate_hz': f'{self.command_rate_hz(finger, now_s):.2f}',
                'commands': str(ch.commands),
                'rejected': str(ch.rejected),
                'last_fault': ch.last_fault,
                'last_fault_age_s': age,
                'guard_state': guard_state,
                'guard_heat_v2': f'{ch.guard.heat_v2:.4f}',
                'guard_heat_fraction': f'{ch.guard.heat_fraction:.4f}',
                'guard_limit_v2': f'{ch.dac.guard.limit_v2:g}',
                'guard_hold_s': f'{ch.guard.hold_s:.3f}',
                'estop': 'true' if self.estop else 'false',
            }
            out.append(ChannelStatus(finger, ch.dac.channel, level, '; '.join(reasons),
                                     values))
        return out


def _zero_of(ch):
    # Code 0 whatever the amplifier: quantise() maps a zero request to the lowest code.
    return ch.dac.output.quantise(0.0, 0.0)
