"""
``learner_node``: fine-tunes the policy's weights on the robot while it drives (paper §V).

It listens to ``scan``, the policy's decisions (``macn/decision``) and the episode events
(``macn/episode``); :mod:`macn_nav.learning` pairs each decision with its scan and turns each
finished episode into the paper's rewards. A worker thread (never the policy's process, so its
10 Hz period is untouched) runs the A2C + auxiliary-reward updates, saves a checkpoint
atomically and publishes a :class:`~macn_nav.events.WeightsUpdate` (``update``, swapped at the
next episode start), or the last good weights (``rollback``) when the evaluation gate says the
new ones do worse. Everything is persisted under ``output_dir``, so a restarted learner resumes
where it stopped; a killed learner leaves the policy driving the weights it has.
On a clean stop (SIGINT / SIGTERM) it hands the policy the best weights (``operator``) unless
those already drive.
"""

import argparse
import sys
import threading
import time

from macn_nav.bags import BagError
from macn_nav.checkpoint import CheckpointError
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.learning import (FineTuner, learn_from_bag, LearnerConfig, LearnerStore,
                               LearningError)
from macn_nav.learning import TransitionAssembler
from macn_nav.nodes.messages import parse_payload, scan_message_to_input
from macn_nav.nodes.parameters import declare_bool, declare_float, declare_int, declare_text
from macn_nav.nodes.runner import main_for
from macn_nav.nodes.topics import latched_qos
from macn_nav.rl.config import A2CConfig
from macn_nav.scan import ACCEPT_EVERY_SCAN, ScanError
from macn_nav.weights import default_checkpoint
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
import torch


DEFAULTS = LearnerConfig()


class LearnerNode(Node):
    """Turns the robot's episodes into weight updates for ``policy_node``."""

    def __init__(self):
        super().__init__('learner_node')
        checkpoint = declare_text(self, 'checkpoint', '',
                                  'Weights the policy starts with (the same file as its '
                                  'checkpoint parameter); empty: the shipped circuit weights')
        output_dir = declare_text(self, 'output_dir', 'runs/finetune',
                                  'Directory of the learner state, published checkpoints, '
                                  'best.safetensors and episodes.jsonl; resumed when present')
        update = DEFAULTS.a2c
        config = LearnerConfig(
            a2c=A2CConfig(
                rollout_steps=declare_int(self, 'rollout_steps', update.rollout_steps, 1, 1000,
                                          'T: steps per update and return horizon (paper: 30)'),
                discount=declare_float(self, 'discount', update.discount, 0.01, 1.0,
                                       'gamma of the returns (paper: 0.95; the shipped '
                                       'weights were trained with 0.99)'),
                reward_scale=declare_float(self, 'reward_scale', update.reward_scale,
                                           1e-6, 1e3,
                                           'Factor on the rewards in the update; match the '
                                           "weights' training (shipped: 0.01), or the critic's "
                                           'scale is wrong and the first updates are large'),
                learning_rate=declare_float(self, 'learning_rate', update.learning_rate,
                                            1e-7, 1.0, 'Adam step size (paper: 1e-4)'),
                max_grad_norm=declare_float(self, 'max_grad_norm', update.max_grad_norm,
                                            1e-3, 100.0, 'Global gradient-norm clip')),
            step_reward=declare_float(self, 'step_reward', DEFAULTS.step_reward, -1e4, 1e4,
                                      'Reward of a step that ends alive (paper: +1)'),
            goal_reward=declare_float(self, 'goal_reward', DEFAULTS.goal_reward, -1e6, 1e6,
                                      'Reward added on reaching the goal (paper: 500 circuit, '
                                      '1000 circuit2)'),
            collision_reward=declare_float(self, 'collision_reward', DEFAULTS.collision_reward,
                                           -1e6, 1e6, 'Reward of the colliding step'),
            gate_episodes=declare_int(self, 'gate.episodes', DEFAULTS.gate_episodes, 1, 1000,
                                      'K: episodes of new weights compared with K of the last '
                                      'good ones'),
            gate_return_margin=declare_float(self, 'gate.return_margin',
                                             DEFAULTS.gate_return_margin, 0.0, 100.0,
                                             'Roll back when the mean return drops by more '
                                             'than this fraction'),
            gate_success_margin=declare_float(self, 'gate.success_margin',
                                              DEFAULTS.gate_success_margin, 0.0, 1.0,
                                              'Roll back when the success rate drops by more '
                                              'than this'))
        self.end_grace = declare_float(self, 'end_grace', 0.5, 0.0, 10.0,
                                       'Seconds to wait after an end event for late decisions')
        self.publish_best_on_exit = declare_bool(
            self, 'publish_best_on_exit', True,
            'On a clean stop, hand the policy the best weights when others drive')
        torch.set_num_threads(declare_int(self, 'torch_threads', 1, 1, 16,
                                          'Threads torch may use for the updates'))

        self.tuner = FineTuner(LearnerStore(output_dir), config,
                               checkpoint or default_checkpoint('circuit'))
        self.spec = self.tuner.meta.scan_spec
        self.assembler = TransitionAssembler(config)
        self.assembler.set_accepted_versions(self.tuner.accepted_versions)
        self.weights = self.create_publisher(String, WEIGHTS_TOPIC, latched_qos(depth=1))
        scan_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                              reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(LaserScan, 'scan', self.on_scan, scan_qos)
        self.create_subscription(String, DECISION_TOPIC, self.on_decision, 100)
        self.create_subscription(String, EPISODE_TOPIC, self.on_episode, latched_qos())
        self.create_timer(0.1, self.close_ended_episode)
        self.end_seen = None
        self.wake = threading.Event()
        self.stopping = False
        self.worker = threading.Thread(target=self.learn_forever, daemon=True)
        self.worker.start()

        counters = ', '.join(f'{name} {value}' for name, value in self.tuner.counters.items())
        if self.tuner.resumed:
            self.get_logger().info(f'resumed from {self.tuner.store.directory}: {counters}')
            if self.tuner.version != self.tuner.base_version:  # a restarted policy drives base
                self.announce(self.tuner.current_publication())
            self.wake.set()
        self.get_logger().info(f'learner ready: weights {self.tuner.version}, output '
                               f'{self.tuner.store.directory}, gate K={config.gate_episodes}')

    def on_scan(self, scan):
        try:
            # Keep every scan the policy may have decided on, whatever its scan limits.
            model_input = scan_message_to_input(scan, self.spec, ACCEPT_EVERY_SCAN)
        except ScanError:
            return  # the policy drops it too, so no decision can name it
        self.assembler.add_scan((int(scan.header.stamp.sec), int(scan.header.stamp.nanosec)),
                                model_input)

    def on_decision(self, message):
        decision = parse_payload(self, Decision, message, 'decision', throttle_duration_sec=2.0)
        if decision is None:
            return
        self.queue(self.assembler.add_decision(decision))

    def on_episode(self, message):
        event = parse_payload(self, EpisodeEvent, message, 'episode event')
        if event is None:
            return
        ignored = dict(self.assembler.ignored)
        self.queue(self.assembler.add_event(event))
        if self.assembler.ignored != ignored:
            self.get_logger().warn(f'episode {event.episode} {event.event}: not learned from '
                                   f'(ignored so far: {self.assembler.ignored})')
        elif event.ends_episode:
            self.end_seen = time.monotonic()

    def close_ended_episode(self):
        if self.end_seen is not None and time.monotonic() - self.end_seen >= self.end_grace:
            self.end_seen = None
            self.queue(self.assembler.close())

    def queue(self, episodes):
        for episode in episodes:
            self.tuner.enqueue(episode)
            self.wake.set()

    def learn_forever(self):
        """Worker thread: learn from each queued episode, publish what the learner returns."""
        while not self.stopping:
            self.wake.wait()
            self.wake.clear()
            while self.tuner.has_pending() and not self.stopping:
                self.get_logger().info('learning from an episode')
                try:
                    result = self.tuner.learn_next()
                except (LearningError, CheckpointError, OSError) as error:
                    self.get_logger().error(f'learning stopped: {error}; the policy keeps '
                                            'driving its weights')
                    return
                self.get_logger().info(f'episode {self.tuner.counters["episodes"]} learned: '
                                       f'{result.note}')
                if result.publication is not None:
                    self.assembler.set_accepted_versions(self.tuner.accepted_versions)
                    self.announce(result.publication)

    def announce(self, publication, reason=None):
        update = WeightsUpdate(checkpoint=publication.checkpoint, version=publication.version,
                               reason=reason or publication.reason, when='episode_start')
        self.weights.publish(String(data=update.to_json()))
        self.get_logger().info(f'published weights {update.version} ({update.reason}): '
                               f'{update.checkpoint}')

    def on_shutdown(self):
        """Stop learning; hand the policy the best weights when newer ones drive."""
        self.stopping = True
        self.wake.set()
        gate = self.tuner.gate
        if self.publish_best_on_exit and self.tuner.version != gate.good_version:
            self.announce(self.tuner.current_publication()._replace(
                checkpoint=gate.good_checkpoint, version=gate.good_version), reason='operator')
            self.weights.wait_for_all_acked(Duration(seconds=0.5))


main = main_for(LearnerNode)


def bag_main(argv=None):
    """``macn_learn_bag``: fine-tune from a recorded run instead of live topics."""
    parser = argparse.ArgumentParser(
        prog='macn_learn_bag', description='Learn from a bag of /scan, macn/decision and '
        'macn/episode as learner_node would have live (same weights, bit for bit, from the '
        'same starting weights and settings).')
    parser.add_argument('bag')
    parser.add_argument('--checkpoint', required=True,
                        help='the weights the recorded run started with')
    parser.add_argument('--output-dir', required=True, help='learner files, resumed if present')
    parser.add_argument('--goal-reward', type=float, default=LearnerConfig.goal_reward)
    parser.add_argument('--gate-episodes', type=int, default=LearnerConfig.gate_episodes)
    parser.add_argument('--torch-threads', type=int, default=1,
                        help="as the live learner's torch_threads (float sums depend on it)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    try:
        tuner = FineTuner(LearnerStore(args.output_dir),
                          LearnerConfig(goal_reward=args.goal_reward,
                                        gate_episodes=args.gate_episodes), args.checkpoint)
        for result in learn_from_bag(args.bag, tuner):
            print(result.note, flush=True)
    except (LearningError, CheckpointError, BagError, OSError) as error:
        print(f'macn_learn_bag: {error}', file=sys.stderr)
        return 2
    print(f'weights {tuner.version}, best {tuner.gate.good_version}; counters {tuner.counters}')
    return 0


if __name__ == '__main__':
    main()
