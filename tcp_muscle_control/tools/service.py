"""
The systemd service of the composed hand: its start-up check and its installer.

``hand_service_check`` (the unit's ``ExecStartPre``) reads the unit's environment file
variables and refuses to let the hand start, with one line naming the problem, when:

* ``HAND_PARAMS_FILE``, or a ``--params-file`` in ``HAND_ROS_ARGS``, does not exist;
* ``HAND_NAMESPACE`` is not a valid ROS namespace (:func:`hand_names.check_namespace`);
* ``ROS_DOMAIN_ID`` is not an integer in 0..232, or ``HAND_MUSCLE_DRIVER`` is not a known
  muscle driver, or ``HAND_EXECUTOR`` is not an executor of the hand.

systemd then runs ``ExecStopPost`` (the zeroing step) and marks the unit failed; the hand
never starts, so nothing but 0 is written.

``install_service`` fills in ``systemd/tcp_muscle_hand.service.in`` with this installation's
paths and writes the unit, the environment file (kept when it exists) and the udev rule::

    sudo install_service --user robot                       # /etc/... paths
    install_service --root stage --user robot               # staged, for a look or a test
    sudo install_service --user robot --fifo 50 --cpus 2,3  # real-time and CPU affinity

It prints the remaining steps (group, udev reload, ``systemctl enable``); it changes no
user, group or running service itself.
"""

import argparse
import os
from pathlib import Path
import shlex
import sys

from tcp_muscle_control import hand_names as names
from tcp_muscle_control.description.dimensions import package_path

UNIT_NAME = 'tcp_muscle_hand.service'
TEMPLATE = 'tcp_muscle_hand.service.in'
ENV_NAME = 'hand.env'
UDEV_NAME = '99-tcp-muscle-control.rules'
GROUP = 'tcpmuscle'
DRIVERS = ('dac', 'pwm')
EXECUTORS = ('single', 'events', 'multi')
DOMAIN_IDS = range(0, 233)


def problems(env):
    """
    Return what is wrong with the service environment ``env``: a list of sentences.

    :param env: a mapping like ``os.environ``.
    """
    out = []
    files = []
    params = env.get('HAND_PARAMS_FILE', '')
    if not params:
        out.append('HAND_PARAMS_FILE is not set')
    else:
        files.append(('HAND_PARAMS_FILE', params))
    try:
        ros_args = shlex.split(env.get('HAND_ROS_ARGS', ''))
    except ValueError as exc:
        out.append(f'HAND_ROS_ARGS cannot be split into words: {exc}')
        ros_args = []
    for i, word in enumerate(ros_args[:-1]):
        if word == '--params-file':
            files.append(('HAND_ROS_ARGS --params-file', ros_args[i + 1]))
    for what, path in files:
        if not Path(path).is_file():
            out.append(f'{what} {path}: no such file')
    try:
        names.check_namespace(env.get('HAND_NAMESPACE', names.DEFAULT_NAMESPACE))
    except names.NamespaceError as exc:
        out.append(f'HAND_NAMESPACE: {exc}')
    domain = env.get('ROS_DOMAIN_ID', '0')
    if not (domain.isdigit() and int(domain) in DOMAIN_IDS):
        out.append(f'ROS_DOMAIN_ID {domain!r}: expected an integer in 0..232')
    driver = env.get('HAND_MUSCLE_DRIVER', 'dac')
    if driver not in DRIVERS:
        out.append(f'HAND_MUSCLE_DRIVER {driver!r}: expected one of {", ".join(DRIVERS)}')
    executor = env.get('HAND_EXECUTOR', 'single')
    if executor not in EXECUTORS:
        out.append(f'HAND_EXECUTOR {executor!r}: expected one of {", ".join(EXECUTORS)}')
    return out


def check_main(args=None):
    """``hand_service_check``: exit 1 with the reasons when the environment is not valid."""
    found = problems(os.environ)
    for line in found:
        print(f'hand_service_check: refusing to start the hand: {line}', file=sys.stderr)
    if found:
        return 1
    print('hand_service_check: environment ok', file=sys.stderr)
    return 0


def share_dir():
    """Return the directory holding ``systemd/`` (source tree or installed share)."""
    path, candidates = package_path('systemd', TEMPLATE)
    if path is None:
        raise FileNotFoundError(f'systemd/{TEMPLATE} not found in '
                                f'{", ".join(str(c.parents[1]) for c in candidates)}')
    return path.parents[1]


def bin_dir():
    """Return the directory of this installation's executables (``hand``, ``zero_outputs``)."""
    # install_service itself is one of them, so its own directory comes first.
    prefix = Path(sys.prefix)
    for path in (Path(sys.argv[0]).resolve().parent, prefix / 'lib' / 'tcp_muscle_control'):
        if (path / 'hand').is_file():
            return path
    here = Path(__file__).resolve()
    if len(here.parents) > 5:
        path = here.parents[5] / 'lib' / 'tcp_muscle_control'
        if (path / 'hand').is_file():
            return path
    raise FileNotFoundError('the hand executable was not found next to this installation')


def render(template, share, bins, env_file, user, group, watchdog_s, fifo=None, cpus=None):
    """Return the unit text with every ``@NAME@`` filled in."""
    values = {
        'SHARE_DIR': str(share), 'BIN_DIR': str(bins), 'ENV_FILE': str(env_file),
        'RUN': str(share / 'systemd' / 'tcp_muscle_run'), 'USER': user, 'GROUP': group,
        'WATCHDOG_S': f'{watchdog_s:g}',
        'FIFO': '' if fifo else '#', 'PRIORITY': str(fifo or 50),
        'AFFINITY': '' if cpus else '#', 'CPUS': ' '.join((cpus or '0').split(',')),
    }
    text = template
    for key, value in values.items():
        text = text.replace(f'@{key}@', value)
    return text


def install_main(args=None):
    """``install_service``: write the unit, the environment file and the udev rule."""
    parser = argparse.ArgumentParser(prog='install_service',
                                     description='Install the hand as a systemd service.')
    parser.add_argument('--root', type=Path, default=Path('/'),
                        help='prefix every destination with this directory (staging)')
    parser.add_argument('--user', default=os.environ.get('SUDO_USER') or 'root',
                        help='user the hand runs as (default: the sudo user)')
    parser.add_argument('--group', default=GROUP, help=f'device group (default: {GROUP})')
    parser.add_argument('--env-file', type=Path,
                        default=Path('/etc/tcp_muscle_control') / ENV_NAME)
    parser.add_argument('--unit-dir', type=Path, default=Path('/etc/systemd/system'))
    parser.add_argument('--udev-dir', type=Path, default=Path('/etc/udev/rules.d'))
    parser.add_argument('--watchdog-s', type=float, default=2.0,
                        help='WatchdogSec (default 2 s); the hand notifies twice per period')
    parser.add_argument('--fifo', type=int, default=None, metavar='PRIORITY',
                        help='CPUSchedulingPolicy=fifo with this priority (1-99)')
    parser.add_argument('--cpus', default=None, help='CPUAffinity, e.g. 2,3')
    parser.add_argument('--bin-dir', type=Path, default=None,
                        help='directory of the hand executables (default: this install)')
    opts = parser.parse_args(sys.argv[1:] if args is None else args[1:])
    if opts.fifo is not None and not 1 <= opts.fifo <= 99:
        parser.error('--fifo: a priority in 1..99')
    share = share_dir()
    bins = opts.bin_dir or bin_dir()

    def dest(path):
        return opts.root / path.relative_to('/') if path.is_absolute() else opts.root / path

    unit = render((share / 'systemd' / TEMPLATE).read_text(encoding='utf-8'), share, bins,
                  opts.env_file, opts.user, opts.group, opts.watchdog_s, opts.fifo,
                  opts.cpus)
    written = []
    for path, text, keep in (
            (dest(opts.unit_dir) / UNIT_NAME, unit, False),
            (dest(opts.env_file), (share / 'systemd' / ENV_NAME).read_text(encoding='utf-8'),
             True),
            (dest(opts.udev_dir) / UDEV_NAME,
             (share / 'systemd' / UDEV_NAME).read_text(encoding='utf-8').replace(
                 f'"{GROUP}"', f'"{opts.group}"').replace(f'chgrp {GROUP}',
                                                          f'chgrp {opts.group}'), False)):
        if keep and path.exists():
            print(f'kept {path}')
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding='utf-8')
        written.append(path)
        print(f'wrote {path}')
    print('\nthen:\n'
          f'  sudo groupadd -f {opts.group} && sudo usermod -aG {opts.group} {opts.user}\n'
          '  sudo udevadm control --reload-rules && sudo udevadm trigger\n'
          f'  edit {opts.env_file} (params file, namespace, ROS_DOMAIN_ID)\n'
          f'  sudo systemctl daemon-reload && sudo systemctl enable --now {UNIT_NAME}\n'
          f'  journalctl -u {UNIT_NAME} -f')
    return 0


if __name__ == '__main__':
    sys.exit(install_main())
