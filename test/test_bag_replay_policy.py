"""A recorded run replayed from its bag into a fresh policy_node reproduces its decisions."""

import sys
import time

from macn_nav.bags import BagReader, BagWriter, QosOffer, topic_info_for
from macn_nav.events import Decision, DECISION_TOPIC
from macn_nav.nodes.bag_recorder import offer_from_qos
import numpy as np
from rcl_interfaces.srv import GetParameters
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from test_policy_node import make_scan, policy_argv  # noqa: I100

BAG = [sys.executable, '-m', 'macn_nav.cli.bag']
SCANS = 40
SCAN_MODE = ('control_mode:=scan', 'seed:=5', 'watchdog_timeout:=5.0')
GATE = '/replay_gate'


def collect_decisions(ros_node):
    decisions = []
    ros_node.node.create_subscription(
        String, DECISION_TOPIC, lambda m: decisions.append(Decision.from_json(m.data)), 100)
    return decisions


def wait_until_policy_sees(ros_node, timeout=60.0):
    """
    Wait until policy_node answers a parameter request sent after our subscriptions existed.

    Discovery announces our endpoints in creation order, so the answer means the policy has
    matched our decision subscription: the decisions it publishes from then on reach us.
    """
    client = ros_node.node.create_client(GetParameters, '/policy_node/get_parameters')
    assert ros_node.spin_until(client.service_is_ready, timeout=timeout)
    future = client.call_async(GetParameters.Request())
    assert ros_node.spin_until(future.done, timeout=timeout)


def play_to_the_end(ros_node, player, decisions, count):
    deadline = time.monotonic() + 120.0
    while player.running() and time.monotonic() < deadline:
        ros_node.spin_for(0.1)
    assert player.stop() == 0, player.log()
    ros_node.spin_until(lambda: len(decisions) >= count, timeout=10.0)
    assert 'playing anyway' not in player.log(), player.log()


def test_replayed_scans_reproduce_the_recorded_decisions(launch, ros_node, tmp_path):
    checkpoint = write_checkpoint(tmp_path / 'w.safetensors', version='replay-test')
    first = launch(policy_argv(checkpoint, *SCAN_MODE), name='policy (live)',
                   ready_line='policy ready')
    bag = tmp_path / 'live'
    recorder = launch(BAG + ['record', '-o', str(bag), '/scan', '/' + DECISION_TOPIC],
                      name='recorder', ready_line='recording to')
    publisher = ros_node.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    recorder.wait_for_line('subscribed to /scan ', timeout=20.0)
    recorder.wait_for_line('subscribed to /macn/decision ', timeout=20.0)
    assert ros_node.spin_until(lambda: publisher.get_subscription_count() >= 2, timeout=20.0)
    ros_node.spin_for(2.0)  # let the recorder's reliable decision subscription match too
    rng = np.random.default_rng(0)
    for index in range(SCANS):
        publisher.publish(make_scan(ranges=rng.uniform(0.3, 5.0, 100).tolist(),
                                    stamp_ns=10 ** 18 + index * 10 ** 8))
        ros_node.spin_for(0.1)
    ros_node.spin_for(1.0)
    recorder.stop()
    first.stop()
    recorded = [Decision.from_json(deserialize_message(message.data, String).data)
                for message in BagReader(bag).messages(topics=['/' + DECISION_TOPIC])]
    assert len(recorded) == SCANS, 'the live run lost scans; nothing to compare'

    replayed = collect_decisions(ros_node)
    launch(policy_argv(checkpoint, *SCAN_MODE), name='policy (replay)',
           ready_line='policy ready')
    wait_until_policy_sees(ros_node)
    player = launch(BAG + ['replay', str(bag), '--topics', '/scan', '--wait-for-subscribers',
                           '20'], name='player')
    play_to_the_end(ros_node, player, replayed, SCANS)
    assert [d.scan_stamp for d in replayed] == [d.scan_stamp for d in recorded]
    assert [d.action for d in replayed] == [d.action for d in recorded]
    assert [d.probabilities for d in replayed] == [d.probabilities for d in recorded]


def test_policy_started_with_the_player_gets_every_scan(launch, ros_node, tmp_path):
    checkpoint = write_checkpoint(tmp_path / 'w.safetensors', version='replay-together')
    bag = tmp_path / 'scans'
    stamps = [10 ** 18 + index * 10 ** 8 for index in range(SCANS)]
    rng = np.random.default_rng(1)
    with BagWriter(bag) as writer:
        writer.add_topic(topic_info_for('/scan', 'sensor_msgs/msg/LaserScan',
                                        [offer_from_qos(qos_profile_sensor_data)]))
        # A topic without messages that only this test subscribes to: the player cannot start
        # before the test is ready to see the decisions.
        writer.add_topic(topic_info_for(GATE, 'std_msgs/msg/String', [QosOffer()]))
        for stamp in stamps:
            scan = make_scan(ranges=rng.uniform(0.3, 5.0, 100).tolist(), stamp_ns=stamp)
            writer.write('/scan', serialize_message(scan), stamp)
    decisions = collect_decisions(ros_node)
    launch(policy_argv(checkpoint, *SCAN_MODE), name='policy')
    player = launch(BAG + ['replay', str(bag), '--wait-for-subscribers', '60'], name='player')
    wait_until_policy_sees(ros_node)
    ros_node.node.create_subscription(String, GATE, lambda message: None, 10)
    play_to_the_end(ros_node, player, decisions, SCANS)
    assert [d.scan_stamp[0] * 10 ** 9 + d.scan_stamp[1] for d in decisions] == stamps
    assert 'played 40 messages; ' in player.log() and 'per topic: /scan 40' in player.log()
