"""
Before a hand process joins DDS: the package's Fast DDS profile, and no stale shared memory.

:func:`prepare` (every node's ``main()`` calls it before ``rclpy.init``, so the composed
hand, the launch file's processes, ``ros2 run`` and the systemd unit all start alike; see
doc/performance.md, "Start-up and discovery"):

* :func:`use_package_profile` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at
  ``config/fastdds_profile.xml`` unless the variable is already set (an integrator's own
  profile wins, and an empty value means Fast DDS's defaults);
* :func:`clean_stale_shm` removes the shared-memory files of Fast DDS participants that are
  gone (a SIGKILLed process leaves its segment and port files in ``/dev/shm``). Fast DDS
  holds an exclusive ``flock`` on each segment's ``<name>_el`` file while the segment is in
  use; a file of this user that can be locked belongs to no live process, and only those are
  removed, while locked.

Nothing here imports rclpy.
"""

import fcntl
import os

from tcp_muscle_control.description.dimensions import package_path

#: The variable Fast DDS 2.x reads its XML profiles from.
DDS_PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE_NAME = 'fastdds_profile.xml'


def package_file(name):
    """
    Find ``config/<name>``: in the source tree, or in an installed ``share/``.

    :return: the path, or None when neither exists.
    """
    path, _ = package_path('config', name)
    return path if path is not None and path.is_file() else None


def use_package_profile(environ=None):
    """
    Set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to the package's profile unless it is set.

    :param environ: the environment to change (default ``os.environ``).
    :return: the profile in effect (None: Fast DDS's defaults).
    """
    environ = os.environ if environ is None else environ
    if DDS_PROFILE_ENV in environ:
        return environ[DDS_PROFILE_ENV] or None
    path = package_file(PROFILE_NAME)
    if path is not None:
        environ[DDS_PROFILE_ENV] = str(path)
    return None if path is None else str(path)


#: Where Fast DDS keeps its shared-memory segments.
SHM_DIR = '/dev/shm'


def clean_stale_shm(directory=SHM_DIR):
    """
    Remove Fast DDS shared-memory files no live process holds; return how many were removed.

    Only this user's ``fastrtps_*`` files are looked at. A ``<name>_el`` lock file that can
    be locked exclusively (``LOCK_NB``) has no live owner: ``<name>``, the lock file and, for
    a port, its ``sem.<name>_mutex`` are removed while the lock is held.
    """
    try:
        names = os.listdir(directory)
    except OSError:
        return 0
    removed = 0
    uid = os.getuid()
    for name in names:
        if not (name.startswith('fastrtps_') and name.endswith('_el')):
            continue
        path = os.path.join(directory, name)
        try:
            fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW)
        except OSError:
            continue
        try:
            if os.fstat(fd).st_uid != uid:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # held: a live participant's
            base = name[:-len('_el')]
            for stale in (base, name, f'sem.{base}_mutex'):
                try:
                    os.unlink(os.path.join(directory, stale))
                    removed += 1
                except OSError:
                    pass
        finally:
            os.close(fd)
    return removed


def prepare(environ=None):
    """Clean stale shared memory and set the package's profile (see the module doc)."""
    clean_stale_shm()
    return use_package_profile(environ)
