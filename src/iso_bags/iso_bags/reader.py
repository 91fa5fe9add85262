"""Opening and reading bags, with typed errors that say what is wrong.

Topic names: bags store fully qualified names ('/sensor_frame', '/rig2/sensor_frame'); a
relative name from the topic contract ('sensor_frame') matches '/sensor_frame' or, if that is
not there, the one topic in the bag that ends in '/sensor_frame'.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from .errors import BagCorruptError, BagError, BagNotFoundError, SuiteTypesError, \
    TopicNotFoundError
from .typestore import INTERFACES_PACKAGE, suite_typestore

__all__ = ['BagInfo', 'Bag', 'open_bag', 'resolve_topic']


@dataclasses.dataclass(frozen=True)
class BagInfo:
    """What a bag holds: topics with types and counts, time span (ns since epoch)."""

    path: Path
    storage: str
    topics: dict          # topic -> message type
    counts: dict          # topic -> message count
    start_ns: int
    end_ns: int
    message_count: int
    custom_data: dict = dataclasses.field(default_factory=dict)   # metadata.yaml's notes

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9


def _custom_data(path: Path) -> dict:
    """metadata.yaml's custom_data (the recorder's notes), {} if there is none."""
    meta = path / 'metadata.yaml'
    if not meta.is_file():
        return {}
    try:
        from ruamel.yaml import YAML
        info = YAML(typ='safe').load(meta.read_text()).get('rosbag2_bagfile_information', {})
    except Exception:
        return {}
    return dict(info.get('custom_data') or {})


def resolve_topic(available, wanted: str) -> str:
    """The bag topic that `wanted` names (see the module docstring); None if none does."""
    available = list(available)
    if wanted in available:
        return wanted
    absolute = wanted if wanted.startswith('/') else '/' + wanted
    if absolute in available:
        return absolute
    if not wanted.startswith('/'):
        matches = [t for t in available if t.endswith('/' + wanted)]
        if len(matches) == 1:
            return matches[0]
    return None


class Bag:
    """An open bag (use ``open_bag``). Iterate with ``raw_messages`` or ``messages``."""

    def __init__(self, path):
        self.path = Path(path)
        self.typestore = suite_typestore()
        if not self.path.exists():
            raise BagNotFoundError(f'{self.path}: no such bag (path does not exist)')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').exists():
            raise BagNotFoundError(f'{self.path}: not a rosbag2 bag (no metadata.yaml); '
                                   'if the recorder was killed, see docs/bags.md')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except ReaderError as error:
            raise BagCorruptError(f'{self.path}: cannot open bag, it is truncated or corrupt: '
                                  f'{error}') from None
        except FileNotFoundError as error:
            raise BagNotFoundError(f'{self.path}: {error}') from None
        except Exception as error:  # storage parsers raise struct/value/index errors
            raise BagCorruptError(f'{self.path}: bag is truncated or corrupt '
                                  f'({type(error).__name__}: {error})') from None
        self.connections = list(self._reader.connections)
        counts: dict[str, int] = {}
        topics: dict[str, str] = {}
        for c in self.connections:
            topics[c.topic] = c.msgtype
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        files = [self.path] if self.path.is_file() else list(self.path.iterdir())
        storage = 'mcap' if any(f.suffix == '.mcap' for f in files) else 'sqlite3'
        self.info = BagInfo(path=self.path, storage=storage, topics=topics,
                            counts=counts, start_ns=self._reader.start_time,
                            end_ns=self._reader.end_time,
                            message_count=self._reader.message_count,
                            custom_data=_custom_data(self.path))

    def close(self) -> None:
        self._reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- topics -------------------------------------------------------------------------
    def topic(self, wanted: str, msgtype: str | None = None) -> str:
        """The bag's name for topic `wanted`, checking its type if `msgtype` is given.

        Raises:
            SuiteTypesError: the bag has none of the suite's types, or the topic has another
                type or another definition of it than the installed iso_interfaces.
            TopicNotFoundError: the topic is not in the bag.
        """
        name = resolve_topic(self.info.topics, wanted)
        if name is None:
            if msgtype is not None and msgtype.startswith(INTERFACES_PACKAGE + '/') \
                    and not any(t.startswith(INTERFACES_PACKAGE + '/')
                                for t in self.info.topics.values()):
                raise SuiteTypesError(
                    f'{self.path}: bag has none of the suite\'s types ({msgtype} needed for '
                    f'{wanted}); its topics: {self._listing()}')
            raise TopicNotFoundError(f'{self.path}: no topic {wanted!r} in the bag; its topics: '
                                     f'{self._listing()}')
        if msgtype is not None:
            found = self.info.topics[name]
            if found != msgtype:
                raise SuiteTypesError(f'{self.path}: topic {name} has type {found}, '
                                      f'expected {msgtype}')
            expected_hash = self.typestore.hash_rihs01(msgtype)
            for c in self.connections:
                if c.topic == name and c.digest and c.digest != expected_hash:
                    raise SuiteTypesError(
                        f'{self.path}: topic {name} was recorded with another definition of '
                        f'{msgtype} (type hash {c.digest}, installed {expected_hash})')
        return name

    def _listing(self) -> str:
        if not self.info.topics:
            return '(none)'
        return ', '.join(f'{t} [{m}]' for t, m in sorted(self.info.topics.items()))

    # -- messages -------------------------------------------------------------------------
    def raw_messages(self, topics=None, start_ns: int | None = None, stop_ns: int | None = None):
        """Yield (topic, msgtype, timestamp_ns, raw CDR bytes) in bag-time order.

        Args:
            topics: bag topic names (as returned by ``topic``); None for all.
            start_ns, stop_ns: bag time window [start, stop), ns since epoch.
        Raises:
            BagCorruptError: the storage is truncated or corrupt part way.
        """
        conns = self.connections if topics is None else \
            [c for c in self.connections if c.topic in set(topics)]
        if not conns:
            return
        try:
            for conn, stamp, data in self._reader.messages(connections=conns, start=start_ns,
                                                           stop=stop_ns):
                yield conn.topic, conn.msgtype, stamp, data
        except BagError:
            raise
        except Exception as error:
            raise BagCorruptError(f'{self.path}: bag is truncated or corrupt while reading '
                                  f'({type(error).__name__}: {error})') from None

    def messages(self, topics=None, **window):
        """Yield (topic, timestamp_ns, message) with messages deserialized (rosbags objects)."""
        for topic, msgtype, stamp, data in self.raw_messages(topics, **window):
            try:
                message = self.typestore.deserialize_cdr(data, msgtype)
            except KeyError:
                raise SuiteTypesError(f'{self.path}: type {msgtype} of {topic} is not known '
                                      '(not a standard Jazzy or iso_interfaces type)') from None
            except Exception as error:
                raise BagCorruptError(f'{self.path}: message on {topic} at {stamp} ns cannot be '
                                      f'deserialized ({type(error).__name__}: {error})') from None
            yield topic, stamp, message


def open_bag(path) -> Bag:
    """Open a bag for reading; raises a BagError subclass naming the problem."""
    return Bag(path)
