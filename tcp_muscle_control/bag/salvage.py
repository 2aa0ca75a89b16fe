"""
Read the storage files of a bag that was not closed: its recorder died, or the disk filled.

A killed recorder leaves MCAP files without their summary and footer (the last chunk may
be torn in the middle of a record) and sqlite3 files whose last transaction never
committed; ``metadata.yaml`` may be missing or tell how far the recording had got at its
last checkpoint. Seeking readers (rosbags', ``ros2 bag info``) need the summary; this
module reads the files from the front instead, as far as they hold whole records:

* MCAP (:func:`scan_mcap`): records are walked from the magic on; a record whose length
  runs past the end of the file, an unknown opcode (zeros of a block that was never
  written), a chunk that does not decompress to its stated size and checksum, or a chunk
  whose records do not fill it exactly, ends the file there, and the bytes from that record
  on are *cut*: reported, never decoded. A DataEnd or Footer record ends a file that was
  closed. Schema and channel records are taken inside and outside chunks (rosbags and libmcap
  place them differently).
* sqlite3 (:func:`scan_sqlite3`): the database is opened read-only, as sqlite3 opens it
  after a crash: only committed transactions are seen (the write-ahead log included).

Pure Python and the standard library: the chunk decompressor is passed in by the caller
(:mod:`.storage`), so this module needs neither rosbags nor ROS.
"""

from dataclasses import dataclass, field
import heapq
from pathlib import Path
import sqlite3
import struct
from typing import Callable, Dict, List, Optional, Tuple

MCAP_MAGIC = b'\x89MCAP0\r\n'
# MCAP opcodes (the MCAP specification, "Records").
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_DATA_END = 0x0F
_KNOWN_OPS = set(range(0x01, 0x11))
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')   # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQI')     # start, end, uncompressed size, uncompressed crc


class SalvageError(Exception):
    """A storage file holds nothing that can be read (not MCAP, empty, not a bag)."""


class _Torn(Exception):
    """A record is incomplete or does not parse: the file ends before it."""


@dataclass
class ChannelInfo:
    """An MCAP channel or sqlite3 topic, as its storage file describes it."""

    id: int
    topic: str
    msgtype: str
    encoding: str
    #: (format, text) of the message definition: format ``ros2msg``, ``ros2idl`` or ''.
    msgdef: Tuple[str, str]
    #: the offered QoS profiles as stored (rosbag2's YAML text), or ''.
    qos_text: str
    type_hash: str
    count: int = 0


@dataclass
class _Block:
    """Where messages sit in an MCAP file: a chunk, or a run of top-level messages."""

    offset: int
    length: int
    compression: Optional[str]   # None: top-level message records
    uncompressed_size: int = 0
    crc: int = 0
    start_ns: Optional[int] = None


@dataclass
class FileScan:
    """What one storage file holds, as far as it holds whole records."""

    path: Path
    size: int
    channels: Dict[int, ChannelInfo] = field(default_factory=dict)
    count: int = 0
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    #: True when the file ended with its summary (MCAP) or committed cleanly (sqlite3).
    closed: bool = False
    #: bytes at the end that were cut away (a torn or damaged record), and why.
    cut_bytes: int = 0
    cut_reason: str = ''
    blocks: List[_Block] = field(default_factory=list)

    def note_message(self, channel_id, stamp_ns):
        self.count += 1
        self.start_ns = stamp_ns if self.start_ns is None else min(self.start_ns, stamp_ns)
        self.end_ns = stamp_ns if self.end_ns is None else max(self.end_ns, stamp_ns)
        if channel_id in self.channels:
            self.channels[channel_id].count += 1


def _string(buf, pos):
    (size,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + size
    if end > len(buf):
        raise _Torn('string past the end of its record')
    return bytes(buf[pos + 4:end]).decode(), end


def _records(buf, pos, end):
    """Yield ``(opcode, body start, body end)`` of the records in ``buf[pos:end]``."""
    while pos < end:
        if end - pos < 9:
            raise _Torn(f'{end - pos} bytes, less than a record header')
        op = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        if op not in _KNOWN_OPS:
            raise _Torn(f'opcode 0x{op:02x} is not an MCAP record')
        if pos + 9 + length > end:
            raise _Torn(f'a record of {length} bytes runs {pos + 9 + length - end} bytes '
                        'past the end')
        yield op, pos + 9, pos + 9 + length
        pos += 9 + length


class _McapScanner:
    """Walk one MCAP file's records: schemas, channels, and where the messages are."""

    def __init__(self, scan, decompress):
        self.scan = scan
        self.decompress = decompress
        self.schemas = {}

    def schema(self, buf, pos):
        (sid,) = _U16.unpack_from(buf, pos)
        name, pos = _string(buf, pos + 2)
        encoding, pos = _string(buf, pos)
        data, _ = _string(buf, pos)
        self.schemas[sid] = (name, encoding, data)

    def channel(self, buf, pos):
        cid, sid = struct.unpack_from('<HH', buf, pos)
        topic, pos = _string(buf, pos + 4)
        encoding, pos = _string(buf, pos)
        (size,) = _U32.unpack_from(buf, pos)
        meta, end, pos = {}, pos + 4 + size, pos + 4
        while pos < end:
            key, pos = _string(buf, pos)
            meta[key], pos = _string(buf, pos)
        name, fmt, text = self.schemas.get(sid, ('', '', ''))
        if cid not in self.scan.channels:
            self.scan.channels[cid] = ChannelInfo(
                cid, topic, name, encoding, (fmt, text), meta.get('offered_qos_profiles', ''),
                meta.get('topic_type_hash', ''))

    def inner(self, buf, end, messages):
        """Take the records of ``buf`` (a chunk's, or the file's data section)."""
        for op, start, stop in _records(buf, 0, end):
            if op == OP_SCHEMA:
                self.schema(buf, start)
            elif op == OP_CHANNEL:
                self.channel(buf, start)
            elif op == OP_MESSAGE:
                if stop - start < _MESSAGE_HEAD.size:
                    raise _Torn('a message record shorter than its header')
                cid, _, stamp, _ = _MESSAGE_HEAD.unpack_from(buf, start)
                messages.append((cid, stamp))

    def chunk(self, data, offset, length):
        """Check one chunk; return its block and ``[(channel, stamp)]`` of its messages."""
        body = data[offset:offset + length]
        _, _, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        compression, pos = _string(body, _CHUNK_HEAD.size)
        (compressed,) = _U64.unpack_from(body, pos)
        if pos + 8 + compressed > len(body):
            raise _Torn('chunk data runs past its record')
        try:
            records = self.decompress(bytes(body[pos + 8:pos + 8 + compressed]),
                                      compression, size, crc)
        except Exception as exc:  # noqa: B902 - any decompressor's error: damaged data
            raise _Torn(f'chunk does not decompress: {exc}') from None
        if len(records) != size:
            raise _Torn('chunk decompresses to another size than it states')
        messages = []
        self.inner(memoryview(records), len(records), messages)
        return _Block(offset + pos + 8, compressed, compression, size, crc), messages


def scan_mcap(path, decompress: Callable):
    """
    Scan an MCAP file from the front, as far as it holds whole records.

    :param decompress: ``decompress(data, compression, size, crc) -> bytes`` for a chunk
        (raises on damaged data).
    :return: a :class:`FileScan`.
    :raises SalvageError: for an empty file or one that is not MCAP.
    """
    path = Path(path)
    data = memoryview(path.read_bytes())
    scan = FileScan(path, len(data))
    if not len(data):
        raise SalvageError(f'{path.name} is empty')
    if bytes(data[:8]) != MCAP_MAGIC:
        raise SalvageError(f'{path.name} is not an MCAP file')
    scanner = _McapScanner(scan, decompress)
    pos, end, run = 8, len(data), None
    try:
        while pos < end:
            # One record at a time, so a torn one is cut from its own start.
            op, start, stop = next(_records(data, pos, end))
            if op in (OP_DATA_END, OP_FOOTER):
                scan.closed = True
                break
            messages = []
            if op == OP_CHUNK:
                block, messages = scanner.chunk(data, start, stop - start)
                run = None
                if messages:
                    scan.blocks.append(block)
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                scanner.inner(data[pos:stop], stop - pos, messages)
                if op == OP_MESSAGE:
                    if run is None:
                        run = _Block(pos, 0, None)
                        scan.blocks.append(run)
                    run.length = stop - run.offset
            for cid, stamp in messages:
                scan.note_message(cid, stamp)
            if messages:
                first = min(stamp for _, stamp in messages)
                block = scan.blocks[-1]
                block.start_ns = first if block.start_ns is None else min(block.start_ns, first)
            pos = stop
    except (_Torn, struct.error, UnicodeDecodeError) as exc:
        scan.cut_bytes = end - pos
        scan.cut_reason = str(exc)
    return scan


def mcap_messages(scan, wanted, decompress):
    """
    Yield ``(channel id, stamp ns, data)`` of a scanned MCAP file in time order.

    Blocks are read in the order of their first stamp; a block's messages wait in a heap
    until no later block can hold an earlier one, so overlapping chunks (a message stamped
    earlier than it was written) still come out in order.

    :param wanted: channel ids to yield.
    """
    with open(scan.path, 'rb') as stream:
        heap, seq = [], 0
        for block in sorted(scan.blocks, key=lambda b: b.start_ns):
            while heap and heap[0][0] < block.start_ns:
                stamp, _, cid, data = heapq.heappop(heap)
                yield cid, stamp, data
            stream.seek(block.offset)
            raw = stream.read(block.length)
            if block.compression is not None:
                raw = decompress(raw, block.compression, block.uncompressed_size, block.crc)
            buf = memoryview(raw)
            for op, start, stop in _records(buf, 0, len(buf)):
                if op != OP_MESSAGE:
                    continue
                cid, _, stamp, _ = _MESSAGE_HEAD.unpack_from(buf, start)
                if cid in wanted:
                    seq += 1
                    heapq.heappush(heap, (stamp, seq, cid,
                                          bytes(buf[start + _MESSAGE_HEAD.size:stop])))
        while heap:
            stamp, _, cid, data = heapq.heappop(heap)
            yield cid, stamp, data


def _sqlite_connect(path):
    return sqlite3.connect(f'file:{path}?mode=ro', uri=True)


def scan_sqlite3(path):
    """
    Read a sqlite3 storage file's topics and committed messages' counts and times.

    :return: a :class:`FileScan` (``closed`` when the file holds rosbag2's metadata row,
        which the writer inserts when it closes the bag).
    :raises SalvageError: for a file that is not a rosbag2 sqlite3 database.
    """
    path = Path(path)
    scan = FileScan(path, path.stat().st_size)
    if not scan.size:
        raise SalvageError(f'{path.name} is empty')
    try:
        db = _sqlite_connect(path)
        try:
            tables = {r[0] for r in db.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not {'topics', 'messages'} <= tables:
                raise SalvageError(f'{path.name} has no rosbag2 tables')
            definitions = {}
            if 'message_definitions' in tables:
                definitions = {t: (e, d) for t, e, d in db.execute(
                    'SELECT topic_type, encoding, encoded_message_definition '
                    'FROM message_definitions')}
            columns = [r[1] for r in db.execute('PRAGMA table_info(topics)')]
            qos = 'offered_qos_profiles' if 'offered_qos_profiles' in columns else "''"
            digest = 'type_description_hash' if 'type_description_hash' in columns else "''"
            for cid, topic, msgtype, fmt, qos_text, type_hash in db.execute(
                    f'SELECT id, name, type, serialization_format, {qos}, {digest} '
                    'FROM topics ORDER BY id'):
                scan.channels[cid] = ChannelInfo(cid, topic, msgtype, fmt,
                                                 definitions.get(msgtype, ('', '')),
                                                 qos_text or '', type_hash or '')
            for cid, count in db.execute(
                    'SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id'):
                if cid in scan.channels:
                    scan.channels[cid].count = count
            scan.count, scan.start_ns, scan.end_ns = db.execute(
                'SELECT COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages').fetchone()
            scan.closed = 'metadata' in tables and db.execute(
                'SELECT COUNT(*) FROM metadata').fetchone()[0] > 0
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise SalvageError(f'{path.name}: {exc}') from None
    return scan


def sqlite3_messages(scan, wanted):
    """Yield ``(topic id, stamp ns, data)`` of a scanned sqlite3 file in time order."""
    db = _sqlite_connect(scan.path)
    try:
        for cid, stamp, data in db.execute(
                'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id'):
            if cid in wanted:
                yield cid, stamp, bytes(data)
    finally:
        db.close()
