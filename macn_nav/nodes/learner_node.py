"""
``learner_node``: fine-tunes the policy's weights on the robot while it drives (paper §IV.C).

It listens to ``scan``, the policy's decisions (``macn/decision``) and the episode events
(``macn/episode``); :mod:`macn_nav.finetune` pairs each decision with its scan and turns each
finished episode into the paper's rewards. A worker thread (never the policy's process, so its
10 Hz period is untouched) runs the A2C + auxiliary-reward updates, saves a checkpoint
atomically and publishes a :class:`~macn_nav.events.WeightsUpdate` (``update``, swapped at the
next episode start), or the last good weights (``rollback``) when the evaluation gate says the
new ones do worse. Everything is persisted under ``output_dir``, so a restarted learner resumes
where it stopped; a killed learner leaves the policy driving the weights it has.
On a clean stop (SIGINT / SIGTERM) it hands the policy the best weights (``operator``) unless
those already drive. Its parameters are the fields of LearnerNodeSettings and LearnerConfig
(``macn_nav.finetune.config``: names, defaults, descriptions, ranges), all listed in
``params/learner.yaml``; ``macn_learn_bag --config`` reads the same file.
"""

import argparse
import sys
import threading
import time

from macn_nav.bags import BagError
from macn_nav.checkpoint import CheckpointError
from macn_nav.events import (Decision, DECISION_TOPIC, EPISODE_TOPIC, EpisodeEvent,
                             WEIGHTS_TOPIC, WeightsUpdate)
from macn_nav.finetune.config import LearnerConfig, LearnerNodeSettings, LearningError
from macn_nav.finetune.episodes import TransitionAssembler
from macn_nav.finetune.from_bag import learn_from_bag
from macn_nav.finetune.parameters import build_settings, Parameter, parameters
from macn_nav.finetune.parameters import parse_assignment, read_params_file
from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from macn_nav.nodes.messages import parse_payload, scan_message_to_input
from macn_nav.nodes.parameters import ranged_descriptor
from macn_nav.nodes.qos import DECISION_DEPTH, latched_qos
from macn_nav.nodes.runner import main_for
from macn_nav.scan import ACCEPT_EVERY_SCAN, ScanError
from macn_nav.weights import default_checkpoint
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import String
import torch

SETTINGS = (LearnerNodeSettings, LearnerConfig)
"""The dataclasses whose fields are the node's parameters (:mod:`macn_nav.finetune.parameters`)."""

UPDATE_WAIT_S = 5.0
"""How long a stopping learner waits for the update under way (``macn_robot`` waits 10 s)."""


def descriptor(parameter: Parameter) -> ParameterDescriptor:
    """Describe a settings parameter to ROS: its description and its range."""
    if parameter.bounds is None:
        return ParameterDescriptor(description=parameter.description)
    return ranged_descriptor(parameter.description, *parameter.bounds,
                             integer=type(parameter.default) is int)


def declare_settings(node):
    """Declare a parameter per field of :data:`SETTINGS`; returns one instance of each."""
    values = {parameter.name: node.declare_parameter(parameter.name, parameter.default,
                                                     descriptor(parameter)).value
              for cls in SETTINGS for parameter in parameters(cls)}
    return build_settings(values, node.get_name(), SETTINGS)


class LearnerNode(Node):
    """Turns the robot's episodes into weight updates for ``policy_node``."""

    def __init__(self):
        super().__init__('learner_node')
        settings, config = declare_settings(self)
        self.end_grace = settings.end_grace
        self.publish_best_on_exit = settings.publish_best_on_exit
        self.torch_threads = settings.torch_threads

        self.tuner = FineTuner(LearnerStore(settings.output_dir), config,
                               settings.checkpoint or default_checkpoint('circuit'))
        self.spec = self.tuner.meta.scan_spec
        self.assembler = TransitionAssembler(config)
        self.assembler.set_accepted_versions(self.tuner.accepted_versions)
        self.weights = self.create_publisher(String, WEIGHTS_TOPIC, latched_qos(depth=1))
        scan_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                              reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(LaserScan, 'scan', self.on_scan, scan_qos,
                                 event_callbacks=self.matches_logged('scans'))
        self.create_subscription(String, DECISION_TOPIC, self.on_decision, DECISION_DEPTH,
                                 event_callbacks=self.matches_logged('decisions'))
        self.create_subscription(String, EPISODE_TOPIC, self.on_episode, latched_qos())
        self.create_timer(0.1, self.close_ended_episode)
        self.end_seen = None
        self.wake = threading.Event()
        self.stopping = False
        self.worker = threading.Thread(target=self.learn_forever, daemon=True)
        self.worker.start()

        for difference in self.tuner.recipe_differences:
            self.get_logger().warn(f'not as the starting weights were trained: {difference}')
        counters = ', '.join(f'{name} {value}' for name, value in self.tuner.counters.items())
        if self.tuner.resumed:
            self.get_logger().info(f'resumed from {self.tuner.store.directory}: {counters}')
            if self.tuner.version != self.tuner.base_version:  # a restarted policy drives base
                self.announce(self.tuner.current_publication())
            self.wake.set()
        self.get_logger().info(f'learner ready: weights {self.tuner.version}, output '
                               f'{self.tuner.store.directory}, gate K={config.gate.episodes}')

    def on_scan(self, scan):
        try:
            # Keep every scan the policy may have decided on, whatever its scan limits.
            model_input = scan_message_to_input(scan, self.spec, ACCEPT_EVERY_SCAN)
        except ScanError:
            return  # the policy drops it too, so no decision can name it
        self.assembler.add_scan((int(scan.header.stamp.sec), int(scan.header.stamp.nanosec)),
                                model_input)

    def matches_logged(self, what: str) -> SubscriptionEventCallbacks:
        """Log this reader's own count of matched writers whenever it changes."""
        # A scan or decision sent before its writer and this reader matched is lost (both are
        # volatile), and a writer's own count says nothing of this side of the match.
        def log(status):
            self.get_logger().info(f'{what} from {status.current_count} publisher(s)')
        return SubscriptionEventCallbacks(matched=log)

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
        # Here, not in __init__: OpenMP keeps the count per thread, and set in __init__ only, the
        # updates of this thread summed floats otherwise than a one-thread replay of its bag.
        torch.set_num_threads(self.torch_threads)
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
        # The update under way ends first: it would otherwise publish after the best weights
        # below (and the policy load it last), or run torch while the interpreter exits.
        self.worker.join(timeout=UPDATE_WAIT_S)
        if self.worker.is_alive():
            self.get_logger().warn(f'an update still runs after {UPDATE_WAIT_S} s: exiting '
                                   'without it')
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
    parser.add_argument('--config', help="the live learner's params file (ros__parameters "
                        'of learner_node, e.g. params/learner.yaml): its settings, checkpoint '
                        'and torch_threads; the flags below override them')
    parser.add_argument('--checkpoint', help='the weights the recorded run started with '
                        "(default: the config's checkpoint; empty: the shipped circuit weights)")
    parser.add_argument('--output-dir', required=True, help='learner files, resumed if present; '
                        'the learned weights go to learned.safetensors there')
    parser.add_argument('--goal-reward', type=float)
    parser.add_argument('--gate-episodes', type=int)
    parser.add_argument('--torch-threads', type=int,
                        help="as the live learner's torch_threads (float sums depend on it)")
    parser.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='any other learner_node parameter (repeatable), e.g. '
                        'clip_to_behaviour:=true')
    args = parser.parse_args(argv)
    flags = {name: value for name, value in (
        ('checkpoint', args.checkpoint), ('goal_reward', args.goal_reward),
        ('gate.episodes', args.gate_episodes), ('torch_threads', args.torch_threads))
        if value is not None}
    source = ' with '.join(filter(None, (args.config, 'the flags'
                                         if flags or args.param else None)))
    try:
        flags.update(parse_assignment(text) for text in args.param)
        values = read_params_file(args.config, 'learner_node') if args.config else {}
        settings, config = build_settings({**values, **flags}, source or 'defaults', SETTINGS)
        torch.set_num_threads(settings.torch_threads)
        tuner = FineTuner(LearnerStore(args.output_dir), config,
                          settings.checkpoint or default_checkpoint('circuit'))
        for difference in tuner.recipe_differences:
            print(f'macn_learn_bag: not as the starting weights were trained: {difference}',
                  file=sys.stderr)
        for result in learn_from_bag(args.bag, tuner):
            print(result.note, flush=True)
        learned = tuner.save_learned()
    except (LearningError, CheckpointError, BagError, OSError) as error:
        print(f'macn_learn_bag: {error}', file=sys.stderr)
        return 2
    print(f'weights {tuner.version}, best {tuner.gate.good_version}; learned weights in '
          f'{learned}; counters {tuner.counters}')
    return 0


if __name__ == '__main__':
    main()
