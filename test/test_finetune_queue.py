"""Episodes that end while the learner is busy wait in its queue: learned in order, logged."""

import json
import math

from macn_nav.finetune.store import LearnerStore
from macn_nav.finetune.tuner import FineTuner
from test_learning import assembler, CONFIG, initial, run_episode  # noqa: F401 - a fixture


def test_episodes_ending_in_slow_updates_wait_and_are_learned(tmp_path, initial):  # noqa: F811
    tuner = FineTuner(LearnerStore(tmp_path / 'run'), CONFIG, initial)
    source = assembler()
    for episode, outcome in enumerate(('goal', 'collision', 'timeout'), start=1):
        tuner.enqueue(run_episode(source, 6 + episode, outcome, episode=episode)[0])
    # Three episodes ended before the first was learned from, as when updates are slower.
    assert LearnerStore(tmp_path / 'run').load_pending()[1][2].outcome == 'timeout'
    results = [tuner.learn_next() for _ in range(3)]
    assert tuner.learn_next() is None and not tuner.has_pending()
    lines = [json.loads(line) for line in tuner.store.log.read_text().splitlines()]
    assert [line['outcome'] for line in lines] == ['goal', 'collision', 'timeout']
    assert [line['steps'] for line in lines] == [7, 8, 9]
    assert [line['queued_after'] for line in lines] == [2, 1, 0]
    assert all(line['learn_seconds'] > 0.0 for line in lines)
    # each line says in brief what the episode's updates did
    for line, result in zip(lines, results):
        brief = line['updates']
        assert brief['updates'] == len(result.updates) > 0
        assert brief['applied'] == sum(stats.applied for stats in result.updates)
        if brief['applied']:
            assert 0.0 < brief['entropy'] <= math.log(5) + 1e-6 and brief['grad_norm'] >= 0.0
    assert tuner.counters['episodes'] == 3 and tuner.counters['dropped_episodes'] == 0
    assert all(result.updates for result in results)
