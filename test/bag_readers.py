"""
Independent readers of the bags ``record`` writes: nothing of the package, nothing of rosbags.

* MCAP: the ``mcap`` and ``mcap-ros2-support`` packages (the ones Foxglove's tools use),
  decoding every message with the ``ros2msg`` schema stored in the file.
* sqlite3: the standard library's ``sqlite3`` and the definitions rosbag2 stores in the
  ``message_definitions`` table, decoded by ``mcap-ros2-support``'s CDR decoder (the same
  concatenated ``.msg`` format).
"""

import collections
from pathlib import Path
import sqlite3

from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory


def read_mcap(path):
    """Return ``({topic: count}, {topic: [decoded]})`` of every message in an MCAP bag."""
    counts, messages = collections.Counter(), collections.defaultdict(list)
    for file in sorted(Path(path).glob('*.mcap')):
        with open(file, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages():
                counts[channel.topic] += 1
                messages[channel.topic].append(decoded)
    return dict(counts), dict(messages)


def read_sqlite3(path):
    """Return ``({topic: count}, {topic: [decoded]})`` of every message in a sqlite3 bag."""
    counts, messages = collections.Counter(), collections.defaultdict(list)
    factory = DecoderFactory()
    for file in sorted(Path(path).glob('*.db3')):
        db = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
        try:
            definitions = dict(db.execute(
                'SELECT topic_type, encoded_message_definition FROM message_definitions '
                'WHERE encoding = ?', ('ros2msg',)))
            topics = {}
            for topic_id, name, msgtype, fmt in db.execute(
                    'SELECT id, name, type, serialization_format FROM topics'):
                schema = Schema(id=topic_id, name=msgtype, encoding='ros2msg',
                                data=definitions[msgtype].encode())
                topics[topic_id] = (name, factory.decoder_for(fmt, schema))
            for topic_id, data in db.execute(
                    'SELECT topic_id, data FROM messages ORDER BY timestamp'):
                name, decode = topics[topic_id]
                counts[name] += 1
                messages[name].append(decode(data))
        finally:
            db.close()
    return dict(counts), dict(messages)


def read_bag(path, storage):
    """Read a bag of ``storage`` (``mcap`` or ``sqlite3``) with the independent reader."""
    return (read_mcap if storage == 'mcap' else read_sqlite3)(path)
