"""
A CPU quota for the processes a benchmark starts: a cgroup they join before they exec.

:class:`CpuGroup` makes a child cgroup of its own, gives it a CPU quota (cgroup v2
``cpu.max``, or v1 ``cpu.cfs_quota_us`` and ``cpu.cfs_period_us``, whichever the machine
has), and hands :meth:`CpuGroup.preexec` to ``subprocess.Popen(preexec_fn=...)``: the child
moves itself into the group between fork and exec, so every CPU cycle of the new program,
its interpreter's start included, and of whatever it starts (the output guardian) counts
against the quota, as under a systemd unit's ``CPUQuota=``. :meth:`CpuGroup.cpu_s` reads the
group's accounted CPU time (v2 ``cpu.stat``, v1 ``cpuacct.usage``), which other work on the
machine does not change, and :meth:`CpuGroup.throttled` how often the quota held it back.

Making a group needs root (or a delegated subtree); :func:`unavailable` says why it cannot
be made here, and the benchmark skips its quota cases with that reason.

Pure: no rclpy.
"""

import os
from pathlib import Path
import time

#: Where the cgroup file systems are mounted.
CGROUP_ROOT = Path('/sys/fs/cgroup')
#: A quarter of one core: 2.5 ms of CPU per 10 ms (systemd ``CPUQuota=25%``).
QUARTER_CORE = (2500, 10000)


def _v2_root(root):
    """Return the v2 hierarchy with the cpu controller under ``root``, or None."""
    controllers = root / 'cgroup.controllers'
    if controllers.is_file() and 'cpu' in controllers.read_text().split():
        return root
    return None


def cgroup_version(root=CGROUP_ROOT):
    """Return 2 (unified, cpu controller), 1 (v1 cpu and cpuacct mounts) or None."""
    if _v2_root(root) is not None:
        return 2
    if (root / 'cpu' / 'cpu.cfs_quota_us').is_file() and \
            (root / 'cpuacct' / 'cpuacct.usage').is_file():
        return 1
    return None


def unavailable(root=CGROUP_ROOT, euid=None):
    """
    Return why a CPU-quota group cannot be made here, or None when it can.

    :param euid: the effective user id to judge for (default: this process's).
    """
    version = cgroup_version(root)
    if version is None:
        return (f'no cgroup with a cpu controller under {root} (neither v2 cpu.max nor v1 '
                'cpu.cfs_quota_us with cpuacct)')
    if (os.geteuid() if euid is None else euid) != 0:
        return 'making a cgroup with a CPU quota needs root (run the benchmark as root)'
    try:
        group = CpuGroup(f'tcp_muscle_probe_{os.getpid()}', quota=QUARTER_CORE, root=root)
    except OSError as exc:
        return f'cannot make a cgroup with a CPU quota under {root}: {exc}'
    group.close()
    return None


def parse_cpu_stat(text):
    """Return ``{key: int}`` of a ``cpu.stat`` file (both versions: ``key value`` lines)."""
    out = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].lstrip('-').isdigit():
            out[parts[0]] = int(parts[1])
    return out


def quota_text(quota):
    """Return ``cpu.max``'s text for ``quota`` ``(quota_us, period_us)``, or None: no limit."""
    if quota is None:
        return 'max 100000'
    quota_us, period_us = quota
    return f'{int(quota_us)} {int(period_us)}'


def core_share(quota):
    """Return the share of one core a quota gives (None: no limit, 1 core or more)."""
    return None if quota is None else quota[0] / quota[1]


class CpuGroup:
    """
    A cgroup with a CPU quota (None: none, for the same accounting without a limit).

    :param name: the group's directory name (one per benchmark run and case).
    :param quota: ``(quota_us, period_us)``, e.g. :data:`QUARTER_CORE`, or None.
    :raises OSError: when the group cannot be made (no root, no cpu controller).
    """

    def __init__(self, name, quota=None, root=CGROUP_ROOT):
        self.quota = quota
        self.version = cgroup_version(root)
        if self.version is None:
            raise OSError(f'no cgroup cpu controller under {root}')
        self.dirs = []
        try:
            if self.version == 2:
                v2 = _v2_root(root)
                subtree = v2 / 'cgroup.subtree_control'
                if 'cpu' not in subtree.read_text().split():
                    subtree.write_text('+cpu')
                self.dirs = [self._make(v2 / name)]
                (self.dirs[0] / 'cpu.max').write_text(quota_text(quota))
            else:
                cpu = self._make(root / 'cpu' / name)
                self.dirs = [cpu]
                self.dirs.append(self._make(root / 'cpuacct' / name))
                (cpu / 'cpu.cfs_period_us').write_text(
                    str(quota[1] if quota else 100000))
                (cpu / 'cpu.cfs_quota_us').write_text(str(quota[0] if quota else -1))
        except OSError:
            self.close()
            raise
        # Written by the child between fork and exec: no Python objects made there.
        self._procs = [str(d / 'cgroup.procs') for d in self.dirs]

    @staticmethod
    def _make(path):
        path.mkdir(exist_ok=True)
        return path

    def preexec(self):
        """Move the calling process into the group (``Popen(preexec_fn=group.preexec)``)."""
        for path in self._procs:
            fd = os.open(path, os.O_WRONLY)
            try:
                os.write(fd, b'0')
            finally:
                os.close(fd)

    def cpu_s(self):
        """Return the CPU seconds every process that was in the group has used."""
        if self.version == 2:
            return parse_cpu_stat((self.dirs[0] / 'cpu.stat').read_text())['usage_usec'] / 1e6
        return int((self.dirs[1] / 'cpuacct.usage').read_text()) / 1e9

    def throttled(self):
        """Return ``(periods throttled, seconds throttled)`` so far."""
        stat = parse_cpu_stat((self.dirs[0] / 'cpu.stat').read_text())
        if self.version == 2:
            return stat.get('nr_throttled', 0), stat.get('throttled_usec', 0) / 1e6
        return stat.get('nr_throttled', 0), stat.get('throttled_time', 0) / 1e9

    def pids(self):
        """Return the pids still in the group."""
        text = (self.dirs[0] / 'cgroup.procs').read_text() if self.dirs else ''
        return [int(p) for p in text.split()]

    def close(self, timeout_s=5.0):
        """Remove the group once its processes are gone (waits up to ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        for path in reversed(self.dirs):
            while True:
                try:
                    path.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    # Busy: a process of the group is still exiting.
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.02)
        self.dirs = []
