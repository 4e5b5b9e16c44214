"""Reading bags: MCAP (complete, unfinished or damaged) and sqlite3, one or several files."""

from dataclasses import dataclass, field
import heapq
import io
from pathlib import Path
import re
import shutil
import sqlite3
import struct
import tempfile
from typing import Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple
import zlib

from macn_nav.bags.format import (
    BagError, MetadataError, SCHEMA_ENCODING, SERIALIZATION_FORMAT)
from macn_nav.bags.interfaces import definition_for, service_event_definition
from macn_nav.bags.metadata import BagMetadata, TopicInfo
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

_MAGIC = b'\x89MCAP0\r\n'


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

    starting_time: int = 0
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
            self.starting_time = self.last_time = log_time
        self.starting_time = min(self.starting_time, log_time)
        self.last_time = max(self.last_time, log_time)
        self.counts[topic] = self.counts.get(topic, 0) + 1


class _McapFile:
    """Sequential, damage-tolerant reader of one MCAP file (complete, unfinished or damaged)."""

    def __init__(self, path: Path):
        self.path = path

    def _records(self, scan: FileScan) -> Iterator[Tuple[int, memoryview, int, bool]]:
        """
        Top-level records as ``(opcode, body, offset, whole)``; stops at the footer.

        A Chunk cut short by the end of the file comes last, with ``whole`` False and the rest of
        the file as its body; any other broken framing ends the file. Both mark ``scan``
        incomplete; a file that does not start with the MCAP magic is a BagError.
        """
        size = self.path.stat().st_size
        with open(self.path, 'rb') as stream:
            if stream.read(len(_MAGIC)) != _MAGIC:
                raise BagError(f'{self.path}: not an MCAP file (it does not start with the MCAP '
                               'magic)')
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
                    if opcode == Opcode.CHUNK:
                        scan.complete = False
                        yield opcode, memoryview(stream.read()), offset, False
                        return
                    break
                body = memoryview(stream.read(length))
                if opcode == Opcode.FOOTER:
                    if stream.read(len(_MAGIC)) != _MAGIC:
                        scan.problems.append(f'{self.path.name}: no closing magic after footer')
                    return
                yield opcode, body, offset, True
                offset += 9 + length
        scan.complete = False
        scan.problems.append(f'{self.path.name}: truncated record at byte {offset} '
                             '(unfinished recording or cut copy)')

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

        def message(body):
            channel_id, _, log_time, publish_time = struct.unpack_from('<HIQQ', body)
            topic = channel_topics.get(channel_id)
            if topic is None:
                raise BagError(f'message on unknown channel {channel_id}')
            return topic, log_time, publish_time, body

        handlers = {Opcode.SCHEMA: on_schema, Opcode.CHANNEL: on_channel}
        scan.storage_identifier = 'mcap'
        for opcode, body, offset, whole in self._records(scan):
            batch = []
            try:
                # A chunk is split whole before its messages count, so broken framing (or an
                # unknown channel) skips all of it.
                records = (_split_records(_chunk_data(body, whole), whole)
                           if opcode == Opcode.CHUNK else [(opcode, body)])
                for inner_opcode, inner_body in records:
                    if inner_opcode in handlers:
                        handlers[inner_opcode](inner_body)
                    elif inner_opcode == Opcode.MESSAGE:
                        batch.append(message(inner_body))
            except Exception as error:  # noqa: B902 -- any decoding failure means damage here
                scan.problems.append(f'{self.path.name}: damaged record at byte {offset} '
                                     f'skipped ({error!r})')
                continue
            if not whole:
                scan.problems.append(
                    f'{self.path.name}: cut short inside the chunk at byte {offset} (unfinished '
                    f'recording or cut copy); {len(batch)} complete messages recovered from it')
            batch.sort(key=lambda entry: entry[1])
            for topic, log_time, publish_time, message_body in batch:
                scan.add(topic, log_time)
                if want_data and (topics is None or topic in topics):
                    yield BagMessage(topic, log_time, publish_time, bytes(message_body[22:]))


def _decompressor(compression: str):
    """Return a streaming decompressor for a chunk: it decodes whole or cut data alike."""
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompressobj()
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.LZ4FrameDecompressor()
    raise BagError(f'unsupported chunk compression {compression!r}')


def _chunk_data(body: memoryview, whole: bool) -> memoryview:
    """
    Return the records part of a Chunk body, decompressed; size- and CRC-checked when whole.

    A cut chunk is decompressed as a stream, as far as its bytes go (zstd and lz4 decode block
    by block), so its records may end inside one; its header must have survived.
    """
    uncompressed_size, crc, name_length = struct.unpack_from('<QII', body, 16)
    position = 16 + 16
    compression = bytes(body[position:position + name_length]).decode()
    position += name_length
    (data_length,) = struct.unpack_from('<Q', body, position)
    data = body[position + 8:position + 8 + data_length]
    if whole and len(data) != data_length:
        raise BagError('chunk data is cut short')
    if compression:
        data = _decompressor(compression).decompress(data)
    if whole and len(data) != uncompressed_size:
        raise BagError('uncompressed size does not match')
    if whole and crc and zlib.crc32(data) != crc:
        raise BagError('CRC mismatch')
    return memoryview(data)[:uncompressed_size]


def _split_records(data: memoryview, whole: bool) -> List[Tuple[int, memoryview]]:
    """Split a chunk's records into ``(opcode, body)``; a cut chunk's partial last is left out."""
    records = []
    position = 0
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, position)
        end = position + 9 + length
        if end > len(data):
            break
        records.append((opcode, data[position + 9:end]))
        position = end
    if whole and position != len(data):
        raise BagError('record runs past the chunk end')
    return records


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
            try:
                tables = {row[0] for row in connection.execute(
                    "SELECT name FROM sqlite_master WHERE type = 'table'")}
            except sqlite3.DatabaseError as error:
                raise BagError(f'{self.path}: not an sqlite3 database ({error})') from None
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


def _storage_files(directory: Path) -> List[Path]:
    return sorted((path for path in directory.iterdir()
                   if path.suffix in ('.mcap', '.db3') and path.is_file()), key=_natural_key)


def _one_bag(directory: Path) -> List[Path]:
    """Storage files of the one bag in a directory without metadata.yaml; else a BagError."""
    files = _storage_files(directory)
    if not files:
        raise BagError(f'{directory} holds no .mcap or .db3 storage file')
    bags: Dict[Tuple[str, str], List[str]] = {}
    for path in files:
        # rosbag2 names the files of a split bag <bag>_<index>.<storage>.
        bags.setdefault((re.sub(r'_\d+$', '', path.stem), path.suffix), []).append(path.name)
    if len(bags) > 1:
        found = '; '.join(', '.join(names) for names in bags.values())
        raise BagError(f'{directory} holds {len(bags)} separate bags ({found}) and no '
                       'metadata.yaml: one bag per directory, name one of its files')
    return files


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
    def starting_time(self) -> int:
        """First log time, ns."""
        times = [scan.starting_time for scan in self.files if scan.message_count]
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
    """
    Reads a bag: a directory (with or without metadata.yaml) or one ``.mcap``/``.db3`` file.

    A directory holds one bag. Without metadata.yaml its storage files are one bag only when
    they are one file or the numbered files of one split bag (``<bag>_0.mcap``, ``<bag>_1.mcap``
    ...); several separate bags are refused. With ``repairing`` a metadata.yaml that cannot be
    used is a problem of the bag, and its storage files are read as if there were none.
    """

    def __init__(self, path, repairing: bool = False):
        self.path = Path(path)
        self.metadata: Optional[BagMetadata] = None
        self.missing_files: List[str] = []
        self._problems: List[str] = []
        if self.path.is_file():
            self.files = [self.path]
        elif self.path.is_dir():
            self.files = self._directory_files(repairing)
        else:
            raise BagError(f'{self.path} does not exist')
        self._index: Optional[BagIndex] = None

    def _directory_files(self, repairing: bool) -> List[Path]:
        metadata_path = self.path / 'metadata.yaml'
        if metadata_path.is_file():
            try:
                return self._listed_files(metadata_path)
            except MetadataError as error:
                if not repairing:
                    raise
                self.metadata, self.missing_files = None, []
                self._problems.append(f'{error}; read without it')
        return _one_bag(self.path)

    def _listed_files(self, metadata_path: Path) -> List[Path]:
        """Storage files metadata.yaml lists; MetadataError when none of them is there."""
        self.metadata = BagMetadata.read(metadata_path)
        listed = [info.path for info in self.metadata.files if info.path]
        present = [self.path / name for name in listed if (self.path / name).is_file()]
        self.missing_files = [name for name in listed if not (self.path / name).is_file()]
        if not present:
            held = ', '.join(path.name for path in _storage_files(self.path)) or 'none'
            listing = ', '.join(listed) or 'no storage file'
            raise MetadataError(f'{metadata_path}: lists {listing}, not in {self.path} (storage '
                                f'files there: {held})')
        return present

    def index(self) -> BagIndex:
        """Scan every file once (cached): topics, counts, times, damage."""
        if self._index is None:
            scans = []
            for path in self.files:
                scan = FileScan(path, '')
                for _ in _storage(path).read(scan, want_data=False):
                    pass
                scans.append(scan)
            problems = self._problems + [f'{name}: listed in metadata.yaml but missing'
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
                 starting_time: Optional[int] = None) -> Iterator[BagMessage]:
        """Messages of all files in log-time order, optionally only ``topics`` and from a time."""
        wanted = None if topics is None else set(topics)
        streams = [_storage(path).read(FileScan(path, ''), want_data=True, topics=wanted)
                   for path in self.files]
        merged = heapq.merge(*streams, key=lambda message: message.log_time)
        if starting_time is None:
            return merged
        return (message for message in merged if message.log_time >= starting_time)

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
                definition = definition_for(type_name, index.definitions)
                if topic.serialization_format != SERIALIZATION_FORMAT:
                    by_type[type_name] = f'serialization {topic.serialization_format!r}'
                elif definition is None:
                    by_type[type_name] = 'no definition in the bag and none installed'
                elif definition[0] != SCHEMA_ENCODING:
                    by_type[type_name] = f'schema encoding {definition[0]!r} is not supported'
                else:
                    schema_name, text = (service_event_definition(type_name, definition[1])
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
