"""
Summarise finished training runs (``macn_train`` or ``bench/peers.py``) into one table.

Each ``LABEL=DIR[,DIR...]`` group is one row (its runs are the seeds): episodes and env steps to
the first 90 % rolling success (100-episode window), the lowest rolling success after that,
the final rolling success, and with ``--eval-episodes N`` the success of each run's
``last.safetensors`` from the world's fixed start, sampled and greedy (``macn_eval``'s
evaluation, seed 0; on circuit2 also with the bookshelf blocking, and the goal share of the
blocked training episodes among the last 1,000 where the run recorded it).
Mean ± std across the runs. Written: the Markdown table on stdout, the learning curves (bands
across seeds, against episodes and env steps) to ``--curves``, and as the last line one JSON
object with every run.

Example: ``python bench/summarize_runs.py --world circuit --eval-episodes 100 --curves c.png
recipe=runs/c/seed_0,runs/c/seed_1 ppo=runs/peers/circuit/ppo/seed_0``; a map world takes
``--world map:<yaml> --start X Y YAW --goal X Y R`` as ``macn_train`` does.
"""

import argparse
import json
from pathlib import Path
import sys

from macn_nav.cli import add_world_arguments
from macn_nav.tasks import world_options
from macn_nav.training.curves import plot_learning_curves
from macn_nav.training.summary import mean_std, run_summary
import torch


HEADER = ('| run | seeds | episodes to 90 % (runs reaching it) | env steps to 90 % | '
          'lowest rolling after 90 % | final rolling | eval sampled | eval greedy |')
BLOCKED_HEADER = (' blocked goals, last 1000 episodes | eval blocked sampled | '
                  'eval blocked greedy |')
"""circuit2's extra columns: with the bookshelf in training (where recorded) and evaluation."""


def row(label: str, runs: list, blocked: bool = False) -> str:
    """One Markdown row: the group's figures, mean ± std across its runs."""
    reached = [run for run in runs if run['episodes_to_90'] is not None]

    def cell(key, digits=0, among=runs):
        return mean_std([run.get(key) for run in among], digits)
    cells = [label, str(len(runs)), f'{cell("episodes_to_90", among=reached)} '
             f'({len(reached)}/{len(runs)})', cell('steps_to_90', among=reached),
             cell('lowest_after_90', 2, reached), cell('final_rolling_success', 2),
             cell('eval_sampled', 2), cell('eval_greedy', 2)]
    if blocked:
        cells += [cell('blocked_success_last_1000', 2), cell('eval_sampled_blocked', 2),
                  cell('eval_greedy_blocked', 2)]
    return '| ' + ' | '.join(cells) + ' |'


def main(argv=None) -> int:
    """Summarise the groups; print the table and the JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('groups', nargs='+', metavar='LABEL=DIR[,DIR...]')
    add_world_arguments(parser)
    parser.add_argument('--eval-episodes', type=int, default=0)
    parser.add_argument('--curves', type=Path, help='PNG of the learning curves')
    parser.add_argument('--threads', type=int, default=1,
                        help="torch CPU threads of the evaluation (1, as macn_eval's default: "
                             'on 2 busy cores 2 threads evaluated 5.6x slower)')
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error(f'--threads must be >= 1, got {args.threads}')
    torch.set_num_threads(args.threads)
    groups = {}
    for group in args.groups:
        label, equals, paths = group.partition('=')
        if not equals or not paths:
            print(f'summarize_runs: a group is LABEL=DIR[,DIR...], got {group!r}',
                  file=sys.stderr)
            return 2
        groups[label] = [Path(path) for path in paths.split(',')]
    summary = {label: [run_summary(path, args.world, args.eval_episodes,
                                   map_options=world_options(args)) for path in paths]
               for label, paths in groups.items()}
    blocked = args.world == 'circuit2'
    header = HEADER + (BLOCKED_HEADER if blocked else '')
    print(header)
    print('|---|' + '---:|' * (header.count('|') - 2))
    for label, runs in summary.items():
        print(row(label, runs, blocked))
    if args.curves is not None:
        plot_learning_curves([[path / 'episodes.csv' for path in paths]
                              for paths in groups.values()], args.curves,
                             f'{args.world}: rolling success, mean ± std across seeds',
                             labels=list(groups))
    print(json.dumps({'world': args.world, 'eval_episodes': args.eval_episodes,
                      'groups': summary}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
