"""Writing rosbag2-compatible MCAP bag directories, crash-safe chunk by chunk."""

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Tuple

from macn_nav.atomic import write_atomically
from macn_nav.bags.format import (
    BagError, COMPRESSIONS, LIBRARY, MCAP_PROFILE, SCHEMA_ENCODING)
from macn_nav.bags.interfaces import message_definition, normalize_type, type_description_hash
from macn_nav.bags.metadata import BagMetadata, FileInfo, TopicInfo
from macn_nav.bags.qos import qos_offers_to_yaml, QosOffer
from mcap.writer import CompressionType, Writer as McapWriter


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
        self.starting_time = 0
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
        return FileInfo(self.path.name, self.starting_time if self.message_count else 0,
                        self.last_time - self.starting_time if self.message_count else 0,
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
            current.starting_time = log_time
        current.starting_time = min(current.starting_time, log_time)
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
                    and log_time - current.starting_time >= options.max_bag_duration_s * 1e9)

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
        write_atomically(self.directory / 'metadata.yaml', metadata.to_yaml())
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
