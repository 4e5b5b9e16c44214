"""
Open-loop evaluation: a checkpoint run over the scans of a recorded run (ROS-free).

Every recorded :class:`~macn_nav.events.Decision` names the exact scan it was computed from. The
checkpoint under test sees those scans in the recorded order, with its memory reset wherever the
recording says an episode started, and its action distribution is compared with the recorded
one (from each recorded episode start on, until a decision whose scan the bag lacks, since the
memory cannot be followed past it): the share
of steps whose most likely action agrees, the mean total-variation distance
between the two distributions, and the largest probability difference. Run with the weights that
drove the recording, the distance is zero up to float rounding; run with others, it measures how
far they would have acted differently on the same inputs.
"""

from collections import defaultdict
import math

from macn_nav.bags import BagReader
from macn_nav.control import load_weights
from macn_nav.events import Decision, DECISION_TOPIC, PayloadError
from macn_nav.scan import ACCEPT_EVERY_SCAN, laserscan_fields, scan_to_input, ScanError
import numpy as np
import torch


class OfflineError(ValueError):
    """A bag that holds nothing to evaluate."""


def _recorded(bag_path, scan_topic):
    reader = BagReader(bag_path)
    decoders, undecodable = reader.decoders()
    decision_topic = '/' + DECISION_TOPIC
    for topic in (scan_topic, decision_topic):
        if topic not in decoders:
            reason = undecodable.get(topic, 'not in the bag')
            raise OfflineError(f'{bag_path}: cannot read {topic} ({reason})')
    scans, decisions, refused = {}, [], 0
    for message in reader.messages(topics=[scan_topic, decision_topic]):
        decoded = decoders[message.topic](message.data)
        if message.topic == scan_topic:
            scans[(int(decoded.header.stamp.sec), int(decoded.header.stamp.nanosec))] = decoded
            continue
        try:
            decisions.append(Decision.from_json(decoded.data))
        except PayloadError:
            refused += 1
    return scans, decisions, refused


def open_loop_agreement(bag_path, checkpoint, scan_topic='/scan', torch_threads=1) -> dict:
    """
    Compare ``checkpoint`` with the decisions recorded in ``bag_path``; returns the figures.

    ``torch_threads`` should be the policy node's (default 1): the thread count changes the
    float rounding of a forward pass, which the recurrent state carries on.
    """
    torch.set_num_threads(torch_threads)
    scans, decisions, refused = _recorded(bag_path, scan_topic)
    if not decisions:
        raise OfflineError(f'{bag_path}: no decisions on /{DECISION_TOPIC}')
    weights = load_weights(checkpoint)
    state = weights.policy.initial_state(1)
    compared = unmatched = unusable = agree = before_start = 0
    distances, largest = [], 0.0
    by_version = defaultdict(int)
    started, previous = False, None
    for decision in decisions:
        # The memory is unknown before the first recorded episode start (a recording that began
        # mid-episode) and after a decision the recorder missed (a gap in the step numbers):
        # either way the replay waits for the next reset.
        gap = previous is not None and decision.step != previous.step + 1
        previous = decision
        started = decision.episode_start or (started and not gap)
        if not started:
            before_start += 1
            continue
        scan = scans.get(tuple(decision.scan_stamp))
        if scan is None:
            # A scan the recorder missed: the memory cannot be followed past it, so wait for
            # the next recorded episode start.
            unmatched += 1
            started = False
            continue
        try:
            # The policy decided on this scan, whatever its limits were: evaluate it too.
            model_input = scan_to_input(spec=weights.spec, limits=ACCEPT_EVERY_SCAN,
                                        **laserscan_fields(scan))
        except ScanError:
            unusable += 1
            continue
        result = weights.policy.act(model_input, state, episode_start=decision.episode_start,
                                    greedy=True)
        state = result.state
        probabilities = result.probabilities[0].astype(np.float64)
        recorded = np.asarray(decision.probabilities)
        if recorded.shape != probabilities.shape:
            raise OfflineError(f'recorded decisions have {recorded.size} actions, the '
                               f'checkpoint {probabilities.size}')
        compared += 1
        by_version[decision.weights_version] += 1
        agree += int(np.argmax(probabilities) == np.argmax(recorded))
        distances.append(0.5 * float(np.abs(probabilities - recorded).sum()))
        largest = max(largest, float(np.abs(probabilities - recorded).max()))
    return {
        'checkpoint_version': weights.version,
        'decisions': len(decisions), 'compared': compared, 'unmatched_scan': unmatched,
        'unusable_scan': unusable, 'refused_payload': refused,
        'skipped_unknown_memory': before_start,
        'recorded_versions': dict(by_version),
        'greedy_agreement': agree / compared if compared else math.nan,
        'mean_total_variation': float(np.mean(distances)) if distances else math.nan,
        'max_probability_difference': largest,
    }
