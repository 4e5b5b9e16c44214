"""
A run's ``episodes.csv`` (one row per finished episode) and its learning curves.

The curves are the rolling success rate and reward against episodes, mean +- std across runs
(seeds), like the paper's figure.
"""

import csv
from pathlib import Path

import numpy as np

CSV_FIELDS = ('episode', 'env_steps', 'env', 'route_start', 'demonstrated', 'outcome', 'reward',
              'length', 'rolling_success', 'rolling_reward', 'wall_time')
"""Columns of ``episodes.csv``; ``wall_time`` is the only one that depends on the machine."""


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


def read_curve(path, column: str = 'rolling_success'):
    """``(episode numbers, values of column)`` from an ``episodes.csv``."""
    rows = read_rows(path)
    return (np.array([int(row['episode']) for row in rows]),
            np.array([float(row[column]) for row in rows]))


def plot_learning_curves(csv_paths, png_path, title: str, labels=None):
    """
    Plot rolling success rate and reward against episodes, mean +- std across the runs.

    ``csv_paths`` may be one list per curve (``labels`` names them) or the runs of one curve.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    groups = csv_paths if labels is not None else [csv_paths]
    figure, axes = pyplot.subplots(1, 2, figsize=(10, 3.6))
    for index, group in enumerate(groups):
        for axis, column, name in ((axes[0], 'rolling_success', 'success rate'),
                                   (axes[1], 'rolling_reward', 'reward')):
            curves = [read_curve(path, column) for path in group]
            length = min(len(episodes) for episodes, _ in curves)
            if length == 0:
                continue
            values = np.stack([curve[:length] for _, curve in curves])
            mean, std = values.mean(axis=0), values.std(axis=0)
            episodes = curves[0][0][:length]
            label = labels[index] if labels is not None else f'{len(group)} run(s)'
            axis.plot(episodes, mean, label=label)
            axis.fill_between(episodes, mean - std, mean + std, alpha=0.25)
            axis.set_xlabel('episode')
            axis.set_ylabel(f'rolling {name}')
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(loc='upper left', fontsize='small')
    figure.suptitle(title)
    figure.tight_layout()
    Path(png_path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png_path, dpi=80)
    pyplot.close(figure)
