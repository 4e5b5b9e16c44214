"""
macn_sweep: run a training grid (worlds x variants/peers x seeds) as trials on Ray.

Each trial of the grid file (:mod:`macn_nav.sweep.grid`) is one ``macn_train`` run in its own
directory ``OUT/<world>/<learner>/seed_<s>`` followed by ``macn_eval``'s evaluation, sampled
and greedy (:mod:`macn_nav.sweep.trial`). With no ``--address`` the trials run on a local Ray
started on 127.0.0.1 with one trial per core; ``--address auto`` or ``HOST:PORT`` joins a
running cluster (``ray start --head`` on one machine, ``ray start --address`` on the others;
every node needs this package installed and ``OUT`` on a shared file system);
``--sequential`` runs them in this process without Ray. Rerun with the same ``OUT``, a sweep
that was stopped (even by SIGKILL) runs only the trials that did not finish. Written to OUT:
``sweep.md``, ``curves_<world>.png`` and ``sweep.json`` (:mod:`macn_nav.sweep.report`); the
last stdout line is the JSON. Exit code 0 when every trial finished, 1 when one failed, 2 for
a grid or cluster that cannot run.
"""

import argparse
from dataclasses import replace
import json
from pathlib import Path
import sys
from typing import List, Optional

from macn_nav.model.config import ModelError
from macn_nav.rl.config import RLError
from macn_nav.sweep.engine import run_sweep, SweepError
from macn_nav.sweep.grid import GridError, load_grid, SweepGrid
from macn_nav.sweep.report import write_report
from macn_nav.sweep.trial import TrialError
from macn_nav.training.settings import default_preset, load_preset, TrainError, TrainSettings
from sim_bridge.geometry import SimError


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of ``macn_sweep``."""
    parser = argparse.ArgumentParser(prog='macn_sweep', description=__doc__.split('\n')[1])
    parser.add_argument('grid', type=Path, help='the grid YAML (worlds, variants, seeds, ...)')
    parser.add_argument('--out', type=Path, required=True, help='the sweep directory')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--address', help='join the Ray cluster at auto or HOST:PORT (default: '
                       'start a local one on 127.0.0.1)')
    where.add_argument('--sequential', action='store_true',
                       help='run the trials one after another in this process, without Ray')
    parser.add_argument('--num-cpus', type=int,
                        help='CPUs of the local Ray, one trial each (default: all cores)')
    return parser


def check_recipes(grid: SweepGrid) -> None:
    """Build every world's preset with the grid's overrides: a bad key fails before any trial."""
    from macn_nav.cli.train import with_overrides
    for world in grid.worlds:
        preset = default_preset(world)
        settings = load_preset(preset) if preset is not None else TrainSettings()
        with_overrides(replace(settings, world=world), grid.assignments())


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``macn_sweep`` console script."""
    args = build_parser().parse_args(argv)
    try:
        if args.num_cpus is not None and args.num_cpus < 1:
            raise GridError(f'--num-cpus must be >= 1, got {args.num_cpus}')
        grid = load_grid(args.grid)
        check_recipes(grid)
        results = run_sweep(grid, args.out, args.address, args.num_cpus, args.sequential)
    except (GridError, SweepError, TrialError, TrainError, ModelError, RLError, SimError) as error:
        print(f'macn_sweep: {error}', file=sys.stderr)
        return 2
    summary = write_report(results, args.out)
    print((args.out / 'sweep.md').read_text(), file=sys.stderr)
    print(json.dumps(summary))
    return 1 if summary['failed'] else 0


if __name__ == '__main__':
    sys.exit(main())
