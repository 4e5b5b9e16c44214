"""
rosbag2-compatible MCAP bags without rclpy: write, read, inspect, repair, convert, replay timing.

A bag is a directory (``metadata.yaml`` plus one or more storage files) or a single storage file.
What we write is what ``ros2 bag`` writes with the MCAP storage plugin:

* MCAP profile ``ros2``; one schema per type, encoding ``ros2msg``, whose text is the type's
  ``.msg`` file followed by every type it depends on (``===`` separator, ``MSG: pkg/Type``);
* one channel per topic, message encoding ``cdr`` (the bytes rmw hands over, unchanged), with
  rosbag2's channel metadata ``offered_qos_profiles`` (YAML list of the publishers' QoS) and
  ``topic_type_hash`` (the RIHS01 hash rosidl generated for the installed type);
* ``metadata.yaml`` version 8 (Jazzy) with per-file information, written when the bag is closed;
* files split by size or duration, named ``<bag>_<index>.mcap``; chunks compressed zstd, lz4 or
  not at all.

Every finished chunk goes straight to the operating system (no user-space buffer), so a recorder
killed with SIGKILL leaves a file whose chunks up to the last one are readable; :func:`check_bag`
reports such a file and :func:`rewrite_bag` writes a repaired copy.

Reading accepts what rosbag2 wrote: single files, split bags with or without ``metadata.yaml``,
unfinished or damaged MCAP files (every intact chunk is used), and sqlite3 ``.db3`` bags, which are
opened without ever writing beside the source.
"""

from dataclasses import dataclass, field
import heapq
import io
import itertools
import os
from pathlib import Path
import re
import shutil
import sqlite3
import struct
import tempfile
import time
from typing import Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple
import zlib

from macn_nav.events import DECISION_TOPIC, EPISODE_TOPIC, WEIGHTS_TOPIC
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer as McapWriter
import yaml

DEFAULT_TOPICS = ('/scan', '/cmd_vel', '/odom', '/clock') + tuple(
    '/' + name for name in (DECISION_TOPIC, EPISODE_TOPIC, WEIGHTS_TOPIC))
"""What ``macn_bag record`` records when no topic is named: every topic macn_nav uses."""

METADATA_VERSION = 8
"""rosbag2 metadata version we write (Jazzy): per-file info, type hashes, ros_distro."""

ROS_DISTRO = 'jazzy'
SERIALIZATION_FORMAT = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
MCAP_PROFILE = 'ros2'
LIBRARY = 'macn_nav.bags (mcap-python)'
COMPRESSIONS = ('zstd', 'lz4', 'none')

_MAGIC = b'\x89MCAP0\r\n'
_DEFINITION_SEPARATOR = '=' * 80
_INFINITE_DURATION = (9223372036, 854775807)
# What Foxy-era rmw implementations reported as 'infinite'; rosbag2 reads them as infinite too.
_FOXY_INFINITE_DURATIONS = ((2147483647, 4294967295), (2147483647, 2147483647))
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
# rmw enum values <-> the names rosbag2 writes from metadata version 9 on; we read both forms.
_QOS_POLICY_NAMES = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
                   'best_available'),
}


class BagError(Exception):
    """A bag that cannot be written or read as asked; the message says which file and why."""


# ---------------------------------------------------------------------------------------------
# QoS as rosbag2 stores it


@dataclass(frozen=True)
class QosOffer:
    """One publisher's offered QoS, with rmw's enum values (the same numbers rclpy uses)."""

    history: int = 1
    """1 keep_last, 2 keep_all (0 system default)."""

    depth: int = 10
    """Queue depth for keep_last."""

    reliability: int = 1
    """1 reliable, 2 best_effort."""

    durability: int = 2
    """1 transient_local, 2 volatile."""

    deadline: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec); rmw reports 'none' as 9223372036 s 854775807 ns."""

    lifespan: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec)."""

    liveliness: int = 1
    """1 automatic, 3 manual_by_topic."""

    liveliness_lease_duration: Tuple[int, int] = _INFINITE_DURATION
    """(sec, nsec)."""

    avoid_ros_namespace_conventions: bool = False
    """Whether the topic name skips ROS name mangling."""

    def to_dict(self) -> dict:
        """Return the mapping rosbag2 writes for metadata versions up to 8 (enums as integers)."""
        def duration(value):
            return {'sec': int(value[0]), 'nsec': int(value[1])}
        return {
            'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
            'durability': self.durability, 'deadline': duration(self.deadline),
            'lifespan': duration(self.lifespan), 'liveliness': self.liveliness,
            'liveliness_lease_duration': duration(self.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, entry: dict) -> 'QosOffer':
        """Parse one entry of ``offered_qos_profiles``; policies may be numbers or names."""
        def policy(name):
            value = entry.get(name, getattr(cls, name))
            if isinstance(value, str):
                names = _QOS_POLICY_NAMES[name]
                if value not in names:
                    raise BagError(f'unknown QoS {name} {value!r}')
                return names.index(value)
            return int(value)

        def duration(name):
            value = entry.get(name)
            if value is None:
                return _INFINITE_DURATION
            pair = int(value['sec']), int(value['nsec'])
            return _INFINITE_DURATION if pair in _FOXY_INFINITE_DURATIONS else pair
        return cls(
            history=policy('history'), depth=int(entry.get('depth', 0)),
            reliability=policy('reliability'), durability=policy('durability'),
            deadline=duration('deadline'), lifespan=duration('lifespan'),
            liveliness=policy('liveliness'),
            liveliness_lease_duration=duration('liveliness_lease_duration'),
            avoid_ros_namespace_conventions=bool(entry.get('avoid_ros_namespace_conventions')))

    def describe(self) -> str:
        """Short human form, e.g. ``reliable, volatile, keep_last 10``."""
        def name(policy, value):
            names = _QOS_POLICY_NAMES[policy]
            return names[value] if 0 <= value < len(names) else str(value)
        history = name('history', self.history)
        if self.history == 1:
            history += f' {self.depth}'
        return (f"{name('reliability', self.reliability)}, "
                f"{name('durability', self.durability)}, {history}")


def qos_offers_to_yaml(offers: Iterable[QosOffer]) -> str:
    """``offered_qos_profiles`` text as rosbag2 writes it ('' for no publishers)."""
    entries = [offer.to_dict() for offer in offers]
    if not entries:
        return ''
    return yaml.safe_dump(entries, sort_keys=False, default_flow_style=False).rstrip('\n')


def qos_offers_from_yaml(text: str) -> List[QosOffer]:
    """Parse ``offered_qos_profiles`` (either numeric or named enums); '' gives []."""
    if not text or not text.strip():
        return []
    try:
        entries = yaml.safe_load(text)
        return [QosOffer.from_dict(entry) for entry in entries or []]
    except (yaml.YAMLError, TypeError, KeyError, ValueError, AttributeError) as error:
        raise BagError(f'offered_qos_profiles is not rosbag2 QoS YAML: {error}') from error


def playback_qos(offers: List[QosOffer]) -> QosOffer:
    """
    Choose the QoS to replay a topic with: the recorded offer if all publishers agreed.

    Mixed offers give the default QoS.

    Like ``ros2 bag play``, history is reset to keep_last 10 (history does not affect matching).
    """
    compatible = {(o.reliability, o.durability, o.deadline, o.liveliness,
                   o.liveliness_lease_duration) for o in offers}
    if len(compatible) != 1:
        return QosOffer()
    first = offers[0]
    return QosOffer(reliability=first.reliability, durability=first.durability,
                    deadline=first.deadline, lifespan=first.lifespan,
                    liveliness=first.liveliness,
                    liveliness_lease_duration=first.liveliness_lease_duration)


# ---------------------------------------------------------------------------------------------
# Interface definitions from the installed share/ directories


def normalize_type(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``; anything else is a BagError."""
    parts = type_name.strip().split('/')
    if len(parts) == 2 and all(parts):
        return f'{parts[0]}/msg/{parts[1]}'
    if len(parts) == 3 and all(parts) and parts[1] in ('msg', 'srv', 'action'):
        return type_name.strip()
    raise BagError(f'{type_name!r} is not a ROS interface type name (pkg/msg/Type)')


def _share_dirs() -> List[Path]:
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '')
    return [Path(prefix) / 'share' for prefix in prefixes.split(os.pathsep) if prefix]


_SERVICE_EVENT = re.compile(r'([^/]+)/srv/([A-Za-z0-9]+)_Event')


def _interface_file(type_name: str, suffix: str) -> Optional[Path]:
    """
    Find an installed interface file: ``pkg/msg/T`` -> ``share/pkg/msg/T<suffix>``.

    A service event ``pkg/srv/S_Event`` is described by its service: ``share/pkg/srv/S<suffix>``.
    """
    package, kind, name = normalize_type(type_name).split('/')
    event = _SERVICE_EVENT.fullmatch(normalize_type(type_name))
    if event is not None:
        name = event.group(2)
        suffix = '.srv' if suffix == '.msg' else suffix
    for share in _share_dirs():
        candidate = share / package / kind / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    return None


def _field_types(package: str, text: str) -> List[str]:
    """Full names (``pkg/msg/Type``) of the non-primitive field types a ``.msg`` text uses."""
    found = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or line.startswith('---'):
            continue
        base = re.split(r'[\[<]', line.split()[0], maxsplit=1)[0]
        if base in _PRIMITIVE_TYPES:
            continue
        if '/' in base:
            found.append(normalize_type(base))
        elif base == 'Header':
            found.append('std_msgs/msg/Header')
        else:
            found.append(f'{package}/msg/{base}')
    return found


def message_definition(type_name: str) -> str:
    """
    Return the ``ros2msg`` schema text of an installed message type, dependencies included.

    Dependencies follow rosbag2's order (depth first, each level sorted, each type once), under
    ``MSG: pkg/Type`` headers. A service event ``pkg/srv/S_Event`` gets the ``.srv`` text, as
    rosbag2 writes it. Raises BagError when the type or a dependency is not installed.
    """
    root = normalize_type(type_name)
    sections = []
    seen = {root}

    def read(name):
        path = _interface_file(name, '.msg')
        if path is None:
            searched = os.pathsep.join(map(str, _share_dirs())) or 'AMENT_PREFIX_PATH unset'
            raise BagError(f'{name} is not installed: no definition file under {searched}')
        return path.read_text()

    def visit(name, text):
        for dependency in sorted(set(_field_types(name.split('/')[0], text))):
            if dependency in seen:
                continue
            seen.add(dependency)
            dependency_text = read(dependency)
            package, _, short = dependency.split('/')
            sections.append(f'{_DEFINITION_SEPARATOR}\nMSG: {package}/{short}\n{dependency_text}')
            visit(dependency, dependency_text)

    root_text = read(root)
    visit(root, root_text)
    return '\n'.join([root_text] + sections)


def type_description_hash(type_name: str) -> str:
    """RIHS01 hash of an installed type, from the description rosidl generated ('' if none)."""
    import json

    path = _interface_file(type_name, '.json')
    if path is None:
        return ''
    wanted = normalize_type(type_name)
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == wanted:
            return entry.get('hash_string', '')
    return ''


def _service_event_definition(type_name: str, text: str) -> Optional[Tuple[str, str]]:
    """
    Rebuild the Event message of a service from the ``.srv`` text rosbag2 stores for it.

    The Event is ``ServiceEventInfo info, Request[<=1] request, Response[<=1] response``. The
    parser we use rejects ``_`` in type names, so the rebuilt types are named ``XEvent``,
    ``XRequest``, ``XResponse`` (names do not change the CDR layout). Returns
    ``(schema name, text)``; None when ``type_name`` is no service event or ``text`` no ``.srv``.
    """
    match = _SERVICE_EVENT.fullmatch(type_name)
    if match is None:
        return None
    package, service = match.groups()
    own, _, nested = text.partition(f'\n{_DEFINITION_SEPARATOR}\n')
    request, separator, response = ('\n' + own).partition('\n---\n')
    if not separator:
        return None
    try:
        info = message_definition('service_msgs/msg/ServiceEventInfo')
    except BagError:
        return None
    parts = [
        f'service_msgs/ServiceEventInfo info\n{service}Request[<=1] request\n'
        f'{service}Response[<=1] response\n',
        f'MSG: {package}/{service}Request\n{request}\n',
        f'MSG: {package}/{service}Response\n{response}\n',
        f'MSG: service_msgs/ServiceEventInfo\n{info}',
    ] + ([nested] if nested else [])
    return f'{package}/msg/{service}Event', f'\n{_DEFINITION_SEPARATOR}\n'.join(parts)


def _definition_for(type_name: str,
                    stored: Dict[str, Tuple[str, str]]) -> Optional[Tuple[str, str]]:
    """Return (encoding, text) for a type: what the bag stored, else the installed one."""
    service = re.sub(r'_Event$', '', type_name) if '/srv/' in type_name else type_name
    for candidate in (type_name, service):
        if stored.get(candidate, ('', ''))[0]:
            return stored[candidate]
    try:
        return SCHEMA_ENCODING, message_definition(type_name)
    except BagError:
        return None


# ---------------------------------------------------------------------------------------------
# Bag metadata (metadata.yaml)


@dataclass(frozen=True)
class TopicInfo:
    """A topic as rosbag2 describes it in metadata.yaml and in MCAP channel metadata."""

    name: str
    """Topic name, e.g. ``/scan``."""

    type_name: str
    """Interface type, e.g. ``sensor_msgs/msg/LaserScan``."""

    offered_qos_profiles: str = ''
    """YAML list of the publishers' QoS (:func:`qos_offers_to_yaml`), '' if unknown."""

    type_description_hash: str = ''
    """RIHS01 hash of the type, '' if unknown (as in some rosbag2 bags)."""

    serialization_format: str = SERIALIZATION_FORMAT
    """Message encoding; rosbag2 uses ``cdr``."""


@dataclass(frozen=True)
class FileInfo:
    """One storage file of a bag."""

    path: str
    """File name relative to the bag directory."""

    starting_time: int
    """Log time of the first message, ns (0 when empty)."""

    duration: int
    """Last minus first log time, ns."""

    message_count: int
    """Messages in this file."""


@dataclass(frozen=True)
class BagMetadata:
    """The content of a rosbag2 ``metadata.yaml``."""

    storage_identifier: str
    """``mcap`` or ``sqlite3``."""

    files: Tuple[FileInfo, ...]
    """Storage files in play order."""

    topics: Tuple[Tuple[TopicInfo, int], ...]
    """Every topic with its message count."""

    version: int = METADATA_VERSION
    """rosbag2 metadata format version."""

    ros_distro: str = ROS_DISTRO
    """Distribution that wrote the bag."""

    custom_data: Dict[str, str] = field(default_factory=dict)
    """Free key/value pairs (rosbag2 ``--custom-data``)."""

    @property
    def message_count(self) -> int:
        """Messages in the whole bag."""
        return sum(info.message_count for info in self.files)

    @property
    def starting_time(self) -> int:
        """Log time of the first message, ns."""
        times = [info.starting_time for info in self.files if info.message_count]
        return min(times) if times else 0

    @property
    def duration(self) -> int:
        """Last minus first log time, ns."""
        ends = [info.starting_time + info.duration for info in self.files if info.message_count]
        return max(ends) - self.starting_time if ends else 0

    def to_yaml(self, top_level: bool = True) -> str:
        """
        Return ``metadata.yaml`` text that ``ros2 bag`` (Jazzy) reads.

        ``top_level=False`` leaves out the ``rosbag2_bagfile_information`` key, as rosbag2 does
        for the copy it keeps inside each file (MCAP metadata ``rosbag2``, db3 table metadata).
        """
        def topic_entry(topic, count):
            return {'topic_metadata': {
                'name': topic.name, 'type': topic.type_name,
                'serialization_format': topic.serialization_format,
                'offered_qos_profiles': topic.offered_qos_profiles,
                'type_description_hash': topic.type_description_hash,
            }, 'message_count': count}
        document = {
            'version': self.version,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time},
            'message_count': self.message_count,
            'topics_with_message_count': [topic_entry(t, c) for t, c in self.topics],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [info.path for info in self.files],
            'files': [{'path': info.path,
                       'starting_time': {'nanoseconds_since_epoch': info.starting_time},
                       'duration': {'nanoseconds': info.duration},
                       'message_count': info.message_count} for info in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': self.ros_distro,
        }
        if top_level:
            document = {'rosbag2_bagfile_information': document}
        return yaml.safe_dump(document, sort_keys=False, default_flow_style=False)

    @classmethod
    def from_yaml(cls, text: str, source: str = 'metadata.yaml') -> 'BagMetadata':
        """Parse any rosbag2 ``metadata.yaml`` (versions 4 to 9), with or without top key."""
        try:
            document = yaml.safe_load(text)
            info = document.get('rosbag2_bagfile_information', document)
            topics = tuple(
                (TopicInfo(name=entry['topic_metadata']['name'],
                           type_name=entry['topic_metadata']['type'],
                           offered_qos_profiles=entry['topic_metadata'].get(
                               'offered_qos_profiles') or '',
                           type_description_hash=entry['topic_metadata'].get(
                               'type_description_hash') or '',
                           serialization_format=entry['topic_metadata'].get(
                               'serialization_format', SERIALIZATION_FORMAT)),
                 int(entry['message_count']))
                for entry in info.get('topics_with_message_count') or [])
            if info.get('files'):
                files = tuple(FileInfo(
                    path=entry['path'],
                    starting_time=int(entry['starting_time']['nanoseconds_since_epoch']),
                    duration=int(entry['duration']['nanoseconds']),
                    message_count=int(entry['message_count'])) for entry in info['files'])
            else:
                # Before version 5 there is no per-file info: the first file stands for all.
                paths = info.get('relative_file_paths') or []
                whole = FileInfo(paths[0] if paths else '',
                                 int(info['starting_time']['nanoseconds_since_epoch']),
                                 int(info['duration']['nanoseconds']), int(info['message_count']))
                files = tuple([whole] + [FileInfo(path, 0, 0, 0) for path in paths[1:]])
            return cls(storage_identifier=info.get('storage_identifier', ''), files=files,
                       topics=topics, version=int(info['version']),
                       ros_distro=info.get('ros_distro') or '',
                       custom_data=dict(info.get('custom_data') or {}))
        except (yaml.YAMLError, TypeError, KeyError, ValueError, AttributeError) as error:
            raise BagError(f'{source} is not rosbag2 metadata: {error!r}') from error


# ---------------------------------------------------------------------------------------------
# Writing


@dataclass(frozen=True)
class WriterOptions:
    """How :class:`BagWriter` lays out a bag."""

    compression: str = 'zstd'
    """Chunk compression: ``zstd``, ``lz4`` or ``none``."""

    chunk_size: int = 768 * 1024
    """Uncompressed bytes after which a chunk is closed (rosbag2's MCAP default, 768 KiB)."""

    chunk_interval_s: float = 1.0
    """A chunk is also closed once it spans this much log time, bounding what SIGKILL loses."""

    max_bag_size: int = 0
    """Start a new file once the current one has this many bytes on disk; 0: never."""

    max_bag_duration_s: float = 0.0
    """Start a new file once the current one spans this much log time; 0: never."""

    def __post_init__(self):
        if self.compression not in COMPRESSIONS:
            raise BagError(f'compression must be one of {COMPRESSIONS}, got {self.compression!r}')
        if self.chunk_size <= 0 or self.chunk_interval_s <= 0:
            raise BagError('chunk_size and chunk_interval_s must be positive')
        if self.max_bag_size < 0 or self.max_bag_duration_s < 0:
            raise BagError('max_bag_size and max_bag_duration_s must be >= 0')


class _UnbufferedFile:
    """Write-only file whose writes go straight to the OS, so a finished chunk survives SIGKILL."""

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._offset = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
            self._offset += written
        return len(data)

    def tell(self) -> int:
        return self._offset

    def flush(self):
        """Nothing is buffered here."""

    def close(self):
        os.close(self._fd)


class _OpenFile:
    """One MCAP file being written, with what metadata.yaml needs to know about it."""

    _COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                    'none': CompressionType.NONE}

    def __init__(self, path: Path, options: WriterOptions):
        self.path = path
        self.stream = _UnbufferedFile(path)
        self.mcap = McapWriter(self.stream, chunk_size=options.chunk_size,
                               compression=self._COMPRESSION[options.compression])
        self.mcap.start(profile=MCAP_PROFILE, library=LIBRARY)
        self.schemas: Dict[str, int] = {}
        self.channels: Dict[str, int] = {}
        self.message_count = 0
        self.first_time = 0
        self.last_time = 0
        self.chunk_start: Optional[int] = None

    def add_topic(self, topic: TopicInfo, definition: str):
        schema_id = self.schemas.get(topic.type_name)
        if schema_id is None:
            schema_id = self.mcap.register_schema(topic.type_name, SCHEMA_ENCODING,
                                                  definition.encode())
            self.schemas[topic.type_name] = schema_id
        self.channels[topic.name] = self.mcap.register_channel(
            topic.name, topic.serialization_format, schema_id,
            {'offered_qos_profiles': topic.offered_qos_profiles,
             'topic_type_hash': topic.type_description_hash})

    def info(self) -> FileInfo:
        return FileInfo(self.path.name, self.first_time if self.message_count else 0,
                        self.last_time - self.first_time if self.message_count else 0,
                        self.message_count)

    def close(self, serialized_metadata: str):
        self.mcap.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        self.mcap.finish()
        self.stream.close()


class BagWriter:
    """
    Writes a rosbag2-compatible MCAP bag directory; use as a context manager or call close().

    Messages are serialized bytes (CDR with its 4-byte encapsulation header, as rmw delivers
    them); times are nanoseconds. ``close`` writes ``metadata.yaml``.
    """

    def __init__(self, directory, options: WriterOptions = WriterOptions(),
                 custom_data: Optional[Dict[str, str]] = None):
        self.directory = Path(directory)
        self.options = options
        self.custom_data = dict(custom_data or {})
        if self.directory.exists() and (not self.directory.is_dir()
                                        or any(self.directory.iterdir())):
            raise BagError(f'{self.directory} already exists and is not an empty directory')
        self.directory.mkdir(parents=True, exist_ok=True)
        self._topics: Dict[str, Tuple[TopicInfo, str]] = {}
        self._counts: Dict[str, int] = {}
        self._closed_files: List[FileInfo] = []
        self._file = self._open_file()

    def _open_file(self) -> _OpenFile:
        index = len(self._closed_files)
        opened = _OpenFile(self.directory / f'{self.directory.name}_{index}.mcap', self.options)
        for topic, definition in self._topics.values():
            opened.add_topic(topic, definition)
        return opened

    @property
    def topics(self) -> Dict[str, TopicInfo]:
        """Topics added so far, by name."""
        return {name: topic for name, (topic, _) in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self._counts.values())

    def add_topic(self, topic: TopicInfo, definition: Optional[str] = None):
        """Declare a topic before writing to it; ``definition`` defaults to the installed one."""
        if topic.name in self._topics:
            raise BagError(f'topic {topic.name} was already added')
        if definition is None:
            definition = message_definition(topic.type_name)
        self._topics[topic.name] = (topic, definition)
        self._counts[topic.name] = 0
        self._file.add_topic(topic, definition)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: Optional[int] = None):
        """Append one serialized message; splits and closes chunks as the options say."""
        if topic not in self._topics:
            raise BagError(f'topic {topic} was not added to the bag')
        current = self._file
        if current.message_count and self._file_is_full(current, log_time):
            self._split()
            current = self._file
        if (current.chunk_start is not None
                and log_time - current.chunk_start >= self.options.chunk_interval_s * 1e9):
            # Close the chunk before this message, so chunks partition the log time.
            current.mcap.flush()
            current.chunk_start = None
        current.mcap.add_message(current.channels[topic], log_time, data,
                                 log_time if publish_time is None else publish_time,
                                 sequence=current.message_count)
        if not current.message_count:
            current.first_time = log_time
        current.first_time = min(current.first_time, log_time)
        current.last_time = max(current.last_time, log_time)
        current.message_count += 1
        self._counts[topic] += 1
        if current.chunk_start is None:
            current.chunk_start = log_time

    def _file_is_full(self, current: _OpenFile, log_time: int) -> bool:
        options = self.options
        if options.max_bag_size and current.stream.tell() >= options.max_bag_size:
            return True
        return bool(options.max_bag_duration_s
                    and log_time - current.first_time >= options.max_bag_duration_s * 1e9)

    def _finish_file(self) -> BagMetadata:
        metadata = self.metadata()
        self._file.close(metadata.to_yaml(top_level=False))
        self._closed_files.append(self._file.info())
        self._file = None
        return metadata

    def _split(self):
        self._finish_file()
        self._file = self._open_file()

    def metadata(self) -> BagMetadata:
        """metadata.yaml content for what was written so far."""
        files = list(self._closed_files)
        if self._file is not None:
            files.append(self._file.info())
        return BagMetadata(storage_identifier='mcap', files=tuple(files),
                           topics=tuple((topic, self._counts[name])
                                        for name, (topic, _) in self._topics.items()),
                           custom_data=self.custom_data)

    def close(self) -> BagMetadata:
        """Finish the last file and write metadata.yaml; safe to call twice."""
        if self._file is None:
            return self.metadata()
        metadata = self._finish_file()
        temporary = self.directory / 'metadata.yaml.tmp'
        temporary.write_text(metadata.to_yaml())
        temporary.replace(self.directory / 'metadata.yaml')
        return metadata

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def topic_info_for(name: str, type_name: str, offers: Iterable[QosOffer] = ()) -> TopicInfo:
    """Describe a live topic: its installed type's hash and the publishers' offers."""
    full_type = normalize_type(type_name)
    return TopicInfo(name=name, type_name=full_type,
                     offered_qos_profiles=qos_offers_to_yaml(offers),
                     type_description_hash=type_description_hash(full_type))


# ---------------------------------------------------------------------------------------------
# Reading


class BagMessage(NamedTuple):
    """One recorded message: serialized bytes and nanosecond times."""

    topic: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class FileScan:
    """What one pass over a storage file found."""

    path: Path
    """The storage file."""

    storage_identifier: str
    """``mcap`` or ``sqlite3``."""

    topics: Dict[str, TopicInfo] = field(default_factory=dict)
    """Topics by name."""

    definitions: Dict[str, Tuple[str, str]] = field(default_factory=dict)
    """Per type: (schema encoding, definition text); text may be '' when none was stored."""

    counts: Dict[str, int] = field(default_factory=dict)
    """Readable messages per topic."""

    first_time: int = 0
    """First log time, ns (0 when empty)."""

    last_time: int = 0
    """Last log time, ns."""

    complete: bool = True
    """False for an unfinished file (no footer): a killed recorder, a partial copy."""

    problems: List[str] = field(default_factory=list)
    """Damage found, one line each; messages in damaged parts are not counted."""

    @property
    def message_count(self) -> int:
        """Readable messages in the file."""
        return sum(self.counts.values())

    def add(self, topic: str, log_time: int):
        """Count one readable message."""
        if not self.message_count:
            self.first_time = self.last_time = log_time
        self.first_time = min(self.first_time, log_time)
        self.last_time = max(self.last_time, log_time)
        self.counts[topic] = self.counts.get(topic, 0) + 1


class _McapFile:
    """Sequential, damage-tolerant reader of one MCAP file (complete, unfinished or damaged)."""

    def __init__(self, path: Path):
        self.path = path

    def _records(self, scan: FileScan) -> Iterator[Tuple[int, memoryview, int]]:
        """Top-level records; stops at the footer or at broken framing (noted in ``scan``)."""
        size = self.path.stat().st_size
        with open(self.path, 'rb') as stream:
            if stream.read(len(_MAGIC)) != _MAGIC:
                scan.complete = False
                scan.problems.append(f'{self.path.name}: not an MCAP file (bad magic)')
                return
            offset = len(_MAGIC)
            while True:
                head = stream.read(9)
                if not head:
                    scan.complete = False
                    scan.problems.append(f'{self.path.name}: ends at byte {offset} without a '
                                         'footer (unfinished recording)')
                    return
                if len(head) < 9:
                    break
                opcode, length = struct.unpack('<BQ', head)
                if length > size - offset - 9:
                    break
                body = memoryview(stream.read(length))
                if opcode == Opcode.FOOTER:
                    if stream.read(len(_MAGIC)) != _MAGIC:
                        scan.problems.append(f'{self.path.name}: no closing magic after footer')
                    return
                yield opcode, body, offset
                offset += 9 + length
        scan.complete = False
        scan.problems.append(f'{self.path.name}: truncated record at byte {offset} '
                             '(unfinished recording or cut copy)')

    @staticmethod
    def _chunk_records(body: memoryview) -> memoryview:
        """Decompressed and CRC-checked records of a Chunk record body."""
        uncompressed_size, crc, name_length = struct.unpack_from('<QII', body, 16)
        position = 16 + 16
        compression = bytes(body[position:position + name_length]).decode()
        position += name_length
        (data_length,) = struct.unpack_from('<Q', body, position)
        data = body[position + 8:position + 8 + data_length]
        if len(data) != data_length:
            raise BagError('chunk data is cut short')
        if compression == 'zstd':
            import zstandard
            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=uncompressed_size)
        elif compression == 'lz4':
            import lz4.frame
            data = lz4.frame.decompress(data)
        elif compression != '':
            raise BagError(f'unsupported chunk compression {compression!r}')
        if len(data) != uncompressed_size:
            raise BagError('uncompressed size does not match')
        if crc and zlib.crc32(data) != crc:
            raise BagError('CRC mismatch')
        return memoryview(data)

    def read(self, scan: FileScan, want_data: bool, topics=None) -> Iterator[BagMessage]:
        """One pass: fills ``scan``; yields messages (sorted by log time within each chunk)."""
        schemas: Dict[int, Schema] = {}
        channel_topics: Dict[int, str] = {}

        def parse(record_class, body):
            return record_class.read(ReadDataStream(io.BytesIO(body)))

        def on_schema(body):
            schema = parse(Schema, body)
            schemas[schema.id] = schema

        def on_channel(body):
            channel = parse(Channel, body)
            if channel.id in channel_topics:
                return
            schema = schemas.get(channel.schema_id)
            type_name = schema.name if schema is not None else ''
            channel_topics[channel.id] = channel.topic
            scan.topics.setdefault(channel.topic, TopicInfo(
                name=channel.topic, type_name=type_name,
                offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
                serialization_format=channel.message_encoding))
            scan.counts.setdefault(channel.topic, 0)
            if schema is not None:
                scan.definitions.setdefault(schema.name, (schema.encoding,
                                                          bytes(schema.data).decode()))

        def on_message(body, batch):
            channel_id, _, log_time, publish_time = struct.unpack_from('<HIQQ', body)
            topic = channel_topics.get(channel_id)
            if topic is None:
                raise BagError(f'message on unknown channel {channel_id}')
            scan.add(topic, log_time)
            if want_data and (topics is None or topic in topics):
                batch.append(BagMessage(topic, log_time, publish_time, bytes(body[22:])))

        handlers = {Opcode.SCHEMA: on_schema, Opcode.CHANNEL: on_channel}
        scan.storage_identifier = 'mcap'
        for opcode, body, offset in self._records(scan):
            batch: List[BagMessage] = []
            try:
                if opcode in handlers:
                    handlers[opcode](body)
                elif opcode == Opcode.MESSAGE:
                    on_message(body, batch)
                elif opcode == Opcode.CHUNK:
                    # Split the whole chunk first, so that broken framing skips all of it.
                    inner = self._chunk_records(body)
                    pending = []
                    position = 0
                    while position < len(inner):
                        inner_opcode, length = struct.unpack_from('<BQ', inner, position)
                        start = position + 9
                        position = start + length
                        if position > len(inner):
                            raise BagError('record runs past the chunk end')
                        pending.append((inner_opcode, inner[start:position]))
                    for inner_opcode, inner_body in pending:
                        if inner_opcode in handlers:
                            handlers[inner_opcode](inner_body)
                        elif inner_opcode == Opcode.MESSAGE:
                            on_message(inner_body, batch)
            except Exception as error:  # noqa: B902 -- any decoding failure means damage here
                scan.problems.append(f'{self.path.name}: damaged record at byte {offset} '
                                     f'skipped ({error!r})')
                continue
            if batch:
                batch.sort(key=lambda message: message.log_time)
                yield from batch


class _Sqlite3File:
    """Read-only reader of a rosbag2 sqlite3 ``.db3`` file that never writes beside it."""

    def __init__(self, path: Path):
        self.path = path

    def _connect(self) -> Tuple[sqlite3.Connection, Optional[tempfile.TemporaryDirectory]]:
        beside = [Path(f'{self.path}{suffix}') for suffix in ('-wal', '-shm', '-journal')]
        if not any(p.exists() for p in beside):
            # immutable=1: no locking, no -wal/-shm files, nothing written anywhere.
            uri = f'file:{self.path.resolve().as_posix()}?immutable=1'
            return sqlite3.connect(uri, uri=True), None
        # Pending WAL content must be applied, which writes: do that on a private copy.
        scratch = tempfile.TemporaryDirectory(prefix='macn_bag_db3_')
        copy = Path(scratch.name) / self.path.name
        shutil.copyfile(self.path, copy)
        for extra in beside:
            if extra.exists():
                shutil.copyfile(extra, Path(scratch.name) / extra.name)
        return sqlite3.connect(copy), scratch

    def read(self, scan: FileScan, want_data: bool, topics=None) -> Iterator[BagMessage]:
        """One pass over the messages table in timestamp order; fills ``scan``."""
        scan.storage_identifier = 'sqlite3'
        try:
            connection, scratch = self._connect()
        except sqlite3.Error as error:
            raise BagError(f'{self.path}: cannot open sqlite3 bag: {error}') from error
        try:
            tables = {row[0] for row in connection.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not {'topics', 'messages'} <= tables:
                raise BagError(f'{self.path}: not a rosbag2 sqlite3 bag (tables {sorted(tables)})')
            columns = {row[1] for row in connection.execute('PRAGMA table_info(topics)')}
            hash_column = ('type_description_hash' if 'type_description_hash' in columns
                           else "''")
            qos_column = 'offered_qos_profiles' if 'offered_qos_profiles' in columns else "''"
            topic_names = {}
            for topic_id, name, type_name, fmt, qos, type_hash in connection.execute(
                    f'SELECT id, name, type, serialization_format, {qos_column}, {hash_column} '
                    'FROM topics ORDER BY id'):
                topic_names[topic_id] = name
                scan.topics[name] = TopicInfo(name, type_name, qos or '', type_hash or '', fmt)
                scan.counts[name] = 0
            if 'message_definitions' in tables:
                for type_name, encoding, text in connection.execute(
                        'SELECT topic_type, encoding, encoded_message_definition '
                        'FROM message_definitions'):
                    scan.definitions[type_name] = (encoding, text)
            cursor = connection.execute(
                'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id')
            for topic_id, timestamp, data in cursor:
                topic = topic_names.get(topic_id)
                if topic is None:
                    scan.problems.append(f'{self.path.name}: message on unknown topic id '
                                         f'{topic_id} skipped')
                    continue
                scan.add(topic, timestamp)
                if want_data and (topics is None or topic in topics):
                    yield BagMessage(topic, timestamp, timestamp, bytes(data))
        except sqlite3.DatabaseError as error:
            scan.complete = False
            scan.problems.append(f'{self.path.name}: sqlite3 error, rest unreadable ({error})')
        finally:
            connection.close()
            if scratch is not None:
                scratch.cleanup()


def _natural_key(path: Path):
    return [int(part) if part.isdigit() else part for part in re.split(r'(\d+)', path.name)]


def _storage(path: Path):
    if path.suffix == '.db3':
        return _Sqlite3File(path)
    return _McapFile(path)


@dataclass
class BagIndex:
    """A whole bag after one pass: topics, counts, times, definitions and problems."""

    files: List[FileScan]
    """Per storage file, in play order."""

    problems: List[str]
    """Bag-level problems (missing files, metadata that disagrees with the data)."""

    @property
    def topics(self) -> Dict[str, TopicInfo]:
        """Every topic, by name (first file that has it wins)."""
        merged: Dict[str, TopicInfo] = {}
        for scan in self.files:
            for name, topic in scan.topics.items():
                merged.setdefault(name, topic)
        return merged

    @property
    def counts(self) -> Dict[str, int]:
        """Readable messages per topic."""
        totals: Dict[str, int] = {}
        for scan in self.files:
            for name, count in scan.counts.items():
                totals[name] = totals.get(name, 0) + count
        return totals

    @property
    def definitions(self) -> Dict[str, Tuple[str, str]]:
        """Per type: (schema encoding, definition text)."""
        merged: Dict[str, Tuple[str, str]] = {}
        for scan in self.files:
            for name, definition in scan.definitions.items():
                if definition[1] or name not in merged:
                    merged[name] = definition
        return merged

    @property
    def message_count(self) -> int:
        """Readable messages in the bag."""
        return sum(scan.message_count for scan in self.files)

    @property
    def start_time(self) -> int:
        """First log time, ns."""
        times = [scan.first_time for scan in self.files if scan.message_count]
        return min(times) if times else 0

    @property
    def end_time(self) -> int:
        """Last log time, ns."""
        times = [scan.last_time for scan in self.files if scan.message_count]
        return max(times) if times else 0

    @property
    def all_problems(self) -> List[str]:
        """Bag-level and per-file problems."""
        return self.problems + [line for scan in self.files for line in scan.problems]


class BagReader:
    """Reads a bag: a directory (with or without metadata.yaml) or one ``.mcap``/``.db3`` file."""

    def __init__(self, path):
        self.path = Path(path)
        self.metadata: Optional[BagMetadata] = None
        self.missing_files: List[str] = []
        if self.path.is_file():
            self.files = [self.path]
        elif self.path.is_dir():
            metadata_path = self.path / 'metadata.yaml'
            if metadata_path.is_file():
                self.metadata = BagMetadata.from_yaml(metadata_path.read_text(),
                                                      str(metadata_path))
                listed = [self.path / info.path for info in self.metadata.files]
                self.files = [p for p in listed if p.is_file()]
                self.missing_files = [p.name for p in listed if not p.is_file()]
            else:
                self.files = sorted((p for p in self.path.iterdir()
                                     if p.suffix in ('.mcap', '.db3') and p.is_file()),
                                    key=_natural_key)
        else:
            raise BagError(f'{self.path} does not exist')
        if not self.files:
            raise BagError(f'{self.path} holds no .mcap or .db3 storage file')
        self._index: Optional[BagIndex] = None

    def index(self) -> BagIndex:
        """Scan every file once (cached): topics, counts, times, damage."""
        if self._index is None:
            scans = []
            for path in self.files:
                scan = FileScan(path, '')
                for _ in _storage(path).read(scan, want_data=False):
                    pass
                scans.append(scan)
            problems = [f'{name}: listed in metadata.yaml but missing'
                        for name in self.missing_files]
            self._index = BagIndex(scans, problems)
            self._index.problems.extend(self._metadata_disagreements(self._index))
        return self._index

    def _metadata_disagreements(self, index: BagIndex) -> List[str]:
        if self.metadata is None:
            return []
        found = index.counts
        problems = []
        for topic, count in self.metadata.topics:
            if topic.name not in found:
                problems.append(f'metadata.yaml lists {topic.name}, which no file holds')
            elif found[topic.name] != count:
                problems.append(f'{topic.name}: metadata.yaml says {count} messages, '
                                f'files hold {found[topic.name]}')
        listed = {topic.name for topic, _ in self.metadata.topics}
        problems += [f'{name}: in the files but not in metadata.yaml'
                     for name in found if name not in listed]
        return problems

    def messages(self, topics: Optional[Iterable[str]] = None,
                 start_time: Optional[int] = None) -> Iterator[BagMessage]:
        """Messages of all files in log-time order, optionally only ``topics`` and from a time."""
        wanted = None if topics is None else set(topics)
        streams = [_storage(path).read(FileScan(path, ''), want_data=True, topics=wanted)
                   for path in self.files]
        merged = heapq.merge(*streams, key=lambda message: message.log_time)
        if start_time is None:
            return merged
        return (message for message in merged if message.log_time >= start_time)

    def decoders(self) -> Tuple[Dict[str, Callable[[bytes], object]], Dict[str, str]]:
        """
        Per topic a decoder from the bag's own schemas (ROS-free), and what cannot be decoded.

        Returns ``(decoders, undecodable)``; ``undecodable`` maps topic -> reason. rosbag2 stores
        service-event schemas as ``.srv`` text: those are rebuilt as the Event message first.
        """
        from mcap_ros2._dynamic import generate_dynamic

        index = self.index()
        by_type: Dict[str, object] = {}
        decoders, undecodable = {}, {}
        for name, topic in index.topics.items():
            type_name = topic.type_name
            if type_name not in by_type:
                definition = _definition_for(type_name, index.definitions)
                if topic.serialization_format != SERIALIZATION_FORMAT:
                    by_type[type_name] = f'serialization {topic.serialization_format!r}'
                elif definition is None:
                    by_type[type_name] = 'no definition in the bag and none installed'
                elif definition[0] != SCHEMA_ENCODING:
                    by_type[type_name] = f'schema encoding {definition[0]!r} is not supported'
                else:
                    schema_name, text = (_service_event_definition(type_name, definition[1])
                                         or (type_name, definition[1]))
                    try:
                        by_type[type_name] = generate_dynamic(schema_name, text)[schema_name]
                    except Exception as error:  # noqa: B902 -- the parser raises many kinds
                        by_type[type_name] = f'schema does not parse ({error!r})'
            decoder = by_type[type_name]
            if callable(decoder):
                decoders[name] = decoder
            else:
                undecodable[name] = f'{type_name}: {decoder}'
        return decoders, undecodable


# ---------------------------------------------------------------------------------------------
# Check, repair and convert


def check_bag(path) -> BagIndex:
    """Scan a bag for damage; ``index.all_problems`` is empty for a healthy bag."""
    reader = BagReader(path)
    index = reader.index()
    if reader.metadata is None and reader.path.is_dir():
        index.problems.append('no metadata.yaml (rosbag2 can reindex; rewrite_bag adds one)')
    return index


def rewrite_bag(source, destination, options: WriterOptions = WriterOptions(),
                topics: Optional[Iterable[str]] = None) -> BagMetadata:
    """
    Copy every readable message of ``source`` (MCAP or db3, damaged or not) to a new MCAP bag.

    This is both ``macn_bag check --repair`` and ``macn_bag convert``. Definitions come from the
    source; when the source stored none (old db3 bags), the installed one is used if any.
    """
    reader = BagReader(source)
    index = reader.index()
    wanted = set(index.topics) if topics is None else set(topics)
    unknown = wanted - set(index.topics)
    if unknown:
        raise BagError(f'{source} has no topic {sorted(unknown)}')
    definitions = index.definitions
    custom = dict(reader.metadata.custom_data) if reader.metadata else {}
    with BagWriter(destination, options, custom_data=custom) as writer:
        for name, topic in index.topics.items():
            if name not in wanted:
                continue
            definition = _definition_for(topic.type_name, definitions)
            # Without any definition rosbag2 writes an empty one too.
            writer.add_topic(topic, definition[1] if definition else '')
        for message in reader.messages(wanted):
            writer.write(message.topic, message.data, message.log_time, message.publish_time)
    return writer.metadata()


# ---------------------------------------------------------------------------------------------
# Replay timing


@dataclass(frozen=True)
class ReplayOptions:
    """How a bag is played back (``macn_bag replay``)."""

    rate: float = 1.0
    """Playback speed factor: 2.0 plays twice as fast."""

    loop: bool = False
    """Start over after the last message, until stopped."""

    start_offset_s: float = 0.0
    """Skip this much bag time from the first message on."""

    clock_hz: float = 0.0
    """Publish the bag time on ``/clock`` this often (wall time); 0: no clock."""

    topics: Tuple[str, ...] = ()
    """Play only these topics; empty: all."""

    remap: Dict[str, str] = field(default_factory=dict)
    """Recorded topic -> topic to publish on."""

    def __post_init__(self):
        if not self.rate > 0.0:
            raise BagError(f'rate must be > 0, got {self.rate!r}')
        if self.start_offset_s < 0.0 or self.clock_hz < 0.0:
            raise BagError('start_offset_s and clock_hz must be >= 0')


CLOCK_TOPIC = '/clock'


class ReplayEvent(NamedTuple):
    """Something to publish ``wall_offset`` seconds after playback started."""

    wall_offset: float
    bag_time: int
    topic: str
    message: Optional[BagMessage]
    """None for a ``/clock`` tick."""


def replay_schedule(reader: BagReader, options: ReplayOptions) -> Iterator[ReplayEvent]:
    """
    When to publish what: message ``m`` at ``(m.log_time - t0) / rate`` s, t0 = start + offset.

    With ``loop`` the bag starts over right after its last message (infinite iterator). Clock
    ticks (topic ``/clock``) are interleaved every ``1 / clock_hz`` s of wall time.
    """
    index = reader.index()
    if not index.message_count:
        return
    t0 = index.start_time + round(options.start_offset_s * 1e9)
    span = (index.end_time - t0) / 1e9 / options.rate
    if span < 0:
        return
    topics = options.topics or None
    period = 1.0 / options.clock_hz if options.clock_hz else None
    next_tick = 0.0
    pass_start = 0.0
    while True:
        played = False
        for message in reader.messages(topics, start_time=t0):
            played = True
            wall = pass_start + (message.log_time - t0) / 1e9 / options.rate
            while period is not None and next_tick <= wall:
                tick_bag = t0 + round((next_tick - pass_start) * options.rate * 1e9)
                yield ReplayEvent(next_tick, tick_bag, CLOCK_TOPIC, None)
                next_tick += period
            yield ReplayEvent(wall, message.log_time,
                              options.remap.get(message.topic, message.topic), message)
        if not (options.loop and played):
            return
        # The next pass starts one mean inter-message gap later, so loops do not burst.
        pass_start += span + span / max(index.message_count - 1, 1)


@dataclass
class ReplayStats:
    """What a playback did; lateness is publish time minus scheduled time, seconds."""

    published: int = 0
    """Messages (not clock ticks) published."""

    lateness: List[float] = field(default_factory=list)
    """Per published message."""


def run_replay(events: Iterable[ReplayEvent], publish: Callable[[ReplayEvent], None],
               should_stop: Callable[[], bool] = lambda: False) -> ReplayStats:
    """Publish each event at its time (monotonic clock); returns lateness statistics."""
    stats = ReplayStats()
    events = iter(events)
    first = next(events, None)
    if first is None:
        return stats
    # The clock starts once the first event is at hand: opening the bag takes time.
    start = time.monotonic()
    for event in itertools.chain([first], events):
        deadline = start + event.wall_offset
        while True:
            if should_stop():
                return stats
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(remaining, 0.05))
        publish(event)
        if event.message is not None:
            stats.published += 1
            stats.lateness.append(time.monotonic() - deadline)
    return stats
