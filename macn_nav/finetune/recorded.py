"""
A recorded run read back as the live nodes received it (ROS-free): :func:`read_run`.

The one bag -> model input reader of learning from a bag (:mod:`~macn_nav.finetune.from_bag`)
and of open-loop evaluation (:mod:`~macn_nav.finetune.open_loop`).
"""

from typing import Iterator, NamedTuple, Optional

from macn_nav.bags import BagReader
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             PayloadError, Stamp)
from macn_nav.finetune.config import LearningError
from macn_nav.scan import ACCEPT_EVERY_SCAN, laserscan_fields, scan_to_input, ScanError, ScanSpec

SCAN, DECISION, EVENT = 'scan', 'decision', 'event'


class Recorded(NamedTuple):
    """One recorded message, decoded."""

    kind: str
    """:data:`SCAN`, :data:`DECISION` or :data:`EVENT`."""

    value: object
    """
    The scan's model input (float32 ``(beams,)``), a :class:`~macn_nav.events.Decision` or an
    :class:`~macn_nav.events.EpisodeEvent`; None for a scan ``scan_to_input`` refuses or a
    payload that does not parse (the live nodes drop these too).
    """

    stamp: Optional[Stamp]
    """A scan's header stamp ``(sec, nanosec)``; None for the other kinds."""


def read_run(bag, spec: ScanSpec, scan_topic: str = '/scan',
             events: bool = True) -> Iterator[Recorded]:
    """
    Read the scans, decisions and (with ``events``) episode events of ``bag`` in log order.

    Every scan becomes model input for ``spec`` without the scan limits
    (``ACCEPT_EVERY_SCAN``): the recorded policy decided on it, whatever its limits were.

    :raises LearningError: now, not while iterating: a topic is missing or undecodable.
    """
    reader = BagReader(bag)
    decoders, undecodable = reader.decoders()
    kinds = {scan_topic: SCAN, '/' + DECISION_TOPIC: DECISION}
    if events:
        kinds['/' + EPISODE_TOPIC] = EVENT
    missing = [f'{topic} ({undecodable.get(topic, "not in the bag")})' for topic in kinds
               if topic not in decoders]
    if missing:
        raise LearningError(f'{bag}: cannot read {", ".join(missing)}')
    return _decoded(reader, decoders, kinds, spec)


def _decoded(reader, decoders, kinds, spec) -> Iterator[Recorded]:
    payloads = {DECISION: Decision, EVENT: EpisodeEvent}
    for message in reader.messages(topics=list(kinds)):
        kind, decoded = kinds[message.topic], decoders[message.topic](message.data)
        if kind == SCAN:
            stamp = (int(decoded.header.stamp.sec), int(decoded.header.stamp.nanosec))
            try:
                value = scan_to_input(spec=spec, limits=ACCEPT_EVERY_SCAN,
                                      **laserscan_fields(decoded))
            except ScanError:
                value = None
            yield Recorded(SCAN, value, stamp)
            continue
        try:
            value = payloads[kind].from_json(decoded.data)
        except PayloadError:
            value = None
        yield Recorded(kind, value, None)
