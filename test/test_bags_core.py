"""Bags without DDS: round trips, rosbag2 layout, split, damage, db3, replay schedule."""

import math
from pathlib import Path
import re
import shutil
import stat

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Twist
from macn_nav.bags import (
    BagError, BagMetadata, BagReader, BagWriter, check_bag, message_definition,
    qos_offers_from_yaml, qos_offers_to_yaml, QosOffer, replay_schedule, ReplayOptions,
    topic_info_for, type_description_hash, WriterOptions)
from macn_nav.cli.bag import main as macn_bag
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header, String
import yaml

SHARED_BAGS = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'bags'
SECOND = 1_000_000_000


def _header(i):
    return Header(stamp=Time(sec=1700000000 + i, nanosec=123 * i), frame_id=f'frame_{i}')


def sample_messages(i):
    """One message of every type macn_nav uses, with contents that depend on ``i``."""
    # float32 fields get values float32 holds exactly, so messages compare equal after a trip.
    scan = LaserScan(header=_header(i), angle_min=-2.0, angle_max=2.0, angle_increment=0.03125,
                     range_min=0.015625, range_max=5.5)
    scan.ranges = [0.5 + 0.01 * (i + k) for k in range(99)] + [math.inf]
    twist = Twist()
    twist.linear.x, twist.angular.z = 0.2, -0.5 * (i % 3)
    odom = Odometry(header=_header(i), child_frame_id='base_link')
    odom.pose.pose.position.x = 0.1 * i
    odom.pose.covariance[7] = 0.25
    odom.twist.twist.angular.z = 1.0
    pose = PoseStamped(header=_header(i))
    pose.pose.orientation.w = 1.0
    diagnostics = DiagnosticArray(header=_header(i), status=[DiagnosticStatus(
        level=DiagnosticStatus.WARN, name='policy', message=f'step {i}',
        values=[KeyValue(key='weights', value='v3')])])
    return {
        '/scan': scan, '/cmd_vel': twist, '/odom': odom, '/mocap/pose': pose,
        '/macn/episode_event': String(data=f'goal {i}'), '/header': _header(i),
        '/diagnostics': diagnostics, '/clock': Clock(clock=Time(sec=i, nanosec=5)),
    }


def _type_name(message):
    module = type(message).__module__.split('.')[0]
    return f'{module}/msg/{type(message).__name__}'


def write_sample_bag(directory, count=5, options=WriterOptions(), step=SECOND // 10):
    """Write ``count`` messages of every sample type; return (topic, log time, message)s."""
    written = []
    with BagWriter(directory, options) as writer:
        for name, message in sample_messages(0).items():
            writer.add_topic(topic_info_for(name, _type_name(message), [QosOffer()]))
        for i in range(count):
            for name, message in sample_messages(i).items():
                log_time = 1_000 * SECOND + i * step
                writer.write(name, serialize_message(message), log_time)
                written.append((name, log_time, message))
    return written


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_every_message_type_round_trips_into_real_messages(tmp_path, compression):
    written = write_sample_bag(tmp_path / 'bag', options=WriterOptions(compression=compression))
    reader = BagReader(tmp_path / 'bag')
    read = list(reader.messages())
    assert [(m.topic, m.log_time) for m in read] == [(n, t) for n, t, _ in written]
    for message, (_, _, original) in zip(read, written):
        assert deserialize_message(message.data, type(original)) == original
    assert reader.index().all_problems == []


def test_files_read_with_plain_mcap_tools_as_rosbag2_would(tmp_path):
    write_sample_bag(tmp_path / 'bag', count=2)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        mcap = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert mcap.get_header().profile == 'ros2'
        summary = mcap.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            offers = qos_offers_from_yaml(channel.metadata['offered_qos_profiles'])
            assert offers == [QosOffer()]
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        decoded = {channel.topic: message for _, channel, _, message
                   in mcap.iter_decoded_messages()}
        assert decoded['/scan'].ranges[-1] == math.inf
        assert decoded['/odom'].pose.covariance[7] == 0.25
        assert decoded['/diagnostics'].status[0].values[0].value == 'v3'
        [record] = list(mcap.iter_metadata())
        assert record.name == 'rosbag2'
        embedded = record.metadata['serialized_metadata']
        assert embedded.startswith('version: 8\n')
        assert BagMetadata.from_yaml(embedded).message_count == 16


def test_schema_text_and_hash_match_what_rosbag2_wrote():
    bag = SHARED_BAGS / 'evo_nav2_turtlebot' / 'nav2_turtlebot.mcap'
    if not bag.is_file():
        pytest.skip('shared bags not present')
    with open(bag, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.name in ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseWithCovarianceStamped'):
            assert message_definition(schema.name).strip() == schema.data.decode().strip()
            assert type_description_hash(schema.name) == channel.metadata['topic_type_hash']


def test_service_events_round_trip_like_rosbag2_writes_them(tmp_path):
    from service_msgs.msg import ServiceEventInfo
    from std_srvs.srv import Trigger
    definition = message_definition('std_srvs/srv/Trigger_Event')
    assert definition.startswith('---\nbool success')
    events = []
    kinds = (ServiceEventInfo.REQUEST_SENT, ServiceEventInfo.RESPONSE_SENT)
    for sequence, kind in enumerate(kinds):
        event = Trigger.Event(info=ServiceEventInfo(event_type=kind, sequence_number=sequence))
        if kind == ServiceEventInfo.RESPONSE_SENT:
            event.response = [Trigger.Response(success=True, message='reset done')]
        else:
            event.request = [Trigger.Request()]
        events.append(event)
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic(topic_info_for('/reset/_service_event', 'std_srvs/srv/Trigger_Event'))
        for i, event in enumerate(events):
            writer.write('/reset/_service_event', serialize_message(event), i)
    reader = BagReader(tmp_path / 'bag')
    topic = reader.index().topics['/reset/_service_event']
    assert topic.type_description_hash == type_description_hash('std_srvs/srv/Trigger_Event')
    assert topic.type_description_hash.startswith('RIHS01_')
    read = [deserialize_message(m.data, Trigger.Event) for m in reader.messages()]
    assert read == events
    decoders, undecodable = reader.decoders()
    assert undecodable == {}
    decoded = [decoders[m.topic](m.data) for m in reader.messages()]
    assert decoded[1].response[0].message == 'reset done' and decoded[0].response == []


def test_definition_of_uninstalled_type_is_a_clear_error():
    with pytest.raises(BagError, match='not installed'):
        message_definition('no_such_pkg/msg/Nothing')
    with pytest.raises(BagError, match='not a ROS interface type'):
        message_definition('LaserScan')


def test_metadata_yaml_is_rosbag2_version_8(tmp_path):
    write_sample_bag(tmp_path / 'bag', count=4)
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['version'] == 8 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 32
    assert info['starting_time']['nanoseconds_since_epoch'] == 1_000 * SECOND
    assert info['duration']['nanoseconds'] == 3 * SECOND // 10
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert info['files'][0]['message_count'] == 32
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert set(counts.values()) == {4} and len(counts) == 8
    scan = next(t['topic_metadata'] for t in info['topics_with_message_count']
                if t['topic_metadata']['name'] == '/scan')
    assert scan['type'] == 'sensor_msgs/msg/LaserScan'
    assert scan['type_description_hash'] == type_description_hash('sensor_msgs/msg/LaserScan')
    assert BagMetadata.from_yaml((tmp_path / 'bag' / 'metadata.yaml').read_text()).files[0] \
        .message_count == 32


def test_qos_offers_read_both_numbers_and_names():
    named = ('- history: keep_last\n  depth: 5\n  reliability: best_effort\n'
             '  durability: transient_local\n  deadline:\n    sec: 1\n    nsec: 2\n'
             '  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: automatic\n'
             '  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n'
             '  avoid_ros_namespace_conventions: false')
    [offer] = qos_offers_from_yaml(named)
    assert (offer.history, offer.depth, offer.reliability, offer.durability) == (1, 5, 2, 1)
    assert offer.deadline == (1, 2)
    assert qos_offers_from_yaml(qos_offers_to_yaml([offer])) == [offer]
    assert qos_offers_from_yaml('') == []
    with pytest.raises(BagError):
        qos_offers_from_yaml('- history: sometimes')


def test_split_by_size_gives_files_whose_counts_add_up(tmp_path):
    options = WriterOptions(chunk_size=4096, max_bag_size=12_000)
    written = write_sample_bag(tmp_path / 'bag', count=40, options=options)
    files = sorted((tmp_path / 'bag').glob('*.mcap'))
    assert len(files) >= 3
    metadata = BagMetadata.from_yaml((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert [info.path for info in metadata.files] == [f'bag_{i}.mcap' for i in range(len(files))]
    per_file = [BagReader(path).index().message_count for path in files]
    assert per_file == [info.message_count for info in metadata.files]
    assert sum(per_file) == len(written) == metadata.message_count
    read = list(BagReader(tmp_path / 'bag').messages())
    assert [(m.topic, m.log_time) for m in read] == [(n, t) for n, t, _ in written]
    with open(files[0], 'rb') as stream:
        [record] = list(make_reader(stream).iter_metadata())
    embedded = BagMetadata.from_yaml(record.metadata['serialized_metadata'])
    assert embedded.files == metadata.files[:1]


def test_split_by_duration(tmp_path):
    options = WriterOptions(max_bag_duration_s=1.0)
    write_sample_bag(tmp_path / 'bag', count=30, options=options)
    metadata = BagMetadata.from_yaml((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert len(metadata.files) == 3
    assert all(info.duration < SECOND for info in metadata.files)


def test_writer_refuses_bad_input(tmp_path):
    with pytest.raises(BagError, match='compression'):
        WriterOptions(compression='gzip')
    write_sample_bag(tmp_path / 'bag', count=1)
    with pytest.raises(BagError, match='already exists'):
        BagWriter(tmp_path / 'bag')
    with BagWriter(tmp_path / 'other') as writer:
        with pytest.raises(BagError, match='not added'):
            writer.write('/scan', b'', 0)


def _chunk_ends(path):
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return sorted((index.chunk_start_offset + index.chunk_length, index.message_end_time)
                  for index in summary.chunk_indexes)


def test_cut_file_keeps_every_chunk_before_the_cut_and_repairs(tmp_path):
    options = WriterOptions(chunk_interval_s=0.25)
    written = write_sample_bag(tmp_path / 'bag', count=20, options=options)
    source = tmp_path / 'bag' / 'bag_0.mcap'
    chunks = _chunk_ends(source)
    assert len(chunks) >= 4
    (cut_at, last_time), next_end = chunks[2], chunks[3][0]
    cut = tmp_path / 'cut'
    cut.mkdir()
    (cut / 'cut_0.mcap').write_bytes(source.read_bytes()[:(cut_at + next_end) // 2])
    index = check_bag(cut)
    assert not index.files[0].complete and index.all_problems
    expected = [(n, t) for n, t, _ in written if t <= last_time]
    assert [(m.topic, m.log_time) for m in BagReader(cut).messages()] == expected
    assert macn_bag(['check', str(cut), '--repair', str(tmp_path / 'fixed')]) == 1
    repaired = BagReader(tmp_path / 'fixed')
    assert repaired.index().all_problems == [] and repaired.metadata is not None
    assert [(m.topic, m.log_time) for m in repaired.messages()] == expected
    assert macn_bag(['check', str(tmp_path / 'fixed')]) == 0


def test_damaged_chunk_is_skipped_and_reported(tmp_path):
    written = write_sample_bag(tmp_path / 'bag', count=20, options=WriterOptions(
        compression='none', chunk_interval_s=0.25))
    path = tmp_path / 'bag' / 'bag_0.mcap'
    with open(path, 'rb') as stream:
        chunk = sorted(make_reader(stream).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 5] ^= 0xFF
    path.write_bytes(bytes(data))
    index = BagReader(tmp_path / 'bag').index()
    assert any('damaged' in problem for problem in index.all_problems)
    lost = [t for _, t, _ in written
            if chunk.message_start_time <= t <= chunk.message_end_time]
    assert index.message_count == len(written) - len(lost)


def _shared_bags():
    if not SHARED_BAGS.is_dir():
        return []
    bags = []
    for folder in sorted(SHARED_BAGS.iterdir()):
        if (folder / 'metadata.yaml').is_file() or 'no_metadata' in folder.name:
            bags.append(folder)
        else:
            bags += sorted(p for p in folder.iterdir() if p.suffix in ('.mcap', '.db3'))
    return bags


def _counts_from_conformance_json(path: Path):
    """Topic -> (schema name, count) from foxglove's expected record stream beside the file."""
    import json
    records = json.loads(path.with_suffix('.json').read_text())['records']
    fields = [(r['type'], dict(r['fields'])) for r in records]
    schemas = {f['id']: f['name'] for kind, f in fields if kind == 'Schema'}
    channels = {f['id']: (f['topic'], schemas.get(f['schema_id'], ''))
                for kind, f in fields if kind == 'Channel'}
    expected = {topic: (schema, 0) for topic, schema in channels.values()}
    for kind, f in fields:
        if kind == 'Message':
            topic, schema = channels[f['channel_id']]
            expected[topic] = (schema, expected[topic][1] + 1)
    return expected


def _expected_counts(bag: Path):
    """Topic -> (type, count) from metadata.yaml, the MCAP summary or the db3 metadata table."""
    if bag.is_dir() and (bag / 'metadata.yaml').is_file():
        metadata = BagMetadata.from_yaml((bag / 'metadata.yaml').read_text())
        return {t.name: (t.type_name, c) for t, c in metadata.topics}
    if bag.suffix == '.db3':
        import sqlite3
        connection = sqlite3.connect(f'file:{bag}?immutable=1', uri=True)
        text = connection.execute('SELECT metadata FROM metadata ORDER BY id DESC').fetchone()[0]
        connection.close()
        return {t.name: (t.type_name, c) for t, c in BagMetadata.from_yaml(text).topics}
    expected = {}
    for path in [bag] if bag.is_file() else sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            summary = make_reader(stream).get_summary()
        if summary is None:
            return _counts_from_conformance_json(path)
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            count = summary.statistics.channel_message_counts.get(channel_id, 0)
            name, previous = channel.topic, expected.get(channel.topic, ('', 0))[1]
            expected[name] = (schema.name if schema else '', previous + count)
    return expected


@pytest.mark.parametrize('bag', _shared_bags(), ids=lambda p: p.name)
def test_shared_bag_topics_types_and_counts_match_its_metadata(bag):
    before = sorted(p.name for p in bag.parent.iterdir())
    reader = BagReader(bag)
    index = reader.index()
    assert index.all_problems == []
    found = {name: (topic.type_name, index.counts[name]) for name, topic in index.topics.items()}
    assert found == _expected_counts(bag)
    decoders, undecodable = reader.decoders()
    for message in reader.messages():
        if message.topic in decoders:
            decoders[message.topic](message.data)
    foreign = {name for name, topic in index.topics.items()
               if topic.serialization_format != 'cdr'}
    assert set(undecodable) == foreign
    assert sorted(p.name for p in bag.parent.iterdir()) == before


def _shared_folders():
    return sorted(SHARED_BAGS.iterdir()) if SHARED_BAGS.is_dir() else []


@pytest.mark.parametrize('folder', _shared_folders(), ids=lambda p: p.name)
def test_shared_folder_reads_as_its_one_bag_or_is_refused_naming_its_bags(folder):
    files = sorted(p for p in folder.iterdir() if p.suffix in ('.mcap', '.db3'))
    # rosbag2 numbers the files of one split bag <bag>_<index>; anything else is separate bags.
    bags = {(re.sub(r'_\d+$', '', p.stem), p.suffix) for p in files}
    if (folder / 'metadata.yaml').is_file() or len(bags) == 1:
        index = BagReader(folder).index()
        assert index.all_problems == []
        assert index.message_count == sum(BagReader(p).index().message_count for p in files)
    else:
        with pytest.raises(BagError, match=f'holds {len(bags)} separate bags') as error:
            BagReader(folder)
        assert all(p.name in str(error.value) for p in files)


def test_db3_in_read_only_directory_is_read_without_side_files_and_converts(tmp_path):
    source = SHARED_BAGS / 'rosbag2_py_sqlite3_talker'
    if not source.is_dir():
        pytest.skip('shared bags not present')
    copy = tmp_path / 'talker'
    shutil.copytree(source, copy)
    copy.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        original = list(BagReader(copy).messages())
        assert sorted(p.name for p in copy.iterdir()) == ['metadata.yaml', 'talker.db3']
    finally:
        copy.chmod(stat.S_IRWXU)
    assert len(original) == 20
    assert macn_bag(['convert', str(copy), str(tmp_path / 'mcap')]) == 0
    converted = BagReader(tmp_path / 'mcap')
    assert list(converted.messages()) == original
    assert converted.index().counts == {'/rosout': 10, '/parameter_events': 0, '/topic': 10}
    strings = [deserialize_message(m.data, String).data for m in original if m.topic == '/topic']
    assert strings == [f'Hello, world! {i}' for i in range(10)]


def test_db3_with_pending_wal_is_read_from_a_private_copy(tmp_path):
    import sqlite3
    path = tmp_path / 'wal' / 'wal_0.db3'
    path.parent.mkdir()
    connection = sqlite3.connect(path)
    connection.execute('PRAGMA journal_mode=WAL')
    connection.execute('PRAGMA wal_autocheckpoint=0')
    connection.executescript(
        'CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, '
        'serialization_format TEXT, offered_qos_profiles TEXT);'
        'CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, '
        "data BLOB); INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String', 'cdr', '');")
    for i in range(3):
        connection.execute('INSERT INTO messages VALUES (?, 1, ?, ?)',
                           (i + 1, i, serialize_message(String(data=str(i)))))
    connection.commit()
    shutil.copyfile(path, tmp_path / 'main.db3')
    shutil.copyfile(f'{path}-wal', tmp_path / 'main.db3-wal')
    connection.close()
    snapshot = tmp_path / 'snapshot'
    snapshot.mkdir()
    shutil.copyfile(tmp_path / 'main.db3', snapshot / 'snap_0.db3')
    shutil.copyfile(tmp_path / 'main.db3-wal', snapshot / 'snap_0.db3-wal')
    before = {p.name: p.read_bytes() for p in snapshot.iterdir()}
    messages = list(BagReader(snapshot / 'snap_0.db3').messages())
    assert [deserialize_message(m.data, String).data for m in messages] == ['0', '1', '2']
    assert {p.name: p.read_bytes() for p in snapshot.iterdir()} == before


def _schedule(bag, **options):
    return replay_schedule(BagReader(bag), ReplayOptions(**options))


def test_replay_schedule_keeps_timing_scaled_by_rate_from_an_offset(tmp_path):
    written = write_sample_bag(tmp_path / 'bag', count=10, step=SECOND // 5)
    events = list(_schedule(tmp_path / 'bag', rate=2.0, start_offset_s=0.5,
                            topics=('/scan',), remap={'/scan': '/scan_played'}))
    times = [t for name, t, _ in written if name == '/scan' and t >= 1_000 * SECOND + SECOND // 2]
    assert [e.bag_time for e in events] == times
    assert {e.topic for e in events} == {'/scan_played'}
    assert [e.wall_offset for e in events] == pytest.approx(
        [(t - (1_000 * SECOND + SECOND // 2)) / 2e9 for t in times])


def test_replay_schedule_loops_and_ticks_the_clock(tmp_path):
    write_sample_bag(tmp_path / 'bag', count=5, step=SECOND // 4)
    events = _schedule(tmp_path / 'bag', loop=True, clock_hz=10.0, topics=('/cmd_vel',))
    first = [next(events) for _ in range(40)]
    messages = [e for e in first if e.message is not None]
    ticks = [e for e in first if e.message is None]
    assert len(messages) > 5, 'the bag did not start over'
    assert [m.bag_time for m in messages[5:10]] == [m.bag_time for m in messages[:5]]
    walls = [e.wall_offset for e in first]
    assert walls == sorted(walls)
    assert [t.wall_offset for t in ticks[:3]] == pytest.approx([0.0, 0.1, 0.2])
    assert {t.topic for t in ticks} == {'/clock'}
    assert ticks[1].bag_time == 1_000 * SECOND + SECOND // 10
    assert list(_schedule(tmp_path / 'bag', loop=True, topics=('/not_recorded',))) == []
    with pytest.raises(BagError, match='rate'):
        ReplayOptions(rate=0.0)


def test_info_lists_topics_types_counts_and_qos(tmp_path, capsys):
    write_sample_bag(tmp_path / 'bag', count=3)
    assert macn_bag(['info', str(tmp_path / 'bag')]) == 0
    text = capsys.readouterr().out
    assert 'Messages:          24' in text
    assert 'Topic: /scan | Type: sensor_msgs/msg/LaserScan | Count: 3' in text
    assert 'QoS: reliable, volatile, keep_last 10' in text
    assert macn_bag(['info', str(tmp_path / 'missing')]) == 2
