"""macn_eval, macn_train and macn_bringup on map worlds: --start and --goal, one-line refusals."""

import json
import subprocess
import sys

from macn_nav.cli import bringup, evaluate, train
import pytest

from checkpoints import write_checkpoint  # noqa: I100 - test helper modules
from ros_harness import ros_environment
from test_sim_maps import write_room_map

TASK = ['--start', '0.6', '1.0', '0.0', '--goal', '3.3', '1.0', '0.3']
IN_THE_PILLAR = ['--start', '2.1', '1.0', '0.0', '--goal', '3.3', '1.0', '0.3']
TINY_PRESET = 'episode_steps: 40\ncheckpoint_every: 2\nrolling_window: 3\n'


@pytest.fixture
def room(tmp_path):
    """Write the room map of test_sim_maps; returns its ``map:`` world name."""
    return f'map:{write_room_map(tmp_path)}'


def names_the_map_task(text):
    text = ' '.join(text.split())  # argparse wraps lines where it likes
    return 'map:<map_server yaml>' in text and '--start X Y YAW' in text and '--goal X Y R' in text


def one_line_error(capsys, program):
    captured = capsys.readouterr()
    error = captured.err.strip()
    assert captured.out == '' and len(error.splitlines()) == 1, captured
    assert error.startswith(f'{program}: '), error
    return error


@pytest.mark.parametrize('parser', [evaluate.build_parser, train.build_parser])
def test_the_help_names_map_worlds_and_their_task(parser):
    assert names_the_map_task(parser().format_help())


def test_bringup_help_names_map_worlds_and_their_task(capsys):
    with pytest.raises(SystemExit) as done:
        bringup.parse_args(['--help'])
    assert done.value.code == 0
    assert names_the_map_task(capsys.readouterr().out)


def test_eval_plays_a_map_task_and_refuses_an_impossible_one(room, tmp_path, capsys):
    checkpoint = write_checkpoint(tmp_path / 'untrained.safetensors', version='map-eval')
    assert evaluate.main(['--checkpoint', str(checkpoint), '--world', room, *TASK,
                          '--episodes', '2', '--num-envs', '2', '--json',
                          '--trajectories', str(tmp_path / 'paths.png')]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['world'] == room and summary['episodes'] == 2
    assert (tmp_path / 'paths.png').stat().st_size > 1000
    assert evaluate.main(['--checkpoint', str(checkpoint), '--world', room, *IN_THE_PILLAR,
                          '--episodes', '1', '--json']) == 2
    assert 'occupied map cell' in one_line_error(capsys, 'macn_eval')
    assert evaluate.main(['--checkpoint', str(checkpoint), '--world', 'circuit', *TASK,
                          '--episodes', '1']) == 2
    assert 'map worlds only' in one_line_error(capsys, 'macn_eval')


def test_train_runs_a_map_task_from_flags_or_preset_keys(room, tmp_path, capsys):
    preset = tmp_path / 'tiny.yaml'
    preset.write_text(TINY_PRESET)
    common = ['--world', room, '--episodes', '2', '--num-envs', '2', '--no-progress', '--json']
    assert train.main(common + TASK + ['--config', str(preset), '--out',
                                       str(tmp_path / 'flags')]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['world'] == room and result['runs'][0]['episodes'] >= 2
    preset.write_text(TINY_PRESET + 'start: [0.6, 1.0, 0.0]\ngoal: [3.3, 1.0, 0.3]\n')
    assert train.main(common + ['--config', str(preset), '--out', str(tmp_path / 'keys')]) == 0
    assert json.loads(capsys.readouterr().out)['runs'][0]['episodes'] >= 2
    preset.write_text(TINY_PRESET + 'start: [3.3, 1.0, 0.0]\ngoal: [3.3, 1.0, 0.3]\n')
    assert train.main(common + ['--config', str(preset), '--out', str(tmp_path / 'bad')]) == 2
    assert 'inside the goal' in one_line_error(capsys, 'macn_train')
    assert not (tmp_path / 'bad').exists()


def test_bringup_refuses_an_impossible_map_task_before_starting(
        room, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert bringup.main(['--world', room, *IN_THE_PILLAR, '--episodes', '1']) == 2
    assert 'occupied map cell' in one_line_error(capsys, 'macn_bringup')
    assert not (tmp_path / 'runs').exists()


def test_bringup_drives_a_map_task_to_its_end(room, tmp_path, ros_domain):
    result = subprocess.run(
        [sys.executable, '-m', 'macn_nav.cli.bringup', '--world', room, *TASK, '--episodes',
         '1', '--real-time-factor', '5', '--timeout', '240', '--json'], cwd=tmp_path,
        env=ros_environment(ros_domain), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary['world'] == room and summary['episodes'] == 1
    logs = tmp_path / 'runs' / 'bringup_logs'
    assert 'goal CircleRegion(x=3.3, y=1.0, radius=0.3)' in (logs / 'goal_checker.log').read_text()
    assert f'simulating {room}' in (logs / 'sim_bridge.log').read_text()
