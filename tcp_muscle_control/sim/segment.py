"""
A fixed-size file in shared memory, created whole and mapped read-write by any process.

The sim bus (:mod:`~tcp_muscle_control.sim.sim_bus`) and the emulators' stamp rings
(:mod:`~tcp_muscle_control.sim.stamp_ring`) are both such segments: a file under
``/dev/shm`` that one process creates with its initial bytes and every other one maps. This
module holds what they share: the atomic creation (the bytes go to a temporary file that is
then hard-linked to the name, so no process ever maps a half-written segment), the mapping
with its size check, the removal, and the handle's closing.

This module never imports rclpy.
"""

import mmap
import os
import uuid


def create_file(path, data):
    """
    Create the file ``path`` holding ``data``, atomically.

    :return: True when it was created, False when a file of that name already existed (it
        is left as it is).
    :raises OSError: when the file cannot be written.
    """
    tmp = f'{path}.{os.getpid()}.{uuid.uuid4().hex}.tmp'
    try:
        with open(tmp, 'wb') as stream:
            stream.write(data)
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        return True
    finally:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass


def unlink(path):
    """Remove the file ``path`` if it is there; handles on it keep working until closed."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


class SizeMismatch(Exception):
    """The file is not of the size its layout needs; ``size`` is the one it has."""

    def __init__(self, size):
        super().__init__(size)
        self.size = size


class Segment:
    """
    A handle on a mapped segment: ``_buf`` is a memoryview of the whole of it.

    Subclasses call :meth:`_map_file` once; :meth:`close` unmaps (and is safe to call
    again), and the handle is a context manager.
    """

    _buf = None
    _map = None

    def _map_file(self, path, size):
        """
        Map the file ``path`` read-write.

        :raises OSError: when it cannot be opened.
        :raises SizeMismatch: when it is not ``size`` bytes long.
        """
        fd = os.open(path, os.O_RDWR)
        try:
            actual = os.fstat(fd).st_size
            if actual != size:
                raise SizeMismatch(actual)
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._buf = memoryview(self._map)

    def close(self):
        """Unmap the segment."""
        if self._buf is not None:
            self._buf.release()
            self._buf = None
            self._map.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except (BufferError, ValueError):
            pass
