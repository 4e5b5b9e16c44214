"""
Scoring a checkpoint in the pybullet simulator (``macn_eval``, the benchmarks).

:func:`evaluate` plays a number of episodes with ``num_envs`` robots at once, sampling actions
from ``pi`` (or, greedy, taking the most likely one), and :func:`summarise` gives the success,
collision and timeout rates, the mean reward and the mean steps to the goal. The same policy,
world, seed and options give the same numbers: env ``i`` is seeded with ``seed + i``, the action
sampling with ``seed``, and episodes are assigned to envs in a fixed order.
"""

from typing import Optional

from macn_nav.actions import ActionSet
from macn_nav.scan import ScanSpec
import numpy as np
from sim_bridge.env import VectorScarabEnv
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


OUTCOME_COLOURS = {'goal': 'tab:green', 'collision': 'tab:red', 'timeout': '0.5'}
"""How plots of episodes colour each outcome."""


def world_figure(world: str, map_options: Optional[dict] = None):
    """Return ``(pyplot, figure, axis)`` with the world drawn: walls, bookshelf, goal circle."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    from sim_bridge.worlds import get_world

    spec = get_world(world, **(map_options or {}))
    figure, axis = pyplot.subplots(figsize=(6, 6))
    for box in spec.walls + spec.blocker:
        corners = np.array(box.corners())
        axis.fill(corners[:, 0], corners[:, 1], color='0.35')
    axis.add_patch(pyplot.Circle((spec.goal.x, spec.goal.y), spec.goal.radius, fill=False,
                                 color='tab:green', linewidth=2))
    axis.set_aspect('equal')
    return pyplot, figure, axis


def save_trajectories(path, world: str, trajectories, map_options: Optional[dict] = None) -> None:
    """Draw the kept episodes' paths over the world (green goal, red collision, grey timeout)."""
    pyplot, figure, axis = world_figure(world, map_options)
    for outcome, points in trajectories:
        points = np.array(points)
        axis.plot(points[:, 0], points[:, 1], color=OUTCOME_COLOURS[outcome], linewidth=0.8)
    axis.set_title(f'{world}: {len(trajectories)} episodes')
    figure.savefig(path, dpi=80)
    pyplot.close(figure)
