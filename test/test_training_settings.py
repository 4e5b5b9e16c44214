"""TrainSettings and the presets: validation, the shipped presets, the renamed A2C-phase key."""

import warnings

from macn_nav.training.settings import default_preset, load_preset, TrainError, TrainSettings
import pytest


@pytest.mark.parametrize('world', ['circuit', 'circuit2', 'levine_world'])
def test_the_shipped_presets_load_without_warnings(world):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        settings = load_preset(default_preset(world))
    assert settings.world == world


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
