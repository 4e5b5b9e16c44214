"""
Benchmark ``policy_node`` end to end over loopback DDS: scan -> decision latency, period jitter.

1. Latency (``control_mode: scan``): publish ``--scans`` scans at ``--scan-rate`` Hz and time
   each one from ``publish()`` to the arrival of the decision that names its stamp (the decision
   and its ``cmd_vel`` go out together), p50 / p99 / max.
2. Jitter (``control_mode: timer``, 10 Hz): scans at 10 Hz for ``--periods`` control periods;
   the deviation of each ``cmd_vel`` inter-arrival time from 100 ms, p50 / p99 / max. The
   probe timestamps arrivals in its own loop, so it also records its own pauses longer than
   :data:`PROBE_STALL` (``probe_stalls``: count, longest, periods they span) and, where there
   were any, the jitter over the periods it was awake through (``period_jitter_ms_probe_awake``).
   ``command_after_scan_ms``: how long after the newest scan's publication each command arrived
   (p1 / p50 / p99), the phase between the probe's scans and the policy's timer.
3. Where the time goes: the node's own per-stage medians from ``/diagnostics`` (adapter,
   inference, publish; :data:`macn_nav.nodes.policy_loop.STAGES`), the rest of the median
   latency being DDS, (de)serialisation and the executor; and inference's share of the period.
4. With ``--learner-episodes N``, both measured again on the same policy process while a
   ``learner_node`` learns ``N`` queued episodes of ``--learner-steps`` steps (its resumed
   queue, so it updates from its start to its end, as when updates lag behind the robot), and
   the learner's wall time per episode (its ``episodes.jsonl``); keys ``*_learning``.
5. The watchdog: once the jitter run's scans stop, the time from the last scan to the first
   zero ``cmd_vel`` (``watchdog_stop_s``; the node's ``watchdog_timeout`` plus at most a period).
6. With ``--starve-core N``, a CPU-starved robot: the policy node runs pinned to core ``N``
   (``taskset``) beside a ``yes`` hog pinned to the same core, for the whole run.
7. ``--policy-core N`` / ``--learner-core M`` pin the two nodes (``taskset``), so that the
   learner updates on the other core; ``policy_cpus_*`` and ``learner_cpus`` record where each ran.
   ``--probe-core N`` pins this process, which stands for the robot's lidar and motor drivers
   (``probe_cpus``): on a robot those share the control path's core, not the learner's.
8. ``--neighbour-hog`` measures the second phase beside a ``yes`` pinned to ``--learner-core``
   instead of a learner (keys ``*_hog``): what any busy core beside the control path costs it.
   ``--learner-idle`` runs ``learner_node`` in Linux's ``SCHED_IDLE`` class (``chrt --idle 0``):
   the scheduler gives it a core only when nothing else wants one; ``--learner-without-scans``
   remaps its ``scan`` to an unused topic, so the probe's scans reach the policy node alone;
   ``--learner-listening`` starts it with nothing queued (DDS traffic, no update).
9. ``--episode-seconds S`` drives in episodes, as a robot that learns does: the probe publishes
   an episode start, ``S`` s of scans, a goal, then ``--episode-gap`` s of scans with the robot
   stopped, and again (``episodes_*`` counts them). A weights update for the next episode is
   loaded while the robot stands still, so without episodes it never loads. Latency counts the
   scans of episodes only (not their first 0.1 s: a scan may overtake the start); jitter spans
   every period, the stopped ones too (``period_jitter_ms_driving*``: those between two driving
   commands only). Without it (0, the default) the robot drives throughout.
10. ``--policy-fifo PRIO`` runs the policy node in Linux's real-time ``SCHED_FIFO`` class at
    priority ``PRIO`` (``chrt --fifo``; its DDS threads inherit it, Fast DDS's asynchronous
    sender excepted, ``macn_nav.placement.real_time``): woken by a scan or its
    timer, it runs at once instead of waiting for the slice of whatever shares its core
    (``policy_sched_*`` records the class each mode ran in). So started it talks UDP only (on
    127.0.0.1 under LOCALHOST; ``bench/peer_joins.py`` says why); a profiles file the
    environment names (``FASTRTPS_DEFAULT_PROFILES_FILE``) is used as it is instead.

Run: ``AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/control_latency.py`` (add
``--checkpoint PATH``; default: the shipped circuit weights). The last line is one JSON object.
"""

import argparse
import contextlib
import gc
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from ros_harness import DomainLease, NodeProcess, RosNode  # noqa: E402, I100


SCHEDULERS = {os.SCHED_OTHER: 'other', os.SCHED_FIFO: 'fifo', os.SCHED_RR: 'rr',
              os.SCHED_BATCH: 'batch', os.SCHED_IDLE: 'idle'}
"""Linux scheduling classes by number, for ``policy_sched_*`` (another: its number)."""

PROBE_STALL = 0.02
"""A pause of the probe's own loop longer than this (s) marks the periods it spans."""

EPISODE_SETTLE = 0.1
"""Scans this soon (s) after an episode start are not timed: one may overtake the start."""


class EpisodeCycle:
    """Episode events on the probe's clock: ``seconds`` of driving, then ``gap`` s stopped."""

    def __init__(self, probe, seconds, gap):
        from macn_nav.events import EPISODE_TOPIC
        from macn_nav.nodes.qos import latched_qos
        from std_msgs.msg import String
        self.message = String
        self.publisher = probe.node.create_publisher(String, EPISODE_TOPIC, latched_qos())
        self.seconds, self.gap = seconds, gap
        self.episodes = 0
        self.running = False
        self.since = -float('inf')  # when the episode or the gap began (perf_counter)

    def publish(self, kind):
        from macn_nav.events import EpisodeEvent
        stamp = divmod(time.time_ns(), 10 ** 9)
        event = EpisodeEvent(event=kind, episode=self.episodes, steps=0, stamp=stamp, pose=None)
        self.publisher.publish(self.message(data=event.to_json()))

    def timed(self) -> bool:
        """Advance the cycle; whether a scan published now is one to time."""
        if self.seconds <= 0:
            return True
        now = time.perf_counter()
        if self.running and now - self.since >= self.seconds:
            self.publish('goal')
            self.running, self.since = False, now
        elif not self.running and now - self.since >= self.gap:
            self.episodes += 1
            self.publish('start')
            self.running, self.since = True, now
        return self.driving(now)

    def driving(self, now) -> bool:
        """Whether an episode runs at ``now`` and began at least :data:`EPISODE_SETTLE` ago."""
        return self.seconds <= 0 or (self.running and now - self.since >= EPISODE_SETTLE)


def scan_message(spec, stamp_ns, rng):
    from sensor_msgs.msg import LaserScan
    scan = LaserScan()
    scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    scan.angle_min, scan.angle_increment = spec.angle_min, spec.increment
    scan.angle_max = spec.angle_min + (spec.beams - 1) * spec.increment
    scan.range_min, scan.range_max = spec.range_min, spec.range_max
    scan.ranges = rng.uniform(0.3, 5.0, spec.beams).tolist()
    return scan


def on_core(core, argv):
    """``argv`` pinned to ``core`` (:func:`macn_nav.placement.pinned`); as is for None."""
    from macn_nav.placement import pinned
    return pinned('' if core is None else str(core), argv)


@contextlib.contextmanager
def cpu_hog(core):
    """Keep a ``yes`` pinned to ``core`` busy while the block runs; nothing for None."""
    hog = (None if core is None else
           subprocess.Popen(on_core(core, ['yes']), stdout=subprocess.DEVNULL))
    try:
        yield
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def start_policy(domain, checkpoint, mode, core=None, fifo=0, prefix=()):
    """Start ``policy_node`` in ``control_mode`` ``mode``, pinned and real-time as asked."""
    from macn_nav.placement import real_time
    argv = on_core(core, real_time(fifo, [*prefix, sys.executable, '-m',
                                          'macn_nav.nodes.policy_node', '--ros-args',
                                          '-p', f'control_mode:={mode}']))
    if checkpoint:
        argv += ['-p', f'checkpoint:={checkpoint}']
    node = NodeProcess(argv, domain, name=f'policy_node ({mode})')
    node.wait_for_line('policy ready', timeout=60.0)
    return node


def collect_stages(probe):
    """Subscribe to the node's ``/diagnostics``; the returned lists fill with each stage's p50."""
    from diagnostic_msgs.msg import DiagnosticArray
    from macn_nav.nodes.policy_loop import STAGES
    stages = {stage: [] for stage in STAGES}

    def on_diagnostics(array):
        for status in array.status:
            values = {pair.key: pair.value for pair in status.values}
            if values.get('command_rate_hz', '0') != '0':
                for stage, samples in stages.items():
                    samples.append(float(values[f'{stage}_ms_p50']))

    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    return stages


def stage_medians(stages):
    """Median over the seconds of each stage's p50 (ms), the first second left out."""
    return {stage: round(float(np.median(samples[1:] or samples)), 3) if samples else None
            for stage, samples in stages.items()}


def measure_latency(probe, spec, count, rate, rng, episodes, first_ns=10 ** 18):
    from macn_nav.events import Decision, DECISION_TOPIC
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import String
    arrivals = {}

    def on_decision(message):
        decision = Decision.from_json(message.data)
        arrivals[decision.scan_stamp] = time.perf_counter()

    probe.node.create_subscription(String, DECISION_TOPIC, on_decision, 100)
    stages = collect_stages(probe)
    publisher = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=20.0)
    sent = {}
    index = 0
    while len(sent) < count:
        stamp_ns = first_ns + index * 10 ** 6
        scan = scan_message(spec, stamp_ns, rng)
        timed = episodes.timed()
        sent_at = time.perf_counter()
        publisher.publish(scan)
        if index >= 20 and timed:  # the first scans warm up discovery and the step
            sent[divmod(stamp_ns, 10 ** 9)] = sent_at
        index += 1
        probe.spin_for(1.0 / rate)
    probe.spin_for(1.5)  # the last second's diagnostics too
    latencies = [arrivals[stamp] - sent_at for stamp, sent_at in sent.items()
                 if stamp in arrivals]
    return np.array(latencies) * 1e3, len(sent) - len(latencies), stage_medians(stages)


def measure_jitter(probe, spec, periods, rng, episodes):
    from geometry_msgs.msg import Twist
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import LaserScan
    arrivals = []  # (perf_counter, stopped)

    def on_command(message):
        stopped = message.linear.x == 0.0 and message.angular.z == 0.0
        arrivals.append((time.perf_counter(), stopped))

    probe.node.create_subscription(Twist, 'cmd_vel', on_command, 10)
    stages = collect_stages(probe)
    publisher = probe.node.create_publisher(LaserScan, 'scan', qos_profile_sensor_data)
    deadline = time.perf_counter() + 1.0 + periods * 0.1
    next_scan = last_scan = looped = time.perf_counter()
    sent = []  # perf_counter of each scan published
    stalls = []  # (start, end) of the probe's own pauses: it timestamps arrivals late there
    # Scans stop within an episode, so that it is the watchdog that stops the robot.
    while time.perf_counter() < deadline or not episodes.driving(time.perf_counter()):
        if time.perf_counter() >= next_scan:
            episodes.timed()
            publisher.publish(scan_message(spec, time.time_ns(), rng))
            last_scan = time.perf_counter()
            sent.append(last_scan)
            next_scan += 0.1
        probe.executor.spin_once(timeout_sec=0.002)
        now = time.perf_counter()
        if now - looped > PROBE_STALL:
            stalls.append((looped, now))
        looped = now
    driving = len(arrivals)
    # The scans stop here: the watchdog should stop the robot within its timeout.
    if not probe.spin_until(lambda: any(stopped for _, stopped in arrivals[driving:]),
                            timeout=10.0):
        raise RuntimeError('the watchdog did not stop the robot within 10 s of the last scan')
    stop = next(at for at, stopped in arrivals[driving:] if stopped)
    times = np.array([at for at, _ in arrivals[10:driving]])
    moving = np.array([not stopped for _, stopped in arrivals[10:driving]])
    jitter = np.abs(np.diff(times) * 1e3 - 100.0)
    # A period the probe slept through (or the one after, whose message it took at once)
    # measures the probe, not the node.
    probe_stalled = np.zeros(jitter.size, bool)
    for start, end in stalls:
        probe_stalled |= (times[1:] >= start) & (times[:-1] <= end + 0.1)
    # Scans and ticks both come at 10 Hz: their phase is set by when each timer started and
    # drifts slowly, and a tick that falls while the policy handles a scan waits for it.
    sent = np.array(sent)
    after_scan = (times - sent[np.maximum(np.searchsorted(sent, times) - 1, 0)]) * 1e3
    return (jitter, moving[1:] & moving[:-1], probe_stalled, stalls, stage_medians(stages),
            stop - last_scan, after_scan)


def drive_scans(probe, publisher, spec, rng, seconds):
    """Publish a scan every 100 ms on ``publisher`` and spin ``probe``, for ``seconds``."""
    end = next_scan = time.perf_counter()
    end += seconds
    while time.perf_counter() < end:
        if time.perf_counter() >= next_scan:
            publisher.publish(scan_message(spec, time.time_ns(), rng))
            next_scan += 0.1
        probe.executor.spin_once(timeout_sec=0.002)


def memory_outcome(policy) -> str:
    """Read what a real-time ``policy``'s memory lock came to in its log (lock_memory)."""
    return policy.wait_for_line(r'memory (locked|not locked \([^)]*\))', timeout=30.0).group(0)


def major_faults(pid) -> int:
    """Process ``pid``'s major page faults so far (``majflt``, proc(5))."""
    with open(f'/proc/{pid}/stat') as stat:
        return int(stat.read().rsplit(')', 1)[1].split()[9])


def start_learning(domain, checkpoint, episodes, steps, directory, rng, core=None, idle=False,
                   scans=True):
    """
    Start a ``learner_node`` with ``episodes`` queued; returns it once it is learning.

    With none queued it only listens (its subscriptions, no update); returned once ready.
    """
    from macn_nav.finetune.config import episode_rewards, LearnerConfig
    from macn_nav.finetune.episodes import EpisodeData
    from macn_nav.finetune.store import LearnerStore
    from macn_nav.finetune.tuner import FineTuner
    from macn_nav.weights import default_checkpoint
    checkpoint = checkpoint or str(default_checkpoint('circuit'))
    tuner = FineTuner(LearnerStore(directory), LearnerConfig(), checkpoint)
    for index in range(episodes):
        outcome = ('goal', 'collision')[index % 2]
        tuner.enqueue(EpisodeData(
            tuner.version, outcome, rng.random((steps, 100), dtype=np.float32), None,
            rng.integers(0, tuner.policy.action_count, steps), np.zeros((steps, 2), np.int64),
            episode_rewards(steps, outcome, LearnerConfig()), None))
    learner = NodeProcess(on_core(core, (['chrt', '--idle', '0'] if idle else []) + [
        sys.executable, '-m', 'macn_nav.nodes.learner_node', '--ros-args',
        '-p', f'checkpoint:={checkpoint}', '-p', f'output_dir:={directory}']
        + ([] if scans else ['-r', 'scan:=control_latency_unused_scan'])),
        domain, name='learner_node')
    learner.wait_for_line('learning from an episode' if episodes else 'learner ready',
                          timeout=120.0)
    return learner


def learned_seconds(directory):
    """Learning wall times (s) of the episodes in the learner's ``episodes.jsonl``."""
    from macn_nav.finetune.store import LearnerStore
    return np.array([line['learn_seconds'] for line in LearnerStore(directory).read_log()])


def percentiles(values):
    return {'p50': round(float(np.percentile(values, 50)), 3),
            'p99': round(float(np.percentile(values, 99)), 3),
            'max': round(float(values.max()), 3)}


def measure(probe, spec, args, rng, mode, phase, results):
    """Measure ``mode`` (latency or jitter) into ``results`` under keys ending in ``phase``."""
    during = {'': '', '_learning': ' while learning', '_hog': ' beside a CPU hog'}[phase]
    gc.freeze()  # the probe's own full collections would pause it, as the nodes' (runner.py)
    episodes = EpisodeCycle(probe, args.episode_seconds, args.episode_gap)
    if mode == 'scan':
        # Later stamps while learning: the policy decides on each scan once.
        latency, lost, stages = measure_latency(probe, spec, args.scans, args.scan_rate, rng,
                                                episodes, 2 * 10 ** 18 if phase else 10 ** 18)
        results[f'latency_ms{phase}'] = percentiles(latency)
        results[f'scans{phase}'], results[f'lost{phase}'] = len(latency), lost
        results[f'episodes_scan{phase}'] = episodes.episodes
        # What the node's callback spends of the median latency; the rest is DDS both ways,
        # (de)serialisation and the executor's dispatch.
        outside = results[f'latency_ms{phase}']['p50'] - sum(
            value for value in stages.values() if value is not None)
        results[f'stages_ms_p50{phase}'] = dict(stages, outside_the_callback=round(outside, 3))
        print(f'scan -> decision latency{during} over {len(latency)} scans at '
              f'{args.scan_rate:g} Hz: {results[f"latency_ms{phase}"]} ms; lost {lost}; '
              f'p50 by stage {results[f"stages_ms_p50{phase}"]} ms')
    else:
        jitter, driving, probe_stalled, stalls, stages, watchdog, after_scan = measure_jitter(
            probe, spec, args.periods, rng, episodes)
        results[f'period_jitter_ms{phase}'] = percentiles(jitter)
        # How long after the newest scan's publication each command arrived (the phase).
        results[f'command_after_scan_ms{phase}'] = {
            name: round(float(np.percentile(after_scan, q)), 3)
            for name, q in (('p1', 1), ('p50', 50), ('p99', 99))}
        if args.episode_seconds > 0:  # the periods between two driving commands only
            results[f'period_jitter_ms_driving{phase}'] = percentiles(jitter[driving])
        results[f'probe_stalls{phase}'] = {
            'count': len(stalls), 'max_ms': round(max(
                (end - start for start, end in stalls), default=0.0) * 1e3, 1),
            'periods': int(probe_stalled.sum())}
        if probe_stalled.any():
            results[f'period_jitter_ms_probe_awake{phase}'] = percentiles(jitter[~probe_stalled])
        results[f'watchdog_stop_s{phase}'] = round(watchdog, 3)
        results[f'episodes_timer{phase}'] = episodes.episodes
        inference = stages['inference']
        share = inference / 100.0 if inference is not None else float('nan')
        results[f'inference_ms_p50{phase}'] = inference
        results[f'inference_share_of_period{phase}'] = round(share, 4)
        print(f'cmd_vel period jitter{during} over {jitter.size} periods: '
              f'{results[f"period_jitter_ms{phase}"]} ms; inference p50 '
              f'{results[f"inference_ms_p50{phase}"]} ms = {share:.2%} of the 100 ms period; '
              f'stopped {watchdog:.3f} s after the last scan; the probe itself paused '
              f'{results[f"probe_stalls{phase}"]}')


def run_modes(domain, args, spec, rng, work, results):
    """Latency (``scan`` mode), then jitter and the watchdog (``timer`` mode), each phase."""
    phases = (('', '_learning') if args.learner_episodes else
              ('', '_hog') if args.neighbour_hog else ('',))
    for mode in ('scan', 'timer'):
        policy = start_policy(domain, args.checkpoint, mode, args.policy_core, args.policy_fifo)
        results[f'policy_cpus_{mode}'] = sorted(os.sched_getaffinity(policy.process.pid))
        policy_class = os.sched_getscheduler(policy.process.pid)
        results[f'policy_sched_{mode}'] = SCHEDULERS.get(policy_class, policy_class)
        if args.policy_fifo:  # it locks its memory (placement.lock_memory) or says why not
            results[f'policy_memory_{mode}'] = memory_outcome(policy)
        probe = RosNode(domain, name=f'latency_probe_{mode}')
        learner = None
        try:
            for phase in phases:
                if phase == '_learning':
                    learner = start_learning(domain, args.checkpoint,
                                             0 if args.learner_listening else
                                             args.learner_episodes, args.learner_steps,
                                             work / mode, rng, args.learner_core,
                                             args.learner_idle, not args.learner_without_scans)
                    results['learner_cpus'] = sorted(
                        os.sched_getaffinity(learner.process.pid))
                loaded = policy.log().count(') accepted')
                faults = major_faults(policy.process.pid)
                with cpu_hog(args.learner_core if phase == '_hog' else None):
                    measure(probe, spec, args, rng, mode, phase, results)
                # Page faults that read the disk (reclaimed pages), each a stall of the loop.
                results[f'policy_major_faults_{mode}{phase}'] = (
                    major_faults(policy.process.pid) - faults)
                # Weights updates loaded (and verified) in this phase.
                loaded = policy.log().count(') accepted') - loaded
                results[f'weights_loaded_{mode}{phase}'] = loaded
                if learner is not None and not args.learner_listening:
                    done = learned_seconds(work / mode)
                    results[f'learner_busy_{mode}'] = bool(done.size < args.learner_episodes)
        finally:
            if learner is not None:
                learner.stop()
            probe.close()
            policy.stop()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--checkpoint', default='')
    parser.add_argument('--scans', type=int, default=1000)
    parser.add_argument('--scan-rate', type=float, default=50.0)
    parser.add_argument('--periods', type=int, default=300)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--learner-episodes', type=int, default=0,
                        help='measure again while learner_node learns this many episodes')
    parser.add_argument('--learner-steps', type=int, default=250, help='steps per episode')
    parser.add_argument('--episode-seconds', type=float, default=0.0,
                        help='drive in episodes this long, each followed by --episode-gap s '
                        'stopped (0: no episode events)')
    parser.add_argument('--episode-gap', type=float, default=0.5,
                        help='seconds stopped between episodes')
    cores = sorted(os.sched_getaffinity(0))
    parser.add_argument('--starve-core', type=int, choices=cores,
                        help='pin the policy node to this core beside a CPU hog on it')
    parser.add_argument('--policy-core', type=int, choices=cores, help='pin the policy node')
    parser.add_argument('--learner-core', type=int, choices=cores, help='pin learner_node')
    parser.add_argument('--probe-core', type=int, choices=cores,
                        help="pin this process, the probe that stands for the robot's lidar "
                        'and motor drivers (its DDS threads too)')
    parser.add_argument('--policy-fifo', type=int, choices=range(1, 100), metavar='PRIO',
                        default=0,
                        help="run the policy node in Linux's SCHED_FIFO class at PRIO "
                        '(chrt --fifo; needs CAP_SYS_NICE)')
    parser.add_argument('--learner-idle', action='store_true',
                        help="run learner_node in Linux's SCHED_IDLE class (chrt --idle 0)")
    parser.add_argument('--learner-listening', action='store_true',
                        help='start learner_node with nothing queued: it subscribes and '
                        'receives everything, and never updates')
    parser.add_argument('--neighbour-hog', action='store_true',
                        help='measure again beside a yes pinned to --learner-core instead of '
                        'a learner (keys *_hog): what any busy neighbour core costs')
    parser.add_argument('--learner-without-scans', action='store_true',
                        help="remap learner_node's scan to an unused topic (it learns from its "
                        'queued episodes all the same)')
    args = parser.parse_args()
    if args.starve_core is not None:
        if args.policy_core not in (None, args.starve_core):
            parser.error('--starve-core pins the policy node: --policy-core must be the same')
        args.policy_core = args.starve_core
    if args.learner_episodes and not args.learner_listening and args.episode_seconds <= 0:
        parser.error('--learner-episodes needs --episode-seconds: the policy loads an update '
                     'only while the robot stands still between episodes')
    if args.neighbour_hog and (args.learner_episodes or args.learner_core is None):
        parser.error('--neighbour-hog needs --learner-core and no --learner-episodes')
    if args.probe_core is not None:  # before the ROS threads exist, so that they inherit it
        os.sched_setaffinity(0, {args.probe_core})
    from macn_nav.scan import ScanSpec
    spec, rng = ScanSpec(), np.random.default_rng(args.seed)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    lease = DomainLease()
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    results = {'benchmark': 'control_latency', 'seed': args.seed,
               'episode_seconds': args.episode_seconds, 'episode_gap': args.episode_gap,
               'probe_cpus': sorted(os.sched_getaffinity(0)),
               'learner_listening': args.learner_listening}
    work = Path(tempfile.mkdtemp(prefix='control_latency_'))
    if args.starve_core is not None:
        results['starved_core'] = args.starve_core
    with cpu_hog(args.starve_core):
        run_modes(lease.domain_id, args, spec, rng, work, results)
    seconds = np.concatenate([learned_seconds(work / mode) for mode in ('scan', 'timer')])
    if seconds.size:
        results['learn_seconds_per_episode'] = percentiles(seconds)
        results['learner_steps_per_episode'] = args.learner_steps
    print(json.dumps(results))


if __name__ == '__main__':
    main()
