"""What reading one storage file yields: messages, and one pass's topics, counts and times."""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, NamedTuple, Tuple

from macn_nav.bags.metadata import TopicInfo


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
