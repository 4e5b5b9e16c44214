"""Checking a bag for damage and copying what is readable to a new MCAP bag."""

from typing import Iterable, Optional

from macn_nav.bags.format import BagError
from macn_nav.bags.interfaces import definition_for
from macn_nav.bags.metadata import BagMetadata
from macn_nav.bags.reader import BagIndex, BagReader
from macn_nav.bags.writer import BagWriter, WriterOptions


def check_bag(path) -> BagIndex:
    """
    Scan a bag for damage; ``index.all_problems`` is empty for a healthy bag.

    A metadata.yaml that cannot be used is damage too: the storage files are checked without it.
    """
    reader = BagReader(path, repairing=True)
    index = reader.index()
    if reader.metadata is None and reader.path.is_dir():
        index.problems.append('no usable metadata.yaml (rosbag2 can reindex; a repaired copy has '
                              'one)')
    return index


def rewrite_bag(source, destination, options: WriterOptions = WriterOptions(),
                topics: Optional[Iterable[str]] = None, repairing: bool = False) -> BagMetadata:
    """
    Copy every readable message of ``source`` (MCAP or db3, damaged or not) to a new MCAP bag.

    This is both ``macn_bag check --repair`` (``repairing``: past a metadata.yaml that cannot be
    used) and ``macn_bag convert``. Definitions come from the source; when the source stored
    none (old db3 bags), the installed one is used if any. Nothing is written for a source that
    is no bag.
    """
    reader = BagReader(source, repairing=repairing)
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
            definition = definition_for(topic.type_name, definitions)
            # Without any definition rosbag2 writes an empty one too.
            writer.add_topic(topic, definition[1] if definition else '')
        for message in reader.messages(wanted):
            writer.write(message.topic, message.data, message.log_time, message.publish_time)
    return writer.metadata()
