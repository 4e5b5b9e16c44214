"""Constants of the bag format we write and the error every bag module raises."""

from macn_nav.events import DECISION_TOPIC, EPISODE_TOPIC, WEIGHTS_TOPIC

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


class BagError(Exception):
    """A bag that cannot be written or read as asked; the message says which file and why."""
