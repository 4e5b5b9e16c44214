"""Bag metadata: topics, files and counts as rosbag2 writes them to ``metadata.yaml``."""

from dataclasses import dataclass, field
from typing import Dict, Tuple

from macn_nav.bags.format import BagError, METADATA_VERSION, ROS_DISTRO, SERIALIZATION_FORMAT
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
