"""Bag metadata: topics, files and counts as rosbag2 writes them to ``metadata.yaml``."""

from dataclasses import dataclass, field
from pathlib import Path
import re
from typing import Dict, List, Tuple

from macn_nav.bags.format import (
    METADATA_VERSION, MetadataError, ROS_DISTRO, SERIALIZATION_FORMAT, yaml_problem)
import yaml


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
        """
        Parse any rosbag2 ``metadata.yaml`` (versions 4 to 9), with or without top key.

        Raises MetadataError naming ``source``, the key and what is wrong with it.
        """
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise MetadataError(f'{source}: not YAML: {yaml_problem(error)}') from None
        if isinstance(document, dict) and 'rosbag2_bagfile_information' in document:
            info = _Fields(source, document['rosbag2_bagfile_information'],
                           'rosbag2_bagfile_information')
        else:
            info = _Fields(source, document, '')
        topics = tuple(
            (TopicInfo(name=topic.text('name'), type_name=topic.text('type'),
                       offered_qos_profiles=topic.text('offered_qos_profiles', ''),
                       type_description_hash=topic.text('type_description_hash', ''),
                       serialization_format=topic.text('serialization_format',
                                                       SERIALIZATION_FORMAT)),
             entry.integer('message_count'))
            for entry in info.entries('topics_with_message_count')
            for topic in [entry.mapping('topic_metadata')])
        if info.entries('files'):
            files = tuple(FileInfo(
                path=entry.text('path'),
                starting_time=entry.integer('starting_time', 'nanoseconds_since_epoch'),
                duration=entry.integer('duration', 'nanoseconds'),
                message_count=entry.integer('message_count')) for entry in info.entries('files'))
        else:
            # Before version 5 there is no per-file info: the first file stands for all.
            paths = info.texts('relative_file_paths')
            whole = FileInfo(paths[0] if paths else '',
                             info.integer('starting_time', 'nanoseconds_since_epoch'),
                             info.integer('duration', 'nanoseconds'),
                             info.integer('message_count'))
            files = tuple([whole] + [FileInfo(path, 0, 0, 0) for path in paths[1:]])
        custom = info.mapping('custom_data', {})
        return cls(storage_identifier=info.text('storage_identifier', ''), files=files,
                   topics=topics, version=info.integer('version'),
                   ros_distro=info.text('ros_distro', ''),
                   custom_data=dict(custom.node))

    @classmethod
    def read(cls, path: Path) -> 'BagMetadata':
        """Parse a ``metadata.yaml`` file; MetadataError names the file and the problem."""
        data = path.read_bytes()
        try:
            text = data.decode('utf-8')
        except UnicodeDecodeError as error:
            raise MetadataError(f'{path}: not UTF-8 text (byte 0x{data[error.start]:02x} at '
                                f'offset {error.start})') from None
        return cls.from_yaml(text, str(path))


_REQUIRED = object()


class _Fields:
    """Checked access to one mapping of a parsed metadata.yaml: errors name the file and key."""

    def __init__(self, source: str, node, where: str):
        if not isinstance(node, dict):
            raise MetadataError(f'{source}: {where or "the document"} must be a mapping, got '
                                f'{_shown(node)}')
        self.source = source
        self.node = node
        self.where = where

    def _name(self, key: str) -> str:
        return f'{self.where}.{key}' if self.where else key

    def _get(self, key: str, default):
        value = self.node.get(key)
        if value is not None:
            return value
        if default is _REQUIRED:
            raise MetadataError(f'{self.source}: {self._name(key)} is missing')
        return default

    def _wrong(self, key: str, kind: str, value) -> MetadataError:
        return MetadataError(f'{self.source}: {self._name(key)} must be {kind}, got '
                             f'{_shown(value)}')

    def mapping(self, key: str, default=_REQUIRED) -> '_Fields':
        """Return the mapping under ``key``."""
        return _Fields(self.source, self._get(key, default), self._name(key))

    def text(self, key: str, default=_REQUIRED) -> str:
        """Return the string under ``key``."""
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self._wrong(key, 'text', value)
        return value

    def integer(self, *keys: str) -> int:
        """Return the integer under the nested ``keys``, e.g. ``('duration', 'nanoseconds')``."""
        fields = self
        for key in keys[:-1]:
            fields = fields.mapping(key)
        value = fields._get(keys[-1], _REQUIRED)
        if isinstance(value, str) and re.fullmatch(r'[+-]?\d+', value.strip()):
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise fields._wrong(keys[-1], 'an integer', value)
        return value

    def _list(self, key: str) -> list:
        value = self._get(key, [])
        if not isinstance(value, list):
            raise self._wrong(key, 'a list', value)
        return value

    def entries(self, key: str) -> List['_Fields']:
        """Return the mappings listed under ``key`` (none when it is absent)."""
        return [_Fields(self.source, entry, f'{self._name(key)}[{index}]')
                for index, entry in enumerate(self._list(key))]

    def texts(self, key: str) -> List[str]:
        """Return the strings listed under ``key`` (none when it is absent)."""
        values = self._list(key)
        for value in values:
            if not isinstance(value, str):
                raise self._wrong(key, 'a list of file names', value)
        return values


def _shown(value) -> str:
    """Show a value in an error message: its repr, shortened to fit one line."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + '...'
