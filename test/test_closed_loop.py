"""The whole simulated stack: sim_bridge + goal_checker + policy_node (+ recorder) via bringup."""

import json
import subprocess
import sys

from macn_nav.bags import BagReader
from macn_nav.events import Decision
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from ros_harness import ros_environment  # noqa: I100

pytestmark = pytest.mark.long  # the shipped weights' five episodes over DDS, ~55 s


def test_bringup_runs_episodes_end_to_end_and_records_them(ros_domain, tmp_path):
    checkpoint = write_checkpoint(tmp_path / 'untrained.safetensors', version='loop-test')
    bag = tmp_path / 'run'
    result = subprocess.run(
        [sys.executable, '-m', 'macn_nav.cli.bringup', '--world', 'circuit', '--episodes', '2',
         '--real-time-factor', '5', '--checkpoint', str(checkpoint), '--record', str(bag),
         '--timeout', '240', '--json'],
        env=ros_environment(ros_domain), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary['episodes'] == 2
    assert sum(summary['outcomes'].values()) == 2
    reader = BagReader(bag)
    counts = reader.index().counts
    assert counts.get('/scan', 0) > 0 and counts.get('/cmd_vel', 0) > 0, counts
    decisions = [Decision.from_json(deserialize_message(message.data, String).data)
                 for message in reader.messages(topics=['/macn/decision'])]
    assert decisions and {d.weights_version for d in decisions} == {'loop-test'}
    assert any(d.episode_start for d in decisions[1:]), 'memory never reset at an episode start'
    # The policy's own boot is a start too (episode 0); the goal checker's first is episode 1.
    first = next(index for index, decision in enumerate(decisions) if decision.episode_start)
    assert 1 in {d.episode for d in decisions if d.episode_start}, 'missed the first episode start'

    # Open loop: the same weights over the recorded scans give the recorded distributions.
    evaluation = subprocess.run(
        [sys.executable, '-m', 'macn_nav.cli.bag', 'evaluate', str(bag), '--checkpoint',
         str(checkpoint)], capture_output=True, text=True, timeout=120)
    assert evaluation.returncode == 0, evaluation.stderr
    figures = json.loads(evaluation.stdout.strip().splitlines()[-1])
    assert figures['compared'] == len(decisions) - first, figures  # all from the first start
    assert figures['greedy_agreement'] == 1.0
    assert figures['max_probability_difference'] < 1e-5
    other = write_checkpoint(tmp_path / 'other.safetensors', version='other', seed=3)
    different = json.loads(subprocess.run(
        [sys.executable, '-m', 'macn_nav.cli.bag', 'evaluate', str(bag), '--checkpoint',
         str(other)], capture_output=True, text=True, timeout=120).stdout.splitlines()[-1])
    assert different['max_probability_difference'] > 1e-3


def test_the_shipped_circuit_weights_reach_the_goal_over_ros(ros_domain):
    """`make demo`'s job: the packaged weights drive the simulated robot to the goal."""
    result = subprocess.run(
        [sys.executable, '-m', 'macn_nav.cli.bringup', '--world', 'circuit', '--episodes', '5',
         '--real-time-factor', '3', '--timeout', '240', '--json'],
        env=ros_environment(ros_domain), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary['episodes'] == 5
    assert summary['outcomes'].get('goal', 0) >= 4, summary
