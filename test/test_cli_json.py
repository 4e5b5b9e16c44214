"""``--json`` stdout of macn_eval and macn_train is the JSON object alone, no pybullet chatter."""

import json
import subprocess
import sys

from checkpoints import write_checkpoint  # noqa: I100 - test helper module


def run_cli(module, arguments, cwd):
    """Run ``python -m module`` the way a shell pipeline would; returns the completed process."""
    result = subprocess.run([sys.executable, '-m', module, *arguments], cwd=cwd,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return result


def test_eval_json_is_the_whole_stdout(tmp_path):
    checkpoint = write_checkpoint(tmp_path / 'untrained.safetensors', version='json-test')
    result = run_cli('macn_nav.cli.evaluate', ['--checkpoint', str(checkpoint), '--episodes',
                                               '3', '--num-envs', '3', '--json'], tmp_path)
    assert result.stdout.count('\n') == 1
    assert json.loads(result.stdout)['episodes'] == 3


def test_train_json_is_the_whole_stdout(tmp_path):
    preset = tmp_path / 'tiny.yaml'
    preset.write_text('episode_steps: 40\ncheckpoint_every: 2\nrolling_window: 3\n')
    result = run_cli('macn_nav.cli.train', ['--config', str(preset), '--episodes', '2',
                                            '--num-envs', '2', '--out', str(tmp_path / 'run'),
                                            '--json'], tmp_path)
    assert result.stdout.count('\n') == 1
    summary = json.loads(result.stdout)
    assert summary['world'] == 'circuit' and summary['runs'][0]['episodes'] >= 2
