"""
A run's ``episodes.csv`` (one row per finished episode) and its learning curves.

The curves are the rolling success rate against episodes and environment steps and the rolling
reward against episodes, mean +- std across runs (seeds), like the paper's figure.
"""

import csv
from pathlib import Path

import numpy as np

CSV_FIELDS = ('episode', 'env_steps', 'env', 'route_start', 'demonstrated', 'outcome', 'reward',
              'length', 'rolling_success', 'rolling_reward', 'wall_time', 'blocker', 'end_x',
              'end_y')
"""
Columns of ``episodes.csv``; ``wall_time`` is the only one that depends on the machine.
``blocker``: 1 where circuit2's bookshelf blocked the short route; ``end_x``, ``end_y``: the
robot's world position (m) on the episode's last step, so where collisions happen can be
mapped. Columns are only ever appended: a file written before one existed, rewritten on
resume, leaves it empty in its old rows.
"""


def read_rows(path) -> list:
    """Return the rows of an ``episodes.csv`` as dicts of strings."""
    with Path(path).open(newline='') as handle:
        return list(csv.DictReader(handle))


def write_rows(path, rows, mode: str = 'a') -> None:
    """Append ``rows`` to an ``episodes.csv`` (``mode='w'``: rewrite it), with a header if new."""
    path = Path(path)
    header = mode == 'w' or not path.exists()
    with path.open(mode, newline='') as handle:
        writer = csv.DictWriter(handle, CSV_FIELDS)
        if header:
            writer.writeheader()
        writer.writerows(rows)


def _band(axis, x, values, label):
    mean, std = values.mean(axis=0), values.std(axis=0)
    axis.plot(x, mean, label=label)
    axis.fill_between(x, mean - std, mean + std, alpha=0.25)


def plot_learning_curves(csv_paths, png_path, title: str, labels=None):
    """
    Plot rolling success against episodes and env steps, and rolling reward, mean +- std.

    ``csv_paths`` may be one list per curve (``labels`` names them) or the runs of one curve.
    Against env steps the runs are compared on a common grid up to the shortest run's steps.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    groups = csv_paths if labels is not None else [csv_paths]
    figure, axes = pyplot.subplots(1, 3, figsize=(14, 3.6))
    for index, group in enumerate(groups):
        label = labels[index] if labels is not None else f'{len(group)} run(s)'
        runs = [read_rows(path) for path in group]
        length = min(len(rows) for rows in runs)
        if length == 0:
            continue
        for axis, column in ((axes[0], 'rolling_success'), (axes[2], 'rolling_reward')):
            values = np.stack([[float(row[column]) for row in rows[:length]] for rows in runs])
            _band(axis, np.arange(1, length + 1), values, label)
        steps = [np.array([float(row['env_steps']) for row in rows]) for rows in runs]
        grid = np.linspace(0.0, min(run_steps[-1] for run_steps in steps), 200)
        values = np.stack([np.interp(grid, run_steps, [float(row['rolling_success'])
                                                       for row in rows])
                           for run_steps, rows in zip(steps, runs)])
        _band(axes[1], grid, values, label)
    for axis, x_label, y_label in ((axes[0], 'episode', 'rolling success rate'),
                                   (axes[1], 'env steps', 'rolling success rate'),
                                   (axes[2], 'episode', 'rolling reward')):
        axis.set_xlabel(x_label)
        axis.set_ylabel(y_label)
    for axis in axes[:2]:
        axis.set_ylim(-0.02, 1.02)
    axes[0].legend(loc='upper left', fontsize='small')
    figure.suptitle(title)
    figure.tight_layout()
    Path(png_path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png_path, dpi=80)
    pyplot.close(figure)
