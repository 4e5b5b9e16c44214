"""
macn_eval: score a checkpoint in the pybullet simulator.

Plays ``--episodes`` episodes on ``--world`` with ``--num-envs`` robots at once, sampling
actions from ``pi`` (or, with ``--greedy``, taking the most likely one) and reports the success,
collision and timeout rates, the mean reward and the mean steps to the goal. The same
checkpoint, world, seed and flags give the same numbers: env ``i`` is seeded with ``seed + i``,
the action sampling with ``seed``, and episodes are assigned to envs in a fixed order. With
``--json`` stdout is one JSON object on one line. A map world (``--world map:<yaml>``) takes its
task from ``--start`` and ``--goal`` or from its YAML, and an impossible task is refused.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import List, Optional

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import CheckpointError, load_checkpoint
from macn_nav.cli import add_world_arguments, world_options
from macn_nav.model.config import ModelError
from macn_nav.scan import ScanSpec
import numpy as np
from sim_bridge.env import VectorScarabEnv
from sim_bridge.geometry import SimError
import torch


class EvalError(ValueError):
    """A checkpoint that does not fit the world, or a bad evaluation request."""


def check_compatible(metadata, action_set: ActionSet, scan_spec: ScanSpec, path) -> None:
    """Refuse a checkpoint trained for other actions or another scan than the simulator's."""
    if metadata.action_set != action_set:
        raise EvalError(f'checkpoint {path} was trained with actions {metadata.action_set}, '
                        f'the simulated robot uses {action_set}')
    if metadata.scan_spec != scan_spec:
        raise EvalError(f'checkpoint {path} was trained on scans {metadata.scan_spec}, '
                        f'the simulated lidar gives {scan_spec}')


def evaluate(policy, world: str, episodes: int, seed: int = 0, greedy: bool = False,
             num_envs: int = 8, random_start: bool = False, randomization: str = 'nominal',
             action_set: ActionSet = ActionSet(), scan_spec: ScanSpec = ScanSpec(),
             keep_trajectories: int = 0, map_options: Optional[dict] = None) -> dict:
    """
    Play ``episodes`` episodes and summarise them (the keys of ``macn_eval --json``).

    Env ``i`` plays episodes ``i, i + B, i + 2B, ...`` (``B = min(num_envs, episodes)``) so the
    assignment, and thus the result, does not depend on how fast episodes end.
    ``keep_trajectories``: also return the poses of the first that many episodes;
    ``map_options``: a map world's ``start`` and ``goal`` (:func:`sim_bridge.worlds.map_world`).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise EvalError(f'episodes must be a positive integer, got {episodes!r}')
    envs = min(num_envs, episodes)
    quota = [len(range(index, episodes, envs)) for index in range(envs)]
    env = VectorScarabEnv(world, envs, action_set, scan_spec, randomization=randomization,
                          random_start=random_start, world_options=map_options)
    generator = torch.Generator().manual_seed(seed)
    policy.eval()
    try:
        observations, infos = env.reset(seed=seed)
        state = policy.initial_state(envs)
        starts = np.ones(envs, dtype=bool)
        played = np.zeros(envs, dtype=np.int64)
        returns = np.zeros(envs)
        paths = [[info['pose'][:2].tolist()] for info in infos]
        results = []
        while (played < quota).any():
            decision = policy.act(observations, state, starts, greedy=greedy,
                                  generator=generator)
            observations, rewards, terminated, truncated, infos = env.step(decision.actions)
            returns += rewards
            starts = terminated | truncated
            for index, info in enumerate(infos):
                paths[index].append(info['pose'][:2].tolist())
                if not starts[index]:
                    continue
                if played[index] < quota[index]:
                    results.append({'episode': index + envs * int(played[index]),
                                    'outcome': info['outcome'], 'reward': float(returns[index]),
                                    'steps': info['steps'], 'blocker': info['blocker'],
                                    'path': paths[index]})
                played[index] += 1
                returns[index] = 0.0
                paths[index] = [info['reset_info']['pose'][:2].tolist()]
            state = decision.state
    finally:
        env.close()
    results.sort(key=lambda result: result['episode'])
    return summarise(results, world, greedy, seed, keep_trajectories)


def summarise(results, world, greedy, seed, keep_trajectories=0) -> dict:
    """Rates and means over the per-episode ``results``."""
    outcomes = [result['outcome'] for result in results]
    goal_steps = [result['steps'] for result in results if result['outcome'] == 'goal']
    summary = {
        'world': world, 'episodes': len(results), 'seed': seed, 'greedy': greedy,
        'success_rate': outcomes.count('goal') / len(results),
        'collision_rate': outcomes.count('collision') / len(results),
        'timeout_rate': outcomes.count('timeout') / len(results),
        'mean_reward': float(np.mean([result['reward'] for result in results])),
        'mean_steps_to_goal': float(np.mean(goal_steps)) if goal_steps else None,
    }
    blocked = [result['outcome'] == 'goal' for result in results if result['blocker']]
    if blocked:
        open_route = [result['outcome'] == 'goal' for result in results
                      if not result['blocker']]
        summary['success_rate_blocked'] = float(np.mean(blocked))
        summary['success_rate_open'] = float(np.mean(open_route)) if open_route else None
    if keep_trajectories:
        summary['trajectories'] = [(result['outcome'], result['path'])
                                   for result in results[:keep_trajectories]]
    return summary


def save_trajectories(path, world: str, trajectories, map_options: Optional[dict] = None) -> None:
    """Draw the kept episodes' paths over the world (green goal, red collision, grey timeout)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    from sim_bridge.worlds import get_world

    spec = get_world(world, **(map_options or {}))
    figure, axis = pyplot.subplots(figsize=(6, 6))
    for box in spec.walls + spec.blocker:
        corners = np.array(box.corners())
        axis.fill(corners[:, 0], corners[:, 1], color='0.35')
    colours = {'goal': 'tab:green', 'collision': 'tab:red', 'timeout': '0.5'}
    for outcome, points in trajectories:
        points = np.array(points)
        axis.plot(points[:, 0], points[:, 1], color=colours[outcome], linewidth=0.8)
    axis.add_patch(pyplot.Circle((spec.goal.x, spec.goal.y), spec.goal.radius, fill=False,
                                 color='tab:green', linewidth=2))
    axis.set_aspect('equal')
    axis.set_title(f'{world}: {len(trajectories)} episodes')
    figure.savefig(path, dpi=80)
    pyplot.close(figure)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of ``macn_eval``."""
    parser = argparse.ArgumentParser(prog='macn_eval', description=__doc__.split('\n')[1])
    parser.add_argument('--checkpoint', type=Path, required=True, help='a .safetensors file')
    add_world_arguments(parser)
    parser.add_argument('--episodes', type=int, default=500)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--greedy', action='store_true',
                        help='take the most likely action instead of sampling')
    parser.add_argument('--num-envs', type=int, default=8, help='robots simulated at once')
    parser.add_argument('--random-start', action='store_true',
                        help="draw starts from the world's start region (default: fixed start)")
    parser.add_argument('--randomization', default='nominal',
                        help='simulator randomisation preset (nominal, reality_gap, ...)')
    parser.add_argument('--trajectories', type=Path,
                        help="PNG of the first 50 episodes' paths")
    parser.add_argument('--threads', type=int, default=1, help='torch CPU threads')
    parser.add_argument('--json', action='store_true',
                        help='print the summary as one JSON object, the only line on stdout')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``macn_eval`` console script."""
    args = build_parser().parse_args(argv)
    action_set, scan_spec = ActionSet(), ScanSpec()
    try:
        if args.num_envs < 1 or args.threads < 1:
            raise EvalError('--num-envs and --threads must be >= 1')
        torch.set_num_threads(args.threads)
        policy, metadata = load_checkpoint(args.checkpoint)
        check_compatible(metadata, action_set, scan_spec, args.checkpoint)
        summary = evaluate(policy, args.world, args.episodes, args.seed, args.greedy,
                           args.num_envs, args.random_start, args.randomization, action_set,
                           scan_spec, keep_trajectories=50 if args.trajectories else 0,
                           map_options=world_options(args))
    except (CheckpointError, EvalError, ModelError, SimError) as error:
        print(f'macn_eval: {error}', file=sys.stderr)
        return 2
    trajectories = summary.pop('trajectories', None)
    if trajectories is not None:
        save_trajectories(args.trajectories, args.world, trajectories, world_options(args))
    summary = {'checkpoint': str(args.checkpoint), 'variant': policy.variant.value,
               'trained_by': metadata.provenance.get('command'), **summary}
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f'{key}: {value}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
