"""
A fixed-size file in shared memory, created whole and mapped read-write by any process.

The sim bus (:mod:`~tcp_muscle_control.sim.sim_bus`) and the emulators' stamp rings
(:mod:`~tcp_muscle_control.sim.stamp_ring`) are both such segments: a file under
``/dev/shm`` that one process creates with its initial bytes and every other one maps. This
module holds what they share: the atomic creation (the bytes go to a temporary file that is
then hard-linked to the name, so no process ever maps a half-written segment), the mapping
with its size check, the removal, the handle's closing, and the single fields read and
written in place (``Segment._get`` and ``Segment._put``).

A field shared with another process is written with one store of its whole width, through a
memoryview cast to its type: a reader in another process sees the old value or the new one,
never bytes of neither. ``struct.pack_into`` cannot be used on a shared segment: it first
zero-fills the bytes it packs into and only then converts and stores the value, so a reader
between the two sees 0 (a held 60 mN read as exactly 0 N once, on the sim bus).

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


#: The field types a segment reads and writes in place: native f64, u64 and u32.
FIELD_TYPES = ('d', 'Q', 'I')


class Segment:
    """
    A handle on a mapped segment: ``_buf`` is a memoryview of the whole of it.

    Subclasses call :meth:`_map_file` once; :meth:`close` unmaps (and is safe to call
    again), and the handle is a context manager.
    """

    _buf = None
    _map = None
    _fields = None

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
        self._fields = {kind: self._buf.cast(kind) for kind in FIELD_TYPES}

    def _get(self, kind, offset):
        """
        Return the field of type ``kind`` (one of :data:`FIELD_TYPES`) at byte ``offset``.

        :raises ValueError: when ``offset`` is not a multiple of the field's size.
        """
        view = self._fields[kind]
        index, rest = divmod(offset, view.itemsize)
        if rest:
            raise ValueError(f'{kind} field at offset {offset}: not aligned')
        return view[index]

    def _put(self, kind, offset, value):
        """
        Store ``value`` in the field of type ``kind`` at byte ``offset``, in one store.

        The value is converted first, so the field holds its old value until the store.

        :raises ValueError: when ``offset`` is not a multiple of the field's size.
        """
        view = self._fields[kind]
        index, rest = divmod(offset, view.itemsize)
        if rest:
            raise ValueError(f'{kind} field at offset {offset}: not aligned')
        view[index] = value

    def close(self):
        """Unmap the segment."""
        if self._buf is not None:
            for view in self._fields.values():
                view.release()
            self._fields = None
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
