"""Writing rosbag2 bags (metadata version 9) with rosbags, optionally split into files.

One ``BagWriter`` is one bag directory. Without splitting it is a plain rosbags ``Writer``.
With a split size or duration, every file is written by its own rosbags ``Writer`` (so each
file and its per-file metadata are exactly what rosbags produces) and moved into the bag
directory as ``<name>_<k>.<ext>``; ``close`` then writes one metadata.yaml that lists all
files, as rosbag2 does for split bags.

Durability (see docs/bags.md): ``flush()`` pushes what has been written to the disk (mcap:
closes the pending chunk and flushes the file; sqlite3: commits), so a killed writer loses at
most what came after the last flush. It relies on the storage objects of rosbags 0.11.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML

from .errors import BagWriteError
from .typestore import suite_typestore

__all__ = ['STORAGES', 'BagWriter', 'append_file', 'write_messages']

#: Storage plugins by the name the tools take; mcap is the default.
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_EXTENSIONS = {'mcap': '.mcap', 'sqlite3': '.db3'}


class BagWriter:
    """A rosbag2 bag being written.

    Args:
        path: bag directory to create (must not exist).
        storage: 'mcap' (default) or 'sqlite3'.
        split_size_bytes: start a new file once the current one holds this many bytes of
            message data (None: no size split).
        split_duration_s: start a new file once the current one spans this many seconds
            of message time (None: no duration split).
        typestore: the rosbags typestore (default: the suite's).
    """

    def __init__(self, path, storage: str = 'mcap', split_size_bytes: int | None = None,
                 split_duration_s: float | None = None, typestore=None):
        if storage not in STORAGES:
            raise BagWriteError(f'unknown storage {storage!r}: use one of {sorted(STORAGES)}')
        self.path = Path(path)
        if self.path.exists():
            raise BagWriteError(f'{self.path} exists already; a bag is never overwritten')
        if split_size_bytes is not None and split_size_bytes <= 0:
            raise BagWriteError(f'split size must be positive, got {split_size_bytes} bytes')
        if split_duration_s is not None and split_duration_s <= 0:
            raise BagWriteError(f'split duration must be positive, got {split_duration_s} s')
        self.storage = storage
        self.typestore = typestore or suite_typestore()
        self.split_size_bytes = split_size_bytes
        self.split_duration_ns = None if split_duration_s is None else int(split_duration_s * 1e9)
        self.split = split_size_bytes is not None or split_duration_s is not None
        self._topics: dict[str, tuple[str, object]] = {}   # topic -> (msgtype, qos list)
        self._connections: dict[str, object] = {}          # topic -> rosbags Connection
        self._files: list[dict] = []                       # closed split files' metadata
        self._writer: Writer | None = None
        self._file_index = 0
        self._file_bytes = 0
        self._file_start_ns: int | None = None
        self.message_count = 0
        self.closed = False
        self._custom_data: dict[str, str] = {}
        if self.split:
            self.path.mkdir(parents=True)
        self._open_file()

    # -- files ------------------------------------------------------------------------------
    def _file_dir(self, index: int) -> Path:
        return self.path / f'{self.path.name}_{index}'

    def _open_file(self) -> None:
        target = self._file_dir(self._file_index) if self.split else self.path
        writer = Writer(target, version=9, storage_plugin=STORAGES[self.storage])
        try:
            writer.open()
        except WriterError as error:
            raise BagWriteError(str(error)) from None
        self._writer = writer
        self._connections = {}
        for topic, (msgtype, qos) in self._topics.items():
            self._add_connection(topic, msgtype, qos)
        self._file_bytes = 0
        self._file_start_ns = None

    def _add_connection(self, topic, msgtype, qos) -> None:
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=qos)
        except (WriterError, KeyError) as error:
            raise BagWriteError(f'cannot add topic {topic} of type {msgtype}: {error}') from None

    def _close_file(self) -> None:
        """Close the current file; with splitting, move it into the bag directory."""
        self._writer.close()
        self._writer = None
        if not self.split:
            return
        directory = self._file_dir(self._file_index)
        yaml = YAML(typ='safe')
        info = yaml.load((directory / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        name = info['relative_file_paths'][0]
        os.replace(directory / name, self.path / name)
        shutil.rmtree(directory)
        self._files.append(info)
        self._file_index += 1

    # -- writing ----------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos=()) -> None:
        """Declare a topic (name as it will appear in the bag, e.g. '/sensor_frame')."""
        if topic in self._topics:
            if self._topics[topic][0] != msgtype:
                raise BagWriteError(f'topic {topic} already has type {self._topics[topic][0]}, '
                                    f'not {msgtype}')
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagWriteError(f'type {msgtype} of topic {topic} is not in the typestore '
                                '(standard Jazzy types and iso_interfaces)')
        self._topics[topic] = (msgtype, list(qos))
        self._add_connection(topic, msgtype, list(qos))

    @property
    def topics(self) -> dict[str, str]:
        return {topic: msgtype for topic, (msgtype, _) in self._topics.items()}

    def write(self, topic: str, timestamp_ns: int, data) -> None:
        """Write one serialized (CDR) message at bag time timestamp_ns (ns since epoch)."""
        if self.split and self._file_start_ns is not None and (
                (self.split_size_bytes is not None and self._file_bytes >= self.split_size_bytes)
                or (self.split_duration_ns is not None
                    and timestamp_ns - self._file_start_ns >= self.split_duration_ns)):
            self._close_file()
            self._open_file()
        try:
            connection = self._connections[topic]
        except KeyError:
            raise BagWriteError(f'topic {topic} was not added to {self.path}') from None
        self._writer.write(connection, int(timestamp_ns), data)
        if self._file_start_ns is None:
            self._file_start_ns = int(timestamp_ns)
        self._file_bytes += len(data)
        self.message_count += 1

    def write_message(self, topic: str, timestamp_ns: int, message) -> None:
        """Serialize a rosbags message object of the topic's type and write it."""
        msgtype = self._topics[topic][0]
        self.write(topic, timestamp_ns, self.typestore.serialize_cdr(message, msgtype))

    def flush(self) -> None:
        """Push everything written so far to the disk (see the module docstring)."""
        storage = getattr(self._writer, 'storage', None)
        if storage is None:
            return
        if self.storage == 'mcap':
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()

    def set_custom_data(self, key: str, value: str) -> None:
        """A key: value string pair for metadata.yaml's custom_data (rosbag2's place for a
        recorder's own notes; `ros2 bag info` shows it). Written at close."""
        if self.closed:
            raise BagWriteError(f'{self.path} is closed: custom data goes in before close')
        self._custom_data[str(key)] = str(value)

    def close(self) -> None:
        """Finish the bag: index/summary of the storage files and metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        for key, value in self._custom_data.items():
            self._writer.set_custom_data(key, value)
        self._close_file()
        if self.split:
            self._write_split_metadata()

    def _write_split_metadata(self) -> None:
        files = self._files
        first = files[0]
        counts: dict[str, int] = {}
        for info in files:
            for entry in info['topics_with_message_count']:
                name = entry['topic_metadata']['name']
                counts[name] = counts.get(name, 0) + entry['message_count']
        starts = [f['starting_time']['nanoseconds_since_epoch']
                  for f in files if f['message_count']]
        ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                for f in files if f['message_count']]
        start = min(starts) if starts else first['starting_time']['nanoseconds_since_epoch']
        end = max(ends) if ends else start
        topics = []
        for topic, (_msgtype, qos) in self._topics.items():
            meta = next(e['topic_metadata'] for e in first['topics_with_message_count']
                        if e['topic_metadata']['name'] == topic)
            topics.append({'topic_metadata': dict(meta, offered_qos_profiles=dump_qos_v9(qos)),
                           'message_count': counts.get(topic, 0)})
        info = dict(first)
        info.update({
            'relative_file_paths': [f['relative_file_paths'][0] for f in files],
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f['message_count'] for f in files),
            'topics_with_message_count': topics,
            'files': [f['files'][0] for f in files],
            'custom_data': dict(self._custom_data),
        })
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        tmp = self.path / 'metadata.yaml.tmp'
        with tmp.open('w') as stream:
            yaml.dump({'rosbag2_bagfile_information': info}, stream)
        os.replace(tmp, self.path / 'metadata.yaml')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_messages(path, messages, topics: dict[str, str], storage: str = 'mcap',
                   **options) -> Path:
    """Write (topic, timestamp_ns, rosbags message object) triples to a new bag.

    Args:
        topics: topic -> message type of every topic written.
    """
    with BagWriter(path, storage=storage, **options) as writer:
        for topic, msgtype in topics.items():
            writer.add_topic(topic, msgtype)
        for topic, stamp, message in messages:
            writer.write_message(topic, stamp, message)
    return Path(path)


def append_file(bag_path, topics: dict[str, str], messages, typestore=None) -> Path:
    """Add a storage file with new topics to an existing bag (rosbag2 bags may hold several
    files) and rewrite its metadata.yaml to list it.

    Args:
        bag_path: an existing bag directory (closed, with metadata.yaml).
        topics: topic -> message type of the new file; must not be in the bag yet.
        messages: iterable of (topic, timestamp_ns, CDR bytes).
    Returns:
        Path of the new storage file.
    """
    bag_path = Path(bag_path)
    meta_path = bag_path / 'metadata.yaml'
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    try:
        info = yaml.load(meta_path.read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError) as error:
        raise BagWriteError(f'{bag_path}: cannot append, metadata.yaml unreadable: {error}') \
            from None
    existing = {e['topic_metadata']['name'] for e in info['topics_with_message_count']}
    clash = sorted(set(topics) & existing)
    if clash:
        raise BagWriteError(f'{bag_path}: cannot append topics {clash}: already in the bag')
    storage = info['storage_identifier']
    index = 0
    while any((bag_path / f'{bag_path.name}_append{index}{ext}').exists()
              for ext in _EXTENSIONS.values()) or (
                  bag_path / f'{bag_path.name}_append{index}').exists():
        index += 1
    staging = bag_path / f'{bag_path.name}_append{index}'
    with BagWriter(staging, storage=storage, typestore=typestore) as writer:
        for topic, msgtype in topics.items():
            writer.add_topic(topic, msgtype)
        for topic, stamp, data in messages:
            writer.write(topic, stamp, data)
    new = yaml.load((staging / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    name = new['relative_file_paths'][0]
    os.replace(staging / name, bag_path / name)
    shutil.rmtree(staging)
    start = min(info['starting_time']['nanoseconds_since_epoch'],
                new['starting_time']['nanoseconds_since_epoch'])
    end = max(info['starting_time']['nanoseconds_since_epoch'] + info['duration']['nanoseconds'],
              new['starting_time']['nanoseconds_since_epoch'] + new['duration']['nanoseconds'])
    info['relative_file_paths'] = list(info['relative_file_paths']) + [name]
    info['files'] = list(info.get('files') or []) + new['files']
    info['topics_with_message_count'] = (list(info['topics_with_message_count'])
                                         + new['topics_with_message_count'])
    info['message_count'] = info['message_count'] + new['message_count']
    info['starting_time'] = {'nanoseconds_since_epoch': start}
    info['duration'] = {'nanoseconds': end - start}
    tmp = bag_path / 'metadata.yaml.tmp'
    with tmp.open('w') as stream:
        yaml.dump({'rosbag2_bagfile_information': info}, stream)
    os.replace(tmp, meta_path)
    return bag_path / name
