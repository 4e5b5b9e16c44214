"""macn_train / macn_eval smoke tests: tiny run, resume, evaluation, shipped weights, bad input."""

import csv
from dataclasses import replace
import json
from pathlib import Path

from macn_nav.checkpoint import load_checkpoint
from macn_nav.cli import evaluate, train
from macn_nav.tasks import TASKS
from macn_nav.training.loop import TrainingRun
from macn_nav.training.settings import TrainError, TrainSettings
from macn_nav.weights import default_checkpoint
import pytest
from sim_bridge.scripted import PathTeacher
import yaml

pytestmark = pytest.mark.long  # shipped weights driven in six cases, ~55 s

TINY = ['--world', 'circuit', '--variant', 'ma_ac_ar', '--num-envs', '2', '--no-progress']
# Episodes capped at 40 steps: a few 30-step rollouts of 2 envs finish several of them.
TINY_PRESET = """
world: circuit
episode_steps: 40
route_start_fraction: 0.5
checkpoint_every: 2
rolling_window: 3
a2c: {learning_rate: 0.0005}
"""


def _rows(path):
    with Path(path).open(newline='') as handle:
        return list(csv.DictReader(handle))


def _last_json(output: str) -> dict:
    return json.loads(output.strip().splitlines()[-1])


@pytest.fixture(scope='module')
def tiny_run(tmp_path_factory):
    """Train 2 envs for 4 episodes of at most 40 steps."""
    out = tmp_path_factory.mktemp('run')
    preset = out.parent / 'tiny.yaml'
    preset.write_text(TINY_PRESET)
    assert train.main(TINY + ['--config', str(preset), '--episodes', '4', '--seed', '3',
                              '--out', str(out)]) == 0
    return out


def test_a_tiny_run_writes_logs_checkpoints_and_a_curve(tiny_run):
    rows = _rows(tiny_run / 'episodes.csv')
    assert len(rows) >= 4 and [int(row['episode']) for row in rows] == list(
        range(1, len(rows) + 1))
    assert {row['outcome'] for row in rows} <= {'goal', 'collision', 'timeout'}
    # Every episode ends inside circuit's outer walls, whose inner faces are at 0 and 5.7 m.
    assert all(0.0 < float(row[axis]) < 5.7 for row in rows for axis in ('end_x', 'end_y'))
    assert (tiny_run / 'learning_curve.png').stat().st_size > 1000
    assert any((tiny_run / 'tensorboard').iterdir())
    policy, metadata = load_checkpoint(tiny_run / 'last.safetensors')
    assert policy.variant.value == 'ma_ac_ar'
    assert metadata.provenance['seed'] == 3 and metadata.provenance['episodes'] == len(rows)
    assert (tiny_run / 'last.safetensors').stat().st_size < 2_000_000


def test_resume_continues_the_run_to_the_new_budget(tiny_run, capsys):
    before = len(_rows(tiny_run / 'episodes.csv'))
    assert train.main(TINY + ['--config', str(tiny_run.parent / 'tiny.yaml'), '--episodes',
                              str(before + 2), '--seed', '3', '--out', str(tiny_run),
                              '--resume']) == 0
    rows = _rows(tiny_run / 'episodes.csv')
    assert len(rows) >= before + 2
    assert [int(row['episode']) for row in rows] == list(range(1, len(rows) + 1))
    _, metadata = load_checkpoint(tiny_run / 'last.safetensors')
    assert metadata.provenance['episodes'] == len(rows)


def test_a_second_run_into_the_same_directory_needs_resume(tiny_run, capsys):
    assert train.main(TINY + ['--episodes', '1', '--out', str(tiny_run)]) == 2
    error = capsys.readouterr().err.strip()
    assert '--resume' in error and len(error.splitlines()) == 1


def test_eval_json_reports_rates_that_add_up_and_repeat_with_the_seed(tiny_run, capsys):
    arguments = ['--checkpoint', str(tiny_run / 'last.safetensors'), '--world', 'circuit',
                 '--episodes', '3', '--seed', '5', '--num-envs', '3', '--json']
    assert evaluate.main(arguments) == 0
    first = _last_json(capsys.readouterr().out)
    assert {'world', 'variant', 'episodes', 'success_rate', 'collision_rate', 'timeout_rate',
            'mean_reward', 'mean_steps_to_goal'} <= set(first)
    assert first['episodes'] == 3 and first['variant'] == 'ma_ac_ar'
    assert first['success_rate'] + first['collision_rate'] + first['timeout_rate'] == \
        pytest.approx(1.0)
    assert evaluate.main(arguments) == 0
    assert _last_json(capsys.readouterr().out) == first


SHIPPED_WORLDS = ['circuit', 'circuit2', 'levine_world']


@pytest.mark.parametrize('world', SHIPPED_WORLDS)
def test_eval_of_the_shipped_weights_prints_json(world, capsys, tmp_path):
    picture = tmp_path / 'paths.png'
    assert evaluate.main(['--checkpoint', str(default_checkpoint(world)), '--world', world,
                          '--episodes', '2', '--greedy', '--json',
                          '--trajectories', str(picture)]) == 0
    summary = _last_json(capsys.readouterr().out)
    assert summary['world'] == world and summary['greedy'] is True
    assert picture.stat().st_size > 1000


@pytest.mark.parametrize('arguments, message', [
    (['--world', 'atlantis'], 'unknown world'),
    (['--variant', 'dqn'], 'unknown variant'),
    (['--num-envs', '0'], 'num_envs'),
    (['--set', 'reverse_start_fraction=1.5'], 'reverse_start_fraction must be a number in [0, 1]'),
    (['--set', 'route_start_fraction=0.5', '--set', 'reverse_start_fraction=0.6'], 'at most 1'),
])
def test_bad_training_requests_fail_in_one_line(arguments, message, tmp_path, capsys):
    assert train.main(['--episodes', '1', '--out', str(tmp_path / 'x'), '--no-progress']
                      + arguments) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and len(error.splitlines()) == 1
    assert not (tmp_path / 'x').exists()


def test_a_bad_preset_and_resuming_nothing_fail_in_one_line(tmp_path, capsys):
    preset = tmp_path / 'preset.yaml'
    preset.write_text('episodes: 3\nlearning_rate: 0.1\n')
    assert train.main(['--config', str(preset), '--out', str(tmp_path / 'a')]) == 2
    assert 'learning_rate' in capsys.readouterr().err
    assert train.main(['--episodes', '1', '--out', str(tmp_path / 'b'), '--resume']) == 2
    error = capsys.readouterr().err.strip()
    assert 'cannot resume' in error and len(error.splitlines()) == 1


def _eval_error(checkpoint, capsys, world='circuit'):
    assert evaluate.main(['--checkpoint', str(checkpoint), '--world', world, '--episodes', '1',
                          '--json']) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    error = captured.err.strip()
    assert len(error.splitlines()) == 1 and error.startswith('macn_eval: ')
    return error


def test_eval_refuses_missing_corrupt_and_mismatched_checkpoints(tiny_run, tmp_path, capsys):
    _eval_error(tmp_path / 'missing.safetensors', capsys)
    corrupt = tmp_path / 'corrupt.safetensors'
    corrupt.write_bytes((tiny_run / 'last.safetensors').read_bytes()[:5000])
    _eval_error(corrupt, capsys)
    assert 'unknown world' in _eval_error(tiny_run / 'last.safetensors', capsys, 'atlantis')


def test_eval_refuses_a_checkpoint_for_other_actions_or_scans(tiny_run, tmp_path, capsys):
    from macn_nav.actions import ActionSet
    from macn_nav.checkpoint import CheckpointMeta, save_checkpoint
    from macn_nav.scan import ScanSpec

    policy, _ = load_checkpoint(tiny_run / 'last.safetensors')
    faster = tmp_path / 'faster.safetensors'
    save_checkpoint(faster, policy, CheckpointMeta(ActionSet(forward_speed=0.4), ScanSpec()))
    assert 'actions' in _eval_error(faster, capsys)
    narrow = tmp_path / 'narrow.safetensors'
    save_checkpoint(narrow, policy, CheckpointMeta(ActionSet(), ScanSpec(fov=3.0)))
    assert 'scans' in _eval_error(narrow, capsys)


def test_imitation_labels_the_first_episodes_with_the_teacher_then_stops(tmp_path):
    settings = replace(TrainSettings.from_dict(yaml.safe_load(TINY_PRESET)), episodes=8,
                       num_envs=2, imitation_episodes=2, demonstration_fraction=0.5,
                       variant='ma_ac_ar')
    settings = replace(settings, a2c=replace(settings.a2c, imitation_weight=1.0),
                       a2c_phase_learning_rate=1e-5)
    run = TrainingRun(settings, tmp_path / 'imitation', resume=False, command='test')
    teacher, batch = PathTeacher(TASKS['circuit'].teacher_paths), run.env.env.batch
    assert list(run.trainer.expert(run.trainer.observations)) == [
        teacher.act(index, batch.poses[index], False, True) for index in range(2)]
    assert run.trainer.optimizer.param_groups[0]['lr'] == settings.a2c.learning_rate
    while not run.done():
        run.step()
    assert run.trainer.expert is None
    assert run.trainer.optimizer.param_groups[0]['lr'] == 1e-5
    run.finish()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    events = EventAccumulator(str(tmp_path / 'imitation' / 'tensorboard'))
    events.Reload()
    agreement = [event.value for event in events.Scalars('update/expert_agreement')]
    assert 0 < len(agreement) < run.progress.updates
    assert all(0.0 <= value <= 1.0 for value in agreement)
    assert len(events.Scalars('update/total_loss')) == run.progress.updates
    rows = _rows(tmp_path / 'imitation' / 'episodes.csv')
    demonstrated = [row['demonstrated'] == '1' for row in rows]
    assert any(demonstrated) and not any(demonstrated[4:])  # only while imitating


@pytest.mark.parametrize('greedy', [False, True])
@pytest.mark.parametrize('world', SHIPPED_WORLDS)
def test_the_shipped_weights_reach_the_goal_from_the_fixed_start(world, greedy, capsys):
    """
    Check a CI-sized slice of BENCHMARKS.md's 200-episode evaluation (>= 0.9 there).

    Every shipped set scores 1.00 both ways over 200 episodes; the sampled floor leaves room for a
    few failures of a future set in a 16-episode slice.
    """
    arguments = ['--checkpoint', str(default_checkpoint(world)), '--world', world,
                 '--episodes', '16', '--seed', '0', '--json'] + (['--greedy'] if greedy else [])
    assert evaluate.main(arguments) == 0
    summary = _last_json(capsys.readouterr().out)
    floor = 0.9 if greedy else 0.75
    assert summary['success_rate'] >= floor, summary


def test_the_linear_schedule_anneals_the_step_size_to_zero_over_the_step_budget(tmp_path):
    settings = replace(TrainSettings.from_dict(yaml.safe_load(TINY_PRESET)), episodes=None,
                       steps=240, num_envs=2, learning_rate_schedule='linear')
    run = TrainingRun(settings, tmp_path / 'linear', resume=False, command='test')
    rates = []
    while not run.done():
        run.step()
        rates.append(run.trainer.optimizer.param_groups[0]['lr'])
    run.finish()
    # 4 rollouts of 2 x 30 steps; each is taken at the share of the budget left before it.
    assert rates == pytest.approx([5e-4 * left for left in (1.0, 0.75, 0.5, 0.25)])


def test_success_annealing_scales_the_step_size_by_the_failures_once_the_window_is_full(
        tmp_path):
    settings = replace(TrainSettings.from_dict(yaml.safe_load(TINY_PRESET)), rolling_window=4,
                       success_annealing_from=0.5)
    run = TrainingRun(settings, tmp_path / 'annealed', resume=False, command='test')

    def rate_after(outcomes):
        run.recent = [(goal, 0.0) for goal in outcomes]
        run._set_learning_rate()
        return run.trainer.optimizer.param_groups[0]['lr']
    try:
        assert rate_after([True, True, True]) == pytest.approx(5e-4)  # window not yet full
        assert rate_after([False, True, False, False]) == pytest.approx(5e-4)  # 25 %: below
        assert rate_after([True, True, True, False]) == pytest.approx(5e-4 * 0.5)  # 75 %
        assert rate_after([True] * 4) == 0.0
    finally:
        run.env.close()
    with pytest.raises(TrainError, match='success_annealing_from'):
        replace(settings, success_annealing_from=1.0)


def test_reuse_until_success_takes_one_plain_step_per_rollout_while_the_window_reaches_it(
        tmp_path):
    preset = yaml.safe_load(TINY_PRESET)
    preset['a2c']['epochs'] = 2
    settings = replace(TrainSettings.from_dict(preset), rolling_window=4,
                       reuse_until_success=0.75)
    run = TrainingRun(settings, tmp_path / 'reuse', resume=False, command='test')

    def passes_with(outcomes):
        run.recent = [(goal, 0.0) for goal in outcomes]
        run._set_reuse()
        stats = run.trainer.step().update
        assert stats.applied
        return stats.reuse_steps or 1  # a plain A2C step reports no reuse steps
    try:
        assert passes_with([True, True, True]) == 2  # window not yet full
        assert passes_with([True, True, False, False]) == 2  # 50 %: below, reused
        assert passes_with([True, True, True, False]) == 1  # 75 %: reached, one step
        assert passes_with([True] * 4) == 1
        assert passes_with([False, True, True, False]) == 2  # a failure gives reuse back
    finally:
        run.env.close()
    assert settings.a2c.epochs == 2  # the preset's own config is left as it was
    for bad in (0.0, 1.5, True):
        with pytest.raises(TrainError, match='reuse_until_success'):
            replace(settings, reuse_until_success=bad)


def test_set_overrides_preset_keys_and_refuses_unknown_ones(tmp_path, capsys):
    args = train.build_parser().parse_args(
        ['--world', 'circuit', '--out', str(tmp_path), '--set', 'collision_reward=0',
         '--set', 'a2c.normalize_advantages=false', '--set', 'model.dense_size=32'])
    settings = train.settings_from_args(args)
    assert settings.collision_reward == 0.0 and not settings.a2c.normalize_advantages
    assert settings.model.dense_size == 32 and settings.a2c.bootstrap_truncation
    for bad, reason in (('a2c.nothing=1', 'no such preset key'), ('collision_reward', 'KEY=VALUE'),
                        ('gate.episodes=3', 'nested'), ('collision_reward=3', 'collision_reward')):
        assert train.main(TINY + ['--out', str(tmp_path / 'bad'), '--set', bad]) == 2
        assert reason in capsys.readouterr().err
    assert not (tmp_path / 'bad').exists()


def test_reversed_starts_train_and_stay_out_of_the_rolling_figures(tmp_path):
    settings = replace(TrainSettings.from_dict(yaml.safe_load(TINY_PRESET)), world='circuit2',
                       episodes=8, num_envs=2, route_start_fraction=0.0,
                       reverse_start_fraction=0.5, rolling_window=100)
    run = TrainingRun(settings, tmp_path / 'reversed', resume=False, command='test')
    while not run.done():
        run.step()
    run.finish()
    rows = _rows(tmp_path / 'reversed' / 'episodes.csv')
    assert {row['route_start'] for row in rows} == {'0', '1'}  # seed 0 draws both kinds
    counted = []
    for row in rows:
        if row['route_start'] == '0':
            counted.append(float(row['reward']))
        assert float(row['rolling_reward']) == pytest.approx(
            sum(counted) / len(counted) if counted else 0.0, abs=1e-3)
