"""
Ablation of the paper's Table I: the 4 variants x the worlds x several seeds, one budget.

Each (world, variant, seed) is trained with ``macn_train``'s presets
(``params/train_<world>.yaml``) for ``--episodes`` episodes, then its final weights are scored
with ``macn_eval``'s evaluation (``--eval-episodes`` from the fixed start, sampled and greedy).
Written to ``--out``: ``ablation.md`` (Table I layout: mean training reward over the last
``--tail`` episodes, beside the paper's; plus the final rolling success rate, the evaluation
success rates and the episodes to a 90 % rolling success rate), ``curves_<world>.png``
(mean +- std across seeds per variant) and the runs themselves. The last stdout line is one
JSON object with every cell.

Example: ``python bench/ablation.py --worlds circuit --episodes 600 --seeds 0 1 --out runs/ab``.
"""

import argparse
import csv
import json
from pathlib import Path
import sys
import time
from typing import Optional

from macn_nav.checkpoint import load_checkpoint
from macn_nav.model.config import Variant
from macn_nav.training.curves import plot_learning_curves
from macn_nav.training.evaluation import evaluate
from macn_nav.training.loop import train
from macn_nav.training.settings import default_preset, load_preset, TrainSettings
from macn_nav.training.summary import episodes_to, mean_std
import numpy as np
import torch

VARIANTS = [variant.value for variant in Variant]
WORLDS = ['circuit', 'circuit2', 'levine_world']
PAPER_TABLE_I = {  # average reward over 500 episodes after 4,000 training episodes (Table I)
    'ac': {'circuit': 34.0, 'circuit2': 200.0, 'levine_world': 18.75},
    'ac_ar': {'circuit': 508.0, 'circuit2': 204.0, 'levine_world': 30.3},
    'ma_ac': {'circuit': -70.0, 'circuit2': 116.0, 'levine_world': 103.0},
    'ma_ac_ar': {'circuit': 462.0, 'circuit2': 818.0, 'levine_world': 513.19},
}


def train_and_score(world, overrides: dict, directory: Path, command: str, eval_episodes: int,
                    seed: int, map_options: Optional[dict] = None):
    """
    Train the world's preset with ``overrides`` into ``directory``, then score its last weights.

    ``map_options``: a map world's ``start`` and ``goal``, for training and the evaluation.

    :returns: ``(run, rows of episodes.csv, wall seconds, sampled summary, greedy summary)``.
    """
    preset = default_preset(world)
    settings = load_preset(preset) if preset is not None else TrainSettings(world=world)
    settings = TrainSettings.from_dict(
        {**settings.to_dict(), 'world': world, **overrides, **(map_options or {})})
    started = time.monotonic()
    run = train(settings, directory, command=command, progress_bar=False)
    wall = time.monotonic() - started
    with (directory / 'episodes.csv').open(newline='') as handle:
        rows = list(csv.DictReader(handle))
    policy, _ = load_checkpoint(directory / 'last.safetensors')
    return (run, rows, wall,
            evaluate(policy, world, eval_episodes, seed=seed, map_options=map_options),
            evaluate(policy, world, eval_episodes, seed=seed, greedy=True,
                     map_options=map_options))


def run_cell(world, variant, seed, episodes, eval_episodes, tail, out: Path,
             imitation_episodes=None) -> dict:
    """Train and score one (world, variant, seed); ``imitation_episodes`` overrides the preset."""
    overrides = {'world': world, 'variant': variant, 'seed': seed, 'episodes': episodes,
                 'steps': None}
    if imitation_episodes is not None:
        overrides['imitation_episodes'] = imitation_episodes
    directory = out / world / variant / f'seed_{seed}'
    run, rows, wall, sampled, greedy = train_and_score(
        world, overrides, directory, f'bench/ablation.py {world} {variant} {seed}',
        eval_episodes, seed)
    return {'world': world, 'variant': variant, 'seed': seed,
            'tail_reward': float(np.mean([float(row['reward']) for row in rows[-tail:]])),
            'final_rolling_success': float(rows[-1]['rolling_success']),
            'eval_success_sampled': sampled['success_rate'],
            'eval_success_greedy': greedy['success_rate'],
            'episodes_to_90': episodes_to(rows), 'env_steps': run.progress.env_steps,
            'steps_per_s': run.progress.env_steps / max(wall, 1e-9),
            'csv': str(directory / 'episodes.csv')}


def success_cells(group) -> list:
    """Format final rolling success, eval success (sampled, greedy), episodes to 90 %."""
    reached = [cell['episodes_to_90'] for cell in group if cell['episodes_to_90'] is not None]
    return [mean_std([cell['final_rolling_success'] for cell in group], 2),
            mean_std([cell['eval_success_sampled'] for cell in group], 2),
            mean_std([cell['eval_success_greedy'] for cell in group], 2),
            f'{mean_std(reached, 0)} ({len(reached)}/{len(group)})']


def table(cells, worlds, episodes, seeds, imitation="the presets'") -> str:
    """Markdown: Table I layout (reward) and the success / speed figures per variant."""
    lines = [f'Budget: {episodes} training episodes per run ({imitation} imitation warm '
             f'start), seeds {seeds}; mean ± std across seeds. Paper: Table I (average reward '
             'over 500 episodes after 4,000 training episodes).', '',
             '| variant | ' + ' | '.join(f'{world} ours | {world} paper' for world in worlds)
             + ' |', '|---|' + '---|---|' * len(worlds)]
    for variant in VARIANTS:
        row = [variant]
        for world in worlds:
            mine = [cell['tail_reward'] for cell in cells
                    if cell['world'] == world and cell['variant'] == variant]
            row += [mean_std(mine), f'{PAPER_TABLE_I[variant][world]:g}']
        lines.append('| ' + ' | '.join(row) + ' |')
    lines += ['', '| world | variant | final rolling success | eval success sampled | '
              'eval success greedy | episodes to 90 % (runs reaching it) | env steps/s |',
              '|---|---|---|---|---|---|---|']
    for world in worlds:
        for variant in VARIANTS:
            group = [cell for cell in cells
                     if cell['world'] == world and cell['variant'] == variant]
            if not group:
                continue
            lines.append('| ' + ' | '.join(
                [world, variant, *success_cells(group),
                 mean_std([cell['steps_per_s'] for cell in group], 0)]) + ' |')
    return '\n'.join(lines) + '\n'


def report(path: Path, markdown: str, summary: dict) -> int:
    """Write the markdown table to ``path``, print it, then the JSON summary line; returns 0."""
    path.write_text(markdown)
    print(markdown)
    print(json.dumps(summary))
    return 0


def main(argv=None) -> int:
    """Run the grid, write the table and the curves, print the JSON summary."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--worlds', nargs='+', default=WORLDS, choices=WORLDS)
    parser.add_argument('--variants', nargs='+', default=VARIANTS, choices=VARIANTS)
    parser.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    parser.add_argument('--episodes', type=int, default=400, help='training episodes per run')
    parser.add_argument('--eval-episodes', type=int, default=50)
    parser.add_argument('--tail', type=int, default=100,
                        help='training episodes averaged for the reward column')
    parser.add_argument('--imitation-episodes', type=int,
                        help="warm-start episodes (default: the presets'; 0: the paper's "
                             'setting, no teacher)')
    parser.add_argument('--out', type=Path, default=Path('runs/ablation'))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # small batches: one thread per process is fastest on 2 cores
    cells = []
    for world in args.worlds:
        for variant in args.variants:
            for seed in args.seeds:
                cells.append(run_cell(world, variant, seed, args.episodes, args.eval_episodes,
                                      args.tail, args.out, args.imitation_episodes))
                print(json.dumps(cells[-1]), file=sys.stderr)
        groups = [[cell['csv'] for cell in cells
                   if cell['world'] == world and cell['variant'] == variant]
                  for variant in args.variants]
        plot_learning_curves(groups, args.out / f'curves_{world}.png',
                             f'{world}: {args.episodes} episodes, seeds {args.seeds}',
                             labels=args.variants)
    imitation = ("the presets'" if args.imitation_episodes is None
                 else f'{args.imitation_episodes}-episode')
    markdown = table(cells, args.worlds, args.episodes, args.seeds, imitation)
    return report(args.out / 'ablation.md', markdown,
                  {'episodes': args.episodes, 'seeds': args.seeds, 'cells': cells})


if __name__ == '__main__':
    sys.exit(main())
