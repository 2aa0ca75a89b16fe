"""
Read and write rosbag2 bags (MCAP and sqlite3) in the layout ``ros2 bag record`` writes on Jazzy.

Built on ``rosbags``' storage plugins. Its writer is close to what rosbag2 writes; the
differences from a bag that ``ros2 bag record`` leaves on Jazzy are closed here, so
``ros2 bag info`` and ``ros2 bag play`` treat the two alike:

* metadata ``version: 9`` with the QoS profiles as a YAML sequence of string enums
  (``reliability: reliable``), ``type_description_hash`` per topic (RIHS01) and
  ``ros_distro: jazzy`` (rosbags writes its own name there);
* storage files named ``<bag>_0.mcap`` / ``<bag>_0.db3``, as rosbag2's first split;
* MCAP: profile ``ros2``, ``ros2msg`` schemas, channel metadata ``offered_qos_profiles``
  *and* ``topic_type_hash`` (rosbag2_storage_mcap writes both), zstd-compressed chunks
  (libmcap's default, which ``ros2 bag record`` keeps), and the ``rosbag2`` metadata record;
* sqlite3: schema version 4 with ``ros_distro`` ``jazzy`` in the ``schema`` table,
  ``topics.type_description_hash`` and the ``message_definitions`` table.

The only field that still tells the two apart is the MCAP header's ``library`` string, which
names rosbags. Every reading error (missing or truncated file, corrupt record, bad metadata)
becomes :class:`BagError` with a one-line message.

This module is the package's only user of rosbags. Its writer subclasses rosbags' storage
plugins and writer (their constructors, ``metadata``, ``close``, the MCAP record helpers),
which are not rosbags' public API and change between releases, so the module checks at import
that the installed rosbags is a version it was tested with (:data:`TESTED_ROSBAGS`) and
refuses any other with :class:`RosbagsVersionError`, before importing rosbags.
"""

from collections import defaultdict
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from io import BytesIO
import os
from pathlib import Path
import re
import sqlite3
import struct
import sys
import threading
from typing import Optional

#: rosbags releases this module was tested with (the pin of requirements.txt and setup.py).
TESTED_ROSBAGS = ('0.11.9',)


class RosbagsVersionError(ImportError):
    """The installed rosbags is not a version the bag storage was tested with."""

    def __init__(self, found):
        super().__init__(
            f'the bag storage is tested with rosbags {", ".join(TESTED_ROSBAGS)} only, and '
            f"rosbags {found} is installed (it builds on rosbags' writer internals, which "
            f'change between releases): pip install rosbags=={TESTED_ROSBAGS[-1]}',
            name='rosbags')
        self.found = found
        self.wrong_version = True


def _check_rosbags_version():
    try:
        found = version('rosbags')
    except PackageNotFoundError:
        raise ModuleNotFoundError("No module named 'rosbags'", name='rosbags') from None
    if found not in TESTED_ROSBAGS:
        raise RosbagsVersionError(found)


_check_rosbags_version()

# Imported only once the version is known to be a tested one.
from rosbags.interfaces import (Connection, ConnectionExtRosbag2,  # noqa: E402
                                MessageDefinition, MessageDefinitionFormat, Qos,
                                QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, ReaderError, Writer, WriterError  # noqa: E402
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin  # noqa: E402
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos  # noqa: E402
from rosbags.rosbag2.storage_mcap import (Channel, decompress, McapWriter,  # noqa: E402
                                          PendingChunk, write_channel, write_record,
                                          write_string, zstd)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer  # noqa: E402
from rosbags.serde import SerdeError  # noqa: E402
from rosbags.typesys import (get_types_from_idl, get_types_from_msg, get_typestore,  # noqa: E402
                             Stores, TypesysError)
from rosbags.typesys.base import Nodetype  # noqa: E402
import yaml  # noqa: E402

from tcp_muscle_control.bag import salvage  # noqa: E402
from tcp_muscle_control.contract import Qos as ContractQos  # noqa: E402

ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
STORAGE_IDS = ('mcap', 'sqlite3')
# rmw's "infinite" duration as rosbag2 writes it in offered_qos_profiles.
INFINITE_TIME = QosTime(9223372036, 854775807)
#: ``custom_data`` key of the metadata a recorder writes while it records (removed when it
#: closes the bag): its presence says the bag was not closed.
RECORDING_KEY = 'tcp_muscle_control.recording'
STORAGE_EXTENSIONS = {'mcap': '.mcap', 'sqlite3': '.db3'}

_TYPESTORE = None


class BagError(Exception):
    """A bag cannot be read or written; the message says which bag and why."""


def typestore():
    """Get the Jazzy typestore: message definitions, RIHS01 hashes, CDR serde."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class UndecodableType(Exception):
    """A message type that neither the Jazzy typestore nor the bag's definitions describe."""


def definition_types(msgdef, msgtype):
    """
    Parse a stored message definition (MCAP schema, sqlite3 ``message_definitions``).

    :param msgdef: a rosbags ``MessageDefinition`` (``ros2msg`` or ``ros2idl``), or a
        ``.msg`` text (the type's own fields, optionally followed by its dependencies in
        rosbag2's ``====`` / ``MSG: pkg/msg/Name`` sections).
    :return: rosbags' typesdict of ``msgtype`` and the types it defines alongside.
    :raises UndecodableType: when there is no definition or it does not parse.
    """
    if isinstance(msgdef, str):
        fmt, text = MessageDefinitionFormat.MSG, msgdef
    elif msgdef is None:
        fmt, text = MessageDefinitionFormat.NONE, ''
    else:
        fmt, text = msgdef.format, msgdef.data
    if fmt == MessageDefinitionFormat.NONE or not text.strip():
        raise UndecodableType('no message definition stored for it')
    try:
        if fmt == MessageDefinitionFormat.MSG:
            return get_types_from_msg(text, msgtype)
        sep = '=' * 80 + '\n'
        if not text.startswith(f'{sep}IDL: '):
            return get_types_from_idl(text)
        types = {}
        for part in text.split(sep)[1:]:
            types.update(get_types_from_idl(part.split('\n', 1)[1]))
        return types
    except (TypesysError, ValueError, IndexError) as exc:
        raise UndecodableType(f'its stored definition does not parse: {_reason(exc)}') \
            from None


def extend_typestore(store, msgtype, msgdef):
    """
    Register ``msgtype`` from ``msgdef`` in ``store`` (a typestore), if it lacks it.

    Types ``store`` already has keep its definition. Afterwards ``msgtype`` and everything
    it refers to are known, or :class:`UndecodableType` says what is missing.
    """
    if msgtype in store.types:
        return store
    types = definition_types(msgdef, msgtype)
    if msgtype not in types:
        raise UndecodableType(f'its stored definition does not define {msgtype}')
    try:
        store.register({k: v for k, v in types.items() if k not in store.fielddefs})
        # Resolves every nested type: a definition without its dependencies fails here.
        store.generate_msgdef(msgtype, ros_version=2)
    except (TypesysError, KeyError, ValueError) as exc:
        raise UndecodableType(f'its stored definition is incomplete: {_reason(exc)}') \
            from None
    return store


def msg_references(text, msgtype):
    """
    Return the message types a ``.msg`` definition refers to (fields, arrays, sequences).

    :param text: the ``.msg`` text of ``msgtype`` (its own fields only).
    :raises TypesysError: when the text does not parse.
    """
    refs = []
    for _, fields in get_types_from_msg(text, msgtype).values():
        for _, (kind, detail) in fields:
            # (NAME, type) or (ARRAY / SEQUENCE, ((NAME, type), size)).
            ref = (kind, detail) if kind == Nodetype.NAME else detail[0] \
                if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) else None
            if ref is not None and ref[0] == Nodetype.NAME:
                refs.append(ref[1])
    return refs


@dataclass(frozen=True)
class QosSpec(ContractQos):
    """The contract's QoS (:class:`~tcp_muscle_control.contract.Qos`), as bags store it."""

    def to_rosbags(self):
        """Return the profile as a rosbags :class:`Qos`, as rosbag2 stores offered QoS."""
        return Qos(QosHistory.KEEP_LAST, self.depth,
                   QosReliability[self.reliability.upper()],
                   QosDurability[self.durability.upper()],
                   INFINITE_TIME, INFINITE_TIME, QosLiveliness.AUTOMATIC, INFINITE_TIME, False)

    @classmethod
    def from_rosbags(cls, qos):
        """Build from a rosbags :class:`Qos` (unknown policies fall back to the defaults)."""
        reliability = 'best_effort' if qos.reliability == QosReliability.BEST_EFFORT \
            else 'reliable'
        durability = 'transient_local' if qos.durability == QosDurability.TRANSIENT_LOCAL \
            else 'volatile'
        depth = qos.depth if qos.depth > 0 else 10
        return cls(reliability, durability, depth)


_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _dump_yaml(data):
    # Key order as given (rosbag2's); a wide line keeps hashes on one line. PyYAML's C
    # emitter writes the same text as ruamel's round-trip mode in a tenth of the time,
    # which counts when the metadata so far is written every checkpoint.
    return yaml.dump(data, Dumper=_YAML_DUMPER, sort_keys=False, width=4096,
                     default_flow_style=False, allow_unicode=True)


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class _JazzyMcapStorage(McapWriter):
    """rosbags' MCAP storage with rosbag2's file names and channel metadata, and checkpoints."""

    def __init__(self, path, compression, index=0):  # noqa: D107 - mirrors the parent's
        # Re-implemented rather than renamed afterwards: the parent opens the file at once.
        self.path = path / f'{path.name}_{index}.mcap'
        self.bio = self.path.open('xb')
        self.bio.write(b'\x89MCAP\x30\r\n')
        rec = BytesIO()
        write_string(rec, 'ros2')
        write_string(rec, 'rosbags (tcp_muscle_control, rosbag2 jazzy layout)')
        write_record(self.bio, 0x01, rec)
        self.schemas = []
        self.channels = []
        self.chunks = []
        self.chunk = PendingChunk(2 ** 63 - 1, 0, BytesIO(), defaultdict(list))
        if compression == CompressionMode.STORAGE:
            self.compression = 'zstd'
            self.compressor = zstd.compress
        else:
            self.compression = ''
            self.compressor = bytes
        self.message_start_time = 2 ** 63 - 1
        self.message_end_time = 0
        self.channel_stats = {}
        self.qos_texts = {}

    def add_connection(self, connection, offered_qos_profiles):
        self.qos_texts[connection.id] = offered_qos_profiles
        metadata = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            write_string(metadata, key)
            write_string(metadata, value)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format,
                                     metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def checkpoint(self):
        """
        Hand every message written so far to the OS: the pending chunk, flushed.

        :return: the file to sync to the disk (:class:`_Syncer` does it off this thread).
        """
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio.flush()
        return self.path

    def size(self):
        """Return the file's size so far, the pending chunk (uncompressed) included."""
        return self.bio.tell() + self.chunk.bio.tell()

    def abort(self):
        """Close after a failed write, without a summary: the file reads as not closed."""
        try:
            self.bio.close()
        except OSError:
            pass


class _JazzySqliteStorage(Sqlite3Writer):
    """
    rosbags' sqlite3 storage with rosbag2's file names and ``ros_distro``, and checkpoints.

    The database runs in write-ahead-log mode while recording (rosbag2's ``resilient``
    storage preset does the same): a checkpoint commits, and a killed recorder leaves every
    committed transaction readable, none half-written. Closing returns it to a rollback
    journal, so a closed bag is its ``.db3`` alone.
    """

    SQLITE_SCHEMA = Sqlite3Writer.SQLITE_SCHEMA.replace("'rosbags'", f"'{ROS_DISTRO}'")

    def __init__(self, path, compression, index=0):  # noqa: D107 - mirrors the parent's
        if compression == CompressionMode.STORAGE:
            raise WriterError('sqlite3 storage does not compress')
        self.path = path / f'{path.name}_{index}.db3'
        self.conn = sqlite3.connect(f'file:{self.path}', uri=True)
        self.conn.execute('PRAGMA journal_mode=WAL')
        # A commit is then in the log at once, safe from a killed process; the log is synced
        # to the disk off the recording thread (_Syncer), as an MCAP file is.
        self.conn.execute('PRAGMA synchronous=NORMAL')
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()
        self.qos_texts = {}

    def add_connection(self, connection, offered_qos_profiles):
        self.qos_texts[connection.id] = offered_qos_profiles
        super().add_connection(connection, offered_qos_profiles)

    def checkpoint(self):
        """
        Commit every message written so far (into the write-ahead log).

        :return: the file to sync to the disk: the log.
        """
        self.conn.commit()
        return self.path.with_name(self.path.name + '-wal')

    def size(self):
        """Return the database's size so far, uncommitted pages included."""
        (pages,), = self.conn.execute('PRAGMA page_count').fetchall()
        (page_size,), = self.conn.execute('PRAGMA page_size').fetchall()
        return pages * page_size

    def close(self, version, metadata):
        self.cursor.execute('INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)',
                            (version, metadata))
        self.conn.commit()
        self.conn.execute('PRAGMA journal_mode=DELETE')
        self.conn.close()

    def abort(self):
        """Close after a failed write: what was committed stays, the rest is rolled back."""
        try:
            self.conn.close()
        except sqlite3.Error:
            pass


class _Syncer:
    """
    Sync files to the disk in a thread of its own, so a slow disk never stalls the writer.

    ``fsync`` waits for the device; on the recording thread that wait would let the
    publishers' histories (reliable, keep last 10) overrun before the recorder takes their
    messages. The data is already with the OS (a killed recorder loses
    none of it); this only bounds what a power cut loses. Requests for a file still waiting
    are merged.
    """

    def __init__(self):
        self._wanted = []
        self._cond = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name='bag_syncer', daemon=True)
        self._thread.start()

    def request(self, path):
        with self._cond:
            if path not in self._wanted:
                self._wanted.append(path)
            self._cond.notify()

    def _run(self):
        while True:
            with self._cond:
                while not self._wanted and not self._stopped:
                    self._cond.wait()
                if not self._wanted:
                    return
                path = self._wanted.pop(0)
            try:
                _fsync(path)
            except OSError:
                pass  # a file the writer has since closed and removed, or a failed disk

    def stop(self):
        """Sync what is still asked for, then end the thread."""
        with self._cond:
            self._stopped = True
            self._cond.notify()
        self._thread.join()


class BagWriteError(BagError):
    """Writing a bag failed (no space, a file size limit): the bag so far stays readable."""


class _JazzyWriter(Writer):
    """rosbags' writer that stores rosbag2 Jazzy's metadata, in split files if asked."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _JazzySqliteStorage,
                       StoragePlugin.MCAP: _JazzyMcapStorage}

    def open(self):
        super().open()
        # Per file: [name, first stamp, last stamp, message count].
        self.files = [[self.storage.path.name, None, None, 0]]

    def write(self, connection, timestamp, data):
        super().write(connection, timestamp, data)
        stats = self.files[-1]
        stats[1] = timestamp if stats[1] is None else min(stats[1], timestamp)
        stats[2] = timestamp if stats[2] is None else max(stats[2], timestamp)
        stats[3] += 1

    def split(self):
        """Close the current storage file and go on in the next one (``<bag>_<k+1>``)."""
        old = self.storage
        old.close(self.version, _dump_yaml(self.metadata()).strip())
        self._sync(old.path)
        self.storage = None
        self.storage = self.STORAGE_PLUGINS[self.storage_plugin](
            self.path, self.compression_mode, len(self.files))
        added = set()
        for conn in self.connections:
            if conn.msgtype not in added:
                self.storage.add_msgtype(conn)
                added.add(conn.msgtype)
            self.storage.add_connection(conn, old.qos_texts[conn.id])
        self.files.append([self.storage.path.name, None, None, 0])

    def metadata(self, recording=False):
        """Return the ``rosbag2_bagfile_information`` mapping as rosbag2 writes it."""
        start = self.min_timestamp if self.max_timestamp else 0
        duration = max(0, self.max_timestamp - self.min_timestamp)
        count = sum(self.counts.values())
        custom = dict(self.custom_data)
        if recording:
            custom[RECORDING_KEY] = 'not closed: the recorder writes this until it closes ' \
                'the bag'
        return {
            'version': METADATA_VERSION,
            'storage_identifier': self.storage_plugin.name.lower(),
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': c.topic, 'type': c.msgtype,
                    'serialization_format': c.ext.serialization_format,
                    'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                    'type_description_hash': c.digest},
                 'message_count': self.counts[c.id]}
                for c in self.connections],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f[0] for f in self.files],
            'files': [{'path': name,
                       'starting_time': {'nanoseconds_since_epoch': first or 0},
                       'duration': {'nanoseconds': (last - first) if n else 0},
                       'message_count': n}
                      for name, first, last, n in self.files],
            'custom_data': custom or None,
            'ros_distro': ROS_DISTRO,
        }

    def write_metadata(self, recording):
        tmp = self.metapath.with_suffix('.yaml.tmp')
        tmp.write_text(_dump_yaml({'rosbag2_bagfile_information': self.metadata(recording)}),
                       'utf8')
        tmp.replace(self.metapath)

    def _sync(self, path):
        if getattr(self, 'syncer', None) is None:
            self.syncer = _Syncer()
        self.syncer.request(path)

    def checkpoint(self):
        """Put the data on disk, then the metadata so far (marked as not closed)."""
        self._sync(self.storage.checkpoint())
        self.write_metadata(recording=True)

    def close(self):
        info = self.metadata()
        path = self.storage.path
        self.storage.close(self.version, _dump_yaml(info).strip())
        self.storage = None
        self._sync(path)
        # Closing waits for the disk: the bag is all there when close() returns.
        self.stop_syncer()
        self.write_metadata(recording=False)

    def stop_syncer(self):
        syncer, self.syncer = getattr(self, 'syncer', None), None
        if syncer is not None:
            syncer.stop()

    def abort(self):
        self.stop_syncer()
        storage, self.storage = self.storage, None
        if storage is not None:
            storage.abort()


class BagWriter:
    """
    Write a rosbag2 bag, MCAP (default) or sqlite3, with CDR-serialised messages.

    Topics are added on first use, with the message definition and RIHS01 hash of the Jazzy
    typestore and the QoS the publishers offered. Use as a context manager or call
    :meth:`close`. :meth:`checkpoint` puts everything written so far on disk (an MCAP chunk,
    a sqlite3 commit) and the metadata so far, marked as not closed (:data:`RECORDING_KEY`),
    so a writer that dies loses only what came after its last checkpoint.

    :param path: bag directory to create (must not exist).
    :param storage: ``'mcap'`` or ``'sqlite3'``.
    :param compress: zstd-compress MCAP chunks (rosbag2's default); ignored for sqlite3.
    :param max_bag_duration_s: go on in a new file (``<bag>_1``, ``<bag>_2``, ...) when a
        message comes this long after the current file's first; None: one file.
    :param max_bag_size: go on in a new file when the current one has reached this many
        bytes; None: no limit.
    :raises BagError: when the directory exists or cannot be created.
    """

    def __init__(self, path, storage='mcap', compress=True, max_bag_duration_s=None,
                 max_bag_size=None):
        if storage not in STORAGE_IDS:
            raise BagError(f'storage must be one of {", ".join(STORAGE_IDS)}, got {storage!r}')
        self.path = Path(path)
        self.storage = storage
        self.max_bag_duration_ns = None if max_bag_duration_s is None else int(
            max_bag_duration_s * 1e9)
        self.max_bag_size = max_bag_size
        #: Splitting waits while this is set (a recorder still taking its snapshot).
        self.hold_split = False
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = _JazzyWriter(self.path, version=METADATA_VERSION,
                                        storage_plugin=plugin)
            if storage == 'mcap' and compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except (WriterError, OSError, sqlite3.Error) as exc:
            raise BagError(f'{self.path}: cannot create bag: {exc}') from None
        self._connections = {}
        self._store = None
        self.closed = False
        #: The write error that stopped the writer, or None.
        self.failed = None

    def _guard(self, action, *args):
        """Run a storage action; a failure closes the writer and raises BagWriteError."""
        if self.failed is not None:
            raise BagWriteError(self.failed)
        try:
            return action(*args)
        except (OSError, sqlite3.Error) as exc:
            where = self._writer.storage.path.name if self._writer.storage else self.path
            self.failed = f'{self.path}: cannot write {where}: {_reason(exc)}'
            self.closed = True
            self._writer.abort()
            try:
                # The metadata as far as the last checkpoint; may fail on a full disk too.
                self._writer.write_metadata(recording=True)
            except OSError:
                pass
            raise BagWriteError(self.failed) from None

    def _typestore_for(self, topic, msgtype, msgdef):
        if msgtype in typestore().types:
            return typestore()
        if self._store is None:
            self._store = get_typestore(Stores.ROS2_JAZZY)
        if msgtype in self._store.types:
            return self._store
        if msgdef is None:
            raise BagError(f'{topic}: type {msgtype} is not in the Jazzy typestore; give its '
                           'message definition')
        try:
            return extend_typestore(self._store, msgtype, msgdef)
        except UndecodableType as exc:
            raise BagError(f'{topic}: cannot store type {msgtype}: {exc}') from None

    def check_type(self, topic, msgtype, msgdef=None):
        """
        Check that ``msgtype`` can be stored (Jazzy's, or ``msgdef`` describes it).

        :raises BagError: naming the topic and the type when it cannot.
        """
        self._typestore_for(topic, msgtype, msgdef)

    def add_topic(self, topic, msgtype, offered_qos=(), msgdef=None):
        """
        Register ``topic`` (idempotent) and return its connection.

        :param msgtype: ROS 2 type name, e.g. ``std_msgs/msg/Float64``.
        :param offered_qos: :class:`QosSpec` or rosbags ``Qos`` profiles of the publishers.
        :param msgdef: for a type outside the Jazzy typestore: its definition (``.msg``
            text or a rosbags ``MessageDefinition`` read from another bag). It is stored
            with the topic (MCAP schema, sqlite3 ``message_definitions``) with its RIHS01
            hash, so readers can decode it.
        :raises BagError: for such a type without a usable definition.
        """
        conn = self._connections.get(topic)
        if conn is None:
            store = self._typestore_for(topic, msgtype, msgdef)
            profiles = [q.to_rosbags() if isinstance(q, QosSpec) else q for q in offered_qos]
            conn = self._guard(lambda: self._writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=profiles))
            self._connections[topic] = conn
        elif conn.msgtype != msgtype:
            raise BagError(f'{topic}: type {msgtype} differs from the recorded '
                           f'{conn.msgtype}')
        return conn

    def has_topic(self, topic):
        return topic in self._connections

    def write(self, topic, timestamp_ns, data, msgtype=None, offered_qos=(), msgdef=None):
        """
        Write one CDR-serialised message received at ``timestamp_ns`` (ns since the epoch).

        :param msgtype: needed only the first time a topic is written (with ``msgdef`` for
            a type outside the Jazzy typestore, see :meth:`add_topic`).
        """
        if topic not in self._connections:
            if msgtype is None:
                raise BagError(f'{topic}: unknown topic; give its msgtype')
            self.add_topic(topic, msgtype, offered_qos, msgdef)
        timestamp_ns = int(timestamp_ns)
        if self._split_due(timestamp_ns):
            self.split()
        self._guard(self._writer.write, self._connections[topic], timestamp_ns, bytes(data))

    def _split_due(self, timestamp_ns):
        if self.hold_split or not self._writer.files[-1][3]:
            return False
        if self.max_bag_duration_ns is not None and \
                timestamp_ns - self._writer.files[-1][1] >= self.max_bag_duration_ns:
            return True
        return self.max_bag_size is not None and \
            self._guard(self._writer.storage.size) >= self.max_bag_size

    def split(self):
        """Close the current storage file and go on in the next, as rosbag2 splits."""
        self._guard(self._writer.split)
        self._guard(self._writer.write_metadata, True)

    @property
    def files(self):
        """Return the storage file names written so far, in order."""
        return [f[0] for f in self._writer.files]

    def write_message(self, topic, timestamp_ns, msg, msgtype, offered_qos=(), msgdef=None):
        """Serialise a typestore message with the typestore and write it."""
        store = self._typestore_for(topic, msgtype, msgdef)
        data = store.serialize_cdr(msg, msgtype)
        self.write(topic, timestamp_ns, data, msgtype, offered_qos, msgdef)

    def types(self):
        """Return the message classes the writer knows (Jazzy and the added definitions)."""
        return (self._store or typestore()).types

    def set_custom_data(self, key, value):
        """Store ``key: value`` (strings) in the metadata's ``custom_data``."""
        self._writer.set_custom_data(str(key), str(value))

    def checkpoint(self):
        """Put every message so far on disk, then ``metadata.yaml`` marked as not closed."""
        self._guard(self._writer.checkpoint)

    @property
    def message_count(self):
        return sum(self._writer.counts.values())

    def close(self):
        """Write indexes and ``metadata.yaml``; safe to call twice (and after a failure)."""
        if not self.closed:
            self._guard(self._writer.close)
            self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass(frozen=True)
class BagMessage:
    """One message read from a bag: topic, type, receive time (ns) and CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes

    def decode(self, store=None):
        """Deserialise with ``store`` (default the Jazzy typestore; no ROS needed)."""
        return (store or typestore()).deserialize_cdr(self.data, self.msgtype)


@dataclass(frozen=True)
class TopicInfo:
    """
    A topic of a bag: name, type, message count, offered QoS and type hash.

    ``msgdef`` is the stored message definition (a rosbags ``MessageDefinition``), which
    :meth:`BagWriter.add_topic` takes to copy a topic of a type outside the Jazzy typestore.
    """

    name: str
    msgtype: str
    count: int
    offered_qos: tuple
    type_hash: str
    msgdef: object = None

    def qos(self):
        """Return the QoS a replaying publisher offers: the first recorded profile."""
        if self.offered_qos:
            return QosSpec.from_rosbags(self.offered_qos[0])
        return QosSpec()


def _reader_errors():
    # Everything rosbags, ruamel, sqlite3 or the OS raise on a damaged bag.
    return (ReaderError, SerdeError, OSError, KeyError, ValueError, TypeError, AssertionError,
            IndexError, struct.error, sqlite3.Error, UnicodeDecodeError, EOFError,
            salvage.SalvageError, yaml.YAMLError)


@dataclass(frozen=True)
class FileInfo:
    """
    One storage file of a bag: name, size (bytes), messages, first and last stamp (ns).

    ``cut`` says what was cut away at its end (a torn record), '' for nothing.
    """

    name: str
    size: int
    count: int
    start_ns: int
    end_ns: int
    cut: str = ''


_FMT = {'ros2msg': MessageDefinitionFormat.MSG, 'ros2idl': MessageDefinitionFormat.IDL,
        'omgidl': MessageDefinitionFormat.IDL}


def _split_index(path):
    match = re.search(r'_(\d+)$', path.stem)
    return int(match.group(1)) if match else -1


def storage_files(path, storage_id, meta=None):
    """
    Return a bag directory's storage files in order.

    Those ``metadata.yaml`` lists, then any further ``<bag>_<k>`` file of the storage on
    disk (a split the metadata did not reach).
    """
    ext = STORAGE_EXTENSIONS[storage_id]
    listed = [path / Path(p).name for p in (meta or {}).get('relative_file_paths') or ()]
    extra = sorted((p for p in path.glob(f'*{ext}') if p not in listed),
                   key=lambda p: (_split_index(p), p.name))
    return listed + extra


def _has_mcap_footer(path):
    with open(path, 'rb') as stream:
        stream.seek(0, os.SEEK_END)
        if stream.tell() < 37:
            return False
        stream.seek(-8, os.SEEK_END)
        return stream.read(8) == salvage.MCAP_MAGIC


def bag_state(path):
    """
    Tell how a bag can be read: ``(storage id, files, metadata or None, why not closed)``.

    A bag was not closed when its directory has storage files but no ``metadata.yaml``, its
    metadata carries :data:`RECORDING_KEY` (a recorder's checkpoint), an MCAP file has no
    footer, or a sqlite3 file still has its write-ahead log. The reason is '' for a bag that
    was closed.

    :raises BagError: for a path that is no bag, or metadata that does not parse.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: cannot read bag: no such file or directory')
    if path.is_file():
        storage_id = next((k for k, v in STORAGE_EXTENSIONS.items() if v == path.suffix), None)
        if storage_id is None:
            raise BagError(f'{path}: cannot read bag: not a .mcap or .db3 file')
        return storage_id, [path], None, _file_not_closed(path, storage_id)
    meta = None
    reason = ''
    if (path / 'metadata.yaml').exists():
        meta = read_metadata(path)
        storage_id = meta.get('storage_identifier')
        if storage_id not in STORAGE_EXTENSIONS:
            raise BagError(f'{path}: cannot read bag: storage {storage_id!r} is not '
                           f'{" or ".join(STORAGE_IDS)}')
        if RECORDING_KEY in (meta.get('custom_data') or {}):
            reason = "its metadata.yaml is a recorder's checkpoint"
    else:
        found = [k for k, ext in STORAGE_EXTENSIONS.items() if any(path.glob(f'*{ext}'))]
        if len(found) != 1:
            raise BagError(f'{path}: cannot read bag: no metadata.yaml and '
                           + ('no .mcap or .db3 file' if not found else 'files of both storages'))
        storage_id = found[0]
        reason = 'it has no metadata.yaml'
    files = storage_files(path, storage_id, meta)
    if meta is not None and not reason:
        missing = [f.name for f in files if not f.exists()]
        if missing:
            raise BagError(f'{path}: cannot read bag: storage file(s) missing: '
                           + ', '.join(missing))
        reason = next(filter(None, (_file_not_closed(f, storage_id) for f in files)), '')
    return storage_id, files, meta, reason


def _file_not_closed(path, storage_id):
    if storage_id == 'mcap':
        return '' if _has_mcap_footer(path) else f'{path.name} has no MCAP footer'
    wal = path.with_name(path.name + '-wal')
    return f'{path.name} still has its write-ahead log' if wal.exists() and \
        wal.stat().st_size else ''


class _SalvagedBag:
    """
    A bag read from the front of its storage files (:mod:`.salvage`), as rosbags' Reader.

    Offers what :class:`BagReader` uses of rosbags' Reader: ``connections`` (one per topic
    and type across the files), ``messages``, the times, counts and custom data.
    """

    def __init__(self, storage_id, files, meta):
        self.storage_id = storage_id
        self.scans = []
        self.problems = []
        for k, file in enumerate(files):
            try:
                self.scans.append(salvage.scan_mcap(file, decompress) if storage_id == 'mcap'
                                  else salvage.scan_sqlite3(file))
            except (salvage.SalvageError, FileNotFoundError) as exc:
                # A last split that the recorder had only begun: nothing in it yet.
                if k == 0 or k < len(files) - 1:
                    raise
                why = f'{file.name} is missing' if isinstance(exc, FileNotFoundError) \
                    else _reason(exc)
                self.problems.append(f'{why}: left out')
        # (topic, type) -> [its first file's channel, messages in all files]
        first = {}
        self.maps = []
        for scan in self.scans:
            ids = {}
            for cid, ch in scan.channels.items():
                key = (ch.topic, ch.msgtype)
                first.setdefault(key, [ch, 0])[1] += ch.count
                ids[cid] = key
            self.maps.append(ids)
        self.by_key = {}
        for k, (key, (ch, count)) in enumerate(first.items()):
            fmt, text = ch.msgdef
            self.by_key[key] = Connection(
                k + 1, ch.topic, ch.msgtype,
                MessageDefinition(_FMT.get(fmt, MessageDefinitionFormat.NONE), text),
                ch.type_hash, count,
                ConnectionExtRosbag2(ch.encoding or 'cdr', parse_qos(ch.qos_text)), None)
        self.connections = list(self.by_key.values())
        stamps = [s for scan in self.scans for s in (scan.start_ns, scan.end_ns)
                  if s is not None]
        self.message_count = sum(scan.count for scan in self.scans)
        self.start_time = min(stamps) if stamps else 2 ** 63 - 1
        self.end_time = max(stamps) + 1 if stamps else 0
        self.ros_distro = (meta or {}).get('ros_distro')
        self.custom = {k: v for k, v in ((meta or {}).get('custom_data') or {}).items()
                       if k != RECORDING_KEY}
        self.is_open = True

    def files(self):
        """Return a :class:`FileInfo` per file read."""
        return [FileInfo(scan.path.name, scan.size, scan.count, scan.start_ns or 0,
                         scan.end_ns or 0,
                         f'{scan.cut_bytes} bytes cut: {scan.cut_reason}'
                         if scan.cut_bytes else '')
                for scan in self.scans]

    def messages(self, connections=(), index=None):
        """
        Yield ``(connection, stamp, data)`` of ``connections`` (default all), file by file.

        :param index: read only the file of this index.
        """
        wanted = {(c.topic, c.msgtype) for c in connections or self.connections}
        for k, (scan, ids) in enumerate(zip(self.scans, self.maps)):
            if index is not None and k != index:
                continue
            cids = {cid for cid, key in ids.items() if key in wanted}
            items = salvage.mcap_messages(scan, cids, decompress) \
                if self.storage_id == 'mcap' else salvage.sqlite3_messages(scan, cids)
            for cid, stamp, data in items:
                yield self.by_key[ids[cid]], stamp, data

    def close(self):
        self.is_open = False


#: The "not closed" lines printed in this process (each once: a tool opens a bag often).
_WARNED = set()


class BagReader:
    """
    Read a rosbag2 bag directory (or a single ``.mcap``/``.db3`` file) without ROS.

    A bag recorded on a robot holds topics of any type. Types of the Jazzy typestore decode
    with it; any other type is decoded from the bag's own stored definition (MCAP schema,
    sqlite3 ``message_definitions``) when one of its topics is decoded, and a topic whose
    type cannot be decoded either way is left out of :meth:`decoded` and noted in
    :attr:`skipped` (the rest of the bag still reads). Topics that are not asked for are
    never decoded.

    A bag split into several files reads as one. A bag that was not closed (its recorder
    was killed, or its disk filled: see :func:`bag_state`) is read from the front of its
    files, as far as they hold whole records (:mod:`.salvage`); :attr:`not_closed` says
    why, and one line on stderr says so, once per process for the same line (``warn=False``
    leaves it out). ``reindex`` makes such a bag whole.

    :param path: the bag.
    :raises BagError: when the bag is missing, truncated, corrupt or of an unknown layout.
    """

    def __init__(self, path, warn=True):
        self.path = Path(path)
        self.topics = {}
        # Topic -> why decoded() left it out.
        self.skipped = {}
        self._store = None
        self._undecodable = {}
        self._reader = None
        try:
            self.storage_id, paths, meta, self.not_closed = bag_state(self.path)
            if self.not_closed:
                self._reader = _SalvagedBag(self.storage_id, paths, meta)
                self.files = self._reader.files()
                self.custom_data = dict(self._reader.custom)
            else:
                self._reader = Reader(self.path)
                self._reader.open()
                self.files = _closed_files(paths, meta, self._reader)
                self.custom_data = dict(self._reader.storage.metadata.custom or {}) \
                    if hasattr(self._reader.storage, 'metadata') else {}
            for conn in self._reader.connections:
                known = self.topics.get(conn.topic)
                count = conn.msgcount + (known.count if known else 0)
                qos = tuple(conn.ext.offered_qos_profiles) if hasattr(
                    conn.ext, 'offered_qos_profiles') else ()
                self.topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count, qos,
                                                    conn.digest or '',
                                                    getattr(conn, 'msgdef', None))
            self.start_ns = self._reader.start_time if self._reader.message_count else 0
            self.end_ns = self._reader.end_time if self._reader.message_count else 0
            self.ros_distro = self._reader.ros_distro
        except BagError:
            self.close()
            raise
        except _reader_errors() as exc:
            self.close()
            raise BagError(f'{self.path}: cannot read bag: {_reason(exc)}') from None
        line = self.not_closed_line()
        if line and warn and line not in _WARNED:
            _WARNED.add(line)
            print(line, file=sys.stderr)

    def not_closed_line(self):
        """Return the one-line warning for a bag that was not closed ('' for a closed one)."""
        if not self.not_closed:
            return ''
        cut = sum(1 for f in self.files if f.cut)
        left = getattr(self._reader, 'problems', [])
        return (f'warning: {self.path} was not closed ({self.not_closed}): reading the '
                f'{self.message_count} whole messages it holds'
                + (f', a torn record cut from {cut} file(s)' if cut else '')
                + ''.join(f'; {line}' for line in left)
                + f'; reindex {self.path} makes it whole')

    @property
    def message_count(self):
        return sum(t.count for t in self.topics.values())

    @property
    def duration_s(self):
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def messages(self, topics=None):
        """
        Yield :class:`BagMessage` in receive-time order.

        :param topics: names to read (default all).
        :raises BagError: when a record turns out to be damaged while reading.
        """
        wanted = [c for c in self._reader.connections if topics is None or c.topic in topics]
        if topics is not None and not wanted:
            return
        try:
            for conn, stamp, data in self._reader.messages(wanted):
                yield BagMessage(conn.topic, conn.msgtype, stamp, bytes(data))
        except _reader_errors() as exc:
            raise BagError(f'{self.path}: damaged bag: {_reason(exc)}') from None

    def file_messages(self, index):
        """
        Yield the :class:`BagMessage` of the storage file ``index`` alone, in time order.

        The bag is read from its files' fronts for this (as a bag that was not closed).
        """
        salvaged = self._reader if isinstance(self._reader, _SalvagedBag) else None
        try:
            if salvaged is None:
                _, paths, meta, _ = bag_state(self.path)
                salvaged = _SalvagedBag(self.storage_id, paths, meta)
            for conn, stamp, data in salvaged.messages(index=index):
                yield BagMessage(conn.topic, conn.msgtype, stamp, bytes(data))
        except _reader_errors() as exc:
            raise BagError(f'{self.path}: damaged bag: {_reason(exc)}') from None

    def typestore_for(self, msgtype):
        """
        Return a typestore that decodes ``msgtype``: Jazzy's, or one with the bag's types.

        :raises UndecodableType: when the bag has no usable definition of it.
        """
        if msgtype in typestore().types:
            return typestore()
        if self._store is not None and msgtype in self._store.types:
            return self._store
        if msgtype not in self._undecodable:
            msgdef = next((c.msgdef for c in self._reader.connections
                           if c.msgtype == msgtype), None)
            try:
                self._store = extend_typestore(
                    self._store or get_typestore(Stores.ROS2_JAZZY), msgtype, msgdef)
                return self._store
            except UndecodableType as exc:
                self._undecodable[msgtype] = str(exc)
        raise UndecodableType(self._undecodable[msgtype])

    def skipped_lines(self):
        """Return one line per topic :meth:`decoded` left out, saying why."""
        return [f'skipped {topic} ({self.topics[topic].msgtype}): {reason}'
                for topic, reason in sorted(self.skipped.items())]

    def decoded(self, topics=None):
        """
        Yield ``(BagMessage, message)`` pairs of ``topics`` (default all), deserialised.

        A topic of a type that cannot be decoded is skipped and noted in :attr:`skipped`.

        :raises BagError: for a damaged message of a decodable type.
        """
        stores = {}
        for name, info in self.topics.items():
            if topics is not None and name not in topics:
                continue
            try:
                stores[name] = self.typestore_for(info.msgtype)
            except UndecodableType as exc:
                self.skipped[name] = f'cannot decode it: {exc}'
        if not stores:
            return
        for item in self.messages(set(stores)):
            try:
                msg = item.decode(stores[item.topic])
            except _reader_errors() as exc:
                raise BagError(f'{self.path}: cannot decode a {item.msgtype} on {item.topic} '
                               f'at {item.timestamp_ns} ns: {_reason(exc)}') from None
            yield item, msg

    def close(self):
        reader, self._reader = getattr(self, '_reader', None), None
        if reader is not None and reader.is_open:
            try:
                reader.close()
            except _reader_errors():
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _reason(exc):
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def read_metadata(path):
    """Return the parsed ``metadata.yaml`` of a bag directory (``rosbag2_bagfile_information``)."""
    meta = Path(path) / 'metadata.yaml'
    try:
        return yaml.load(meta.read_text(), Loader=_YAML_LOADER)['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, yaml.YAMLError) as exc:
        raise BagError(f'{path}: cannot read metadata.yaml: {_reason(exc)}') from None


def _closed_files(paths, meta, reader):
    """Return a :class:`FileInfo` per file of a closed bag (from its metadata)."""
    entries = {Path(f.get('path', '')).name: f for f in (meta or {}).get('files') or ()}
    out = []
    for path in paths:
        entry = entries.get(path.name)
        if entry is None:
            count, start = reader.message_count, reader.start_time
            end = reader.end_time - 1 if count else 0
        else:
            count = entry.get('message_count', 0)
            start = entry.get('starting_time', {}).get('nanoseconds_since_epoch', 0)
            end = start + entry.get('duration', {}).get('nanoseconds', 0)
        out.append(FileInfo(path.name, path.stat().st_size, count, start if count else 0,
                            end if count else 0))
    return out


def storage_of(path) -> Optional[str]:
    """Return ``'mcap'`` or ``'sqlite3'`` for a bag directory, from its metadata."""
    return read_metadata(path).get('storage_identifier')
