"""
Reading bags: one or several storage files (MCAP or sqlite3) as one bag, in log-time order.

The files themselves are read by :mod:`.mcap_file` and :mod:`.sqlite_file` into the types of
:mod:`.records`.
"""

from dataclasses import dataclass
import heapq
from pathlib import Path
import re
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Tuple

from macn_nav.bags.format import (
    BagError, MetadataError, SCHEMA_ENCODING, SERIALIZATION_FORMAT)
from macn_nav.bags.interfaces import definition_for, service_event_definition
from macn_nav.bags.mcap_file import McapFile
from macn_nav.bags.metadata import BagMetadata, TopicInfo
from macn_nav.bags.records import BagMessage, FileScan
from macn_nav.bags.sqlite_file import Sqlite3File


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
        return Sqlite3File(path)
    return McapFile(path)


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
