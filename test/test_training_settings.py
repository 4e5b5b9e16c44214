"""TrainSettings and the presets: validation, the shipped presets, the renamed A2C-phase key."""

from dataclasses import fields
import math
import warnings

from macn_nav.training.settings import (default_preset, load_preset, NUMBER_FIELDS, TrainError,
                                        TrainSettings)
import pytest


WORLDS = ['circuit', 'circuit2', 'levine_world']


@pytest.mark.parametrize('world', WORLDS)
def test_the_shipped_presets_load_without_warnings(world):
    for name in (f'train_{world}.yaml', f'train_paper_{world}.yaml',
                 f'train_teacher_{world}.yaml'):
        with warnings.catch_warnings():
            warnings.simplefilter('error')
            settings = load_preset(default_preset(world).parent / name)
        assert settings.world == world, name


@pytest.mark.parametrize('world', WORLDS)
def test_the_default_recipe_has_no_teacher_and_the_paper_preset_no_deviation(world):
    default = load_preset(default_preset(world))
    assert default.imitation_episodes == 0 and default.demonstration_fraction == 0.0
    paper = load_preset(default_preset(world).parent / f'train_paper_{world}.yaml')
    a2c = paper.a2c
    assert (a2c.discount, a2c.learning_rate, a2c.reward_scale, a2c.rollout_steps) == \
        (0.95, 1e-4, 1.0, 30)
    assert not (a2c.normalize_advantages or a2c.bootstrap_truncation
                or a2c.state_prediction_per_feature or a2c.reward_prediction_scaled)
    assert (paper.imitation_episodes, paper.route_start_fraction, paper.collision_reward,
            paper.initialisation, paper.random_start, paper.episodes) == \
        (0, 0.0, 0.0, 'default', False, 4000)


def test_the_old_fine_tune_key_still_sets_the_a2c_phase_rate_with_a_warning():
    with pytest.warns(FutureWarning, match='fine_tune_learning_rate is deprecated.*'
                      'a2c_phase_learning_rate'):
        settings = TrainSettings.from_dict({'fine_tune_learning_rate': 1e-4})
    assert settings.a2c_phase_learning_rate == 1e-4
    assert 'fine_tune_learning_rate' not in settings.to_dict()
    with pytest.raises(TrainError, match='give a2c_phase_learning_rate only'):
        TrainSettings.from_dict({'fine_tune_learning_rate': 1e-4,
                                 'a2c_phase_learning_rate': 1e-4})


def test_a_preset_with_an_unknown_key_names_the_file(tmp_path):
    preset = tmp_path / 'preset.yaml'
    preset.write_text('episodes: 3\nlearning_rate: 0.1\n')
    with pytest.raises(TrainError, match=f'config {preset}: preset keys'):
        load_preset(preset)


def test_imitation_needs_a_world_with_a_teacher_path():
    with pytest.raises(TrainError, match='no teacher path'):
        TrainSettings(world='map:/somewhere/map.yaml', imitation_episodes=10)
    with pytest.raises(TrainError, match='imitation_episodes'):
        TrainSettings(imitation_episodes=-1)
    with pytest.raises(TrainError, match='demonstration_fraction'):
        TrainSettings(demonstration_fraction=1.5)
    with pytest.raises(TrainError, match='a2c_phase_learning_rate'):
        TrainSettings(a2c_phase_learning_rate=0.0)


def test_map_worlds_share_the_map_preset_of_the_default_recipe():
    path = default_preset('map:/any/where/room.yaml')
    assert path is not None and path.name == 'train_map.yaml'
    settings = load_preset(path)
    assert not settings.random_start and settings.route_start_fraction == 0.0
    assert settings.imitation_episodes == 0
    circuit = load_preset(default_preset('circuit'))
    assert settings.a2c == circuit.a2c and settings.steps == circuit.steps


@pytest.mark.parametrize('name', sorted(NUMBER_FIELDS))
def test_every_number_setting_refuses_what_lies_outside_its_interval(name):
    assert name in {item.name for item in fields(TrainSettings)}
    interval = NUMBER_FIELDS[name]
    outside = [float('nan'), True, '0.5', interval.high + 1.0 if interval.high < math.inf
               else -1.0, interval.low - 1.0]
    if interval.low_open:
        outside.append(interval.low)
    if interval.high_open and interval.high < math.inf:
        outside.append(interval.high)
    if not interval.nullable:
        outside.append(None)
    for value in outside:
        with pytest.raises(TrainError, match=f'{name} must be '):
            TrainSettings(**{name: value})
    inside = [interval.low if not interval.low_open else interval.low + 1e-3,
              interval.high if not interval.high_open else min(interval.high - 1e-3, 1.0)]
    for value in inside + ([None] if interval.nullable else []):
        TrainSettings(**{name: value})
