"""
Open-loop evaluation (``macn_bag evaluate``): a checkpoint run over a recorded run (ROS-free).

Every recorded :class:`~macn_nav.events.Decision` names the exact scan it was computed from. The
checkpoint under test sees those scans in the recorded order, with its memory reset wherever the
recording says an episode started, and its action distribution is compared with the recorded
one (from each recorded episode start on, until a decision whose scan the bag lacks, since the
memory cannot be followed past it): the share of steps whose most likely action agrees, the mean
total-variation distance between the two distributions, and the largest probability difference.
Run with the weights that drove the recording, the distance is zero up to float rounding; run
with others, it measures how far they would have acted differently on the same inputs. The bag
is read by :func:`~macn_nav.finetune.recorded.read_run`, as for learning from it.
"""

from collections import defaultdict
import math

from macn_nav.control import load_weights
from macn_nav.events import DECISION_TOPIC
from macn_nav.finetune.config import LearningError
from macn_nav.finetune.recorded import read_run, SCAN
import numpy as np


def open_loop_agreement(bag_path, checkpoint, scan_topic='/scan') -> dict:
    """
    Compare ``checkpoint`` with the decisions recorded in ``bag_path``; returns the figures.

    The checkpoint decides through the policy node's own numpy step, so a run with the weights
    that drove the recording repeats its distributions to float rounding.
    """
    weights = load_weights(checkpoint)
    scans, decisions, refused = {}, [], 0
    for record in read_run(bag_path, weights.spec, scan_topic, events=False):
        if record.kind == SCAN:
            scans[record.stamp] = record.value
        elif record.value is None:
            refused += 1
        else:
            decisions.append(record.value)
    if not decisions:
        raise LearningError(f'{bag_path}: no decisions on /{DECISION_TOPIC}')
    state = weights.step.initial_state()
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
        if tuple(decision.scan_stamp) not in scans:
            # A scan the recorder missed: the memory cannot be followed past it, so wait for
            # the next recorded episode start.
            unmatched += 1
            started = False
            continue
        model_input = scans[tuple(decision.scan_stamp)]
        if model_input is None:
            unusable += 1
            continue
        result = weights.step.decide(model_input, state, episode_start=decision.episode_start,
                                     greedy=True)
        state = result.state
        probabilities = result.probabilities.astype(np.float64)
        recorded = np.asarray(decision.probabilities)
        if recorded.shape != probabilities.shape:
            raise LearningError(f'recorded decisions have {recorded.size} actions, the '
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
