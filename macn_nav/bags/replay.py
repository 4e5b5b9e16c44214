"""Replay timing: when each message of a bag is published, and a loop that keeps to it."""

from dataclasses import dataclass, field
import itertools
import time
from typing import Callable, Dict, Iterable, Iterator, List, NamedTuple, Optional, Tuple

from macn_nav.bags.format import BagError
from macn_nav.bags.reader import BagReader
from macn_nav.bags.records import BagMessage


@dataclass(frozen=True)
class ReplayOptions:
    """How a bag is played back (``macn_bag replay``)."""

    rate: float = 1.0
    """Playback speed factor: 2.0 plays twice as fast."""

    loop: bool = False
    """Start over after the last message, until stopped."""

    start_offset_s: float = 0.0
    """Skip this much bag time from the first message on."""

    clock_hz: float = 0.0
    """Publish the bag time on ``/clock`` this often (wall time); 0: no clock."""

    topics: Tuple[str, ...] = ()
    """Play only these topics; empty: all."""

    remap: Dict[str, str] = field(default_factory=dict)
    """Recorded topic -> topic to publish on."""

    wait_for_subscribers_s: float = 5.0
    """
    Longest wait, before the first message, for subscribers to be ready for it; 0: no wait.

    The default is longer than the 2.9 s that DDS discovery took here at worst (it depends on
    DDS announcement periods); the wait ends as soon as every topic's subscribers are ready.
    """

    def __post_init__(self):
        if not self.rate > 0.0:
            raise BagError(f'rate must be > 0, got {self.rate!r}')
        if min(self.start_offset_s, self.clock_hz, self.wait_for_subscribers_s) < 0.0:
            raise BagError('start_offset_s, clock_hz and wait_for_subscribers_s must be >= 0')


CLOCK_TOPIC = '/clock'


class ReplayEvent(NamedTuple):
    """Something to publish ``wall_offset`` seconds after playback started."""

    wall_offset: float
    bag_time: int
    topic: str
    message: Optional[BagMessage]
    """None for a ``/clock`` tick."""


def replay_schedule(reader: BagReader, options: ReplayOptions) -> Iterator[ReplayEvent]:
    """
    When to publish what: message ``m`` at ``(m.log_time - t0) / rate`` s, t0 = start + offset.

    With ``loop`` the bag starts over right after its last message (infinite iterator). Clock
    ticks (topic ``/clock``) are interleaved every ``1 / clock_hz`` s of wall time.
    """
    index = reader.index()
    if not index.message_count:
        return
    t0 = index.starting_time + round(options.start_offset_s * 1e9)
    span = (index.end_time - t0) / 1e9 / options.rate
    if span < 0:
        return
    topics = options.topics or None
    period = 1.0 / options.clock_hz if options.clock_hz else None
    next_tick = 0.0
    pass_start = 0.0
    while True:
        played = False
        for message in reader.messages(topics, starting_time=t0):
            played = True
            wall = pass_start + (message.log_time - t0) / 1e9 / options.rate
            while period is not None and next_tick <= wall:
                tick_bag = t0 + round((next_tick - pass_start) * options.rate * 1e9)
                yield ReplayEvent(next_tick, tick_bag, CLOCK_TOPIC, None)
                next_tick += period
            yield ReplayEvent(wall, message.log_time,
                              options.remap.get(message.topic, message.topic), message)
        if not (options.loop and played):
            return
        # The next pass starts one mean inter-message gap later, so loops do not burst.
        pass_start += span + span / max(index.message_count - 1, 1)


@dataclass
class ReplayStats:
    """What a playback did; lateness is publish time minus scheduled time, seconds."""

    counts: Dict[str, int] = field(default_factory=dict)
    """Messages (not clock ticks) published, per topic published on."""

    lateness: List[float] = field(default_factory=list)
    """Per published message."""

    @property
    def published(self) -> int:
        """Messages (not clock ticks) published."""
        return sum(self.counts.values())


def run_replay(events: Iterable[ReplayEvent], publish: Callable[[ReplayEvent], None],
               should_stop: Callable[[], bool] = lambda: False) -> ReplayStats:
    """Publish each event at its time (monotonic clock); returns lateness statistics."""
    stats = ReplayStats()
    events = iter(events)
    first = next(events, None)
    if first is None:
        return stats
    # The clock starts once the first event is at hand: opening the bag takes time.
    start = time.monotonic()
    for event in itertools.chain([first], events):
        deadline = start + event.wall_offset
        while True:
            if should_stop():
                return stats
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            time.sleep(min(remaining, 0.05))
        publish(event)
        if event.message is not None:
            stats.counts[event.topic] = stats.counts.get(event.topic, 0) + 1
            stats.lateness.append(time.monotonic() - deadline)
    return stats
