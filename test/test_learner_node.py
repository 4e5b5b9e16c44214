"""``learner_node`` with ``policy_node`` over real DDS; the test plays robot and goal checker."""

import json
import math
import re
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from macn_nav.checkpoint import load_checkpoint, load_training_state
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.finetune.config import LearnerConfig
from macn_nav.finetune.episodes import EpisodeData
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.nodes.learner_node import bag_main
from macn_nav.nodes.qos import latched_qos
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
import torch
import yaml

from checkpoints import write_checkpoint  # noqa: I100 - test helper module
from ros_harness import policy_values

pytestmark = pytest.mark.long  # learning nodes over DDS, ~65 s

SPEC = ScanSpec()
RATE = 10.0


class Robot:
    """Publishes scans and episode events; records commands, decisions and weights updates."""

    def __init__(self, ros_node):
        self.ros = ros_node
        node = ros_node.node
        self.scans = node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
        self.events = node.create_publisher(String, EPISODE_TOPIC, latched_qos())
        self.commands, self.decisions, self.updates = [], [], []
        node.create_subscription(Twist, 'cmd_vel',
                                 lambda m: self.commands.append((time.monotonic(), m)), 10)
        node.create_subscription(String, DECISION_TOPIC,
                                 lambda m: self.decisions.append(Decision.from_json(m.data)), 100)
        node.create_subscription(String, WEIGHTS_TOPIC,
                                 lambda m: self.updates.append(WeightsUpdate.from_json(m.data)),
                                 latched_qos())
        self.policy_health = {}  # the policy's newest /diagnostics values
        node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)
        self.episode = 0
        self.step = 0

    def on_diagnostics(self, array):
        self.policy_health = policy_values(array) or self.policy_health

    def matched(self, key, count):
        """Whether the policy's last ``/diagnostics`` report ``key`` (a matched count) >= count."""
        return int(self.policy_health.get(key, 0)) >= count

    def wait_for_graph(self, learner, recorder=False, timeout=20.0):
        """
        Wait until every writer and reader of the stack matched, as each side reports it.

        This test's publishers count their matched readers, the policy reports its own on
        ``/diagnostics`` and ``learner`` logs its scan and decision readers matching their
        writers: a volatile scan or decision sent before that is lost to the learner, whatever
        the writer counts. A ``recorder`` reads the scans, the decisions and the episode events
        as well (it subscribes to a topic only once it knows the topic's writers).
        """
        readers = 3 if recorder else 2
        assert self.ros.spin_until(
            lambda: (self.scans.get_subscription_count() >= readers
                     and self.events.get_subscription_count() >= readers
                     and self.matched('decision_subscribers', readers)
                     and self.matched('weights_publishers', 1)
                     and learner.search(r'decisions from 1 publisher')
                     and learner.search(r'scans from 1 publisher')), timeout=timeout), \
            f'policy and learner never matched: {self.policy_health}'

    def scan(self):
        scan = LaserScan()
        scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(time.time_ns(), 10 ** 9)
        scan.angle_min, scan.angle_increment = SPEC.angle_min, SPEC.increment
        scan.angle_max = SPEC.angle_min + (SPEC.beams - 1) * SPEC.increment
        scan.range_min, scan.range_max = 0.02, 5.6
        self.step += 1
        # Varying ranges: every scan is a different model input.
        scan.ranges = [1.0 + 0.5 * math.sin(0.1 * self.step + 0.07 * i) for i in range(SPEC.beams)]
        return scan

    def stream(self, seconds):
        """Publish scans at 10 Hz for ``seconds`` while spinning."""
        deadline = time.monotonic() + seconds
        next_scan = time.monotonic()
        while time.monotonic() < deadline:
            if time.monotonic() >= next_scan:
                self.scans.publish(self.scan())
                next_scan += 1.0 / RATE
            self.ros.executor.spin_once(timeout_sec=max(0.0, min(0.005, next_scan -
                                                                 time.monotonic())))

    def stream_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.stream(0.1)
        return bool(predicate())

    def publish_event(self, kind):
        if kind == 'start':
            self.episode += 1
        stamp = divmod(time.time_ns(), 10 ** 9)
        event = EpisodeEvent(event=kind, episode=self.episode, steps=0, stamp=stamp, pose=None)
        self.events.publish(String(data=event.to_json()))
        return stamp

    def run_episode(self, seconds, outcome='goal'):
        """Start an episode, drive it for ``seconds``, end it; returns its decisions."""
        self.publish_event('start')
        first = len(self.decisions)
        assert self.stream_until(lambda: any(d.episode_start for d in self.decisions[first:]),
                                 timeout=10.0), 'the policy did not start the episode'
        begin = next(i for i in range(first, len(self.decisions))
                     if self.decisions[i].episode_start)
        self.stream(seconds)
        end = self.publish_event(outcome)
        self.stream(0.3)
        episode = self.decisions[begin].episode
        return [d for d in self.decisions[begin:]
                if tuple(d.scan_stamp) <= end and d.episode == episode]

    def command_rate(self, since):
        times = [arrival for arrival, _ in self.commands if arrival >= since]
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0


@pytest.fixture
def checkpoint(tmp_path):
    return write_checkpoint(tmp_path / 'initial.safetensors', version='test-v1')


def start_stack(launch, checkpoint, output_dir, *learner_arguments):
    """Start policy and learner side by side (their start-ups overlap), wait for both."""
    policy = launch([sys.executable, '-m', 'macn_nav.nodes.policy_node', '--ros-args', '-p',
                     f'checkpoint:={checkpoint}'], name='policy_node')
    learner = start_learner(launch, checkpoint, output_dir, *learner_arguments, ready=False)
    policy.wait_for_line('policy ready', timeout=30.0)
    learner.wait_for_line('learner ready', timeout=30.0)
    return {'policy': policy, 'learner': learner}


def start_learner(launch, checkpoint, output_dir, *arguments, ready=True):
    """``arguments``: more ROS arguments (``-p NAME:=VALUE``, ``--params-file FILE``)."""
    argv = [sys.executable, '-m', 'macn_nav.nodes.learner_node', '--ros-args',
            '-p', f'checkpoint:={checkpoint}', '-p', f'output_dir:={output_dir}',
            '-p', 'gate.episodes:=1', '-p', 'end_grace:=0.2', *arguments]
    return launch(argv, name='learner_node', ready_line='learner ready' if ready else None)


def start_recorder(launch, bag):
    return launch([sys.executable, '-m', 'macn_nav.cli.bag', 'record', '-o', bag, '/scan',
                   '/' + DECISION_TOPIC, '/' + EPISODE_TOPIC], name='recorder')


def learn_bag(*arguments):
    """Run ``macn_learn_bag`` in this process (it sets torch's thread count: restored here)."""
    threads = torch.get_num_threads()
    try:
        return bag_main([str(argument) for argument in arguments])
    finally:
        torch.set_num_threads(threads)


def weights_equal(first, second):
    second = second.policy.state_dict()
    return all(torch.equal(tensor, second[name])
               for name, tensor in first.policy.state_dict().items())


def test_transitions_match_decisions_and_the_update_is_hot_swapped_at_10_hz(
        launch, ros_node, checkpoint, tmp_path):
    recorder = start_recorder(launch, tmp_path / 'bag')
    stack = start_stack(launch, checkpoint, tmp_path / 'run')
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'], recorder=True)
    decided = robot.run_episode(4.0, 'goal')
    robot.publish_event('start')  # the next episode drives while the learner updates
    measured_from = time.monotonic()
    assert robot.stream_until(lambda: robot.updates, timeout=30.0), 'no weights published'
    robot.stream(max(0.0, 3.0 - (time.monotonic() - measured_from)))
    learner_log = stack['learner'].log()
    assert 'learning from an episode' in learner_log and 'learned' in learner_log
    rate = robot.command_rate(measured_from)
    assert 9.0 <= rate <= 11.0, f'cmd_vel at {rate:.2f} Hz while the learner updated'

    logged = json.loads((tmp_path / 'run' / 'episodes.jsonl').read_text().splitlines()[0])
    assert logged['trained'] and len(decided) >= 30
    assert logged['actions'] == [d.action for d in decided]
    assert logged['scan_stamps'] == [list(d.scan_stamp) for d in decided]

    update = robot.updates[-1]
    assert (update.version, update.reason, update.when) == (
        'test-v1+ft1', 'update', 'episode_start')
    assert load_checkpoint(update.checkpoint)[1].provenance['version'] == 'test-v1+ft1'
    stack['policy'].wait_for_line(r'weights test-v1\+ft1 \(update\) accepted', timeout=20.0)
    robot.publish_event('goal')
    robot.stream(0.3)
    assert {d.weights_version for d in robot.run_episode(1.0)} == {'test-v1+ft1'}

    # Replaying the recorded run into a fresh learner reproduces the live weights exactly.
    stack['learner'].wait_for_line(r'episode 3 learned', timeout=30.0)
    assert recorder.stop(signal.SIGINT) == 0, recorder.log()
    live = load_training_state(tmp_path / 'run' / 'learner_state.safetensors')
    assert learn_bag(tmp_path / 'bag', '--checkpoint', checkpoint, '--output-dir',
                     tmp_path / 'replay', '--gate-episodes', '1') == 0
    replay = load_training_state(tmp_path / 'replay' / 'learner_state.safetensors')
    assert replay.counters == live.counters and weights_equal(live, replay)


def test_a_live_run_on_a_params_file_is_reproduced_from_its_bag_with_the_same_file(
        launch, ros_node, checkpoint, tmp_path):
    # Not the defaults, and value_coefficient, which learner_node once could not set at all.
    params = tmp_path / 'learner.yaml'
    params.write_text(yaml.safe_dump({'learner_node': {'ros__parameters': {
        'discount': 0.9, 'reward_scale': 0.05, 'rollout_steps': 12, 'value_coefficient': 0.25,
        'goal_reward': 200.0, 'gate': {'episodes': 1}, 'end_grace': 0.2}}}))
    recorder = start_recorder(launch, tmp_path / 'bag')
    stack = start_stack(launch, checkpoint, tmp_path / 'run', '--params-file', params)
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'], recorder=True)
    decided = robot.run_episode(3.0, 'goal')
    stack['learner'].wait_for_line(r'episode 1 learned: goal .*: (\d+) of \1 updates applied',
                                   timeout=30.0)
    assert recorder.stop(signal.SIGINT) == 0, recorder.log()
    live = load_training_state(tmp_path / 'run' / 'learner_state.safetensors')
    # 12-step rollouts: one update per started 12 steps of the episode.
    assert live.counters['updates'] == -(-len(decided) // 12) >= 2, live.counters

    assert learn_bag(tmp_path / 'bag', '--config', params, '--checkpoint', checkpoint,
                     '--output-dir', tmp_path / 'replay') == 0
    replay = load_training_state(tmp_path / 'replay' / 'learner_state.safetensors')
    assert replay.counters == live.counters and weights_equal(live, replay)
    learned, _ = load_checkpoint(tmp_path / 'replay' / 'learned.safetensors')
    assert weights_equal(live, replay._replace(policy=learned))
    # The file's settings made the difference: the defaults learn other weights.
    assert learn_bag(tmp_path / 'bag', '--checkpoint', checkpoint, '--output-dir',
                     tmp_path / 'defaults', '--gate-episodes', '1') == 0
    defaults = load_training_state(tmp_path / 'defaults' / 'learner_state.safetensors')
    assert defaults.counters['updates'] < live.counters['updates']
    assert not weights_equal(live, defaults)


def test_a_nan_reward_publishes_nothing_and_the_learner_keeps_learning(
        launch, ros_node, checkpoint, tmp_path):
    # Inject an episode with a NaN reward into the queue a (re)started learner resumes.
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), LearnerConfig(), checkpoint)
    rewards = np.ones(40, dtype=np.float32)
    rewards[-1] = np.nan
    tuner.enqueue(EpisodeData('test-v1', 'goal', np.full((40, SPEC.beams), 0.5, np.float32),
                              None, np.zeros(40, np.int64), np.zeros((40, 2), np.int64),
                              rewards, None))
    stack = start_stack(launch, checkpoint, tmp_path / 'run')
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'])
    stack['learner'].wait_for_line(r'non-finite reward; update skipped', timeout=30.0)
    robot.stream(1.0)
    assert robot.updates == [] and stack['learner'].running()
    robot.run_episode(2.0, 'collision')  # finite rewards: learning goes on
    assert robot.stream_until(lambda: robot.updates, timeout=30.0), stack['learner'].log()
    assert robot.updates[-1].version == 'test-v1+ft1'


def test_a_forced_regression_rolls_back_and_the_policy_drives_the_old_weights(
        launch, ros_node, checkpoint, tmp_path):
    stack = start_stack(launch, checkpoint, tmp_path / 'run')
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'])
    robot.run_episode(3.0, 'goal')
    stack['policy'].wait_for_line(r'weights test-v1\+ft1 \(update\) accepted', timeout=30.0)
    regressed = robot.run_episode(0.5, 'collision')
    assert {d.weights_version for d in regressed} == {'test-v1+ft1'}
    assert robot.stream_until(lambda: any(u.reason == 'rollback' for u in robot.updates),
                              timeout=30.0), stack['learner'].log()
    rollback = robot.updates[-1]
    assert rollback.version == 'test-v1' and rollback.checkpoint == str(checkpoint.resolve())
    stack['policy'].wait_for_line(r'weights test-v1 \(rollback\) accepted', timeout=20.0)
    assert {d.weights_version for d in robot.run_episode(1.0)} == {'test-v1'}


def test_sigkill_mid_update_leaves_cmd_vel_at_10_hz_and_a_restart_resumes(
        launch, ros_node, checkpoint, tmp_path):
    stack = start_stack(launch, checkpoint, tmp_path / 'run')
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'])
    robot.run_episode(4.0, 'goal')
    robot.publish_event('start')
    first = len(robot.decisions)
    assert robot.stream_until(lambda: stack['learner'].search('learning from an episode'),
                              timeout=30.0)
    # Kill without waiting: the scans must keep flowing while the learner dies.
    stack['learner'].send(signal.SIGKILL)
    # The policy may not have seen the episode start yet (it holds zero until then): measure
    # from its first decision of the episode, which a stall after the kill would also prevent.
    assert robot.stream_until(lambda: any(d.episode_start for d in robot.decisions[first:]),
                              timeout=10.0), f'no episode start:\n{stack["policy"].log()}'
    driving_from = time.monotonic()
    robot.stream(2.5)
    assert stack['learner'].stop() == -signal.SIGKILL
    learned_before = len(re.findall(r'episode \d+ learned', stack['learner'].log()))
    rate = robot.command_rate(driving_from)
    assert 9.0 <= rate <= 11.0, (f'cmd_vel at {rate:.2f} Hz after the learner was killed:\n'
                                 f'{stack["policy"].log()}')
    assert all(twist.linear.x > 0.0 for arrival, twist in robot.commands
               if arrival >= driving_from), 'the policy stopped driving'

    restarted = start_learner(launch, checkpoint, tmp_path / 'run')
    restarted.wait_for_line(rf'resumed from .*: episodes {learned_before},', timeout=20.0)
    # An episode killed mid-update was still queued: the restarted learner learns it.
    assert robot.stream_until(lambda: any(u.version == 'test-v1+ft1' for u in robot.updates),
                              timeout=30.0), restarted.log()
    restarted.wait_for_line(r'episode 1 learned', timeout=10.0)


def test_sigint_mid_update_lets_the_update_finish_and_exits_0(
        launch, ros_node, checkpoint, tmp_path):
    stack = start_stack(launch, checkpoint, tmp_path / 'run')
    robot = Robot(ros_node)
    robot.wait_for_graph(stack['learner'])
    robot.run_episode(4.0, 'goal')
    assert robot.stream_until(lambda: stack['learner'].search('learning from an episode'),
                              timeout=30.0)
    # Stopped mid-update, the learner finishes it (and publishes what it gives) before it hands
    # over and exits: nothing of it runs while the interpreter is torn down.
    assert stack['learner'].stop(signal.SIGINT, timeout=30.0) == 0, stack['learner'].log()
    log = stack['learner'].log()
    assert log.index('episode 1 learned') > log.index('learning from an episode'), log
