"""
Where a training run's episodes ended: collisions mapped per window of episodes.

Reads the ``end_x`` / ``end_y`` columns of ``episodes.csv`` (written since 2026-12-22) of each
run directory and prints, per window of ``--window`` episodes, the start-region episodes'
goals, collisions and timeouts and the 1 m cells where most of their collisions happened; so a
fall in rolling success can be told apart as one place forgotten (one cell) or driving worse
everywhere. ``--png`` draws every start-region collision over the world, coloured by episode.
The last line is one JSON object with the windows of every run.

Example: ``python bench/collision_map.py --world circuit --window 100 --png c.png
runs/circuit/reuse_ema_s0``.
"""

import argparse
from collections import Counter
import json
import math
from pathlib import Path
import sys

from macn_nav.training.curves import read_rows
from macn_nav.training.evaluation import world_figure


def windows(rows: list, size: int, cells: int) -> list:
    """Per ``size`` episodes: start-region outcomes and the ``cells`` most crashed-into cells."""
    result = []
    for first in range(0, len(rows), size):
        chunk = [row for row in rows[first:first + size] if row['route_start'] != '1']
        outcomes = Counter(row['outcome'] for row in chunk)
        places = Counter(f'({math.floor(float(row["end_x"]))},{math.floor(float(row["end_y"]))})'
                         for row in chunk if row['outcome'] == 'collision' and row.get('end_x'))
        result.append({'episodes': f'{first + 1}-{first + len(rows[first:first + size])}',
                       'env_steps': int(rows[min(first + size, len(rows)) - 1]['env_steps']),
                       'start_region': len(chunk), 'goal': outcomes['goal'],
                       'collision': outcomes['collision'], 'timeout': outcomes['timeout'],
                       'cells': places.most_common(cells)})
    return result


def draw(png: Path, world: str, runs: dict) -> None:
    """Scatter every start-region collision of the runs over the world, coloured by episode."""
    pyplot, figure, axis = world_figure(world)
    for rows in runs.values():
        crashes = [row for row in rows if row['route_start'] != '1'
                   and row['outcome'] == 'collision' and row.get('end_x')]
        points = axis.scatter([float(row['end_x']) for row in crashes],
                              [float(row['end_y']) for row in crashes],
                              c=[int(row['episode']) for row in crashes], s=8, cmap='viridis')
    if runs:
        figure.colorbar(points, ax=axis, label='episode')
    axis.set_title(f'{world}: start-region collisions')
    figure.savefig(png, dpi=80)
    pyplot.close(figure)


def main(argv=None) -> int:
    """Print each run's windows and the JSON line; draw the PNG."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('runs', nargs='+', type=Path, help='run directories (episodes.csv)')
    parser.add_argument('--world', default='circuit')
    parser.add_argument('--window', type=int, default=100, help='episodes per window')
    parser.add_argument('--cells', type=int, default=3, help='cells listed per window')
    parser.add_argument('--png', type=Path, help='collisions over the world')
    args = parser.parse_args(argv)
    runs = {str(run): read_rows(run / 'episodes.csv') for run in args.runs}
    report = {}
    for name, rows in runs.items():
        report[name] = windows(rows, args.window, args.cells)
        print(f'{name}:')
        for window in report[name]:
            places = ' '.join(f'{cell}x{count}' for cell, count in window['cells'])
            print(f"  {window['episodes']:>11} ({window['env_steps']:>7} steps): "
                  f"{window['goal']:>3} goals {window['collision']:>3} collisions "
                  f"{window['timeout']:>3} timeouts of {window['start_region']:>3}  {places}")
    if args.png:
        draw(args.png, args.world, runs)
    print(json.dumps(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
