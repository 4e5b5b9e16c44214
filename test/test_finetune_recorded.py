"""One reader of recorded runs for learning from a bag and for evaluating a checkpoint on it."""

import math

from macn_nav.bags import BagWriter, QosOffer, topic_info_for
from macn_nav.events import Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent
from macn_nav.finetune.config import GateConfig, LearnerConfig, LearningError
from macn_nav.finetune.from_bag import learn_from_bag
from macn_nav.finetune.open_loop import open_loop_agreement
from macn_nav.finetune.recorded import DECISION, EVENT, read_run, SCAN
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module

SPEC = ScanSpec()
SECOND = 10 ** 9
BLIND = [math.nan] * SPEC.beams
"""A scan no policy could decide on: nothing valid in view."""


def laserscan(second, ranges):
    scan = LaserScan(angle_min=SPEC.angle_min, angle_increment=SPEC.increment,
                     angle_max=SPEC.angle_min + (SPEC.beams - 1) * SPEC.increment,
                     range_min=0.02, range_max=5.6, ranges=list(ranges))
    scan.header.stamp.sec = second
    return scan


def decision(step):
    return Decision(scan_stamp=(100 + step, 0), action=step % 5, probabilities=(0.2,) * 5,
                    value=0.0, weights_version='recorded', episode=1, step=step,
                    episode_start=step == 0, greedy=False)


def record(directory, events=True):
    """Three steps (the second on a blind scan), a payload that does not parse, the goal."""
    topics = {'/scan': 'sensor_msgs/msg/LaserScan', '/' + DECISION_TOPIC: 'std_msgs/msg/String'}
    if events:
        topics['/' + EPISODE_TOPIC] = 'std_msgs/msg/String'
    with BagWriter(directory) as writer:
        for name, type_name in topics.items():
            writer.add_topic(topic_info_for(name, type_name, [QosOffer()]))
        for step in range(3):
            second = 100 + step
            ranges = BLIND if step == 1 else np.linspace(1.0, 3.0, SPEC.beams) + step
            writer.write('/scan', serialize_message(laserscan(second, ranges)), second * SECOND)
            writer.write('/' + DECISION_TOPIC, serialize_message(String(
                data=decision(step).to_json())), second * SECOND + 1)
        writer.write('/' + DECISION_TOPIC, serialize_message(String(data='{"step": ')),
                     102 * SECOND + 2)
        if events:
            goal = EpisodeEvent(event='goal', episode=1, steps=3, stamp=(103, 0), pose=None)
            writer.write('/' + EPISODE_TOPIC, serialize_message(String(data=goal.to_json())),
                         103 * SECOND)


def test_a_run_is_read_in_log_order_with_unusable_messages_marked(tmp_path):
    record(tmp_path / 'bag')
    records = list(read_run(tmp_path / 'bag', SPEC))
    assert [(r.kind, r.value is None) for r in records] == [
        (SCAN, False), (DECISION, False), (SCAN, True), (DECISION, False), (SCAN, False),
        (DECISION, False), (DECISION, True), (EVENT, False)]
    assert [r.stamp for r in records if r.kind == SCAN] == [(100, 0), (101, 0), (102, 0)]
    assert records[0].value.shape == (SPEC.beams,) and records[0].value.dtype == np.float32
    assert [r.value.step for r in records if r.kind == DECISION and r.value] == [0, 1, 2]
    assert records[-1].value.event == 'goal' and records[1].stamp is None


def test_a_missing_topic_is_refused_before_anything_is_read(tmp_path):
    record(tmp_path / 'bag', events=False)
    with pytest.raises(LearningError, match=r'bag: cannot read /macn/episode \(not in the bag\)'):
        read_run(tmp_path / 'bag', SPEC)
    assert len(list(read_run(tmp_path / 'bag', SPEC, events=False))) == 7
    with pytest.raises(LearningError, match='cannot read /front_scan'):
        read_run(tmp_path / 'bag', SPEC, scan_topic='/front_scan', events=False)


def test_evaluation_and_learning_see_the_same_run(tmp_path):
    record(tmp_path / 'bag')
    checkpoint = write_checkpoint(tmp_path / 'recorded.safetensors', version='recorded')
    figures = open_loop_agreement(tmp_path / 'bag', checkpoint)
    assert (figures['decisions'], figures['compared'], figures['unusable_scan'],
            figures['refused_payload'], figures['unmatched_scan']) == (3, 2, 1, 1, 0)
    tuner = FineTuner(LearnerStore(tmp_path / 'run'),
                      LearnerConfig(gate=GateConfig(episodes=1)), checkpoint)
    results = learn_from_bag(tmp_path / 'bag', tuner)
    # The blind scan never reached the learner either: the episode has a gap, not trained on.
    assert len(results) == 1 and '1 of 3 scans were not received' in results[0].note
    assert tuner.counters['dropped_episodes'] == 1 and tuner.counters['transitions'] == 0
