"""
Blind scans: too many invalid or too-close readings in the model's view are refused.

Except by the tools that replay what the policy decided: it may have run with any limits.
"""

import math

from hypothesis import given, settings, strategies as st
from macn_nav.bags import BagWriter, QosOffer, topic_info_for
from macn_nav.events import Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent
from macn_nav.finetune.config import GateConfig, LearnerConfig
from macn_nav.finetune.from_bag import learn_from_bag
from macn_nav.finetune.open_loop import open_loop_agreement
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.scan import ACCEPT_EVERY_SCAN, adapt_scan, scan_to_input, ScanError, ScanLimits
from macn_nav.scan import ScanSpec, TOO_CLOSE
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module

SPEC = ScanSpec()
URG = {'angle_min': -2.0862138, 'angle_increment': 0.0061359233, 'range_min': 0.02,
       'range_max': 5.6}
"""Geometry of the Hokuyo URG-04LX in ``real_scans/ccny_hokuyo_demo``: 681 beams, 239 degrees."""


def urg_scan(ranges, **kwargs):
    return scan_to_input(ranges, spec=SPEC, **URG, **kwargs)


@pytest.mark.parametrize('value', [math.nan, -1.0, -math.nan])
def test_a_scan_of_only_invalid_readings_is_refused_with_the_reason(value):
    with pytest.raises(ScanError, match=r'too many invalid readings: 681 of the 681 .*100\.0%'):
        urg_scan(np.full(681, value))


def test_ninety_percent_invalid_is_refused_wherever_the_invalid_readings_are():
    rng = np.random.default_rng(0)
    for invalid in (np.arange(681) < 613, rng.permutation(681) < 613):
        ranges = np.where(invalid, math.nan, 2.0)
        with pytest.raises(ScanError, match=r'613 of the 681 .*\(90\.0%\).*share 0\.5 allows'):
            urg_scan(ranges)


def test_invalid_and_too_close_readings_together_count_against_the_larger_limit():
    rng = np.random.default_rng(1)
    kinds = rng.permutation(681)
    ranges = np.where(kinds < 306, math.nan, np.where(kinds < 612, 0.0, 2.0))  # 45 % and 45 %
    with pytest.raises(ScanError, match=r'too few measured readings: 612 of the 681 .*larger '
                                        r'limit 0\.5'):
        urg_scan(ranges)
    assert urg_scan(ranges, limits=ScanLimits(max_invalid_share=0.9)).shape == (100,)
    mostly_measured = np.where(kinds < 204, math.nan, np.where(kinds < 306, 0.0, 2.0))
    assert urg_scan(mostly_measured).shape == (100,)  # 30 % and 15 %: 45 % together


def test_the_limit_is_inclusive_and_configurable():
    ranges = np.full(100, 2.0)
    ranges[:50] = math.nan
    spec_geometry = (SPEC.angle_min, SPEC.increment, 0.02, 5.6, SPEC)
    assert scan_to_input(ranges, *spec_geometry).shape == (100,)  # 50 % at the 0.5 default
    ranges[50] = -1.0
    with pytest.raises(ScanError, match='51 of the 100'):
        scan_to_input(ranges, *spec_geometry)
    assert scan_to_input(ranges, *spec_geometry,
                         limits=ScanLimits(max_invalid_share=0.6)).shape == (100,)
    with pytest.raises(ScanError, match='max_invalid_share 0.2'):
        scan_to_input(np.where(np.arange(100) < 21, math.nan, 2.0), *spec_geometry,
                      limits=ScanLimits(max_invalid_share=0.2))


def test_no_limit_still_refuses_a_scan_without_one_usable_reading():
    with pytest.raises(ScanError, match='too many invalid readings'):
        urg_scan(np.full(681, math.nan), limits=ACCEPT_EVERY_SCAN)
    assert urg_scan(np.where(np.arange(681) < 680, math.nan, 2.0),
                    limits=ACCEPT_EVERY_SCAN).shape == (100,)


@pytest.mark.parametrize('name', ['max_invalid_share', 'max_too_close_share'])
@pytest.mark.parametrize('share', [-0.1, 1.5, math.nan])
def test_a_limit_outside_zero_to_one_is_refused(name, share):
    with pytest.raises(ScanError, match=rf'{name} must be in \[0, 1\]'):
        ScanLimits(**{name: share})


@pytest.mark.parametrize('value', [0.0, -math.inf, 0.01])
def test_a_scan_of_only_too_close_readings_is_refused_with_the_reason(value):
    # A covered window, or a Hokuyo driver reporting every reading as its error value 0.
    with pytest.raises(ScanError, match=r'too many too-close readings: 681 of the 681 .*100\.0%.*'
                                        r'below range_min or -inf'):
        urg_scan(np.full(681, value))


def test_sixty_percent_zeros_are_refused_wherever_they_are():
    rng = np.random.default_rng(0)
    for zero in (np.arange(681) < 409, rng.permutation(681) < 409):
        with pytest.raises(ScanError, match=r'409 of the 681 .*\(60\.1%\).*'
                                            r'max_too_close_share 0\.5 allows'):
            urg_scan(np.where(zero, 0.0, 2.0))


def test_the_too_close_limit_is_inclusive_and_configurable():
    ranges = np.full(100, 2.0)
    ranges[:50] = 0.0
    spec_geometry = (SPEC.angle_min, SPEC.increment, 0.02, 5.6, SPEC)
    assert scan_to_input(ranges, *spec_geometry).shape == (100,)  # 50 % at the 0.5 default
    ranges[50] = -math.inf
    with pytest.raises(ScanError, match='51 of the 100'):
        scan_to_input(ranges, *spec_geometry)
    assert scan_to_input(ranges, *spec_geometry,
                         limits=ScanLimits(max_too_close_share=0.6)).shape == (100,)


def test_tools_replaying_decisions_accept_every_scan_the_policy_may_have_used():
    # A policy run with both limits at 1.0 decides on these; the learner must keep them.
    for ranges in (np.zeros(681), np.full(681, -math.inf)):
        assert np.all(urg_scan(ranges, limits=ACCEPT_EVERY_SCAN) == TOO_CLOSE)
    mixed = np.where(np.arange(681) < 400, math.nan, 0.0)  # 59 % invalid, the rest too close
    with pytest.raises(ScanError):
        urg_scan(mixed)
    assert urg_scan(mixed, limits=ACCEPT_EVERY_SCAN).shape == (100,)


def test_a_sensor_looking_only_outside_the_models_view_is_refused():
    # 60 degrees straight behind the robot: nothing of the model's 240 degrees is measured.
    increment = math.radians(60.0) / 99
    with pytest.raises(ScanError, match="no reading falls inside the model's field of view"):
        scan_to_input(np.full(100, 2.0), math.radians(150.0), increment, 0.02, 5.6, SPEC)


def test_invalid_readings_outside_the_models_view_do_not_count():
    # A 360 degree scanner blind behind the robot (a mount in the way), fine within 240 degrees.
    increment = 2 * math.pi / 360
    angles = np.degrees(-math.pi + increment * np.arange(360))
    ranges = np.where(np.abs(angles) > 121.0, math.nan, 2.0)
    assert np.count_nonzero(np.isnan(ranges)) > 100
    out = scan_to_input(ranges, -math.pi, increment, 0.1, 12.0, SPEC)
    np.testing.assert_allclose(out, 2.0 / 5.6, rtol=1e-6)


def test_health_counts_readings_inside_the_view_and_the_coverage():
    # A 180 degree SICK at 1 degree under the 240 degree model (the Intel lab geometry).
    ranges = np.full(180, 3.0)
    ranges[:9] = 0.0
    ranges[100:118] = math.nan
    out, health = adapt_scan(ranges, -math.pi / 2, math.radians(1.0), 0.1, 80.0, SPEC)
    assert health.readings == 180 and health.invalid == 18 and health.too_close == 9
    assert health.invalid_share == pytest.approx(0.1) and health.too_close_share == 0.05
    assert health.coverage == pytest.approx(0.76)  # bins 12 to 87 of 100
    assert health.refusal() is None and out.shape == (100,)


def test_health_of_a_blind_scan_names_the_refusal_without_raising():
    _, health = adapt_scan(np.full(681, math.nan), spec=SPEC, **URG)
    assert health.invalid_share == 1.0 and health.coverage == 1.0
    assert 'too many invalid readings' in health.refusal()


def record_episode(directory, scans):
    """Record one episode of decisions on ``scans`` (beams = the spec's bins), then its goal."""
    topics = {'/scan': 'sensor_msgs/msg/LaserScan', '/' + DECISION_TOPIC: 'std_msgs/msg/String',
              '/' + EPISODE_TOPIC: 'std_msgs/msg/String'}
    with BagWriter(directory) as writer:
        for name, type_name in topics.items():
            writer.add_topic(topic_info_for(name, type_name, [QosOffer()]))
        for step, ranges in enumerate(scans):
            second = 1000 + step
            scan = LaserScan(angle_min=SPEC.angle_min, angle_increment=SPEC.increment,
                             angle_max=SPEC.angle_min + (SPEC.beams - 1) * SPEC.increment,
                             range_min=0.02, range_max=5.6, ranges=list(ranges))
            scan.header.stamp.sec = second
            decision = Decision(scan_stamp=(second, 0), action=step % 5,
                                probabilities=(0.2,) * 5, value=0.0, weights_version='recorded',
                                episode=1, step=step, episode_start=step == 0, greedy=False)
            writer.write('/scan', serialize_message(scan), second * 10 ** 9)
            writer.write('/' + DECISION_TOPIC, serialize_message(String(
                data=decision.to_json())), second * 10 ** 9 + 1)
        second = 1000 + len(scans)
        goal = EpisodeEvent(event='goal', episode=1, steps=len(scans), stamp=(second, 0),
                            pose=None)
        writer.write('/' + EPISODE_TOPIC, serialize_message(String(data=goal.to_json())),
                     second * 10 ** 9)


def test_learning_from_and_evaluating_a_bag_use_every_scan_the_policy_decided_on(tmp_path):
    # A policy run with both limits raised decided on a 60 % NaN and an all-zero scan.
    scans = [np.full(SPEC.beams, 2.0), np.where(np.arange(SPEC.beams) < 60, math.nan, 2.0),
             np.zeros(SPEC.beams), np.full(SPEC.beams, 3.0)]
    record_episode(tmp_path / 'bag', scans)
    checkpoint = write_checkpoint(tmp_path / 'recorded.safetensors', version='recorded')
    figures = open_loop_agreement(tmp_path / 'bag', checkpoint)
    assert (figures['compared'], figures['unusable_scan']) == (4, 0), figures
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), LearnerConfig(gate=GateConfig(episodes=1)),
                      checkpoint)
    notes = [result.note for result in learn_from_bag(tmp_path / 'bag', tuner)]
    assert tuner.counters['transitions'] == 4, notes


@settings(max_examples=200, deadline=None)
@given(count=st.integers(10, 4000),
       fov=st.floats(0.1, math.radians(239.0)),
       clockwise=st.booleans(),
       limits=st.builds(ScanLimits, st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
       seed=st.integers(0, 2 ** 32 - 1),
       data=st.data())
def test_a_scan_inside_the_view_is_refused_exactly_when_too_many_readings_are_blind(
        count, fov, clockwise, limits, seed, data):
    invalid = data.draw(st.integers(0, count))
    too_close = data.draw(st.integers(0, count - invalid))
    rng = np.random.default_rng(seed)
    ranges = rng.choice([2.0, 7.0, math.inf], size=count)
    order = rng.permutation(count)
    ranges[order[:invalid]] = rng.choice([math.nan, -0.5], size=invalid)
    ranges[order[invalid:invalid + too_close]] = rng.choice([0.0, 0.01, -math.inf],
                                                            size=too_close)
    increment = fov / (count - 1) * (-1 if clockwise else 1)
    larger_limit = max(limits.max_invalid_share, limits.max_too_close_share)
    blind = (invalid == count or invalid / count > limits.max_invalid_share
             or too_close / count > limits.max_too_close_share
             or (invalid + too_close) / count > larger_limit)
    try:
        scan_to_input(ranges, -(count - 1) * increment / 2, increment, 0.02, 5.6, SPEC,
                      limits=limits)
    except ScanError as error:
        assert blind, str(error)
    else:
        assert not blind
