"""
Remove the Fast DDS shared-memory files of processes that are gone, never a live one's.

Fast DDS's shared-memory transport keeps its segments and ports as files in ``/dev/shm``:
``fastrtps_<id>`` (a participant's data segment) with its lock file ``fastrtps_<id>_el``,
``fastrtps_port<N>`` (a listening port) with ``fastrtps_port<N>_el`` and its semaphore
``sem.fastrtps_port<N>_mutex``. A process that exits cleanly removes its own; a killed one
leaves them (a day of killed test runs left about 600). Fast DDS itself takes a segment for
a dead one's when it can lock its ``_el`` file (the owner holds an exclusive ``flock`` on it
for as long as it lives: ``RobustExclusiveLock::is_locked`` in its ``SharedMemManager``); an
``flock`` needs an open file, and so does a mapping. The test here is the kernel's own answer
to "does any other process have this file open or mapped": a write lease
(``fcntl(F_SETLEASE, F_WRLCK)``), which Linux grants only when no other open file or
mapping of it exists. A file is removed only when:

* its name is one of the five forms above and it belongs to this user;
* it has not changed for :data:`MIN_AGE_S` (a process between creating a file and opening
  it again is not mistaken for a dead one);
* the write lease is granted; the file is unlinked while the lease is held, so a process
  opening it meanwhile waits for the lease to be released.

The kernel tells a lease's holder that another process opens the file by SIGIO, whose default
action ends the holder: a process starting Fast DDS beside the removal (a second hand on the
same domain, which opens the same port files) ended a hand that way. So the removal runs
with SIGIO ignored, and only in the main thread, the one that can set it; off the main thread
it removes nothing.

The ``hand`` runs :func:`remove_stale` at start; ``make test`` (test/conftest.py) at its
end; ``python -m tcp_muscle_control.nodes.dds_shm`` by hand or from a service's
``ExecStartPre`` (doc/robot.md). Nothing here imports ROS.
"""

from contextlib import contextmanager
import fcntl
import os
from pathlib import Path
import re
import signal
import sys
import threading
import time

SHM_DIR = Path('/dev/shm')
#: A file younger than this (by its last change), s, is left alone.
MIN_AGE_S = 60.0
_NAMES = re.compile(r'^(?:fastrtps_(?:[0-9a-f]{16}|port[0-9]+)(?:_el)?'
                    r'|sem\.fastrtps_port[0-9]+_mutex)$')


def _old_and_mine(path, now_s, min_age_s):
    try:
        st = path.lstat()
    except FileNotFoundError:
        return False
    return st.st_uid == os.getuid() and now_s - max(st.st_mtime, st.st_ctime) >= min_age_s


def _remove_if_unused(path):
    """Unlink ``path`` under a write lease; return False when another process has it open."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        try:
            fcntl.fcntl(fd, fcntl.F_SETLEASE, fcntl.F_WRLCK)
        except OSError:
            return False  # open or mapped elsewhere (EAGAIN), or no leases here
        try:
            path.unlink()
            return True
        except OSError:
            return False
        finally:
            fcntl.fcntl(fd, fcntl.F_SETLEASE, fcntl.F_UNLCK)
    finally:
        os.close(fd)


def remove_stale(directory=SHM_DIR, min_age_s=MIN_AGE_S, now_s=None):
    """
    Remove the Fast DDS files of dead processes in ``directory``; return the names removed.

    See the module notes for what counts as dead.

    :param now_s: the wall-clock time to judge ages by (default: now).
    """
    directory = Path(directory)
    now_s = time.time() if now_s is None else now_s
    try:
        names = sorted(os.listdir(directory))
    except OSError:
        return []
    stale = [name for name in names if _NAMES.match(name)
             and _old_and_mine(directory / name, now_s, min_age_s)]
    if not stale or threading.current_thread() is not threading.main_thread():
        return []
    with _lease_breaks_ignored():
        return [name for name in stale if _remove_if_unused(directory / name)]


@contextmanager
def _lease_breaks_ignored():
    """Ignore SIGIO (a lease break's signal) in the block, then restore what it was."""
    before = signal.signal(signal.SIGIO, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGIO, before)


def main(args=None):
    """Remove the stale files of /dev/shm (or of the directory given) and say how many."""
    args = sys.argv[1:] if args is None else args
    directory = Path(args[0]) if args else SHM_DIR
    removed = remove_stale(directory)
    print(f'dds_shm: removed {len(removed)} Fast DDS shared-memory file(s) of dead processes '
          f'from {directory}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
