"""The batch-1 controller behind policy_node: memory resets, weight swaps, non-finite output."""

from macn_nav.actions import ActionSet
from macn_nav.control import Controller, load_weights, Weights, weights_version, WeightsError
from macn_nav.model import traced
from macn_nav.model.policy import build_policy
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
import torch

from checkpoints import write_checkpoint  # noqa: I100 - test helper module

SCAN = np.full(100, 0.5, dtype=np.float32)


def weights(version, seed=0, actions=5):
    torch.manual_seed(seed)
    policy = build_policy('ma_ac_ar', action_count=actions).eval()
    return Weights(policy, ActionSet(angular_rates=tuple(np.linspace(-1, 1, actions))),
                   ScanSpec(), version, f'/{version}')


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
    broken = weights('broken')
    with torch.no_grad():
        for parameter in broken.policy.parameters():
            parameter.fill_(float('inf'))
    controller = Controller(broken)
    assert controller.decide(SCAN) is None
    assert controller.reset_next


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


def test_a_swap_retires_the_old_module_as_a_spare_that_never_drives():
    old, new = weights('a'), weights('b', seed=1)
    controller = Controller(old)
    assert controller.spare_policy() is None
    controller.offer(new)
    assert controller.spare_policy() is None  # queued and running: nothing is spare
    controller.begin_episode()
    assert controller.spare_policy() is old.policy
    controller.offer(Weights(old.policy, old.action_set, old.spec, 'c', '/c'))
    assert controller.spare_policy() is None  # offered again, so no longer spare


def test_weights_loaded_into_a_spare_reuse_its_trace_and_match_a_fresh_load(tmp_path):
    first = load_weights(write_checkpoint(tmp_path / 'a.safetensors', version='a', seed=0))
    controller = Controller(first)
    controller.offer(load_weights(write_checkpoint(tmp_path / 'b.safetensors', 'b', seed=1)),
                     now=True)
    spare = controller.spare_policy()
    trace = traced._CACHE[spare][1]
    path = write_checkpoint(tmp_path / 'c.safetensors', version='c', seed=2)
    reused, fresh = load_weights(path, spare), load_weights(path)
    assert reused.policy is spare and reused.version == 'c'
    assert traced._CACHE[spare][1] is trace  # no retrace
    state = spare.initial_state(1)
    assert np.array_equal(reused.policy.act(SCAN, state, greedy=True).probabilities,
                          fresh.policy.act(SCAN, state, greedy=True).probabilities)


def test_a_spare_of_another_architecture_is_left_alone(tmp_path):
    spare = load_weights(write_checkpoint(tmp_path / 'a.safetensors', 'a')).policy
    before = {name: tensor.clone() for name, tensor in spare.state_dict().items()}
    loaded = load_weights(write_checkpoint(tmp_path / 'b.safetensors', 'b', variant='ac'), spare)
    assert loaded.policy is not spare
    assert all(torch.equal(before[name], tensor) for name, tensor in spare.state_dict().items())


def test_a_spare_given_at_start_is_offered():
    spare = weights('spare').policy
    controller = Controller(weights('a'), spares=[spare])
    assert controller.spare_policy() is spare


def test_updates_faster_than_episodes_always_find_a_spare():
    running, first, second = weights('a'), weights('s1').policy, weights('s2').policy
    controller = Controller(running, spares=[first, second])

    def queue(version):
        spare = controller.spare_policy()
        controller.offer(Weights(spare, running.action_set, running.spec, version, '/' + version))
        return spare

    # No episode starts: each update replaces the queued one, whose module is free again.
    assert [queue(version) for version in 'bcde'] == [first, second, first, second]
    controller.begin_episode()  # 'e' drives; the module that drove 'a' is spare again
    assert controller.spare_policy() is running.policy
