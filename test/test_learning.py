"""The on-robot learner's core: transitions by scan stamp, rewards, updates, gate, resume."""

from dataclasses import replace

from macn_nav.checkpoint import CheckpointMeta, load_checkpoint, save_checkpoint
from macn_nav.events import Decision, EpisodeEvent
from macn_nav.finetune.config import episode_rewards, GateConfig, LearnerConfig, LearningError
from macn_nav.finetune.episodes import episode_rollouts, TransitionAssembler
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.model import build_policy, ModelConfig
from macn_nav.rl import A2CConfig
import numpy as np
import pytest
import torch

SMALL = ModelConfig(encoder_channels=4, feature_size=8, vi_iterations=2, controller_size=16,
                    memory_slots=8, word_size=4, read_heads=1, dense_size=16, auxiliary_size=8)
CONFIG = LearnerConfig(a2c=A2CConfig(rollout_steps=4, learning_rate=1e-3), goal_reward=50.0,
                       gate=GateConfig(episodes=1))
UNIFORM = (0.2,) * 5


@pytest.fixture
def initial(tmp_path):
    policy = build_policy('ma_ac_ar', SMALL, 5, seed=0)
    return save_checkpoint(tmp_path / 'initial.safetensors', policy,
                           CheckpointMeta(provenance={'version': 'sim-v1'}))


def stamp(step, episode=1):
    return (100 * episode + step // 10, (step % 10) * 100_000_000)


def decision(step, episode=1, version='sim-v1', action=None, greedy=False):
    return Decision(scan_stamp=stamp(step, episode), action=step % 5 if action is None
                    else action, probabilities=UNIFORM, value=0.0, weights_version=version,
                    episode=episode, step=step, episode_start=step == 0, greedy=greedy)


def event(kind, steps, episode=1):
    return EpisodeEvent(event=kind, episode=episode, steps=steps,
                        stamp=stamp(steps, episode), pose=None)


def scan_input(step, episode=1):
    return np.random.default_rng(1000 * episode + step).random(100, dtype=np.float32)


def run_episode(assembler, length, outcome='goal', episode=1, version='sim-v1',
                scan_first=True, final=True):
    """Feed ``length`` steps and an end; returns the finished episodes."""
    finished = []
    for step in range(length):
        if scan_first:
            assembler.add_scan(stamp(step, episode), scan_input(step, episode))
        finished += assembler.add_decision(decision(step, episode, version))
        if not scan_first:
            assembler.add_scan(stamp(step, episode), scan_input(step, episode))
    if final:
        assembler.add_scan(stamp(length, episode), scan_input(length, episode))
    finished += assembler.add_event(event(outcome, length, episode))
    return finished + assembler.close()


def assembler(versions=('sim-v1',)):
    result = TransitionAssembler(CONFIG)
    result.set_accepted_versions(versions)
    return result


def test_rewards_follow_the_paper_and_the_simulator():
    assert episode_rewards(3, 'goal', CONFIG).tolist() == [1.0, 1.0, 51.0]
    # The crash step pays the training recipe's collision reward (-100, as the simulator pays
    # with params/train_circuit.yaml), the learner's default since it follows the weights.
    assert CONFIG.collision_reward == -100.0
    assert episode_rewards(3, 'collision', CONFIG).tolist() == [1.0, 1.0, -100.0]
    assert episode_rewards(3, 'timeout', CONFIG).tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(LearningError, match='outcome'):
        episode_rewards(3, 'start', CONFIG)


@pytest.mark.parametrize('scan_first', [True, False])
def test_each_action_is_paired_with_the_scan_it_was_computed_from(scan_first):
    episodes = run_episode(assembler(), 7, scan_first=scan_first)
    assert len(episodes) == 1
    episode = episodes[0]
    assert episode.problem is None and episode.version == 'sim-v1'
    assert episode.actions.tolist() == [step % 5 for step in range(7)]
    assert [tuple(s) for s in episode.stamps.tolist()] == [stamp(step) for step in range(7)]
    np.testing.assert_array_equal(episode.scans, np.stack([scan_input(s) for s in range(7)]))
    np.testing.assert_array_equal(episode.final_scan, scan_input(7))
    assert episode.total_reward == 57.0 and episode.success


def test_missing_scans_steps_and_foreign_versions_are_never_trained_on():
    source = assembler()
    for step in range(5):
        if step != 2:
            source.add_scan(stamp(step), scan_input(step))
        source.add_decision(decision(step))
    source.add_event(event('collision', 5))
    assert 'not received' in source.close()[0].problem

    source = assembler()
    for step in (0, 1, 3):
        source.add_scan(stamp(step), scan_input(step))
        source.add_decision(decision(step))
    source.add_event(event('timeout', 4))
    assert 'follows step' in source.close()[0].problem

    assert "not this learner's" in run_episode(assembler(), 4, version='other')[0].problem
    mixed = assembler(('sim-v1', 'sim-v2'))
    for step in range(4):
        mixed.add_scan(stamp(step), scan_input(step))
        mixed.add_decision(decision(step, version='sim-v1' if step < 2 else 'sim-v2'))
    mixed.add_event(event('goal', 4))
    assert 'changed within' in mixed.close()[0].problem


def test_old_latched_events_and_late_decisions_are_ignored():
    source = assembler()
    source.add_event(event('goal', 3, episode=0))  # latched from before the learner started
    for step in range(3):
        source.add_scan(stamp(step), scan_input(step))
        source.add_decision(decision(step))
    source.add_event(event('goal', 30, episode=0))  # older than the episode's first scan
    source.add_event(event('collision', 3))
    late = decision(4)  # a decision on a scan after the end
    source.add_scan(late.scan_stamp, scan_input(4))
    source.add_decision(late)
    episode = source.close()[0]
    assert episode.outcome == 'collision' and len(episode.actions) == 3
    assert source.ignored == {'goal without an open episode': 1,
                              'goal from before the episode': 1,
                              'decision after the episode ended': 1}


@pytest.mark.parametrize('decision_first', [True, False])
def test_a_decision_on_the_scan_that_ended_the_episode_is_not_one_of_its_steps(decision_first):
    """The end at the scan of step 3: the action chosen on it never drove; step 2's crashed."""
    source = assembler()
    for step in range(3):
        source.add_scan(stamp(step), scan_input(step))
        source.add_decision(decision(step))
    source.add_scan(stamp(3), scan_input(3))
    calls = [lambda: source.add_decision(decision(3)),
             lambda: source.add_event(event('collision', 3))]
    for call in calls if decision_first else calls[::-1]:
        call()
    episode = source.close()[0]
    assert episode.actions.tolist() == [0, 1, 2]
    assert episode.rewards.tolist() == [1.0, 1.0, -100.0]
    np.testing.assert_array_equal(episode.final_scan, scan_input(3))
    assert source.ignored == {'decision after the episode ended': 1}


def test_an_end_on_the_first_decisions_scan_leaves_no_episode_to_learn():
    source = assembler()
    source.add_scan(stamp(0), scan_input(0))
    source.add_decision(decision(0))
    source.add_event(event('collision', 0))
    assert source.close() == []
    assert source.ignored == {'decision after the episode ended': 1,
                              'collision before the first decision took effect': 1}


def test_rollouts_cover_the_episode_and_end_it_once():
    episode = run_episode(assembler(), 10)[0]
    rollouts = list(episode_rollouts(episode, 4))
    assert [first for first, _ in rollouts] == [0, 4, 8]
    assert [r.actions.shape[0] for _, r in rollouts] == [4, 4, 2]
    assert torch.cat([r.actions[:, 0] for _, r in rollouts]).tolist() == \
        episode.actions.tolist()
    assert [r.episode_starts[:, 0].tolist() for _, r in rollouts] == [
        [True, False, False, False, False], [False] * 5, [False, False, True]]
    first, middle = rollouts[0][1], rollouts[1][1]
    assert torch.equal(first.scans[4], middle.scans[0])
    assert torch.equal(rollouts[2][1].next_scans[-1, 0], torch.from_numpy(episode.final_scan))
    assert bool(rollouts[2][1].next_valid.all())


def test_the_probability_of_each_action_taken_reaches_the_rollouts_as_log_pi_b():
    source = assembler()
    skewed = (0.05, 0.1, 0.15, 0.3, 0.4)
    for step in range(6):
        source.add_scan(stamp(step), scan_input(step))
        source.add_decision(replace(decision(step), probabilities=skewed))
    source.add_scan(stamp(6), scan_input(6))
    source.add_event(event('goal', 6))
    episode = source.close()[0]
    expected = [skewed[step % 5] for step in range(6)]
    np.testing.assert_allclose(episode.behaviour, expected, rtol=1e-6)
    logged = torch.cat([rollout.behaviour_log_probabilities[:, 0]
                        for _, rollout in episode_rollouts(episode, 4)])
    np.testing.assert_allclose(logged.numpy(), np.log(expected), rtol=1e-6)
    unknown = episode._replace(behaviour=None)  # saved before behaviour was recorded
    assert all(rollout.behaviour_log_probabilities is None
               for _, rollout in episode_rollouts(unknown, 4))


def weights_of(policy):
    return {name: tensor.clone() for name, tensor in policy.state_dict().items()}


def same_weights(first, second):
    return all(torch.equal(first[name], second[name]) for name in first)


def test_updates_publish_a_loadable_checkpoint_after_the_initial_weights_are_scored(
        tmp_path, initial):
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    before = weights_of(tuner.policy)
    tuner.enqueue(run_episode(assembler(), 10)[0])
    result = tuner.learn_next()
    assert [stats.applied for stats in result.updates] == [True, True, True]
    assert result.publication is not None and result.publication.reason == 'update'
    assert result.publication.version == 'sim-v1+ft1'
    assert not same_weights(before, weights_of(tuner.policy))
    policy, meta = load_checkpoint(result.publication.checkpoint)
    assert meta.provenance['version'] == 'sim-v1+ft1' and meta.provenance['parent'] == 'sim-v1'
    assert same_weights(weights_of(policy), weights_of(tuner.policy))
    assert tuner.accepted_versions == ['sim-v1', 'sim-v1+ft1']
    assert tuner.counters['updates'] == 3 and tuner.counters['episodes'] == 1


def test_nothing_is_published_before_k_episodes_of_the_initial_weights(tmp_path, initial):
    config = LearnerConfig(a2c=CONFIG.a2c, goal_reward=50.0, gate=GateConfig(episodes=2))
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), config, initial)
    tuner.enqueue(run_episode(assembler(), 5)[0])
    assert tuner.learn_next().publication is None
    tuner.enqueue(run_episode(assembler(), 5, episode=2)[0])
    assert tuner.learn_next().publication.version == 'sim-v1+ft1'


def test_the_learned_weights_are_saved_under_one_name(tmp_path, initial):
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    for episode in (1, 2, 3):  # a frozen run's episodes: the candidates never drive
        tuner.enqueue(run_episode(assembler(), 5, episode=episode)[0])
        tuner.learn_next()
    assert tuner.counters['trained_episodes'] == 3
    policy, meta = load_checkpoint(tuner.save_learned())
    assert same_weights(weights_of(policy), weights_of(tuner.policy))
    newest = load_checkpoint(tuner.gate.checkpoint_of(tuner.version))[0]
    assert same_weights(weights_of(policy), weights_of(newest))
    assert meta.provenance['version'] == 'sim-v1+learned3'
    assert meta.provenance['parent'] == tuner.version == 'sim-v1+ft3'


def test_non_finite_reward_skips_the_update_and_publishes_nothing(tmp_path, initial):
    config = LearnerConfig(a2c=CONFIG.a2c, goal_reward=float('nan'), gate=CONFIG.gate)
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), config, initial)
    before = weights_of(tuner.policy)
    source = TransitionAssembler(config)
    source.set_accepted_versions(['sim-v1'])
    tuner.enqueue(run_episode(source, 6)[0])
    result = tuner.learn_next()
    assert result.publication is None and 'non-finite reward' in result.note
    assert same_weights(before, weights_of(tuner.policy))
    assert tuner.counters['skipped_updates'] == 1 and tuner.counters['updates'] == 0


def test_a_regression_rolls_back_to_the_last_good_weights(tmp_path, initial):
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    good = weights_of(tuner.policy)
    tuner.enqueue(run_episode(assembler(), 20, 'goal')[0])
    candidate = tuner.learn_next().publication.version
    source = assembler(tuner.accepted_versions)
    tuner.enqueue(run_episode(source, 3, 'collision', episode=2, version=candidate)[0])
    result = tuner.learn_next()
    assert result.publication.reason == 'rollback' and 'rolling back' in result.note
    assert result.publication.version == 'sim-v1'
    assert result.publication.checkpoint == str(initial.resolve())
    assert same_weights(good, weights_of(tuner.policy))
    assert tuner.accepted_versions == ['sim-v1'] and tuner.counters['rollbacks'] == 1
    # The rolled-back candidate's later episodes are dropped, not learned from.
    tuner.enqueue(run_episode(source, 3, 'goal', episode=3, version=candidate)[0])
    assert 'dropped' in tuner.learn_next().note


def test_an_equal_or_better_window_promotes_the_candidate(tmp_path, initial):
    store = LearnerStore(tmp_path / 'run')
    tuner = FineTuner(store, CONFIG, initial)
    tuner.enqueue(run_episode(assembler(), 8, 'goal')[0])
    candidate = tuner.learn_next().publication
    tuner.enqueue(run_episode(assembler(tuner.accepted_versions), 8, 'goal', episode=2,
                              version=candidate.version)[0])
    result = tuner.learn_next()
    assert 'new best' in result.note and tuner.gate.good_version == candidate.version
    assert load_checkpoint(store.best)[1].provenance['version'] == candidate.version


def test_a_restarted_learner_resumes_weights_counters_gate_and_queue(tmp_path, initial):
    store = LearnerStore(tmp_path / 'run')
    tuner = FineTuner(store, CONFIG, initial)
    tuner.enqueue(run_episode(assembler(), 9)[0])
    tuner.learn_next()
    tuner.enqueue(run_episode(assembler(tuner.accepted_versions), 6, episode=2,
                              version='sim-v1+ft1')[0])
    resumed = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    assert resumed.resumed and resumed.counters == tuner.counters
    assert resumed.version == 'sim-v1+ft1' and resumed.gate == tuner.gate
    assert same_weights(weights_of(resumed.policy), weights_of(tuner.policy))
    assert resumed.has_pending()
    # Both continue identically: same queue, weights and Adam state -> identical weights.
    tuner.learn_next()
    resumed.learn_next()
    assert same_weights(weights_of(resumed.policy), weights_of(tuner.policy))
    assert not resumed.has_pending()


def test_learning_the_same_episodes_twice_gives_bit_identical_weights(tmp_path, initial):
    episodes = [run_episode(assembler(), 9)[0]]
    results = []
    for run in ('first', 'second'):
        tuner = FineTuner(LearnerStore(tmp_path / run), CONFIG, initial)
        for episode in episodes:
            tuner.enqueue(episode)
            tuner.learn_next()
        results.append(weights_of(tuner.policy))
    assert same_weights(*results)
