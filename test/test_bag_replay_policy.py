"""A recorded run replayed from its bag into a fresh policy_node reproduces its decisions."""

import sys
import time

from macn_nav.bags import BagReader
from macn_nav.events import Decision, DECISION_TOPIC
import numpy as np
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from test_policy_node import make_scan, policy_argv  # noqa: I100

BAG = [sys.executable, '-m', 'macn_nav.cli.bag']
SCANS = 40


def collect_decisions(ros_node):
    decisions = []
    ros_node.node.create_subscription(
        String, DECISION_TOPIC, lambda m: decisions.append(Decision.from_json(m.data)), 100)
    return decisions


def test_replayed_scans_reproduce_the_recorded_decisions(launch, ros_node, tmp_path):
    checkpoint = write_checkpoint(tmp_path / 'w.safetensors', version='replay-test')
    scan_mode = ('control_mode:=scan', 'seed:=5', 'watchdog_timeout:=5.0')
    first = launch(policy_argv(checkpoint, *scan_mode), name='policy (live)',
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

    launch(policy_argv(checkpoint, *scan_mode), name='policy (replay)',
           ready_line='policy ready')
    replayed = collect_decisions(ros_node)
    player = launch(BAG + ['replay', str(bag), '--topics', '/scan', '--wait-for-subscribers',
                           '20'], name='player')
    deadline = time.monotonic() + 60.0
    while player.running() and time.monotonic() < deadline:
        ros_node.spin_for(0.1)
    ros_node.spin_until(lambda: len(replayed) >= SCANS, timeout=5.0)
    assert [d.scan_stamp for d in replayed] == [d.scan_stamp for d in recorded]
    assert [d.action for d in replayed] == [d.action for d in recorded]
    assert [d.probabilities for d in replayed] == [d.probabilities for d in recorded]
