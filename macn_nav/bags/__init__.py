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
Modules: :mod:`.format` (constants, :class:`BagError`), :mod:`.qos`, :mod:`.interfaces` (message
definitions, type hashes), :mod:`.metadata`, :mod:`.writer`, :mod:`.reader` (a bag of one or more
files) over :mod:`.mcap_file` and :mod:`.sqlite_file` (one storage file each, yielding
:mod:`.records`), :mod:`.repair` (check, rewrite) and :mod:`.replay` (timing). Every public name is
importable from ``macn_nav.bags`` itself.
"""

from macn_nav.bags.format import (
    BagError, COMPRESSIONS, DEFAULT_TOPICS, LIBRARY, MCAP_PROFILE, METADATA_VERSION,
    RECORDER_NODE, ROS_DISTRO, SCHEMA_ENCODING, SERIALIZATION_FORMAT)
from macn_nav.bags.interfaces import message_definition, normalize_type, type_description_hash
from macn_nav.bags.metadata import BagMetadata, FileInfo, TopicInfo
from macn_nav.bags.qos import playback_qos, qos_offers_from_yaml, qos_offers_to_yaml, QosOffer
from macn_nav.bags.reader import BagIndex, BagReader
from macn_nav.bags.records import BagMessage, FileScan
from macn_nav.bags.repair import check_bag, rewrite_bag
from macn_nav.bags.replay import (
    CLOCK_TOPIC, replay_schedule, ReplayEvent, ReplayOptions, ReplayStats, run_replay)
from macn_nav.bags.writer import BagWriter, topic_info_for, WriterOptions

__all__ = [
    'BagError', 'BagIndex', 'BagMessage', 'BagMetadata', 'BagReader', 'BagWriter', 'check_bag',
    'CLOCK_TOPIC', 'COMPRESSIONS', 'DEFAULT_TOPICS', 'FileInfo', 'FileScan', 'LIBRARY',
    'MCAP_PROFILE', 'message_definition', 'METADATA_VERSION', 'normalize_type', 'playback_qos',
    'qos_offers_from_yaml', 'qos_offers_to_yaml', 'QosOffer', 'replay_schedule', 'ReplayEvent',
    'RECORDER_NODE', 'ReplayOptions', 'ReplayStats', 'rewrite_bag', 'ROS_DISTRO', 'run_replay',
    'SCHEMA_ENCODING', 'SERIALIZATION_FORMAT', 'TopicInfo', 'topic_info_for',
    'type_description_hash', 'WriterOptions',
]
