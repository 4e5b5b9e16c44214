"""
A sweep's results as tables and curves: one row per (world, learner), mean ± std over seeds.

Written to the sweep's ``--out``: ``sweep.md`` (episodes and env steps to a 90 % rolling
success, the lowest rolling success after it, the final one, evaluation success sampled and
greedy, on circuit2 also with the bookshelf blocking, wall time per trial; failed trials listed
with their errors), ``curves_<world>.png`` (rolling success against episodes and env steps,
bands across seeds) and ``sweep.json`` (every trial's result), whose content is also the
sweep's last stdout line.
"""

import json
from pathlib import Path
from typing import List

from macn_nav.atomic import write_atomically
from macn_nav.sweep.grid import path_name
from macn_nav.training.curves import plot_learning_curves
from macn_nav.training.summary import mean_std

HEADER = ('| world | learner | seeds | episodes to 90 % (runs reaching it) | env steps to 90 % | '
          'lowest rolling after 90 % | final rolling | eval sampled | eval greedy | '
          'eval blocked sampled | eval blocked greedy | wall s per trial |')


def _row(world: str, learner: str, group: List[dict]) -> str:
    reached = [result for result in group if result['episodes_to_90'] is not None]

    def cell(key, digits=0, among=group):
        return mean_std([result.get(key) for result in among], digits)
    return '| ' + ' | '.join([
        world, learner, str(len(group)),
        f'{cell("episodes_to_90", among=reached)} ({len(reached)}/{len(group)})',
        cell('steps_to_90', among=reached), cell('lowest_after_90', 2, reached),
        cell('final_rolling_success', 2), cell('eval_sampled', 2), cell('eval_greedy', 2),
        cell('eval_sampled_blocked', 2), cell('eval_greedy_blocked', 2),
        cell('wall_s')]) + ' |'


def tables(results: List[dict]) -> str:
    """Markdown: the figures per (world, learner) of the trials that finished, then failures."""
    done = [result for result in results if result['status'] == 'ok']
    lines = ['Mean ± std across seeds; a run that never reached 90 % is left out of the '
             '"to 90 %" columns.', '', HEADER,
             '|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    cells = dict.fromkeys((result['spec']['world'], result['spec']['learner'])
                          for result in done)
    for world, learner in cells:
        group = [result for result in done
                 if (result['spec']['world'], result['spec']['learner']) == (world, learner)]
        lines.append(_row(world, learner, group))
    failed = [result for result in results if result['status'] != 'ok']
    if failed:
        lines += ['', f'{len(failed)} trial(s) failed:', '']
        lines += [f'- {result["spec"]["world"]} {result["spec"]["learner"]} seed '
                  f'{result["spec"]["seed"]}: {result["error"]}' for result in failed]
    return '\n'.join(lines) + '\n'


def write_report(results: List[dict], out: Path) -> dict:
    """Write ``sweep.md``, the curves and ``sweep.json`` into ``out``; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = [result for result in results if result['status'] == 'ok']
    for world in dict.fromkeys(result['spec']['world'] for result in done):
        learners = list(dict.fromkeys(result['spec']['learner'] for result in done
                                      if result['spec']['world'] == world))
        groups = [[Path(result['directory']) / 'episodes.csv' for result in done
                   if result['spec']['world'] == world and result['spec']['learner'] == learner]
                  for learner in learners]
        plot_learning_curves(groups, out / f'curves_{path_name(world)}.png',
                             f'{world}: rolling success, mean ± std across seeds',
                             labels=learners)
    summary = {'trials': len(results), 'failed': len(results) - len(done), 'results': results}
    write_atomically(out / 'sweep.md', tables(results))
    write_atomically(out / 'sweep.json', json.dumps(summary))
    return summary
