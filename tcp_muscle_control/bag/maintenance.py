"""
Make a bag whole again (:func:`reindex`) and describe one (:func:`info_text`).

``reindex BAG`` is rosbag2's verb for a bag whose recorder died. Here it rewrites the bag
from what it holds (:class:`~tcp_muscle_control.bag.storage.BagReader` reads a bag that was
not closed from the front of its files): every storage file again, MCAP with its summary and
footer so seeking readers (rosbags', ``ros2 bag info``) open it, sqlite3 as one ``.db3``
without its write-ahead log, and ``metadata.yaml`` with the counts, the split files and the
custom data (the parameter snapshot). A torn last record is not copied. A bag that was
closed is rewritten the same way, which changes nothing of its messages.

The new files are written beside the bag first (``.<bag>.reindex/``) and moved in one by
one over the old ones, ``metadata.yaml`` last, so a reindex that is itself interrupted
leaves a bag that still reads.
"""

import datetime
import os
from pathlib import Path
import shutil

from tcp_muscle_control.bag.convert import SNAPSHOT_KEY
from tcp_muscle_control.bag.storage import (bag_state, BagError, BagReader, BagWriter,
                                            QosSpec)
from tcp_muscle_control.bag.topics import PARAMETER_EVENTS_TOPIC


def reindex(path):
    """
    Rewrite the bag at ``path`` whole; return ``(before, after)`` :class:`BagReader` summaries.

    Each summary is a dict: ``files`` (:class:`~tcp_muscle_control.bag.storage.FileInfo`),
    ``messages``, ``not_closed`` (why, or '').

    :raises BagError: for a path that is not a bag directory, or a bag that cannot be read
        or written.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: reindex needs a bag directory')
    work = path.parent / f'.{path.name}.reindex'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    try:
        with BagReader(path, warn=False) as bag:
            before = _summary(bag)
            _, old_files, _, _ = bag_state(path)
            new = work / path.name
            writer = BagWriter(new, bag.storage_id)
            for name, info in bag.topics.items():
                writer.add_topic(name, info.msgtype, info.offered_qos, info.msgdef)
            for key, value in bag.custom_data.items():
                writer.set_custom_data(key, value)
            for k in range(len(bag.files)):
                if k:
                    writer.split()
                for item in bag.file_messages(k):
                    writer.write(item.topic, item.timestamp_ns, item.data)
            files = writer.files
            writer.close()
        _move_in(path, new, files, old_files, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    with BagReader(path, warn=False) as bag:
        return before, _summary(bag)


def _move_in(path, new, files, old_files, work):
    """Replace the bag's storage files by the new ones, metadata.yaml last."""
    aside = work / 'old'
    aside.mkdir()
    for name in files:
        target = path / name
        # A database's old write-ahead log must never meet the new database.
        for side in (target.with_name(name + '-wal'), target.with_name(name + '-shm')):
            if side.exists():
                os.replace(side, aside / side.name)
        os.replace(new / name, target)
    for old in old_files:
        if old.name not in files and old.exists():
            for side in (old, old.with_name(old.name + '-wal'), old.with_name(old.name + '-shm')):
                if side.exists():
                    os.replace(side, aside / side.name)
    os.replace(new / 'metadata.yaml', path / 'metadata.yaml')


def _summary(bag):
    return {'files': list(bag.files), 'messages': bag.message_count,
            'not_closed': bag.not_closed}


def _size(size):
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.1f} {unit}' if unit != 'B' else f'{size} B'
        size /= 1024.0
    return f'{size} B'


def _time(ns):
    stamp = datetime.datetime.fromtimestamp(ns // 1_000_000_000, datetime.timezone.utc)
    return f'{stamp:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ' \
        f'({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})'


def _qos(info):
    if not info.offered_qos:
        return 'none stored'
    texts = [f'{q.reliability}, {q.durability}, depth {q.depth}'
             for q in (QosSpec.from_rosbags(p) for p in info.offered_qos)]
    # One entry per publisher: the same profile of several publishers counted once.
    return '; '.join(text + (f' (x{texts.count(text)})' if texts.count(text) > 1 else '')
                     for text in dict.fromkeys(texts))


def info_text(path):
    """
    Describe a bag as ``ros2 bag info`` does, and say whether it was closed.

    Storage, files and sizes, duration, start and end, messages per topic with type and
    offered QoS, the parameter snapshot's presence; for a bag that was not closed, why,
    what was cut, and that ``reindex`` makes it whole.

    :raises BagError: for a bag that cannot be read.
    """
    lines = []
    with BagReader(path, warn=False) as bag:
        width = max((len(f.name) for f in bag.files), default=0)
        for k, f in enumerate(bag.files):
            head = 'Files:' if not k else ''
            lines.append(f'{head:19s}{f.name:{width}s}  {_size(f.size):>10s}  '
                         f'{f.count} messages' + (f'  ({f.cut})' if f.cut else ''))
        lines.append(f'{"Bag size:":19s}{_size(sum(f.size for f in bag.files))}')
        lines.append(f'{"Storage id:":19s}{bag.storage_id}')
        lines.append(f'{"ROS Distro:":19s}{bag.ros_distro or "unknown"}')
        duration = max(0, bag.end_ns - bag.start_ns - 1) if bag.message_count else 0
        lines.append(f'{"Duration:":19s}{duration / 1e9:.9f}s')
        if bag.message_count:
            lines.append(f'{"Start:":19s}{_time(bag.start_ns)}')
            lines.append(f'{"End:":19s}{_time(bag.end_ns - 1)}')
        lines.append(f'{"Messages:":19s}{bag.message_count}')
        for k, (name, info) in enumerate(sorted(bag.topics.items())):
            head = 'Topic information:' if not k else ''
            lines.append(f'{head:19s}Topic: {name} | Type: {info.msgtype} | Count: '
                         f'{info.count} | Serialization Format: cdr | QoS: {_qos(info)}')
        snapshot = bag.custom_data.get(SNAPSHOT_KEY)
        events = bag.topics.get(PARAMETER_EVENTS_TOPIC)
        controllers = sum(1 for line in (snapshot or '').splitlines()
                          if line and not line[0].isspace())
        lines.append(f'{"Parameters:":19s}' + (
            f'snapshot of {controllers} controller(s) in custom_data {SNAPSHOT_KEY}'
            if snapshot else 'no snapshot in custom_data')
            + (f'; {events.count} {PARAMETER_EVENTS_TOPIC} message(s)' if events else ''))
        if bag.not_closed:
            lines.append(f'{"Closed:":19s}no: {bag.not_closed}; reindex {bag.path} makes it '
                         'whole')
        else:
            lines.append(f'{"Closed:":19s}yes')
    return '\n'.join(lines)
