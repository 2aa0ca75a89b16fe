"""
The systemd service of the composed hand, as far as it can be tested without systemd running.

* The unit ``install_service`` writes passes ``systemd-analyze verify`` (skipped when
  systemd-analyze cannot run here); a broken copy fails it, so the check is real.
* The hand, started by the unit's ExecStart line under ``NOTIFY_SOCKET`` (a socket this
  test binds) and ``WATCHDOG_USEC``, sends
  ``READY=1`` once up, ``WATCHDOG=1`` at half the watchdog period from its executor, and
  ``STOPPING=1`` on SIGTERM.
* The unit's own command lines, expanded from its environment file as systemd does: the
  ``ExecStopPost`` zeroing step brings a killed hand's channels to 0; a missing params file
  or a bad namespace makes ``ExecStartPre`` refuse with a clear message, and the zeroing
  step then writes nothing.
"""

import grp
import os
from pathlib import Path
import pwd
import re
import shlex
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time

import pytest

from conftest import CONFIG, REPO
from tcp_muscle_control.nodes.systemd_notify import ServiceNotifier, watchdog_period_s
from tcp_muscle_control.sim.sim_bus import N_CHANNELS
from tcp_muscle_control.tools import service

HAND = 'tcp_muscle_control.nodes.hand'
WATCHDOG_USEC = 1_000_000
UP_TIMEOUT_S = 60.0
MARK_V = 1.0


def install(tmp_path, bin_dir, *extra):
    """Run install_service into a staging root; return the unit's path."""
    user = pwd.getpwuid(os.getuid()).pw_name
    group = grp.getgrgid(os.getgid()).gr_name
    root = tmp_path / 'root'
    code = service.install_main(['install_service', '--root', str(root), '--user', user,
                                 '--group', group, '--bin-dir', str(bin_dir), *extra])
    assert code == 0
    return root / 'etc' / 'systemd' / 'system' / service.UNIT_NAME


def make_bin_dir(tmp_path):
    """Executables as an installation has them, running this source tree's modules."""
    bins = tmp_path / 'bin'
    bins.mkdir(parents=True)
    for name, module in (('hand', HAND), ('zero_outputs', 'tcp_muscle_control.nodes.'
                                                          'zero_outputs'),
                         ('hand_service_check', 'tcp_muscle_control.tools.service')):
        func = 'check_main' if name == 'hand_service_check' else 'main'
        script = bins / name
        script.write_text(f'#!{sys.executable}\nimport sys\nfrom {module} import {func}\n'
                          f'sys.exit({func}())\n')
        script.chmod(0o755)
    return bins


def read_unit(path):
    """``{key: [values]}`` of the unit's [Service] section."""
    out, section = {}, None
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        if line.startswith('['):
            section = line
            continue
        if section == '[Service]':
            key, value = line.split('=', 1)
            out.setdefault(key, []).append(value)
    return out


def read_env_file(path):
    """An EnvironmentFile as systemd reads it (KEY=VALUE, # comments, no quoting needed)."""
    env = {}
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line and not line.startswith('#'):
            key, value = line.split('=', 1)
            env[key.strip()] = value.strip()
    return env


def expand(command, env):
    """Expand an Exec line as systemd does: ``${X}`` one word, ``$X`` split into words."""
    words = []
    for word in shlex.split(command):
        whole = re.fullmatch(r'\$([A-Za-z_][A-Za-z0-9_]*)', word)
        if whole:
            words.extend(env.get(whole.group(1), '').split())
            continue
        words.append(re.sub(r'\$\{([A-Za-z_][A-Za-z0-9_]*)\}',
                            lambda m: env.get(m.group(1), ''), word))
    return words


def write_env(tmp_path, ros_env, bus, **changes):
    """The unit's environment file for the sim backend on ``bus``; return its path."""
    env = read_env_file(REPO / 'systemd' / 'hand.env')
    env.update({'ROS_DOMAIN_ID': ros_env['ROS_DOMAIN_ID'], 'ROS_SETUP': '',
                'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'HAND_PARAMS_FILE': str(CONFIG),
                'HAND_DRIVER_ARGS': f'--backend sim --sim-bus {bus.name}'})
    env.update(changes)
    path = tmp_path / 'hand.env'
    path.write_text(''.join(f'{k}={v}\n' for k, v in env.items()))
    return path


def exec_command(unit, key, env_file, ros_env):
    """Return ``(argv, env)`` of the unit's ``key`` command, as systemd would run it."""
    env = dict(ros_env)
    env.update(read_env_file(env_file))
    (line,) = read_unit(unit)[key]
    return expand(line, env), env


def run_exec(unit, key, env_file, ros_env, timeout_s=60.0):
    """Run the unit's ``key`` command with its environment, as systemd would."""
    argv, env = exec_command(unit, key, env_file, ros_env)
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout_s,
                          cwd=str(REPO))


@pytest.mark.system
def test_the_unit_passes_systemd_analyze_verify(tmp_path):
    analyze = shutil.which('systemd-analyze')
    if analyze is None or subprocess.run([analyze, '--version'],
                                         capture_output=True).returncode != 0:
        pytest.skip('systemd-analyze cannot run here')
    unit = install(tmp_path, make_bin_dir(tmp_path), '--fifo', '40', '--cpus', '0')
    text = unit.read_text()
    assert 'CPUSchedulingPolicy=fifo' in text and '\nCPUAffinity=0' in text
    assert not re.search(r'@[A-Z_]+@', text), text
    result = subprocess.run([analyze, 'verify', '--man=no', str(unit)], capture_output=True,
                            text=True, cwd=str(tmp_path))
    assert result.returncode == 0 and not result.stderr.strip(), result.stderr
    broken = tmp_path / 'broken.service'
    broken.write_text(text.replace('Restart=on-failure', 'Restart=sometimes').replace(
        str(REPO / 'systemd' / 'tcp_muscle_run'), str(tmp_path / 'missing')))
    result = subprocess.run([analyze, 'verify', '--man=no', str(broken)], capture_output=True,
                            text=True, cwd=str(tmp_path))
    assert result.returncode != 0 and 'missing' in result.stderr, result.stderr
    # The default unit leaves real-time scheduling and affinity off.
    plain = install(tmp_path / 'plain', make_bin_dir(tmp_path / 'plain')).read_text()
    assert '#CPUSchedulingPolicy=fifo' in plain and '#CPUAffinity=' in plain


@pytest.mark.unit
def test_watchdog_period_follows_systemd_rules():
    assert watchdog_period_s({}) is None
    assert watchdog_period_s({'WATCHDOG_USEC': '2000000'}) == pytest.approx(1.0)
    assert watchdog_period_s({'WATCHDOG_USEC': '2000000', 'WATCHDOG_PID': '1'},
                             pid=2) is None
    assert watchdog_period_s({'WATCHDOG_USEC': '0'}) is None
    quiet = ServiceNotifier({})
    quiet.ready()
    quiet.watchdog()
    assert not quiet.enabled and quiet.sent == 0 and quiet.period_s is None


@pytest.mark.system
@pytest.mark.timeout(180)
def test_hand_notifies_ready_watchdog_and_stopping_and_the_stop_step_zeroes(
        tmp_path, ros_env, bus):
    sock_path = tmp_path / 'notify.sock'
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(sock_path))
    sock.settimeout(0.2)
    # The unit's own ExecStart line, with what systemd adds to the environment.
    unit = install(tmp_path, make_bin_dir(tmp_path))
    env_file = write_env(tmp_path, ros_env, bus)
    argv, env = exec_command(unit, 'ExecStart', env_file, ros_env)
    env.update(NOTIFY_SOCKET=str(sock_path), WATCHDOG_USEC=str(WATCHDOG_USEC))
    log = open(tmp_path / 'hand.log', 'w+b')
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO))
    messages = []

    def receive(until, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not until():
            try:
                data = sock.recv(4096).decode()
            except socket.timeout:
                assert proc.poll() is None or until(), log_text()
                continue
            messages.append((time.monotonic(), data))
        return until()

    def log_text():
        log.flush()
        log.seek(0)
        return log.read().decode(errors='replace')

    def watchdogs():
        return [t for t, m in messages if m == 'WATCHDOG=1']

    try:
        assert receive(lambda: len(watchdogs()) >= 8, UP_TIMEOUT_S), (messages, log_text())
        assert messages[0][1].startswith('READY=1\nSTATUS=hand up in /hand:'), messages[:2]
        times = watchdogs()
        intervals = [b - a for a, b in zip(times, times[1:])]
        period = WATCHDOG_USEC * 1e-6 / 2
        # The median, so one late wake-up on a loaded machine does not decide it.
        print(f'watchdog notifications: median interval {statistics.median(intervals):.3f} s '
              f'for a configured {period:.3f} s, max {max(intervals):.3f} s')
        assert 0.5 * period < statistics.median(intervals) < 2.0 * period, intervals
        for channel in range(N_CHANNELS):
            bus.set_dac_voltage(channel, MARK_V)
        proc.send_signal(signal.SIGTERM)
        assert receive(lambda: any(m.startswith('STOPPING=1') for _, m in messages), 30.0)
        assert proc.wait(30.0) == 0, log_text()
        assert bus.dac_voltages() == [0.0] * N_CHANNELS
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
        sock.close()
        log.close()

    # A hand that died without its own zero (SIGKILL, watchdog's SIGABRT) left the chip
    # driven: the unit's ExecStopPost brings every channel to 0.
    for channel in range(N_CHANNELS):
        bus.set_dac_voltage(channel, MARK_V)
    result = run_exec(unit, 'ExecStopPost', env_file, ros_env)
    assert result.returncode == 0, result.stderr
    assert bus.dac_voltages() == [0.0] * N_CHANNELS
    assert 'all 8 channels at code 0' in result.stderr


@pytest.mark.system
@pytest.mark.parametrize('change, reason', [
    ({'HAND_PARAMS_FILE': '/nonexistent/hbs2_hand.yaml'},
     'HAND_PARAMS_FILE /nonexistent/hbs2_hand.yaml: no such file'),
    ({'HAND_NAMESPACE': '/hand/9fingers'}, "HAND_NAMESPACE: namespace '/hand/9fingers'"),
])
def test_bad_environment_fails_the_start_clearly_and_writes_nothing(
        tmp_path, ros_env, bus, change, reason):
    unit = install(tmp_path, make_bin_dir(tmp_path))
    env_file = write_env(tmp_path, ros_env, bus, **change)
    start = run_exec(unit, 'ExecStartPre', env_file, ros_env)
    assert start.returncode != 0
    assert f'refusing to start the hand: {reason}' in start.stderr, start.stderr
    # systemd runs ExecStopPost after a failed start too: it refuses as clearly and
    # writes nothing, so the channels stay at 0.
    stop = run_exec(unit, 'ExecStopPost', env_file, ros_env)
    assert stop.returncode != 0
    assert 'zero_outputs' in stop.stderr and ('no such file' in stop.stderr
                                              or 'namespace' in stop.stderr), stop.stderr
    assert [bus.dac_writes(c) for c in range(N_CHANNELS)] == [0] * N_CHANNELS
    assert bus.dac_voltages() == [0.0] * N_CHANNELS


@pytest.mark.system
def test_a_valid_environment_passes_the_start_check(tmp_path, ros_env, bus):
    unit = install(tmp_path, make_bin_dir(tmp_path))
    result = run_exec(unit, 'ExecStartPre', write_env(tmp_path, ros_env, bus), ros_env)
    assert result.returncode == 0, result.stderr
