"""The learner's defaults are the recipe the shipped weights were trained with."""

from dataclasses import replace

from macn_nav.checkpoint import load_checkpoint
from macn_nav.finetune.config import LearnerConfig, RECIPE, recipe_differences
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.training.settings import load_preset
from macn_nav.weights import default_checkpoint

from ros_harness import REPO_ROOT  # noqa: I100 - test helper module


def test_the_recipe_fields_default_to_params_train_circuit():
    preset = load_preset(REPO_ROOT / 'params' / 'train_circuit.yaml')
    config = LearnerConfig()
    assert {name: getattr(config.a2c, name) for name in RECIPE} == {
        name: getattr(preset.a2c, name) for name in RECIPE}
    assert config.collision_reward == preset.collision_reward == -100.0
    assert config.a2c.normalize_advantages and config.a2c.reward_prediction_scaled


def test_the_shipped_weights_were_trained_with_the_learners_recipe():
    _, meta = load_checkpoint(default_checkpoint('circuit'))
    assert meta.provenance['settings']['a2c']['discount'] == 0.99
    assert recipe_differences(LearnerConfig(), meta.provenance) == []


def test_a_differing_setting_is_named_and_weights_without_settings_give_none():
    _, meta = load_checkpoint(default_checkpoint('circuit'))
    config = LearnerConfig(a2c=replace(LearnerConfig().a2c, normalize_advantages=False),
                           collision_reward=0.0, step_reward=0.0)
    # the shipped weights' provenance predates step_reward (trained with +1): not compared
    assert recipe_differences(config, meta.provenance) == [
        'normalize_advantages: learner False, weights trained with True',
        'collision_reward: learner 0.0, weights trained with -100.0']
    settings = {**meta.provenance['settings'], 'step_reward': 1.0}
    trained = {**meta.provenance, 'settings': settings}
    assert recipe_differences(config, trained)[-1] == (
        'step_reward: learner 0.0, weights trained with 1.0')
    assert recipe_differences(config, {'version': 'hand-made'}) == []


def test_the_fine_tuner_reports_the_differences_of_its_starting_weights(tmp_path):
    config = LearnerConfig(a2c=replace(LearnerConfig().a2c, discount=0.95))
    tuner = FineTuner(LearnerStore(tmp_path), config, default_checkpoint('circuit'))
    assert tuner.recipe_differences == ['discount: learner 0.95, weights trained with 0.99']
    resumed = FineTuner(LearnerStore(tmp_path), LearnerConfig(), default_checkpoint('circuit'))
    assert resumed.resumed and resumed.recipe_differences == []
