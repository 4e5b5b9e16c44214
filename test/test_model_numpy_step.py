"""The robot's numpy batch-1 step equals the eager model, reads its weights, refuses bad scans."""

import warnings

from macn_nav.model import build_policy, ModelConfig, ModelError
from macn_nav.model.numpy_step import NumpyStep, parameter_shapes
from macn_nav.model.state import map_state
from macn_nav.model.step_kernels import compile_kernels, memory_step, value_iteration
from macn_nav.model.traced import eager_step
import numpy as np
import pytest
import torch

VARIANTS = ('ac', 'ac_ar', 'ma_ac', 'ma_ac_ar')


def as_numpy(state):
    return map_state(lambda tensor: tensor.numpy().copy(), state)


def scans(count, beams=100, seed=0):
    return np.random.default_rng(seed).random((count, beams), dtype=np.float32)


def assert_same_step(numpy_result, eager_result):
    """``(pi, V, state)`` of both paths agree on what does not depend on slot order."""
    probabilities, value, state = numpy_result
    expected_probabilities, expected_value, expected_state = eager_result
    np.testing.assert_allclose(probabilities, expected_probabilities.numpy()[0], rtol=0,
                               atol=1e-6)
    assert value == pytest.approx(float(expected_value[0]), rel=1e-6, abs=1e-6)
    if hasattr(state, 'access'):
        # Slots of equal usage may be allocated in another order (float rounding breaks the
        # tie): the memory is then permuted, and what it reads is not.
        np.testing.assert_allclose(state.access.read_vectors,
                                   expected_state.access.read_vectors.numpy(), atol=1e-6)
        np.testing.assert_allclose(np.sort(state.access.usage),
                                   np.sort(expected_state.access.usage.numpy()), atol=1e-6)
        state, expected_state = state.controller, expected_state.controller
    np.testing.assert_allclose(state.hidden, expected_state.hidden.numpy(), atol=1e-6)
    np.testing.assert_allclose(state.cell, expected_state.cell.numpy(), atol=1e-5)


@pytest.mark.parametrize('variant', VARIANTS)
@pytest.mark.parametrize('critic', ['shared', 'separate'])
def test_each_step_equals_the_eager_step_from_the_same_state(variant, critic):
    policy = build_policy(variant, ModelConfig(critic=critic), 5, seed=1).eval()
    step = NumpyStep.from_policy(policy)
    state = policy.initial_state(1)
    with torch.inference_mode():
        for scan in scans(30):
            expected = eager_step(policy, torch.from_numpy(scan[None]), state)
            assert_same_step(step.step(scan, as_numpy(state)), expected)
            state = expected[2]


def test_a_run_of_its_own_stays_with_the_eager_run():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=3).eval()
    step = NumpyStep.from_policy(policy)
    state, numpy_state = policy.initial_state(1), step.initial_state()
    with torch.inference_mode():
        for scan in scans(40, seed=4):
            probabilities, _, state = eager_step(policy, torch.from_numpy(scan[None]), state)
            numpy_probabilities, _, numpy_state = step.step(scan, numpy_state)
            np.testing.assert_allclose(numpy_probabilities, probabilities.numpy()[0], atol=1e-6)


def test_the_step_reads_weights_loaded_into_its_policy():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=0).eval()
    step = NumpyStep.from_policy(policy)
    scan = scans(1)[0]
    before = step.step(scan, step.initial_state())[0]
    other = build_policy('ma_ac_ar', ModelConfig(), 5, seed=7).eval()
    policy.load_state_dict(other.state_dict())  # what a weights update does
    after = step.step(scan, step.initial_state())[0]
    with torch.inference_mode():
        expected = eager_step(other, torch.from_numpy(scan[None]), other.initial_state(1))[0]
    np.testing.assert_allclose(after, expected.numpy()[0], atol=1e-6)
    assert not np.allclose(after, before)


def test_greedy_decisions_are_the_actions_act_takes():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=2).eval()
    step = NumpyStep.from_policy(policy)
    state, numpy_state = policy.initial_state(1), step.initial_state()
    for index, scan in enumerate(scans(40, seed=6)):
        start = index % 15 == 0
        decision = step.decide(scan, numpy_state, start, greedy=True)
        result = policy.act(scan, state, start, greedy=True)
        assert decision.action == int(result.actions[0])
        np.testing.assert_allclose(decision.probabilities, result.probabilities[0], atol=1e-6)
        numpy_state, state = decision.state, result.state


def test_sampled_decisions_invert_the_cdf_at_the_generators_draws():
    step = NumpyStep.from_policy(build_policy('ma_ac_ar', ModelConfig(), 5, seed=2).eval())
    draws = np.random.default_rng(5)
    generator, state, actions = np.random.default_rng(5), step.initial_state(), []
    for scan in scans(200, seed=6):
        decision = step.decide(scan, state, generator=generator)
        expected = min(int((np.cumsum(decision.probabilities) < draws.random()).sum()), 4)
        assert decision.action == expected
        state = decision.state
        actions.append(decision.action)
    assert set(actions) == set(range(5))  # a near-uniform untrained policy tries every action


def test_an_episode_start_resets_the_memory():
    policy = build_policy('ma_ac', ModelConfig(), 5, seed=0).eval()
    step = NumpyStep.from_policy(policy)
    scan = scans(1)[0]
    fresh = step.decide(scan, step.initial_state(), greedy=True)
    worn = step.initial_state()
    for other in scans(10, seed=9):
        worn = step.decide(other, worn).state
    assert not np.allclose(step.decide(scan, worn, greedy=True).probabilities,
                           fresh.probabilities)
    np.testing.assert_array_equal(
        step.decide(scan, worn, episode_start=True, greedy=True).probabilities,
        fresh.probabilities)


@pytest.mark.parametrize('scan, reason', [
    (np.full(99, 0.5), 'one scan of 100 beams'),
    (np.full((2, 100), 0.5), 'one scan of 100 beams'),
    (np.r_[np.full(99, 0.5), np.nan], r'normalised into \[0, 1\]'),
    (np.r_[np.full(99, 0.5), 1.5], r'normalised into \[0, 1\]'),
])
def test_bad_scans_are_refused_with_the_reason(scan, reason):
    step = NumpyStep.from_policy(build_policy('ac', ModelConfig(), 5, seed=0).eval())
    with pytest.raises(ModelError, match=reason):
        step.decide(scan, step.initial_state())


def test_non_finite_weights_give_non_finite_outputs_without_warnings():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=0).eval()
    with torch.no_grad():
        for parameter in policy.parameters():
            parameter.fill_(float('inf'))
    step = NumpyStep.from_policy(policy)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        decision = step.decide(scans(1)[0], step.initial_state())
    assert not np.all(np.isfinite(decision.probabilities))


def test_compiling_ahead_covers_every_kernel_call_of_the_step():
    compile_kernels()
    compiled = {kernel: list(kernel.signatures) for kernel in (value_iteration, memory_step)}
    step = NumpyStep.from_policy(build_policy('ma_ac_ar', ModelConfig(), 5, seed=2).eval())
    state = step.initial_state()
    for scan in scans(3, seed=5):
        state = step.decide(scan, state).state
    assert {kernel: list(kernel.signatures) for kernel in compiled} == compiled


@pytest.mark.parametrize('variant', VARIANTS)
@pytest.mark.parametrize('config', [ModelConfig(), ModelConfig(
    beams=60, grid_rows=6, encoder_channels=4, feature_size=12, vi_actions=3, value_pool=3,
    controller_size=10, memory_slots=5, word_size=3, read_heads=1, dense_size=7,
    critic='separate')])
def test_the_shapes_the_step_checks_are_the_torch_models(variant, config):
    policy = build_policy(variant, config, 4, seed=0)
    expected = {name: tuple(tensor.shape) for name, tensor in policy.state_dict().items()
                if not name.startswith('auxiliary.')}
    assert parameter_shapes(config, policy.variant, 4) == expected


def test_a_missing_or_misshapen_parameter_is_refused_before_any_step():
    policy = build_policy('ma_ac_ar', ModelConfig(), 5, seed=0).eval()
    arrays = {name: tensor.numpy() for name, tensor in policy.state_dict().items()}
    with pytest.raises(ModelError, match="needs parameter 'core.interface.bias'"):
        NumpyStep({name: array for name, array in arrays.items()
                   if name != 'core.interface.bias'}, policy.config, policy.variant, 5)
    with pytest.raises(ModelError, match=r"'core.interface.weight' is float32 \[52, 128\]"):
        NumpyStep({**arrays, 'core.interface.weight': arrays['core.interface.weight'][:52]},
                  policy.config, policy.variant, 5)
    with pytest.raises(ModelError, match=r"'actor.bias' is float64 \[5\]"):
        NumpyStep({**arrays, 'actor.bias': arrays['actor.bias'].astype(np.float64)},
                  policy.config, policy.variant, 5)
    with pytest.raises(ModelError, match="'actor.weight'"):
        NumpyStep(arrays, policy.config, policy.variant, 4)
