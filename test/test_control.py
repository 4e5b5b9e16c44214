"""The batch-1 controller behind policy_node: memory resets, weight swaps, non-finite output."""

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import load_checkpoint, weights_version
from macn_nav.control import Controller, load_weights, Weights, WeightsError
from macn_nav.model.numpy_step import NumpyStep
from macn_nav.model.policy import build_policy
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
import torch

from checkpoints import write_checkpoint  # noqa: I100 - test helper module

SCAN = np.full(100, 0.5, dtype=np.float32)


def weights(version, seed=0, actions=5, policy=None):
    torch.manual_seed(seed)
    policy = policy or build_policy('ma_ac_ar', action_count=actions).eval()
    return Weights(ActionSet(angular_rates=tuple(np.linspace(-1, 1, actions))),
                   ScanSpec(), version, f'/{version}', NumpyStep.from_policy(policy))


def test_first_decision_starts_an_episode_and_the_next_does_not():
    controller = Controller(weights('a'))
    first, second = controller.decide(SCAN), controller.decide(SCAN)
    assert first.episode_start and not second.episode_start
    assert abs(sum(first.probabilities) - 1.0) < 1e-5 and first.version == 'a'
    controller.begin_episode()
    assert controller.decide(SCAN).episode_start


def test_offered_weights_drive_from_the_next_episode_start_only():
    controller = Controller(weights('a'))
    controller.decide(SCAN)
    controller.offer(weights('b', seed=1))
    assert controller.decide(SCAN).version == 'a'
    controller.begin_episode()
    step = controller.decide(SCAN)
    assert step.version == 'b' and step.episode_start


def test_weights_offered_before_an_episodes_first_decision_drive_that_episode():
    controller = Controller(weights('a'))
    controller.decide(SCAN)
    controller.begin_episode()
    controller.offer(weights('b', seed=1))
    step = controller.decide(SCAN)
    assert step.version == 'b' and step.episode_start
    controller.offer(weights('c', seed=2))
    assert controller.decide(SCAN).version == 'b'


def test_offer_now_swaps_at_once_with_a_fresh_memory():
    controller = Controller(weights('a'))
    controller.decide(SCAN)
    controller.offer(weights('b', seed=1), now=True)
    step = controller.decide(SCAN)
    assert step.version == 'b' and step.episode_start


def test_incompatible_weights_are_refused_and_the_old_keep_driving():
    controller = Controller(weights('a'))
    with pytest.raises(WeightsError, match='actions'):
        controller.offer(weights('b', actions=3))
    controller.begin_episode()
    assert controller.decide(SCAN).version == 'a'


def test_non_finite_output_gives_no_decision_and_resets_the_memory():
    policy = build_policy('ma_ac_ar', action_count=5).eval()
    broken = weights('broken', policy=policy)
    with torch.no_grad():  # the step reads views of the parameters: it sees the change
        for parameter in policy.parameters():
            parameter.fill_(float('inf'))
    controller = Controller(broken)
    assert controller.decide(SCAN) is None
    assert controller.reset_next


def scans(count, seed=3):
    generator = np.random.default_rng(seed)
    return [generator.uniform(0.1, 1.0, 100).astype(np.float32) for _ in range(count)]


def test_a_prepared_step_commits_as_the_same_step_taken_at_the_tick():
    inputs = scans(6)
    at_tick, prepared = Controller(weights('a'), seed=5), Controller(weights('a'), seed=5)
    for model_input in inputs:
        prepared.prepare(model_input)
        assert prepared.decide(model_input) == at_tick.decide(model_input)


def test_only_the_newest_scans_step_is_committed_and_the_memory_steps_once():
    first, newest = scans(2)
    reference, controller = Controller(weights('a'), greedy=True), Controller(weights('a'),
                                                                              greedy=True)
    controller.prepare(first)
    controller.prepare(newest)
    assert controller.decide(newest) == reference.decide(newest)
    controller.prepare(first)  # a step on a scan the tick does not use is taken again
    assert controller.decide(newest) == reference.decide(newest)
    assert controller.decide(first) == reference.decide(first)


@pytest.mark.parametrize('change', ['episode start', 'swap', 'greedy'])
def test_a_preparation_is_void_once_the_memory_weights_or_greedy_change(change):
    model_input, = scans(1)
    controller = Controller(weights('a'), greedy=True)
    controller.decide(model_input)
    controller.prepare(model_input)
    if change == 'episode start':
        controller.begin_episode()
    elif change == 'swap':
        controller.offer(weights('b', seed=1), now=True)
    else:
        controller.greedy = False
    step = controller.decide(model_input)
    assert step.episode_start == (change != 'greedy')
    assert step.version == ('b' if change == 'swap' else 'a')
    fresh = Controller(weights(step.version, seed=1 if change == 'swap' else 0), greedy=True)
    if change == 'greedy':
        fresh.decide(model_input)
    np.testing.assert_allclose(step.probabilities, fresh.decide(model_input).probabilities,
                               atol=1e-6)


def test_same_seed_same_sampled_actions():
    runs = []
    for _ in range(2):
        controller = Controller(weights('a'), seed=7)
        runs.append([controller.decide(SCAN).action for _ in range(20)])
    assert runs[0] == runs[1]


def test_loaded_weights_carry_their_version(tmp_path):
    path = write_checkpoint(tmp_path / 'w.safetensors', version='v9')
    assert load_weights(path).version == 'v9'
    assert weights_version(path, {}).startswith('sha256:')


def test_decisions_follow_the_loaded_weights(tmp_path):
    first = load_weights(write_checkpoint(tmp_path / 'a.safetensors', version='a', seed=0))
    path = write_checkpoint(tmp_path / 'b.safetensors', version='b', seed=1)
    second, _ = load_checkpoint(path)
    controller = Controller(first, greedy=True)
    controller.offer(load_weights(path), now=True)
    step = controller.decide(SCAN)
    expected = second.act(SCAN, second.initial_state(1), episode_start=True, greedy=True)
    assert step.version == 'b' and step.action == int(expected.actions[0])
    np.testing.assert_allclose(step.probabilities, expected.probabilities[0], atol=1e-6)
