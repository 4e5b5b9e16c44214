"""One MCAP storage file, read sequentially and damage-tolerantly (unfinished or cut files too)."""

import io
from pathlib import Path
import struct
from typing import Dict, Iterator, List, Tuple
import zlib

from macn_nav.bags.format import BagError
from macn_nav.bags.metadata import TopicInfo
from macn_nav.bags.records import BagMessage, FileScan
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

_MAGIC = b'\x89MCAP0\r\n'


class McapFile:
    """Sequential, damage-tolerant reader of one MCAP file (complete, unfinished or damaged)."""

    def __init__(self, path: Path):
        self.path = path

    def _records(self, scan: FileScan) -> Iterator[Tuple[int, memoryview, int, bool]]:
        """
        Top-level records as ``(opcode, body, offset, whole)``; stops at the footer.

        A Chunk cut short by the end of the file comes last, with ``whole`` False and the rest of
        the file as its body; any other broken framing ends the file. Both mark ``scan``
        incomplete; a file that does not start with the MCAP magic is a BagError.
        """
        size = self.path.stat().st_size
        with open(self.path, 'rb') as stream:
            if stream.read(len(_MAGIC)) != _MAGIC:
                raise BagError(f'{self.path}: not an MCAP file (it does not start with the MCAP '
                               'magic)')
            offset = len(_MAGIC)
            while True:
                head = stream.read(9)
                if not head:
                    scan.complete = False
                    scan.problems.append(f'{self.path.name}: ends at byte {offset} without a '
                                         'footer (unfinished recording)')
                    return
                if len(head) < 9:
                    break
                opcode, length = struct.unpack('<BQ', head)
                if length > size - offset - 9:
                    if opcode == Opcode.CHUNK:
                        scan.complete = False
                        yield opcode, memoryview(stream.read()), offset, False
                        return
                    break
                body = memoryview(stream.read(length))
                if opcode == Opcode.FOOTER:
                    if stream.read(len(_MAGIC)) != _MAGIC:
                        scan.problems.append(f'{self.path.name}: no closing magic after footer')
                    return
                yield opcode, body, offset, True
                offset += 9 + length
        scan.complete = False
        scan.problems.append(f'{self.path.name}: truncated record at byte {offset} '
                             '(unfinished recording or cut copy)')

    def read(self, scan: FileScan, want_data: bool, topics=None) -> Iterator[BagMessage]:
        """One pass: fills ``scan``; yields messages (sorted by log time within each chunk)."""
        schemas: Dict[int, Schema] = {}
        channel_topics: Dict[int, str] = {}

        def parse(record_class, body):
            return record_class.read(ReadDataStream(io.BytesIO(body)))

        def on_schema(body):
            schema = parse(Schema, body)
            schemas[schema.id] = schema

        def on_channel(body):
            channel = parse(Channel, body)
            if channel.id in channel_topics:
                return
            schema = schemas.get(channel.schema_id)
            type_name = schema.name if schema is not None else ''
            channel_topics[channel.id] = channel.topic
            scan.topics.setdefault(channel.topic, TopicInfo(
                name=channel.topic, type_name=type_name,
                offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
                serialization_format=channel.message_encoding))
            scan.counts.setdefault(channel.topic, 0)
            if schema is not None:
                scan.definitions.setdefault(schema.name, (schema.encoding,
                                                          bytes(schema.data).decode()))

        def message(body):
            channel_id, _, log_time, publish_time = struct.unpack_from('<HIQQ', body)
            topic = channel_topics.get(channel_id)
            if topic is None:
                raise BagError(f'message on unknown channel {channel_id}')
            return topic, log_time, publish_time, body

        handlers = {Opcode.SCHEMA: on_schema, Opcode.CHANNEL: on_channel}
        scan.storage_identifier = 'mcap'
        for opcode, body, offset, whole in self._records(scan):
            batch = []
            try:
                # A chunk is split whole before its messages count, so broken framing (or an
                # unknown channel) skips all of it.
                records = (_split_records(_chunk_data(body, whole), whole)
                           if opcode == Opcode.CHUNK else [(opcode, body)])
                for inner_opcode, inner_body in records:
                    if inner_opcode in handlers:
                        handlers[inner_opcode](inner_body)
                    elif inner_opcode == Opcode.MESSAGE:
                        batch.append(message(inner_body))
            except Exception as error:  # noqa: B902 -- any decoding failure means damage here
                scan.problems.append(f'{self.path.name}: damaged record at byte {offset} '
                                     f'skipped ({error!r})')
                continue
            if not whole:
                scan.problems.append(
                    f'{self.path.name}: cut short inside the chunk at byte {offset} (unfinished '
                    f'recording or cut copy); {len(batch)} complete messages recovered from it')
            batch.sort(key=lambda entry: entry[1])
            for topic, log_time, publish_time, message_body in batch:
                scan.add(topic, log_time)
                if want_data and (topics is None or topic in topics):
                    yield BagMessage(topic, log_time, publish_time, bytes(message_body[22:]))


def _decompressor(compression: str):
    """Return a streaming decompressor for a chunk: it decodes whole or cut data alike."""
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompressobj()
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.LZ4FrameDecompressor()
    raise BagError(f'unsupported chunk compression {compression!r}')


def _chunk_data(body: memoryview, whole: bool) -> memoryview:
    """
    Return the records part of a Chunk body, decompressed; size- and CRC-checked when whole.

    A cut chunk is decompressed as a stream, as far as its bytes go (zstd and lz4 decode block
    by block), so its records may end inside one; its header must have survived.
    """
    uncompressed_size, crc, name_length = struct.unpack_from('<QII', body, 16)
    position = 16 + 16
    compression = bytes(body[position:position + name_length]).decode()
    position += name_length
    (data_length,) = struct.unpack_from('<Q', body, position)
    data = body[position + 8:position + 8 + data_length]
    if whole and len(data) != data_length:
        raise BagError('chunk data is cut short')
    if compression:
        data = _decompressor(compression).decompress(data)
    if whole and len(data) != uncompressed_size:
        raise BagError('uncompressed size does not match')
    if whole and crc and zlib.crc32(data) != crc:
        raise BagError('CRC mismatch')
    return memoryview(data)[:uncompressed_size]


def _split_records(data: memoryview, whole: bool) -> List[Tuple[int, memoryview]]:
    """Split a chunk's records into ``(opcode, body)``; a cut chunk's partial last is left out."""
    records = []
    position = 0
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, position)
        end = position + 9 + length
        if end > len(data):
            break
        records.append((opcode, data[position + 9:end]))
        position = end
    if whole and position != len(data):
        raise BagError('record runs past the chunk end')
    return records
