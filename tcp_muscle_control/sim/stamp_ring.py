"""
The emulators' timestamp hook: rings of ``(sequence, CLOCK_MONOTONIC ns, tag)`` in shared memory.

A benchmark in another process needs the exact moment of every ADC answer and of every DAC
update, and which sample each DAC word answers; polling the sim bus counters only gives them
to within a poll interval. When a segment of this kind exists for a sim bus, the HX711
emulator records every conversion it answers and the TLV5628 emulator every channel update
here, and any process can read them back.

The segment is a file ``/dev/shm/tcp_muscle_stamps.<bus name>`` next to the sim bus. It is
never created by the nodes: whoever wants stamps (the pipeline benchmark, a test) creates it
before the nodes start (``StampRing(name, create=True)``); the emulators attach to it when
it is there (:meth:`StampRing.attach`) and record nothing otherwise, so ordinary runs pay
nothing.

Layout, little-endian: a 16-byte header (magic ``b'TCPS'``, u16 version, u16 streams, u32
depth, u32 padding), then per stream a u64 ``count`` (the sequence of the newest entry) and
``depth`` entries of three u64: ``sequence``, ``ns`` and ``tag``. Streams 0..4 are the
fingers' conversions (sequence = the bus's conversion count, tag 0); streams 5..12 are the
DAC channels' updates (sequence = the channel's update count, tag = the conversion count of
the finger the channel drives at the moment of the update, i.e. the newest sample read
before the word). Each stream has one writer, which writes the entry first (its sequence,
then its time and tag) and the count last, each field in one store
(:mod:`~tcp_muscle_control.sim.segment`); a reader reads an entry's sequence before and
after its time and tag, so an entry overwritten while it was read is seen as lost, never as
a wrong stamp.

This module never imports rclpy.
"""

import os
import struct

from tcp_muscle_control.sim import segment
from tcp_muscle_control.sim.segment import Segment, SizeMismatch
from tcp_muscle_control.sim.sim_bus import bus_directory, bus_path, N_CHANNELS, N_FINGERS

MAGIC = b'TCPS'
VERSION = 1
DEPTH = 2048
STREAMS = N_FINGERS + N_CHANNELS
DAC_BASE = N_FINGERS

_HEADER = struct.Struct('<4sHHII')
_ENTRY = struct.Struct('<QQQ')
_STREAM_SIZE = 8 + DEPTH * _ENTRY.size
SIZE = _HEADER.size + STREAMS * _STREAM_SIZE


def stamp_path(name):
    """Return the file of the stamp segment of sim bus ``name`` (the name is checked)."""
    bus_path(name)
    return os.path.join(bus_directory(), f'tcp_muscle_stamps.{name}')


def dac_stream(channel):
    """Return the stream index of DAC ``channel``'s updates."""
    return DAC_BASE + int(channel)


class StampRing(Segment):
    """
    A handle on the stamp segment of one sim bus.

    :param name: the sim bus name.
    :param create: True: create the segment fresh (it must not exist); False: attach.
    :raises FileExistsError: with ``create=True`` when it exists already.
    :raises FileNotFoundError: with ``create=False`` when it does not exist.
    """

    def __init__(self, name, create=False):
        self.name = name
        self.path = stamp_path(name)
        if create:
            data = bytearray(SIZE)
            _HEADER.pack_into(data, 0, MAGIC, VERSION, STREAMS, DEPTH, 0)
            if not segment.create_file(self.path, data):
                raise FileExistsError(f'{self.path}: a stamp segment exists already')
        try:
            self._map_file(self.path, SIZE)
        except SizeMismatch:
            raise FileNotFoundError(f'{self.path}: not a stamp segment of this layout') from None
        if _HEADER.unpack_from(self._buf, 0)[:4] != (MAGIC, VERSION, STREAMS, DEPTH):
            self.close()
            raise FileNotFoundError(f'{self.path}: not a stamp segment of this layout')

    @classmethod
    def attach(cls, name):
        """Return the stamp segment of sim bus ``name`` when one exists, else None."""
        try:
            return cls(name)
        except (FileNotFoundError, OSError):
            return None

    @staticmethod
    def unlink(name):
        """Remove the stamp segment of sim bus ``name`` (handles keep working until closed)."""
        segment.unlink(stamp_path(name))

    @staticmethod
    def _base(stream):
        if not 0 <= stream < STREAMS:
            raise IndexError(f'stamp stream {stream} out of range 0..{STREAMS - 1}')
        return _HEADER.size + stream * _STREAM_SIZE

    def record(self, stream, sequence, ns, tag=0):
        """Record entry ``sequence`` (>= 1) of ``stream``: the entry first, the count last."""
        base = self._base(stream)
        entry = base + 8 + (sequence % DEPTH) * _ENTRY.size
        self._put('Q', entry, sequence)
        self._put('Q', entry + 8, ns)
        self._put('Q', entry + 16, tag)
        self._put('Q', base, sequence)

    def count(self, stream):
        """Return the sequence of ``stream``'s newest entry (0: none)."""
        return self._get('Q', self._base(stream))

    def read_since(self, stream, after):
        """
        Return the entries of ``stream`` newer than sequence ``after``, oldest first.

        :return: ``(entries, lost)``: ``[(sequence, ns, tag), ...]`` and how many entries in
            that range were already overwritten.
        """
        base = self._base(stream)
        newest = self.count(stream)
        first = max(after + 1, newest - DEPTH + 1, 1)
        out, lost = [], first - (after + 1)
        for seq in range(first, newest + 1):
            entry = base + 8 + (seq % DEPTH) * _ENTRY.size
            if self._get('Q', entry) == seq:
                ns, tag = self._get('Q', entry + 8), self._get('Q', entry + 16)
                if self._get('Q', entry) == seq:
                    out.append((seq, ns, tag))
                    continue
            lost += 1
        return out, lost
