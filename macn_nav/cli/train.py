"""
macn_train: train a MACN policy in the pybullet simulator (paper §IV.B).

One run per seed (:func:`macn_nav.training.loop.train`): ``--num-envs`` simulated Scarabs
collect 30-step rollouts for the A2C (+AR) update of :mod:`macn_nav.rl` until ``--episodes``
episodes (or ``--steps`` environment steps) are done. A run directory holds ``episodes.csv`` (one
row per finished episode), TensorBoard scalars (``tensorboard/``), ``last.safetensors`` (written
every ``checkpoint_every`` episodes and at the end), ``best.safetensors`` (best rolling success
rate), ``training_state.safetensors`` (weights + optimizer + counters, for ``--resume``; also
written on Ctrl-C or SIGTERM) and ``learning_curve.png``. With several seeds each run goes to
``DIR/seed_<s>`` and DIR gets the mean +- std learning curve across them, like the paper's
figure.

Settings come from a YAML preset (``--config``, default ``params/train_<world>.yaml``) whose
keys are the fields of :class:`macn_nav.training.settings.TrainSettings`; command-line flags
override it. A map world (``--world map:<yaml>``) takes its task from ``--start`` and ``--goal``
(or the preset's ``start`` / ``goal`` keys, or the map YAML's), starts every episode there, and
an impossible task is refused before anything is written.
"""

import argparse
from dataclasses import replace
import json
from pathlib import Path
import signal
import sys
from typing import List, Optional

from macn_nav.checkpoint import CheckpointError
from macn_nav.cli import add_world_arguments
from macn_nav.model.config import ModelError, Variant
from macn_nav.rl.config import RLError
from macn_nav.tasks import world_options
from macn_nav.training.curves import plot_learning_curves
from macn_nav.training.loop import train
from macn_nav.training.settings import default_preset, load_preset, TrainError, TrainSettings
from sim_bridge.geometry import SimError
from sim_bridge.worlds import get_world
import torch
import yaml


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of ``macn_train``."""
    parser = argparse.ArgumentParser(prog='macn_train', description=__doc__.split('\n')[1])
    add_world_arguments(parser)
    parser.add_argument('--variant', help='ac, ac_ar, ma_ac, ma_ac_ar (default: the preset)')
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument('--episodes', type=int, help='episode budget (default: the preset)')
    budget.add_argument('--steps', type=int, help='environment-step budget instead')
    parser.add_argument('--num-envs', type=int, help='parallel simulated robots')
    parser.add_argument('--seed', type=int, nargs='+', help='one run per seed')
    parser.add_argument('--out', type=Path, required=True, help='run directory')
    parser.add_argument('--resume', action='store_true', help='continue the run(s) in --out')
    parser.add_argument('--config', type=Path,
                        help='YAML preset (default: params/train_<world>.yaml)')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='override one preset key (YAML value; a2c.KEY / model.KEY for '
                        'the nested ones), e.g. --set collision_reward=0 --set '
                        'a2c.normalize_advantages=false; repeatable')
    parser.add_argument('--threads', type=int, default=1,
                        help='torch CPU threads (1: small batches run fastest single-threaded)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    parser.add_argument('--json', action='store_true',
                        help="print the runs' final figures as one JSON object, the only line on "
                        'stdout')
    return parser


def with_overrides(settings: TrainSettings, assignments: List[str]) -> TrainSettings:
    """Apply ``--set KEY=VALUE`` assignments (values read as YAML) to the preset's settings."""
    data = settings.to_dict()
    for assignment in assignments:
        key, equals, text = assignment.partition('=')
        if not equals or not key:
            raise TrainError(f'--set wants KEY=VALUE, got {assignment!r}')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise TrainError(f'--set {key}: the value is not YAML: {error}') from None
        section, dot, name = key.partition('.')
        if dot and section not in ('a2c', 'model'):
            raise TrainError(f'--set {key}: only a2c. and model. keys are nested')
        target = data[section] if dot else data
        if (name if dot else key) not in target:
            raise TrainError(f'--set {key}: no such preset key')
        target[name if dot else key] = value
    return TrainSettings.from_dict(data)


def settings_from_args(args) -> TrainSettings:
    """
    Preset (``--config`` or the world's) overridden by the flags that were given.

    The world is built once here, so that an unknown world or an impossible map task fails
    before anything is written; a world without a start region (a map) disables random starts.
    """
    preset = args.config if args.config is not None else default_preset(args.world)
    settings = load_preset(preset) if preset is not None else TrainSettings()
    if args.set:
        settings = with_overrides(settings, args.set)
    overrides = {'world': args.world, **world_options(args)}
    if args.variant is not None:
        overrides['variant'] = Variant.parse(args.variant).value
    if args.episodes is not None:
        overrides.update(episodes=args.episodes, steps=None)
    if args.steps is not None:
        overrides.update(steps=args.steps, episodes=None)
    if args.num_envs is not None:
        overrides['num_envs'] = args.num_envs
    settings = replace(settings, **overrides)
    if get_world(settings.world, **world_options(settings)).start_region is None:
        settings = replace(settings, random_start=False)
    return settings


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``macn_train`` console script."""
    args = build_parser().parse_args(argv)
    command = 'macn_train ' + ' '.join(sys.argv[1:] if argv is None else argv)
    # SIGTERM (a job scheduler, `kill`) stops like Ctrl-C: with a resumable state saved.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if args.threads < 1:
            raise TrainError(f'--threads must be >= 1, got {args.threads}')
        torch.set_num_threads(args.threads)
        settings = settings_from_args(args)
        seeds = args.seed if args.seed is not None else [settings.seed]
        runs = []
        for seed in seeds:
            directory = args.out if len(seeds) == 1 else args.out / f'seed_{seed}'
            runs.append(train(replace(settings, seed=seed), directory, args.resume, command,
                              progress_bar=not args.no_progress))
        if len(runs) > 1:
            plot_learning_curves([run.directory / 'episodes.csv' for run in runs],
                                 args.out / 'learning_curve.png',
                                 f'{settings.variant} on {settings.world}, seeds {seeds}')
    except KeyboardInterrupt:
        return 130
    except (TrainError, CheckpointError, ModelError, RLError, SimError) as error:
        print(f'macn_train: {error}', file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    results = [{'seed': run.settings.seed, 'directory': str(run.directory),
                'episodes': run.progress.episodes, 'env_steps': run.progress.env_steps,
                'rolling_success': success, 'rolling_reward': reward}
               for run in runs for success, reward in [run.rolling()]]
    if args.json:
        print(json.dumps({'world': settings.world, 'variant': settings.variant,
                          'runs': results}))
        return 0
    for result in results:
        print(f'{result["directory"]}: {result["episodes"]} episodes, {result["env_steps"]} '
              f'steps, rolling success {result["rolling_success"]:.2f}, reward '
              f'{result["rolling_reward"]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
