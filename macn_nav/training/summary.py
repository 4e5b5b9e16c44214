"""
What a training run says: when it first reached 90 %, whether it held it, how its weights score.

The figures every comparison reports (``bench/ablation.py``, ``bench/peers.py``,
``bench/summarize_runs.py``, ``macn_sweep``), from the rows that ``macn_train`` and the peers
write: the first episode and env step whose rolling success over a full 100-episode window
reaches 0.9, the lowest rolling success after it, and the last one; and ``mean ± std`` across
seeds as the tables print it.
"""

from pathlib import Path
from typing import Optional

from macn_nav.checkpoint import load_checkpoint
from macn_nav.training.curves import read_rows
from macn_nav.training.evaluation import evaluate
import numpy as np


RECENT_EPISODES = 1000
"""How many of a run's last episodes ``blocked_success_last_1000`` looks at."""


def first_reaching(rows, threshold: float = 0.9, window: int = 100) -> Optional[int]:
    """Index of the first row whose full-window rolling success reaches ``threshold``, or None."""
    for index in range(window - 1, len(rows)):
        if float(rows[index]['rolling_success']) >= threshold:
            return index
    return None


def episodes_to(rows, threshold: float = 0.9, window: int = 100) -> Optional[int]:
    """First episode whose rolling success (over a full window) reaches ``threshold``, or None."""
    index = first_reaching(rows, threshold, window)
    return int(rows[index]['episode']) if index is not None else None


def curve_figures(rows) -> dict:
    """
    Episodes and env steps to 90 %, the lowest rolling success after, the final one.

    ``episodes_to_90``, ``steps_to_90`` and ``lowest_after_90`` are None for a run that never
    reached 90 %; ``episodes`` and ``env_steps`` are the run's totals. Where the rows record
    circuit2's bookshelf (``blocker``), ``blocked_success_last_1000`` is the goal share of the
    blocked episodes among the last 1,000 that count in the rolling figures (no curriculum
    start), else None.
    """
    first = first_reaching(rows)
    rolling = [float(row['rolling_success']) for row in rows]
    blocked = [row['outcome'] == 'goal' for row in rows[-RECENT_EPISODES:]
               if row.get('blocker') == '1' and row.get('route_start') != '1']
    return {'episodes': len(rows), 'env_steps': int(rows[-1]['env_steps']) if rows else 0,
            'episodes_to_90': int(rows[first]['episode']) if first is not None else None,
            'steps_to_90': int(rows[first]['env_steps']) if first is not None else None,
            'lowest_after_90': min(rolling[first:]) if first is not None else None,
            'final_rolling_success': rolling[-1] if rows else 0.0,
            'blocked_success_last_1000': float(np.mean(blocked)) if blocked else None}


def evaluation_figures(mode: str, scored: dict, prefix: str = 'eval') -> dict:
    """
    Return ``{prefix}_{mode}``, the success rate of one evaluation summary (``macn_eval``'s).

    Where the summary splits by circuit2's bookshelf, also ``{prefix}_{mode}_blocked`` and
    ``{prefix}_{mode}_open``.
    """
    figures = {f'{prefix}_{mode}': scored['success_rate']}
    for route in ('blocked', 'open'):
        if f'success_rate_{route}' in scored:
            figures[f'{prefix}_{mode}_{route}'] = scored[f'success_rate_{route}']
    return figures


def run_summary(directory: Path, world: str, eval_episodes: int, seed: int = 0,
                map_options: Optional[dict] = None) -> dict:
    """
    Figures of one run directory: its ``episodes.csv``, and its ``last.safetensors`` evaluated.

    With ``eval_episodes`` > 0 the weights are scored from the world's fixed start
    (``macn_eval``'s evaluation, ``seed``), sampled (``eval_sampled``) and greedy
    (``eval_greedy``); on circuit2 also with the bookshelf blocking and open
    (``eval_sampled_blocked``, ...). ``map_options``: a map world's ``start`` and ``goal``.
    """
    run = {'directory': str(directory), **curve_figures(read_rows(directory / 'episodes.csv'))}
    weights = directory / 'last.safetensors'
    if eval_episodes and weights.exists():
        policy, _ = load_checkpoint(weights)
        for mode, greedy in (('sampled', False), ('greedy', True)):
            scored = evaluate(policy, world, eval_episodes, seed=seed, greedy=greedy,
                              map_options=map_options)
            run.update(evaluation_figures(mode, scored))
    return run


def mean_std(values, digits: int = 1) -> str:
    """``'mean ± std'`` of the values that are not None (population std), or '—' if none."""
    values = [value for value in values if value is not None]
    if not values:
        return '—'
    return f'{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}'
