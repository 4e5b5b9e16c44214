"""A run's figures from its episodes.csv rows: to 90 %, held after, blocked share, mean ± std."""

from macn_nav.training.summary import curve_figures, episodes_to, first_reaching, mean_std
import pytest


def rows_of(rolling, blockers=None, starts=None, outcomes=None):
    """Rows as ``read_rows`` gives them (strings), one per rolling-success value."""
    count = len(rolling)
    blockers = blockers or [None] * count
    starts = starts or ['0'] * count
    outcomes = outcomes or ['goal'] * count
    rows = []
    for index, success in enumerate(rolling):
        row = {'episode': str(index + 1), 'env_steps': str(100 * (index + 1)),
               'rolling_success': str(success), 'route_start': starts[index],
               'outcome': outcomes[index]}
        if blockers[index] is not None:
            row['blocker'] = blockers[index]
        rows.append(row)
    return rows


def test_90_percent_counts_only_once_a_full_window_has_been_seen():
    rows = rows_of([1.0] * 5 + [0.5] * 5 + [0.95] * 3)
    assert first_reaching(rows, window=3) == 2  # the third row: the first full window
    assert first_reaching(rows, window=12) == 11
    assert episodes_to(rows, window=12) == 12
    assert first_reaching(rows_of([0.5] * 10), window=3) is None


def test_the_figures_of_a_run_that_reached_and_dipped_after():
    rows = rows_of([0.2] * 99 + [0.9, 0.85, 0.95])
    figures = curve_figures(rows)
    assert figures['episodes_to_90'] == 100 and figures['steps_to_90'] == 10_000
    assert figures['lowest_after_90'] == 0.85 and figures['final_rolling_success'] == 0.95
    assert figures['episodes'] == 102 and figures['env_steps'] == 10_200
    never = curve_figures(rows_of([0.5] * 200))
    assert never['episodes_to_90'] is None and never['lowest_after_90'] is None


def test_the_blocked_share_counts_blocked_episodes_without_a_curriculum_start():
    blockers = ['1', '1', '1', '0', '1']
    starts = ['0', '0', '1', '0', '0']  # the third began at a curriculum start: not counted
    outcomes = ['goal', 'collision', 'goal', 'collision', 'collision']
    figures = curve_figures(rows_of([0.0] * 5, blockers, starts, outcomes))
    assert figures['blocked_success_last_1000'] == pytest.approx(1 / 3)
    # rows written before the column existed (or with no blocked episode): no figure
    assert curve_figures(rows_of([0.0] * 5))['blocked_success_last_1000'] is None
    assert curve_figures(rows_of([0.0] * 2, ['0', '0']))['blocked_success_last_1000'] is None


def test_mean_std_skips_missing_values():
    assert mean_std([1, 2, 3, None], 1) == '2.0 ± 0.8'
    assert mean_std([None, None]) == '—'
