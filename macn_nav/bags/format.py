"""Constants of the bag format we write and the errors every bag module raises."""

from macn_nav.events import DECISION_TOPIC, EPISODE_TOPIC, WEIGHTS_TOPIC
import yaml

DEFAULT_TOPICS = ('/scan', '/cmd_vel', '/odom', '/clock') + tuple(
    '/' + name for name in (DECISION_TOPIC, EPISODE_TOPIC, WEIGHTS_TOPIC))
"""What ``macn_bag record`` records when no topic is named: every topic macn_nav uses."""

RECORDER_NODE = 'macn_bag_recorder'
"""The node name of ``macn_bag record`` (:mod:`macn_nav.nodes.bag_recorder`)."""

METADATA_VERSION = 8
"""rosbag2 metadata version we write (Jazzy): per-file info, type hashes, ros_distro."""

ROS_DISTRO = 'jazzy'
SERIALIZATION_FORMAT = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
MCAP_PROFILE = 'ros2'
LIBRARY = 'macn_nav.bags (mcap-python)'
COMPRESSIONS = ('zstd', 'lz4', 'none')


class BagError(Exception):
    """A bag that cannot be written or read as asked; the message says which file and why."""


class MetadataError(BagError):
    """A ``metadata.yaml`` that cannot be used: not text, not YAML, or not rosbag2's layout."""


def yaml_problem(error: yaml.YAMLError) -> str:
    """One line for a YAML error: what is wrong and where (PyYAML's text spans several lines)."""
    if isinstance(error, yaml.MarkedYAMLError) and error.problem_mark is not None:
        mark = error.problem_mark
        return f'{error.problem} (line {mark.line + 1}, column {mark.column + 1})'
    if isinstance(error, yaml.reader.ReaderError):
        code = error.character if isinstance(error.character, int) else ord(error.character)
        return f'{error.reason}: character #x{code:04x} at offset {error.position}'
    return ' '.join(str(error).split())
