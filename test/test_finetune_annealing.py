"""The learner's success annealing: weights that keep reaching the goal stand still."""

from dataclasses import replace

from macn_nav.finetune.config import GateConfig, LearnerConfig, LearningError
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
import pytest
from test_learning import (assembler, CONFIG, initial, run_episode,  # noqa: F401 - a fixture
                           same_weights, weights_of)


@pytest.mark.parametrize('successes, rate', [
    ([True] * 9, 1e-4),                        # the window is not full yet: full rate
    ([True] * 10, 0.0),                        # every goal: the weights stand still
    ([False] * 2 + [True] * 8, 0.4e-4),        # 80 % from 50 %: (1 - 0.8) / (1 - 0.5)
    ([False] * 6 + [True] * 4, 1e-4),          # below the threshold: full rate
    ([True] * 10 + [False] * 10, 1e-4),        # only the newest window counts
])
def test_the_step_size_falls_with_the_success_over_the_window(successes, rate):
    config = LearnerConfig(success_annealing_from=0.5, success_annealing_window=10)
    assert config.learning_rate(successes) == pytest.approx(rate, abs=1e-12)
    assert LearnerConfig(success_annealing_from=1.0).learning_rate([True] * 10) == 1e-4  # off


@pytest.mark.parametrize('change', [{'success_annealing_from': 1.5},
                                    {'success_annealing_window': 0},
                                    {'success_annealing_window': 2.5},
                                    {'success_annealing_window': True}])
def test_impossible_annealing_settings_are_refused(change):
    with pytest.raises(LearningError):
        LearnerConfig(**change)


def test_a_goal_keeps_the_weights_a_failure_moves_them_and_a_resume_remembers(
        tmp_path, initial):  # noqa: F811
    # A gate that never rolls back: the failure's update is what must move the weights.
    config = replace(CONFIG, success_annealing_from=0.0, success_annealing_window=1,
                     gate=GateConfig(episodes=1, return_margin=100.0, success_margin=1.0))
    store = LearnerStore(tmp_path / 'run')
    tuner = FineTuner(store, config, initial)
    start = weights_of(tuner.policy)
    tuner.enqueue(run_episode(assembler(), 10, 'goal')[0])
    assert all(stats.applied for stats in tuner.learn_next().updates)
    assert same_weights(start, weights_of(tuner.policy))  # one goal of one: step size 0
    assert FineTuner(store, config, initial).recent_successes == [True]
    tuner.enqueue(run_episode(assembler(tuner.accepted_versions), 10, 'timeout', episode=2,
                              version=tuner.version)[0])
    tuner.learn_next()
    assert not same_weights(start, weights_of(tuner.policy))
    assert FineTuner(store, config, initial).recent_successes == [False]
