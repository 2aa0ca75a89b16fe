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
from io import BytesIO, StringIO
from pathlib import Path
import sqlite3
import struct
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
from rosbags.interfaces import (MessageDefinitionFormat, Qos, QosDurability,  # noqa: E402
                                QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, ReaderError, Writer, WriterError  # noqa: E402
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin  # noqa: E402
from rosbags.rosbag2.metadata import dump_qos_v9  # noqa: E402
from rosbags.rosbag2.storage_mcap import (Channel, McapWriter, PendingChunk,  # noqa: E402
                                          write_channel, write_record, write_string, zstd)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer  # noqa: E402
from rosbags.serde import SerdeError  # noqa: E402
from rosbags.typesys import (get_types_from_idl, get_types_from_msg, get_typestore,  # noqa: E402
                             Stores, TypesysError)
from rosbags.typesys.base import Nodetype  # noqa: E402
from ruamel.yaml import YAML  # noqa: E402

from tcp_muscle_control.contract import Qos as ContractQos  # noqa: E402

ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
STORAGE_IDS = ('mcap', 'sqlite3')
# rmw's "infinite" duration as rosbag2 writes it in offered_qos_profiles.
INFINITE_TIME = QosTime(9223372036, 854775807)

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


def _dump_yaml(data):
    # Round-trip mode keeps rosbag2's key order; a wide line keeps hashes on one line.
    yaml = YAML(typ='rt')
    yaml.default_flow_style = False
    yaml.width = 4096
    stream = StringIO()
    yaml.dump(data, stream)
    return stream.getvalue()


class _JazzyMcapStorage(McapWriter):
    """rosbags' MCAP storage with rosbag2's file name and channel metadata."""

    def __init__(self, path, compression):  # noqa: D107 - mirrors the parent's
        # Re-implemented rather than renamed afterwards: the parent opens the file at once.
        self.path = path / f'{path.name}_0.mcap'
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

    def add_connection(self, connection, offered_qos_profiles):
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


class _JazzySqliteStorage(Sqlite3Writer):
    """rosbags' sqlite3 storage with rosbag2's file name and ``ros_distro``."""

    SQLITE_SCHEMA = Sqlite3Writer.SQLITE_SCHEMA.replace("'rosbags'", f"'{ROS_DISTRO}'")

    def __init__(self, path, compression):  # noqa: D107 - mirrors the parent's
        if compression == CompressionMode.STORAGE:
            raise WriterError('sqlite3 storage does not compress')
        self.path = path / f'{path.name}_0.db3'
        self.conn = sqlite3.connect(f'file:{self.path}', uri=True)
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()


class _JazzyWriter(Writer):
    """rosbags' writer that stores rosbag2 Jazzy's metadata."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _JazzySqliteStorage,
                       StoragePlugin.MCAP: _JazzyMcapStorage}

    def metadata(self):
        """Return the ``rosbag2_bagfile_information`` mapping as rosbag2 writes it."""
        start = self.min_timestamp if self.max_timestamp else 0
        duration = max(0, self.max_timestamp - self.min_timestamp)
        count = sum(self.counts.values())
        name = self.storage.path.name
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
            'relative_file_paths': [name],
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self):
        info = self.metadata()
        self.storage.close(self.version, _dump_yaml(info).strip())
        self.storage = None
        tmp = self.metapath.with_suffix('.yaml.tmp')
        tmp.write_text(_dump_yaml({'rosbag2_bagfile_information': info}), 'utf8')
        tmp.replace(self.metapath)

    def flush_chunk(self):
        """Write the pending MCAP chunk to disk, so a crash loses less."""
        if isinstance(self.storage, McapWriter) and self.storage.chunk.bio.tell():
            self.storage.close_chunk()


class BagWriter:
    """
    Write a rosbag2 bag, MCAP (default) or sqlite3, with CDR-serialised messages.

    Topics are added on first use, with the message definition and RIHS01 hash of the Jazzy
    typestore and the QoS the publishers offered. Use as a context manager or call
    :meth:`close`; a bag that is never closed has no ``metadata.yaml``.

    :param path: bag directory to create (must not exist).
    :param storage: ``'mcap'`` or ``'sqlite3'``.
    :param compress: zstd-compress MCAP chunks (rosbag2's default); ignored for sqlite3.
    :raises BagError: when the directory exists or cannot be created.
    """

    def __init__(self, path, storage='mcap', compress=True):
        if storage not in STORAGE_IDS:
            raise BagError(f'storage must be one of {", ".join(STORAGE_IDS)}, got {storage!r}')
        self.path = Path(path)
        self.storage = storage
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = _JazzyWriter(self.path, version=METADATA_VERSION,
                                        storage_plugin=plugin)
            if storage == 'mcap' and compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f'{self.path}: cannot create bag: {exc}') from None
        self._connections = {}
        self._store = None
        self.closed = False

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
            conn = self._writer.add_connection(topic, msgtype, typestore=store,
                                               offered_qos_profiles=profiles)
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
        self._writer.write(self._connections[topic], int(timestamp_ns), bytes(data))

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

    def flush(self):
        """Put buffered MCAP messages on disk (a new chunk)."""
        self._writer.flush_chunk()

    @property
    def message_count(self):
        return sum(self._writer.counts.values())

    def close(self):
        """Write indexes and ``metadata.yaml``; safe to call twice."""
        if not self.closed:
            self.closed = True
            self._writer.close()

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
            IndexError, struct.error, sqlite3.Error, UnicodeDecodeError, EOFError)


class BagReader:
    """
    Read a rosbag2 bag directory (or a single ``.mcap``/``.db3`` file) without ROS.

    A bag recorded on a robot holds topics of any type. Types of the Jazzy typestore decode
    with it; any other type is decoded from the bag's own stored definition (MCAP schema,
    sqlite3 ``message_definitions``) when one of its topics is decoded, and a topic whose
    type cannot be decoded either way is left out of :meth:`decoded` and noted in
    :attr:`skipped` (the rest of the bag still reads). Topics that are not asked for are
    never decoded.

    :param path: the bag.
    :raises BagError: when the bag is missing, truncated, corrupt or of an unknown layout.
    """

    def __init__(self, path):
        self.path = Path(path)
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except _reader_errors() as exc:
            raise BagError(f'{self.path}: cannot read bag: {_reason(exc)}') from None
        self.topics = {}
        # Topic -> why decoded() left it out.
        self.skipped = {}
        self._store = None
        self._undecodable = {}
        try:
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
            self.custom_data = dict(self._reader.storage.metadata.custom or {}) if hasattr(
                self._reader.storage, 'metadata') else {}
        except _reader_errors() as exc:
            self.close()
            raise BagError(f'{self.path}: cannot read bag: {_reason(exc)}') from None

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
            for conn, stamp, data in self._reader.messages(connections=wanted):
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
        return YAML(typ='safe').load(meta.read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError) as exc:
        raise BagError(f'{path}: cannot read metadata.yaml: {_reason(exc)}') from None


def storage_of(path) -> Optional[str]:
    """Return ``'mcap'`` or ``'sqlite3'`` for a bag directory, from its metadata."""
    return read_metadata(path).get('storage_identifier')
