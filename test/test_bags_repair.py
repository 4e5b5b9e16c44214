"""Repair of a real rosbag2 recording cut short: every complete message of a cut chunk stays."""

from collections import Counter
import io
import struct

import lz4.frame
from macn_nav.bags import BagReader, BagWriter, check_bag, QosOffer, topic_info_for, WriterOptions
from macn_nav.cli.bag import main as macn_bag
from mcap.reader import make_reader
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String
import zstandard

NAV2 = 'data/bags/evo_nav2_turtlebot/nav2_turtlebot.mcap'
MESSAGE = 0x05
"""MCAP opcode of a Message record."""
STREAMS = {
    'zstd': lambda: zstandard.ZstdDecompressor().decompressobj(),
    'lz4': lambda: lz4.frame.LZ4FrameDecompressor(),
}
"""Streaming decoders, which decode a cut stream as far as its complete blocks go."""


def _records(data: bytes):
    """(opcode, end offset, body) of each whole record in uncompressed chunk data."""
    position = 0
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, position)
        end = position + 9 + length
        if end > len(data):
            return
        yield opcode, end, data[position + 9:end]
        position = end


def _expected_messages(original: bytes, cut_at: int):
    """
    Return the messages complete in the first ``cut_at`` bytes, and how many the cut chunk has.

    Worked out from the complete file: whole chunks count entirely; of the cut chunk, the
    messages that end within what its cut stream still decodes to. Messages are
    ``(topic, log time, data)``, sorted.
    """
    summary = make_reader(io.BytesIO(original)).get_summary()
    topics = {channel.id: channel.topic for channel in summary.channels.values()}
    expected, from_cut_chunk = [], 0
    for index in sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset):
        records_start = (index.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4
                         + len(index.compression) + 8)
        compressed = original[records_start:records_start + index.compressed_size]
        stream = STREAMS.get(index.compression)
        whole = stream().decompress(compressed) if stream else compressed
        assert len(whole) == index.uncompressed_size
        end_of_chunk = index.chunk_start_offset + index.chunk_length
        cut_chunk = index.chunk_start_offset < cut_at < end_of_chunk
        left = compressed[:max(0, cut_at - records_start)]
        decodable = len(whole) if end_of_chunk <= cut_at else len(
            stream().decompress(left) if stream else left)
        for opcode, end, body in _records(whole):
            if opcode == MESSAGE and end <= decodable:
                channel_id, _, log_time = struct.unpack_from('<HIQ', body)
                expected.append((topics[channel_id], log_time, bytes(body[22:])))
                from_cut_chunk += cut_chunk
    return sorted(expected), from_cut_chunk


@pytest.mark.parametrize('percent', [10, 50, 90])
def test_cut_nav2_recording_repairs_every_complete_message(shared_dir, tmp_path, capsys,
                                                           percent):
    original = (shared_dir / NAV2).read_bytes()
    cut_at = len(original) * percent // 100
    cut = tmp_path / 'cut'
    cut.mkdir()
    (cut / 'nav2_turtlebot.mcap').write_bytes(original[:cut_at])
    expected, from_cut_chunk = _expected_messages(original, cut_at)
    assert 0 < len(expected) <= 8197

    index = check_bag(cut)
    assert not index.files[0].complete
    assert index.message_count == len(expected)
    assert macn_bag(['check', str(cut), '--repair', str(tmp_path / 'fixed')]) == 1
    output = capsys.readouterr().out
    assert f'repaired copy {tmp_path / "fixed"}: {len(expected)} messages' in output
    if from_cut_chunk:
        assert f'{from_cut_chunk} complete messages recovered' in output
    repaired = BagReader(tmp_path / 'fixed')
    assert repaired.index().all_problems == []
    assert sorted((m.topic, m.log_time, m.data) for m in repaired.messages()) == expected
    # And they are the recording's own messages, byte for byte.
    complete = Counter((m.topic, m.log_time, m.data) for m in BagReader(shared_dir / NAV2)
                       .messages())
    assert not Counter(expected) - complete


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_cut_chunk_of_our_own_bag_keeps_its_complete_messages(tmp_path, compression):
    options = WriterOptions(compression=compression, chunk_size=10 ** 8, chunk_interval_s=1e6)
    with BagWriter(tmp_path / 'bag', options) as writer:
        writer.add_topic(topic_info_for('/chatter', 'std_msgs/msg/String', [QosOffer()]))
        for i in range(3000):
            text = f'{i} ' + ''.join(chr(97 + (i * k) % 26) for k in range(80))
            writer.write('/chatter', serialize_message(String(data=text)), i)
    original = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    cut_at = len(original) // 2
    expected, from_cut_chunk = _expected_messages(original, cut_at)
    assert 0 < from_cut_chunk == len(expected) < 3000
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(original[:cut_at])
    reader = BagReader(cut)
    assert sorted((m.topic, m.log_time, m.data) for m in reader.messages()) == expected
    assert f'{len(expected)} complete messages recovered' in ' '.join(reader.index().all_problems)
