"""The learner's KL anchor is its last good weights: the start, each promoted or restored."""

from dataclasses import replace

from macn_nav.checkpoint import load_checkpoint
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from test_learning import (assembler, CONFIG, initial, run_episode,  # noqa: F401 - a fixture
                           same_weights, weights_of)

ANCHORED = replace(CONFIG, a2c=replace(CONFIG.a2c, anchor_coefficient=1.0))


def test_the_anchor_follows_the_gate_and_every_update_is_anchored(tmp_path, initial):  # noqa: F811
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), ANCHORED, initial)
    start = weights_of(tuner.policy)
    assert same_weights(start, weights_of(tuner.anchor))
    tuner.enqueue(run_episode(assembler(), 10, 'goal')[0])
    result = tuner.learn_next()
    assert all(stats.applied and stats.anchor_kl is not None for stats in result.updates)
    assert same_weights(start, weights_of(tuner.anchor))  # not promoted yet
    candidate = result.publication
    tuner.enqueue(run_episode(assembler(tuner.accepted_versions), 10, 'goal', episode=2,
                              version=candidate.version)[0])
    second = tuner.learn_next()
    assert 'new best' in second.note
    promoted = weights_of(load_checkpoint(candidate.checkpoint)[0])
    assert same_weights(promoted, weights_of(tuner.anchor))
    newer = second.publication  # learned on after the promotion: the next candidate
    tuner.enqueue(run_episode(assembler(tuner.accepted_versions), 2, 'collision', episode=3,
                              version=newer.version)[0])
    assert tuner.learn_next().publication.reason == 'rollback'
    assert same_weights(promoted, weights_of(tuner.anchor))
    assert same_weights(promoted, weights_of(tuner.policy))
    # The log says which weights followed each episode, for counting rollbacks.
    assert [line['weights'] for line in tuner.store.read_log()] == ['update', 'update', 'rollback']


def test_without_the_anchor_no_second_policy_is_kept(tmp_path, initial):  # noqa: F811
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    assert tuner.anchor is None
    tuner.enqueue(run_episode(assembler(), 6, 'goal')[0])
    assert all(stats.anchor_kl is None for stats in tuner.learn_next().updates)
