"""
Learning from a recorded run (``macn_learn_bag``), as the live learner would have (ROS-free).

:func:`learn_from_bag` feeds a bag of ``/scan``, decisions and episode events through the same
:class:`~macn_nav.finetune.episodes.TransitionAssembler` into a
:class:`~macn_nav.finetune.tuner.FineTuner`: learning offline from robot time already spent.
From the live learner's starting weights and settings it reproduces the live run's weights bit
for bit when the live learner received every recorded scan and decision (one thread, same
episodes in the same order).
"""

from typing import List

from macn_nav.finetune.episodes import TransitionAssembler
from macn_nav.finetune.recorded import DECISION, read_run, SCAN
from macn_nav.finetune.tuner import FineTuner, LearnResult


def learn_from_bag(bag, tuner: FineTuner, scan_topic: str = '/scan') -> List[LearnResult]:
    """
    Learn from a recorded run as the live learner would have, in the bag's log-time order.

    Episodes close at the next start (or the bag's end), and each is learned from before the
    next message is read, so the gate and the accepted versions evolve as they did live. For
    bit-identical weights run with as many torch threads as the live learner (its
    ``torch_threads``, default 1): float sums depend on the thread count.

    :raises LearningError: the bag lacks the scan, decision or episode topic.
    """
    recorded = read_run(bag, tuner.meta.scan_spec, scan_topic)
    assembler = TransitionAssembler(tuner.config)
    assembler.set_accepted_versions(tuner.accepted_versions)
    results: List[LearnResult] = []

    def learn(finished):
        for episode in finished:
            tuner.enqueue(episode)
            while tuner.has_pending():
                results.append(tuner.learn_next())
                assembler.set_accepted_versions(tuner.accepted_versions)

    for record in recorded:
        if record.value is None:
            continue  # an unusable scan or payload: the live nodes drop these too
        if record.kind == SCAN:
            assembler.add_scan(record.stamp, record.value)
        elif record.kind == DECISION:
            learn(assembler.add_decision(record.value))
        else:
            learn(assembler.add_event(record.value))
    learn(assembler.close())
    return results
