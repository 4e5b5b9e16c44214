"""
The standard peers on the same env as ``macn_train``: SB3 A2C / PPO, sb3-contrib RecurrentPPO.

Each peer trains on ``--num-envs`` :class:`~sim_bridge.env.ScarabNavEnv` robots (nominal
simulator) for ``--steps`` environment steps per seed, on the env settings of the world's
``macn_train`` preset unless a flag says otherwise: its start distribution (random starts from
the start region, ``--route-start-fraction`` of them on the route,
``--reverse-start-fraction`` turned round and ``--free-start-fraction`` anywhere free, or
``--fixed-start``; a map world, ``--world map:<yaml> --start X Y YAW --goal X Y R``, starts
every episode at its start, as ``macn_train`` does), its ``--collision-reward``, ``--step-reward``
and its ``--reward-scale``; curriculum episodes are left out of the rolling success as in
``macn_train``. Then each is scored from the world's fixed start
(``--eval-episodes``, sampling and most-likely action). ``--with-macn`` trains our ``ma_ac_ar``
preset on the same step budget in the same run, so the throughputs compare on one machine
state; ``--macn-set KEY=VALUE`` overrides a key of that preset as ``macn_train --set`` does
(before the env flags are read from it, so an env key holds for every peer; ``--num-envs``
holds for every learner). Written to
``--out``: ``peers.md`` (episodes to a 90 % rolling success rate, final rolling success,
evaluation success rates, env steps/s), ``curves_<world>.png`` and one ``episodes.csv`` per
run; the last stdout line is one JSON object with every run. A comparison killed between
cells resumes when rerun with the same ``--out`` (finished cells are read back, not retrained).

Needs the optional peers dependencies: ``pip install -r requirements-peers.txt``.

Example: ``python bench/peers.py --world circuit --steps 400000 --seeds 0 --with-macn``.
"""

import argparse
import csv
from dataclasses import replace
import json
from pathlib import Path
import sys
import time

# bench/ sibling module (the bench scripts run as files, so bench/ is on the path)
from ablation import report, success_cells  # noqa: I100
from ablation import train_and_score  # noqa: I100
import gymnasium as gym
from macn_nav.atomic import write_atomically
from macn_nav.cli import add_world_arguments
from macn_nav.cli.train import with_overrides
from macn_nav.goal import GoalError
from macn_nav.tasks import world_label, world_options
from macn_nav.training.curves import plot_learning_curves
from macn_nav.training.evaluation import summarise
from macn_nav.training.settings import default_preset, load_preset, TrainError, TrainSettings
from macn_nav.training.starts import START_SHARES, StartCurriculum
from macn_nav.training.summary import episodes_to, evaluation_figures, mean_std
import numpy as np
from sim_bridge.env import ScarabNavEnv
from sim_bridge.geometry import SimError
from sim_bridge.worlds import get_world
import torch

PEERS = ('a2c', 'ppo', 'recurrent_ppo')
FIELDS = ('episode', 'env_steps', 'route_start', 'outcome', 'reward', 'length', 'rolling_success',
          'rolling_reward', 'blocker')


class EpisodeLog:
    """Outcomes of every finished training episode, across the vectorised envs."""

    def __init__(self, window: int = 100, all_route_starts: bool = False):
        self.rows, self.window, self.env_steps = [], window, 0
        self.counted, self.all_route_starts = [], all_route_starts

    def add(self, outcome: str, reward: float, length: int, route_start: bool = False,
            blocker: bool = False):
        """Log one episode; route starts count in the rolling figures only if all are."""
        if self.all_route_starts or not route_start:
            self.counted = (self.counted + [(outcome == 'goal', reward)])[-self.window:]
        self.rows.append({
            'episode': len(self.rows) + 1, 'env_steps': self.env_steps,
            'route_start': int(route_start), 'outcome': outcome, 'reward': reward,
            'length': length, 'blocker': int(blocker),
            'rolling_success': np.mean([goal for goal, _ in self.counted] or [0.0]),
            'rolling_reward': np.mean([total for _, total in self.counted] or [0.0])})

    def write(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open('w', newline='') as handle:
            writer = csv.DictWriter(handle, FIELDS)
            writer.writeheader()
            writer.writerows(self.rows)


class Logged(gym.Wrapper):
    """
    Scales the reward for learning; logs each episode's outcome and unscaled reward.

    Curriculum starts (route points, reversed and free starts) are drawn by ``starts`` as
    ``macn_train`` draws them (:class:`~macn_nav.training.starts.StartCurriculum`).
    """

    def __init__(self, env, log: EpisodeLog, reward_scale: float, starts: StartCurriculum,
                 seed: int = 0):
        super().__init__(env)
        self.log, self.reward_scale, self.total = log, reward_scale, 0.0
        self.starts = starts
        self.rng, self.route_start = np.random.default_rng(seed), False

    def reset(self, **kwargs):
        self.total = 0.0
        pose = self.starts.draw(self.rng)
        self.route_start = pose is not None
        if pose is not None:
            kwargs['options'] = {'start': pose}
        return self.env.reset(**kwargs)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(int(action))
        self.total += reward
        self.log.env_steps += 1
        if terminated or truncated:
            self.log.add(info['outcome'], self.total, info['steps'], self.route_start,
                         info['blocker'])
        return observation, reward * self.reward_scale, terminated, truncated, info


def build_peer(name, venv, seed):
    """Build the peer with its library defaults (A2C: the paper's gamma and horizon)."""
    if name == 'a2c':
        from stable_baselines3 import A2C
        return A2C('MlpPolicy', venv, n_steps=30, gamma=0.95, seed=seed, device='cpu')
    if name == 'ppo':
        from stable_baselines3 import PPO
        return PPO('MlpPolicy', venv, seed=seed, device='cpu')
    from sb3_contrib import RecurrentPPO
    return RecurrentPPO('MlpLstmPolicy', venv, seed=seed, device='cpu')


def score_peer(model, world, episodes, seed, deterministic, map_options=None) -> dict:
    """
    ``macn_eval``'s summary from the fixed start; a recurrent peer carries its state.

    On circuit2 the summary splits the success rate by the bookshelf (``success_rate_blocked``,
    ``success_rate_open``), as ``macn_eval``'s does; ``map_options``: a map world's ``start``
    and ``goal``.
    """
    env = ScarabNavEnv(world, world_options=map_options)
    results = []
    for episode in range(episodes):
        observation, _ = env.reset(seed=seed + episode)
        state, start, total = None, np.ones((1,), dtype=bool), 0.0
        while True:
            action, state = model.predict(observation, state=state, episode_start=start,
                                          deterministic=deterministic)
            start = np.zeros((1,), dtype=bool)
            observation, reward, terminated, truncated, info = env.step(int(action))
            total += reward
            if terminated or truncated:
                results.append({'episode': episode, 'outcome': info['outcome'],
                                'reward': total, 'steps': info['steps'],
                                'blocker': info['blocker']})
                break
    env.close()
    return summarise(results, world, deterministic, seed)


def eval_figures(model, world, episodes, seed, map_options=None) -> dict:
    """Return the cell's evaluation: ``eval_success_<mode>`` and, on circuit2, ``_<route>``."""
    figures = {}
    for mode, deterministic in (('sampled', False), ('greedy', True)):
        scored = score_peer(model, world, episodes, seed, deterministic, map_options)
        figures.update(evaluation_figures(mode, scored, 'eval_success'))
    return figures


def finished_cell(directory: Path, args):
    """
    Read back the figures of a cell that an earlier run of this comparison finished, or None.

    A comparison killed between cells restarts where it stopped: each finished cell leaves
    ``cell.json`` beside its ``episodes.csv``. One left by other settings is refused.
    """
    path = directory / 'cell.json'
    if not path.exists():
        return None
    cell = json.loads(path.read_text())
    # Cells written before reversed and free starts, or the step reward, existed had none / +1.
    # Cells written before map worlds were supported had no map options.
    # Cells written before --macn-set existed had no preset overrides.
    recorded = {**dict.fromkeys(START_SHARES, 0.0), 'step_reward': 1.0, 'map_options': {},
                'macn_set': [], **cell.get('settings', {})}
    if recorded != cell_settings(args):
        raise SystemExit(f'{path} was written with other settings ({cell.get("settings")}); '
                         'choose another --out')
    print(f'{directory}: finished earlier, read back', file=sys.stderr)
    return cell


def cell_settings(args) -> dict:
    """Return what a cell's result depends on besides peer and seed (compared on resume)."""
    return {'steps': args.steps, 'num_envs': args.num_envs, 'fixed_start': args.fixed_start,
            **{name: getattr(args, name) for name in START_SHARES},
            'collision_reward': args.collision_reward, 'step_reward': args.step_reward,
            'reward_scale': args.reward_scale, 'eval_episodes': args.eval_episodes,
            'map_options': args.map_options, 'macn_set': args.macn_set}


def keep_cell(directory: Path, cell: dict, args) -> dict:
    """Write ``cell.json`` (atomically) so that a restarted comparison skips this cell."""
    cell = {**cell, 'settings': cell_settings(args)}
    write_atomically(directory / 'cell.json', json.dumps(cell))
    return cell


def run_peer(name, world, seed, args) -> dict:
    """Train and score one peer for one seed (or read back the figures of a finished one)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    directory = args.out / world_label(world) / name / f'seed_{seed}'
    done = finished_cell(directory, args)
    if done is not None:
        return done

    starts = StartCurriculum.from_settings(get_world(world, **args.map_options), args)
    log = EpisodeLog(all_route_starts=starts.every_episode)

    def make_env(index):
        return lambda: Logged(
            ScarabNavEnv(world, random_start=not args.fixed_start,
                         collision_reward=args.collision_reward,
                         step_reward=args.step_reward, world_options=args.map_options),
            log, args.reward_scale, starts, seed + 1000 * index)
    venv = DummyVecEnv([make_env(index) for index in range(args.num_envs)])
    venv.seed(seed)
    model = build_peer(name, venv, seed)
    started = time.monotonic()
    model.learn(total_timesteps=args.steps)
    wall = time.monotonic() - started
    log.write(directory / 'episodes.csv')
    cell = {'peer': name, 'world': world, 'seed': seed, 'env_steps': log.env_steps,
            'episodes': len(log.rows), 'steps_per_s': log.env_steps / wall,
            'episodes_to_90': episodes_to(log.rows),
            'final_rolling_success': float(log.rows[-1]['rolling_success']) if log.rows else 0.0,
            **eval_figures(model, world, args.eval_episodes, seed, args.map_options),
            'csv': str(directory / 'episodes.csv')}
    venv.close()
    return keep_cell(directory, cell, args)


def run_macn(world, seed, args) -> dict:
    """Our ``ma_ac_ar`` preset on the same step budget, scored with ``macn_eval``."""
    directory = args.out / world_label(world) / 'macn_ma_ac_ar' / f'seed_{seed}'
    done = finished_cell(directory, args)
    if done is not None:
        return done
    run, rows, wall, sampled, greedy = train_and_score(
        world, {**args.preset.to_dict(), 'seed': seed, 'steps': args.steps, 'episodes': None,
                'num_envs': args.num_envs, **env_settings(args)},
        directory, f'bench/peers.py {world} macn {seed}', args.eval_episodes, seed,
        args.map_options)
    return keep_cell(directory, {
        'peer': 'macn_ma_ac_ar', 'world': world, 'seed': seed,
        'env_steps': run.progress.env_steps, 'episodes': run.progress.episodes,
        'steps_per_s': run.progress.env_steps / wall, 'episodes_to_90': episodes_to(rows),
        'final_rolling_success': float(rows[-1]['rolling_success']),
        **evaluation_figures('sampled', sampled, 'eval_success'),
        **evaluation_figures('greedy', greedy, 'eval_success'),
        'csv': str(directory / 'episodes.csv')},
        args)


def table(cells, args) -> str:
    """Markdown comparison, one row per peer (mean ± std across seeds)."""
    blocked = any('eval_success_sampled_blocked' in cell for cell in cells)
    starts = 'fixed start' if args.fixed_start else (
        f'random starts, {args.route_start_fraction:g} of them on the route and '
        f'{args.reverse_start_fraction:g} reversed, {args.free_start_fraction:g} free')
    lines = [f'{args.world}: {args.steps} env steps per run, {args.num_envs} envs, seeds '
             f'{args.seeds}, rewards x {args.reward_scale}, collision reward '
             f'{args.collision_reward:g}, step reward {args.step_reward:g}, {starts}; '
             f'evaluation: {args.eval_episodes} episodes from the fixed start.', '',
             '| peer | final rolling success | eval success sampled | eval success greedy | '
             'episodes to 90 % (runs reaching it) | episodes in budget | env steps/s |'
             + (' eval blocked sampled | eval blocked greedy |' if blocked else ''),
             '|---|---|---|---|---|---|---|' + ('---|---|' if blocked else '')]
    for name in dict.fromkeys(cell['peer'] for cell in cells):
        group = [cell for cell in cells if cell['peer'] == name]
        row = [name, *success_cells(group), mean_std([cell['episodes'] for cell in group], 0),
               mean_std([cell['steps_per_s'] for cell in group], 0)]
        if blocked:  # circuit2: with the bookshelf blocking the short route
            row += [mean_std([cell.get(f'eval_success_{mode}_blocked') for cell in group], 2)
                    for mode in ('sampled', 'greedy')]
        lines.append('| ' + ' | '.join(row) + ' |')
    return '\n'.join(lines) + '\n'


def env_settings(args) -> dict:
    """Return the env settings of this comparison as :class:`TrainSettings` keys."""
    return {**{name: getattr(args, name) for name in START_SHARES},
            'collision_reward': args.collision_reward, 'step_reward': args.step_reward,
            'random_start': not args.fixed_start,
            'a2c': {**args.preset.a2c.to_dict(), 'reward_scale': args.reward_scale}}


def resolve_env_settings(args) -> None:
    """Fill the env flags that were not given from the world's preset (and ``--macn-set``)."""
    preset = default_preset(args.world)
    base = load_preset(preset) if preset is not None else TrainSettings()
    # The world is the flag's: the map preset names none, so its settings say circuit.
    args.preset = replace(with_overrides(base, args.macn_set), world=args.world)
    for name in START_SHARES:
        if getattr(args, name) is None:
            setattr(args, name, getattr(args.preset, name))
    if args.collision_reward is None:
        args.collision_reward = args.preset.collision_reward
    if args.step_reward is None:
        args.step_reward = args.preset.step_reward
    if args.reward_scale is None:
        args.reward_scale = args.preset.a2c.reward_scale
    args.fixed_start = args.fixed_start or not args.preset.random_start


def main(argv=None) -> int:
    """Train every peer for every seed, write the table and curves, print the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    add_world_arguments(parser)
    parser.add_argument('--peers', nargs='+', default=list(PEERS), choices=PEERS)
    parser.add_argument('--with-macn', action='store_true',
                        help='also train our ma_ac_ar preset on the same budget')
    parser.add_argument('--macn-set', action='append', default=[], metavar='KEY=VALUE',
                        help="override one key of our preset, as macn_train's --set (an env "
                        'key then holds for every peer)')
    parser.add_argument('--seeds', nargs='+', type=int, default=[0])
    parser.add_argument('--steps', type=int, default=400_000, help='env steps per run')
    parser.add_argument('--num-envs', type=int, default=16)
    parser.add_argument('--reward-scale', type=float,
                        help="factor on the rewards the learner sees (default: the preset's)")
    parser.add_argument('--route-start-fraction', type=float,
                        help='share of training episodes started on the route (default: '
                        "the preset's)")
    parser.add_argument('--reverse-start-fraction', type=float,
                        help='share of training episodes started in the start region turned '
                        "round (default: the preset's)")
    parser.add_argument('--free-start-fraction', type=float,
                        help='share of training episodes started anywhere on the free floor '
                        "(default: the preset's)")
    parser.add_argument('--fixed-start', action='store_true',
                        help="train from the world's fixed start instead of its start region")
    parser.add_argument('--collision-reward', type=float,
                        help="reward of a collision step (default: the preset's)")
    parser.add_argument('--step-reward', type=float,
                        help="reward of every step alive (default: the preset's)")
    parser.add_argument('--eval-episodes', type=int, default=50)
    parser.add_argument('--out', type=Path, default=Path('runs/peers'))
    args = parser.parse_args(argv)
    args.map_options = world_options(args)
    try:
        get_world(args.world, **args.map_options)
    except (SimError, GoalError) as error:
        parser.error(str(error))
    try:
        resolve_env_settings(args)
    except TrainError as error:
        parser.error(str(error))
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError:
        print('bench/peers.py needs the peers dependencies: '
              'pip install -r requirements-peers.txt', file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    cells = []
    for seed in args.seeds:
        if args.with_macn:
            cells.append(run_macn(args.world, seed, args))
            print(json.dumps(cells[-1]), file=sys.stderr)
        for name in args.peers:
            cells.append(run_peer(name, args.world, seed, args))
            print(json.dumps(cells[-1]), file=sys.stderr)
    names = list(dict.fromkeys(cell['peer'] for cell in cells))
    plot_learning_curves([[cell['csv'] for cell in cells if cell['peer'] == name]
                          for name in names], args.out / f'curves_{world_label(args.world)}.png',
                         f'{args.world}: {args.steps} env steps, seeds {args.seeds}',
                         labels=names)
    markdown = table(cells, args)
    return report(args.out / 'peers.md', markdown,
                  {'world': args.world, 'steps': args.steps, 'cells': cells})


if __name__ == '__main__':
    sys.exit(main())
