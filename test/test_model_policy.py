"""MACN policy: variants, the act / unroll paths, recurrent-state resets and input checks."""

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import load_checkpoint, save_checkpoint
from macn_nav.model import (build_policy, DNCState, LSTMState, ModelConfig, ModelError,
                            Variant)
from macn_nav.model.policy import detach_state
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
import torch

SMALL = ModelConfig(encoder_channels=4, feature_size=8, vi_iterations=3, controller_size=16,
                    memory_slots=8, word_size=4, read_heads=2, dense_size=16, auxiliary_size=8)
VARIANTS = ['ac', 'ac_ar', 'ma_ac', 'ma_ac_ar']


def scans(steps, batch, seed=0):
    return np.random.default_rng(seed).random((steps, batch, 100), dtype=np.float32)


@pytest.mark.parametrize('variant', VARIANTS)
def test_variant_flag_selects_memory_and_auxiliary_heads(variant):
    policy = build_policy(variant, SMALL, len(ActionSet()))
    flags = Variant.parse(variant)
    assert (policy.auxiliary is not None) == flags.auxiliary == variant.endswith('_ar')
    assert isinstance(policy.initial_state(3), DNCState if flags.memory else LSTMState)
    assert policy.actor.out_features == 5
    names = {name.split('.')[0] for name, _ in policy.named_parameters()}
    assert ('auxiliary' in names) == flags.auxiliary


def test_defaults_follow_the_paper():
    config = ModelConfig()
    assert config.beams == ScanSpec().beams == 100
    assert (config.grid_rows, config.grid_columns) == (10, 10)
    assert (config.memory_slots, config.word_size) == (64, 8)
    assert ModelConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize('bad', [{'beams': 99}, {'vi_iterations': 0}, {'read_heads': 1.5},
                                 {'vi_discount': 1.5}, {'value_pool': 11},
                                 {'critic': 'none'}, {'critic': 1}])
def test_bad_configs_are_refused(bad):
    with pytest.raises(ModelError):
        ModelConfig(**bad)


def test_bad_variants_and_action_counts_are_refused():
    with pytest.raises(ModelError, match='variant'):
        build_policy('ppo', SMALL, 5)
    with pytest.raises(ModelError):
        build_policy('ac', SMALL, 1)
    with pytest.raises(ModelError):
        ModelConfig.from_dict({'beams': 100})


def test_configs_saved_before_the_critic_key_load_with_the_shared_critic():
    older = {key: value for key, value in SMALL.to_dict().items() if key != 'critic'}
    assert ModelConfig.from_dict(older) == SMALL
    assert ModelConfig.from_dict(older).critic == 'shared'
    with pytest.raises(ModelError, match='exactly the keys'):
        ModelConfig.from_dict({**older, 'critc': 'separate'})


def groups_with_gradient(policy, output):
    """Which parameter groups (first name part) get a non-zero gradient from ``output``."""
    policy.zero_grad()
    output.sum().backward()
    return {name.split('.')[0] for name, parameter in policy.named_parameters()
            if parameter.grad is not None and bool(parameter.grad.abs().sum() > 0)}


@pytest.mark.parametrize('variant', ['ac', 'ma_ac_ar'])
def test_a_separate_critic_keeps_the_value_loss_out_of_the_trunk(variant):
    config = ModelConfig(**{**SMALL.to_dict(), 'critic': 'separate'})
    policy = build_policy(variant, config, 5, seed=0)
    inputs = torch.from_numpy(scans(4, 3))
    starts = torch.zeros(4, 3, dtype=torch.bool)
    unroll = policy.unroll(inputs, policy.initial_state(3), starts)
    assert groups_with_gradient(policy, unroll.values) == {'critic', 'critic_dense'}
    unroll = policy.unroll(inputs, policy.initial_state(3), starts)
    assert groups_with_gradient(policy, unroll.logits) == {'encoder', 'core', 'dense', 'actor'}
    shared = build_policy(variant, SMALL, 5, seed=0)
    unroll = shared.unroll(inputs, shared.initial_state(3), starts)
    assert {'encoder', 'core', 'dense'} <= groups_with_gradient(shared, unroll.values)


def test_a_separate_critic_survives_a_checkpoint(tmp_path):
    config = ModelConfig(**{**SMALL.to_dict(), 'critic': 'separate'})
    policy = build_policy('ma_ac_ar', config, 5, seed=3)
    loaded, _ = load_checkpoint(save_checkpoint(tmp_path / 'separate.safetensors', policy))
    assert loaded.config.critic == 'separate'
    batch = scans(1, 2)[0]
    saved = policy.act(batch, policy.initial_state(2), greedy=True)
    restored = loaded.act(batch, loaded.initial_state(2), greedy=True)
    for field in ('actions', 'values', 'probabilities'):
        np.testing.assert_array_equal(getattr(saved, field), getattr(restored, field))


def test_seeded_build_is_reproducible_and_leaves_the_global_rng_alone():
    torch.manual_seed(5)
    expected = torch.rand(1)
    torch.manual_seed(5)
    first = build_policy('ma_ac_ar', SMALL, 5, seed=11)
    assert torch.equal(torch.rand(1), expected)
    second = build_policy('ma_ac_ar', SMALL, 5, seed=11)
    for one, two in zip(first.parameters(), second.parameters()):
        assert torch.equal(one, two)


@pytest.mark.parametrize('variant', VARIANTS)
def test_unroll_recomputes_what_act_saw_across_episode_starts(variant):
    policy = build_policy(variant, SMALL, 5, seed=2)
    observations = scans(6, 3)
    starts = np.zeros((6, 3), dtype=bool)
    starts[0] = True
    starts[2, 1] = starts[4, 0] = True
    state = policy.initial_state(3)
    start_state = detach_state(state)
    probabilities, values = [], []
    for step in range(6):
        decision = policy.act(observations[step], state, starts[step])
        probabilities.append(decision.probabilities)
        values.append(decision.values)
        state = decision.state
    with torch.no_grad():
        unroll = policy.unroll(torch.from_numpy(observations), start_state,
                               torch.from_numpy(starts))
    np.testing.assert_allclose(torch.softmax(unroll.logits, -1).numpy(), np.stack(probabilities),
                               atol=1e-6)
    np.testing.assert_allclose(unroll.values.numpy(), np.stack(values), atol=1e-5)


@pytest.mark.parametrize('variant', ['ac', 'ma_ac'])
def test_episode_start_resets_only_its_own_sequence(variant):
    policy = build_policy(variant, SMALL, 5, seed=4)
    history = scans(4, 2)
    state = policy.initial_state(2)
    for step in range(4):
        state = policy.act(history[step], state, step == 0).state
    fresh_scan = scans(1, 2, seed=9)[0]
    continued = policy.act(fresh_scan, state, np.array([True, False]), greedy=True)
    restarted = policy.act(fresh_scan, policy.initial_state(2), True, greedy=True)
    np.testing.assert_allclose(continued.probabilities[0], restarted.probabilities[0], atol=1e-6)
    assert not np.allclose(continued.probabilities[1], restarted.probabilities[1], atol=1e-6)


def test_act_at_batch_one_for_the_ros_node():
    policy = build_policy('ma_ac_ar', SMALL, 5, seed=0).eval()
    scan = scans(1, 1)[0, 0]
    state = policy.initial_state()
    decision = policy.act(scan, state, episode_start=True, greedy=True)
    assert decision.actions.shape == (1,) and decision.actions.dtype == np.int64
    assert decision.probabilities.shape == (1, 5)
    assert decision.probabilities.sum() == pytest.approx(1.0, abs=1e-6)
    assert decision.actions[0] == decision.probabilities[0].argmax()
    assert decision.values.shape == (1,) and np.isfinite(decision.values).all()
    # Sampling is reproducible from a generator and follows the probabilities' support.
    sampled = [policy.act(scan, state, True, generator=torch.Generator().manual_seed(3)).actions
               for _ in range(2)]
    np.testing.assert_array_equal(sampled[0], sampled[1])


def test_sampling_follows_the_policy_distribution():
    policy = build_policy('ac', SMALL, 5, seed=0)
    batch = 4000
    scan = np.repeat(scans(1, 1), batch, axis=1)[0]
    decision = policy.act(scan, policy.initial_state(batch), True,
                          generator=torch.Generator().manual_seed(0))
    counts = np.bincount(decision.actions, minlength=5) / batch
    np.testing.assert_allclose(counts, decision.probabilities[0], atol=0.03)


@pytest.mark.parametrize('scan', [np.zeros(99), np.zeros((2, 3, 100)), np.full(100, 1.5),
                                  np.full(100, np.nan), np.full(100, -0.1), 'scan'])
def test_bad_scans_are_refused(scan):
    policy = build_policy('ac', SMALL, 5)
    with pytest.raises(ModelError):
        policy.act(scan, policy.initial_state(1), True)


def test_foreign_states_are_refused():
    memory_policy = build_policy('ma_ac', SMALL, 5)
    lstm_policy = build_policy('ac', SMALL, 5)
    scan = scans(1, 2)[0]
    with pytest.raises(ModelError, match='DNCState'):
        memory_policy.act(scan, lstm_policy.initial_state(2), True)
    with pytest.raises(ModelError, match='batch 2'):
        memory_policy.act(scan, memory_policy.initial_state(3), True)
    with pytest.raises(ModelError):
        memory_policy.initial_state(0)
