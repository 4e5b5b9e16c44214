"""
macn_eval: score a checkpoint in the pybullet simulator.

Plays ``--episodes`` episodes on ``--world`` with ``--num-envs`` robots at once, sampling
actions from ``pi`` (or, with ``--greedy``, taking the most likely one) and reports the success,
collision and timeout rates, the mean reward and the mean steps to the goal. The same
checkpoint, world, seed and flags give the same numbers: env ``i`` is seeded with ``seed + i``,
the action sampling with ``seed``, and episodes are assigned to envs in a fixed order. With
``--json`` stdout is one JSON object on one line. A map world (``--world map:<yaml>``) takes its
task from ``--start`` and ``--goal`` or from its YAML, and an impossible task is refused. The
evaluation itself is :mod:`macn_nav.training.evaluation`.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import List, Optional

from macn_nav.actions import ActionSet
from macn_nav.checkpoint import CheckpointError, load_checkpoint
from macn_nav.cli import add_world_arguments
from macn_nav.model.config import ModelError
from macn_nav.scan import ScanSpec
from macn_nav.tasks import world_options
from macn_nav.training.evaluation import check_compatible, EvalError, evaluate, \
    save_trajectories
from sim_bridge.geometry import SimError
import torch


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
