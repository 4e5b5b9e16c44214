"""
One trial of a sweep: exactly one ``macn_train`` run (or one ``bench/peers.py`` peer), scored.

A variant's trial calls ``macn_train``'s own entry point with the trial's world, variant, seed,
budget and the grid's ``--set`` overrides, so its ``episodes.csv`` is the one a plain
``macn_train`` with those flags writes (all columns but ``wall_time``); then its
``last.safetensors`` is evaluated from the fixed start, sampled and greedy
(:func:`macn_nav.training.summary.run_summary`). A peer's trial runs ``bench/peers.py`` for one
peer and seed (a source checkout only). A finished trial leaves ``trial.json`` (written
atomically, last); a directory without it is a trial that did not finish and is started over.
"""

import contextlib
import io
import json
import os
from pathlib import Path
import shutil
import socket
import subprocess
import sys
import time
from typing import Optional

from macn_nav.atomic import write_atomically
from macn_nav.sweep.grid import PEER_SETTINGS, SweepGrid, Trial
from macn_nav.training.curves import read_rows
from macn_nav.training.summary import curve_figures, run_summary

RESULT_FILE = 'trial.json'
"""A finished trial's result, in its directory."""

PEERS_SCRIPT = Path(__file__).resolve().parents[2] / 'bench' / 'peers.py'
"""``bench/peers.py`` of the source checkout this package runs from (absent when installed)."""


class TrialError(RuntimeError):
    """A trial that failed; the message is what its learner said."""


def trial_spec(trial: Trial, grid: SweepGrid) -> dict:
    """Return what a trial's result depends on (kept in ``trial.json``, compared on resume)."""
    return {**trial._asdict(), 'steps': grid.steps, 'episodes': grid.episodes,
            'num_envs': grid.num_envs, 'set': grid.overrides,
            'eval_episodes': grid.eval_episodes}


def finished_result(directory: Path, spec: dict) -> Optional[dict]:
    """
    Return the result of the trial finished earlier in ``directory``, or None.

    :raises TrialError: the directory holds a trial of other settings (another grid).
    """
    path = Path(directory) / RESULT_FILE
    if not path.exists():
        return None
    try:
        result = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise TrialError(f'{path} is unreadable ({error}); remove it to rerun the trial')
    if result.get('spec') != spec:
        raise TrialError(f'{path} was written by another grid ({result.get("spec")}); '
                         'choose another --out')
    return result


def _train(trial: Trial, grid: SweepGrid, directory: Path) -> None:
    from macn_nav.cli import train
    arguments = ['--world', trial.world, '--variant', trial.learner, '--seed', str(trial.seed),
                 '--out', str(directory), '--no-progress', *grid.set_arguments()]
    if grid.steps is not None:
        arguments += ['--steps', str(grid.steps)]
    if grid.episodes is not None:
        arguments += ['--episodes', str(grid.episodes)]
    if grid.num_envs is not None:
        arguments += ['--num-envs', str(grid.num_envs)]
    errors = io.StringIO()
    with contextlib.redirect_stderr(errors), contextlib.redirect_stdout(io.StringIO()):
        code = train.main(arguments)
    if code != 0:
        raise TrialError(f'macn_train exited {code}: {errors.getvalue().strip()}')


def _train_peer(trial: Trial, grid: SweepGrid, directory: Path) -> dict:
    if not PEERS_SCRIPT.is_file():
        raise TrialError(f'peers run bench/peers.py of a source checkout; {PEERS_SCRIPT} '
                         'is not here')
    command = [sys.executable, str(PEERS_SCRIPT), '--world', trial.world, '--peers',
               trial.peer, '--seeds', str(trial.seed), '--steps', str(grid.steps),
               '--eval-episodes', str(grid.eval_episodes), '--out', str(directory / 'peers')]
    if grid.num_envs is not None:
        command += ['--num-envs', str(grid.num_envs)]
    for key, flag in PEER_SETTINGS.items():
        if key in grid.overrides:
            command += [flag, str(grid.overrides[key])]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        said = done.stderr.strip().splitlines() or ['(nothing on stderr)']
        raise TrialError(f'bench/peers.py exited {done.returncode}: {said[-1]}')
    cell = json.loads(done.stdout.strip().splitlines()[-1])['cells'][0]
    shutil.copyfile(cell['csv'], directory / 'episodes.csv')
    # bench/peers.py names its evaluation eval_success_<mode>[_<route>], macn_eval's eval_<...>
    evaluation = {key.replace('eval_success_', 'eval_', 1): value for key, value in cell.items()
                  if key.startswith('eval_success_')}
    return {'directory': str(directory), **curve_figures(read_rows(directory / 'episodes.csv')),
            **evaluation}


def run_trial(trial: Trial, grid: SweepGrid, out: Path, node: str = '') -> dict:
    """
    Run one trial into its directory under ``out`` (started over if it is there) and score it.

    Returns its result: ``status`` (``ok`` or ``failed``, with ``error``), the trial, the
    figures of :func:`~macn_nav.training.summary.run_summary`, ``wall_s`` and where it ran
    (``node``, ``host``, ``pid``). Only an ``ok`` result is written (``trial.json``).
    """
    directory = trial.directory(out)
    spec = trial_spec(trial, grid)
    where = {'node': node, 'host': socket.gethostname(), 'pid': os.getpid()}
    started = time.monotonic()
    try:
        if directory.exists():  # an unfinished earlier attempt: start over, as a fresh run
            shutil.rmtree(directory)
        directory.mkdir(parents=True)
        if trial.peer is None:
            _train(trial, grid, directory)
            figures = run_summary(directory, trial.world, grid.eval_episodes, seed=trial.seed)
        else:
            figures = _train_peer(trial, grid, directory)
    except Exception as error:  # noqa: B902 - any failure is this trial's, never the sweep's
        return {'status': 'failed', 'error': f'{type(error).__name__}: {error}', 'spec': spec,
                **where, 'wall_s': time.monotonic() - started}
    result = {'status': 'ok', 'spec': spec, **figures, **where,
              'wall_s': time.monotonic() - started}
    write_atomically(directory / RESULT_FILE, json.dumps(result))
    return result
