"""
How far single updates move a policy: the weights after each update, scored on their own.

Trains one seed as ``macn_train`` would (the arguments after ``--`` are its own: preset,
``--set`` overrides, ``--seed``; the run is the same, row for row of ``episodes.csv``) up to
``--from-steps``, then after each of the next ``--updates`` updates plays a copy of the weights
for ``--episodes`` episodes from the world's start region (sampled; its own simulator and
seed, so training is not disturbed) and prints that score beside the rolling window and the
step size at that update. The rolling window averages ~40 updates' episodes; this shows
whether the policy under it drifts or jumps. The last line is one JSON object.

Example::

    python bench/update_swings.py --out runs/swings/s1 --from-steps 62000 --updates 45 \
        --episodes 20 -- --world circuit --seed 1 --set a2c.epochs=4 --set a2c.minibatches=4
"""

import argparse
import copy
from dataclasses import replace
import json
from pathlib import Path
import sys

from macn_nav.cli import train
from macn_nav.training.evaluation import evaluate
from macn_nav.training.loop import open_run
import torch


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ours, theirs = (argv[:argv.index('--')], argv[argv.index('--') + 1:]) if '--' in argv \
        else (argv, [])
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, required=True, help='the run directory (new)')
    parser.add_argument('--from-steps', type=int, required=True,
                        help='env steps to train before scoring every update')
    parser.add_argument('--updates', type=int, default=40, help='updates to score')
    parser.add_argument('--episodes', type=int, default=20, help='episodes per score')
    parser.add_argument('--threads', type=int, default=1)
    args = parser.parse_args(ours)
    torch.set_num_threads(args.threads)
    training = train.build_parser().parse_args(theirs + ['--out', str(args.out)])
    settings = train.settings_from_args(training)
    if training.seed is not None:
        if len(training.seed) != 1:
            parser.error('give one --seed')
        settings = replace(settings, seed=training.seed[0])
    run = open_run(settings, args.out, command='bench/update_swings.py ' + ' '.join(argv))
    rows = []
    try:
        while run.progress.env_steps < args.from_steps:
            run.step()
        print('| update | env steps | rolling success | learning rate | own success |')
        print('|---:|---:|---:|---:|---:|')
        for _ in range(args.updates):
            run.step()
            rate = run.trainer.optimizer.param_groups[0]['lr']  # set by step() for its update
            scored = evaluate(copy.deepcopy(run.trainer.policy), settings.world,
                              args.episodes, seed=run.progress.updates, random_start=True,
                              action_set=run.action_set, scan_spec=run.scan_spec)
            rows.append({'update': run.progress.updates, 'env_steps': run.progress.env_steps,
                         'rolling_success': round(run.rolling()[0], 3),
                         'learning_rate': rate, 'success_rate': scored['success_rate']})
            print(f'| {rows[-1]["update"]} | {rows[-1]["env_steps"]} | '
                  f'{rows[-1]["rolling_success"]:.2f} | {rate:.2e} | '
                  f'{scored["success_rate"]:.2f} |', flush=True)
    finally:
        run.finish()
    print(json.dumps({'world': settings.world, 'seed': settings.seed,
                      'episodes': args.episodes, 'updates': rows}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
