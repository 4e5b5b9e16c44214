"""The evaluation gate alone: scores by version, verdicts at the margins, promotion, rollback."""

import json

from macn_nav.finetune.config import GateConfig, LearningError
from macn_nav.finetune.gate import Gate, GateRecord
import pytest

K2 = GateConfig(episodes=2, return_margin=0.2, success_margin=0.2)


def gate_with_candidates(*versions):
    gate = Gate('v0', '/w/v0.safetensors')
    gate.candidates += [(version, f'/w/{version}.safetensors') for version in versions]
    return gate


def score(gate, version, *episodes):
    return [gate.record(version, reward, success, keep=2) for reward, success in episodes]


def test_episodes_are_scored_by_the_version_that_drove_them():
    gate = gate_with_candidates('v1', 'v2')
    assert gate.versions == ['v0', 'v1', 'v2']
    assert gate.checkpoint_of('v2') == '/w/v2.safetensors'
    assert gate.checkpoint_of('v0') == '/w/v0.safetensors'
    assert score(gate, 'v0', (10.0, True), (20.0, False), (30.0, True)) == [True] * 3
    assert gate.good == GateRecord([20.0, 30.0], [False, True])  # the newest K
    assert score(gate, 'v2', (5.0, False)) == [True] and gate.newest_driven == 'v2'
    assert score(gate, 'v1', (7.0, True)) == [True] and gate.newest_driven == 'v2'
    assert gate.window == GateRecord([5.0, 7.0], [False, True])
    assert score(gate, 'other', (1.0, True)) == [False]
    assert len(gate.window.returns) == 2 and len(gate.good.returns) == 2


def test_no_verdict_before_k_episodes_of_candidates_and_one_of_the_good_weights():
    gate = gate_with_candidates('v1')
    score(gate, 'v1', (100.0, True), (100.0, True))
    assert gate.verdict(K2) is None  # the good weights have no score yet
    score(gate, 'v0', (100.0, True))
    assert gate.verdict(K2) == 'promote'
    assert gate.verdict(GateConfig(episodes=3)) is None


@pytest.mark.parametrize('good, window, verdict', [
    ([(100.0, True)], [(80.0, True), (80.0, True)], 'promote'),      # exactly at the margin
    ([(100.0, True)], [(79.0, True), (80.0, True)], 'rollback'),     # below it
    ([(-100.0, False)], [(-120.0, False)] * 2, 'promote'),           # margin of |mean return|
    ([(0.0, False)], [(-1.0, False)] * 2, 'rollback'),               # margin of at least 0.2
    ([(0.0, False)], [(-0.2, False)] * 2, 'promote'),
    ([(10.0, True)], [(50.0, True), (50.0, False)], 'rollback'),     # success 1.0 -> 0.5
    ([(10.0, True), (10.0, False)], [(10.0, False)] * 2, 'rollback'),  # 0.5 -> 0.0
    ([(10.0, True)] * 2, [(10.0, True), (10.0, True)], 'promote'),
])
def test_the_verdict_compares_mean_return_and_success_rate_with_the_margins(
        good, window, verdict):
    gate = gate_with_candidates('v1')
    score(gate, 'v0', *good)
    score(gate, 'v1', *window)
    assert gate.verdict(K2) == verdict


def test_promotion_makes_the_newest_candidate_that_drove_the_good_one():
    gate = gate_with_candidates('v1', 'v2', 'v3')
    score(gate, 'v0', (10.0, True))
    score(gate, 'v1', (12.0, True))
    score(gate, 'v2', (14.0, True))
    gate.promote()
    assert (gate.good_version, gate.good_checkpoint) == ('v2', '/w/v2.safetensors')
    assert gate.good == GateRecord([12.0, 14.0], [True, True])
    assert gate.candidates == [('v3', '/w/v3.safetensors')]  # published after v2: still new
    assert gate.window == GateRecord() and gate.newest_driven is None
    assert gate.versions == ['v2', 'v3']


def test_rollback_forgets_every_candidate_and_keeps_the_good_scores():
    gate = gate_with_candidates('v1', 'v2')
    score(gate, 'v0', (10.0, True))
    score(gate, 'v1', (0.0, False))
    gate.roll_back()
    assert gate.versions == ['v0'] and gate.good == GateRecord([10.0], [True])
    assert gate.window == GateRecord() and gate.newest_driven is None
    assert score(gate, 'v1', (5.0, True)) == [False]  # a rejected version counts no more


def test_the_gate_survives_a_json_round_trip_and_refuses_a_malformed_one():
    gate = gate_with_candidates('v1', 'v2')
    score(gate, 'v0', (10.0, True))
    score(gate, 'v2', (3.0, False))
    restored = Gate.from_dict(json.loads(json.dumps(gate.to_dict())))
    assert restored == gate and isinstance(restored.candidates[0], tuple)
    data = gate.to_dict()
    del data['window']
    with pytest.raises(LearningError, match='saved gate state is malformed'):
        Gate.from_dict(data)
    with pytest.raises(LearningError, match='malformed'):
        Gate.from_dict(dict(gate.to_dict(), good={'returns': [1.0], 'wins': [True]}))
