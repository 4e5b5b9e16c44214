"""``macn_bag record`` and ``replay`` as real processes over DDS (loopback, per-test domain)."""

from pathlib import Path
import signal
import subprocess
import sys

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from macn_nav.bags import (
    BagMetadata, BagReader, BagWriter, check_bag, qos_offers_from_yaml, QosOffer,
    topic_info_for, WriterOptions)
import pytest
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header, String

BAG = [sys.executable, '-m', 'macn_nav.cli.bag']
SHARED_BAGS = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'bags'
SECOND = 1_000_000_000
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def _wait_matched(ros_node, publishers):
    assert ros_node.spin_until(
        lambda: all(p.get_subscription_count() > 0 for p in publishers), timeout=20.0)


def test_record_writes_what_was_published_and_sigint_closes(launch, ros_node, tmp_path):
    out = tmp_path / 'run'
    recorder = launch(BAG + ['record', '-o', str(out), '/scan', '/cmd_vel', '/header'],
                      name='recorder', ready_line='recording to')
    scans = ros_node.node.create_publisher(LaserScan, '/scan', qos_profile_sensor_data)
    twists = ros_node.node.create_publisher(Twist, '/cmd_vel', RELIABLE)
    headers = ros_node.node.create_publisher(Header, '/header', RELIABLE)
    for topic in ('/scan', '/cmd_vel', '/header'):
        recorder.wait_for_line(f'subscribed to {topic} ', timeout=20.0)
    _wait_matched(ros_node, [scans, twists, headers])
    sent = []
    for i in range(10):
        scan = LaserScan(range_max=5.5, ranges=[0.25 * i] * 100)
        twist = Twist()
        twist.angular.z = 0.5 * i
        header = Header(frame_id=f'f{i}', stamp=Time(sec=i))
        for publisher, message in ((scans, scan), (twists, twist), (headers, header)):
            publisher.publish(message)
            sent.append(message)
        ros_node.spin_for(0.02)
    ros_node.spin_for(0.5)
    assert recorder.stop(signal.SIGINT) == 0, recorder.log()
    assert 'closed' in recorder.log()
    metadata = BagMetadata.from_yaml((out / 'metadata.yaml').read_text())
    assert {t.name: c for t, c in metadata.topics} == {'/scan': 10, '/cmd_vel': 10, '/header': 10}
    reader = BagReader(out)
    assert reader.index().all_problems == []
    received = {}
    for message in reader.messages():
        kind = {'/scan': LaserScan, '/cmd_vel': Twist, '/header': Header}[message.topic]
        received.setdefault(message.topic, []).append(deserialize_message(message.data, kind))
    assert received['/scan'] == [m for m in sent if isinstance(m, LaserScan)]
    assert received['/cmd_vel'] == [m for m in sent if isinstance(m, Twist)]
    assert received['/header'] == [m for m in sent if isinstance(m, Header)]
    offers = qos_offers_from_yaml(reader.index().topics['/scan'].offered_qos_profiles)
    assert [o.reliability for o in offers] == [int(ReliabilityPolicy.BEST_EFFORT)]


def test_record_defaults_to_the_macn_topics_and_sigterm_closes(launch, ros_node, tmp_path):
    out = tmp_path / 'default'
    recorder = launch(BAG + ['record', '-o', str(out)], name='recorder',
                      ready_line='recording to')
    twists = ros_node.node.create_publisher(Twist, '/cmd_vel', RELIABLE)
    other = ros_node.node.create_publisher(String, '/not_ours', RELIABLE)
    recorder.wait_for_line('subscribed to /cmd_vel ', timeout=20.0)
    _wait_matched(ros_node, [twists])
    for _ in range(3):
        twists.publish(Twist())
        other.publish(String(data='ignored'))
    ros_node.spin_for(0.5)
    assert recorder.stop(signal.SIGTERM) == 0, recorder.log()
    assert '/not_ours' not in recorder.log()
    assert BagReader(out).index().counts == {'/cmd_vel': 3}
    assert (out / 'metadata.yaml').is_file()


def test_sigkilled_recorder_leaves_all_but_the_last_chunk(launch, ros_node, tmp_path):
    out = tmp_path / 'killed'
    recorder = launch(BAG + ['record', '-o', str(out), '/chatter', '--chunk-interval', '0.5'],
                      name='recorder', ready_line='recording to')
    chatter = ros_node.node.create_publisher(String, '/chatter', RELIABLE)
    recorder.wait_for_line('subscribed to /chatter ', timeout=20.0)
    _wait_matched(ros_node, [chatter])
    burst, bursts = 10, 4
    for round_index in range(bursts):
        for i in range(burst):
            chatter.publish(String(data=f'{round_index}.{i}'))
        ros_node.spin_for(0.7)
    recorder.stop(signal.SIGKILL)
    assert not (out / 'metadata.yaml').exists()
    index = check_bag(out)
    assert not index.files[0].complete
    repaired = tmp_path / 'repaired'
    check = subprocess.run(BAG + ['check', str(out), '--repair', str(repaired)],
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 1 and 'UNFINISHED' in check.stdout, check.stdout + check.stderr
    strings = [deserialize_message(m.data, String).data for m in BagReader(repaired).messages()]
    published = [f'{r}.{i}' for r in range(bursts) for i in range(burst)]
    # Each burst opens a chunk (0.7 s apart, interval 0.5 s): only the last one may be lost.
    assert strings == published[:len(strings)]
    assert len(strings) >= len(published) - burst, check.stdout


def _string_bag(directory, count, step, options=WriterOptions()):
    with BagWriter(directory, options) as writer:
        writer.add_topic(topic_info_for('/numbers', 'std_msgs/msg/String', [QosOffer()]))
        for i in range(count):
            writer.write('/numbers', serialize_message(String(data=str(i))),
                         100 * SECOND + i * step)


def _collect(ros_node, topic, sink, kind=String):
    ros_node.node.create_subscription(kind, topic, sink.append, RELIABLE)


def test_replay_plays_split_files_in_order_remapped_with_clock(launch, ros_node, tmp_path):
    bag = tmp_path / 'split'
    _string_bag(bag, 60, SECOND // 20, WriterOptions(chunk_size=256, max_bag_size=1500))
    assert len(list(bag.glob('*.mcap'))) >= 3
    numbers, clocks = [], []
    _collect(ros_node, '/renamed', numbers)
    _collect(ros_node, '/clock', clocks, Clock)
    player = launch(BAG + ['replay', str(bag), '--rate', '3', '--remap', '/numbers:=/renamed',
                           '--clock', '50', '--wait-for-subscribers', '20'], name='player')
    assert ros_node.spin_until(lambda: len(numbers) == 60 and player.process.poll() is not None,
                               timeout=30.0), f'{len(numbers)} received\n{player.log()}'
    assert [m.data for m in numbers] == [str(i) for i in range(60)]
    assert player.process.returncode == 0 and 'played 60 messages' in player.log()
    stamps = [c.clock.sec * SECOND + c.clock.nanosec for c in clocks]
    assert stamps and stamps == sorted(stamps)
    assert 100 * SECOND <= stamps[0] and stamps[-1] <= 100 * SECOND + 60 * SECOND // 20


def test_replay_loops_from_a_start_offset_until_sigint(launch, ros_node, tmp_path):
    bag = tmp_path / 'short'
    _string_bag(bag, 10, SECOND // 10)
    numbers = []
    _collect(ros_node, '/numbers', numbers)
    player = launch(BAG + ['replay', str(bag), '--loop', '--start-offset', '0.5', '--rate', '4',
                           '--wait-for-subscribers', '20'], name='player')
    assert ros_node.spin_until(lambda: len(numbers) >= 12, timeout=30.0), player.log()
    assert player.stop(signal.SIGINT) == 0, player.log()
    values = [m.data for m in numbers[:12]]
    assert values == ['5', '6', '7', '8', '9'] * 2 + ['5', '6']


def test_replay_plays_a_rosbag2_bag(launch, ros_node):
    talker = SHARED_BAGS / 'rosbag2_py_mcap_talker'
    if not talker.is_dir():
        pytest.skip('shared bags not present')
    received = []
    _collect(ros_node, '/topic', received)
    player = launch(BAG + ['replay', str(talker), '--topics', '/topic', '--rate', '10',
                           '--wait-for-subscribers', '20'], name='player')
    assert ros_node.spin_until(lambda: len(received) == 10, timeout=30.0), \
        f'{len(received)} received\n{player.log()}'
    assert [m.data for m in received] == [f'Hello, world! {i}' for i in range(10)]


def test_replay_by_default_waits_until_subscribers_started_first_get_message_1(
        launch, ros_node, tmp_path):
    bag = tmp_path / 'both'
    with BagWriter(bag) as writer:
        writer.add_topic(topic_info_for('/reliable', 'std_msgs/msg/String', [QosOffer()]))
        writer.add_topic(topic_info_for('/best_effort', 'std_msgs/msg/String',
                                        [QosOffer(reliability=2)]))
        for i in range(20):
            for topic in ('/reliable', '/best_effort'):
                writer.write(topic, serialize_message(String(data=str(i))),
                             100 * SECOND + i * SECOND // 20)
    reliable, best_effort = [], []
    _collect(ros_node, '/reliable', reliable)
    ros_node.node.create_subscription(String, '/best_effort', best_effort.append,
                                      qos_profile_sensor_data)
    # No --wait-for-subscribers: DDS discovery alone took up to 2.9 s here.
    player = launch(BAG + ['replay', str(bag)], name='player')
    assert ros_node.spin_until(lambda: not player.running(), timeout=60.0), player.log()
    ros_node.spin_until(lambda: len(reliable) == len(best_effort) == 20, timeout=5.0)
    assert [m.data for m in reliable] == [str(i) for i in range(20)], player.log()
    assert [m.data for m in best_effort] == [str(i) for i in range(20)], player.log()
    assert 'per topic: /best_effort 20, /reliable 20' in player.log()
    assert 'playing anyway' not in player.log()


def test_replay_summary_counts_what_was_published_and_names_what_was_not(launch, tmp_path):
    bag = tmp_path / 'mixed'
    with BagWriter(bag) as writer:
        writer.add_topic(topic_info_for('/chatter', 'std_msgs/msg/String', [QosOffer()]))
        writer.add_topic(topic_info_for('/alien', 'alien_msgs/msg/Thing', [QosOffer()]),
                         definition='int32 x')
        for i in range(3):
            writer.write('/chatter', serialize_message(String(data=str(i))), i * SECOND // 10)
        for i in range(2):
            writer.write('/alien', b'\x00\x01\x00\x00\x07\x00\x00\x00', i * SECOND // 10)
    player = launch(BAG + ['replay', str(bag), '--wait-for-subscribers', '0'], name='player')
    assert player.process.wait(timeout=60.0) == 0, player.log()
    summary = player.wait_for_line(r'played .*').group(0)
    assert summary.startswith('played 3 messages; lateness p99 ')
    assert '; per topic: /chatter 3; not played: ' in summary
    assert summary.endswith('; not played: /alien (2 messages: alien_msgs/msg/Thing is not '
                            "installed (No module named 'alien_msgs'))")
