"""The learner's files alone: layout, the pending queue's round trip and atomicity, the log."""

import json

from macn_nav.finetune.config import LearningError
from macn_nav.finetune.episodes import EpisodeData
from macn_nav.finetune.store import LearnerStore
import numpy as np
import pytest


def episode(length, version='v1', outcome='goal', final=True, problem=None, seed=0,
            behaviour=False):
    rng = np.random.default_rng(seed)
    return EpisodeData(
        version=version, outcome=outcome, scans=rng.random((length, 100), dtype=np.float32),
        final_scan=rng.random(100, dtype=np.float32) if final else None,
        actions=rng.integers(0, 5, length), stamps=np.arange(2 * length).reshape(length, 2),
        rewards=np.full(length, 1.0, np.float32), problem=problem,
        behaviour=rng.random(length, dtype=np.float32) if behaviour else None)


def assert_same_episode(first: EpisodeData, second: EpisodeData):
    for name in EpisodeData._fields:
        a, b = getattr(first, name), getattr(second, name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype, name
        else:
            assert a == b, name


def test_the_layout_of_a_run_directory(tmp_path):
    store = LearnerStore(tmp_path / 'run')
    assert store.directory == (tmp_path / 'run').resolve() and store.checkpoints.is_dir()
    assert store.checkpoint(7) == store.checkpoints / 'ft0007.safetensors'
    assert (store.state.name, store.pending.name, store.best.name, store.log.name) == (
        'learner_state.safetensors', 'pending.npz', 'best.safetensors', 'episodes.jsonl')
    assert store.load_pending() == (0, [])


def test_pending_episodes_round_trip_exactly(tmp_path):
    store = LearnerStore(tmp_path)
    queued = [episode(5), episode(3, 'v1+ft1', 'collision', final=False,
                                  problem='2 of 3 scans were not received', seed=1),
              episode(4, seed=2, behaviour=True)]
    store.save_pending(queued, learned=4)
    learned, loaded = LearnerStore(tmp_path).load_pending()
    assert learned == 4 and len(loaded) == 3
    for saved, read in zip(queued, loaded):
        assert_same_episode(saved, read)
    store.save_pending([], learned=6)
    assert store.load_pending() == (6, [])


def test_a_failed_write_leaves_the_previous_queue_and_no_temporary_file(tmp_path, monkeypatch):
    store = LearnerStore(tmp_path)
    store.save_pending([episode(4)], learned=1)
    before = store.pending.read_bytes()

    def broken_savez(handle, **arrays):
        handle.write(b'PK\x03\x04 half a zip')
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr('macn_nav.finetune.store.np.savez', broken_savez)
    with pytest.raises(OSError, match='No space left'):
        store.save_pending([episode(4), episode(2)], learned=1)
    assert store.pending.read_bytes() == before
    assert sorted(path.name for path in tmp_path.iterdir()) == ['checkpoints', 'pending.npz']


def flip_middle_byte(data):
    middle = len(data) // 2
    return data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1:]


@pytest.mark.parametrize('damage', [lambda data: data[:100], lambda data: data[:-30],
                                    flip_middle_byte, lambda data: b''],
                         ids=['truncated', 'end cut', 'flipped byte', 'empty'])
def test_an_unreadable_queue_is_a_learning_error(tmp_path, damage):
    store = LearnerStore(tmp_path)
    store.save_pending([episode(4)], learned=1)
    store.pending.write_bytes(damage(store.pending.read_bytes()))
    with pytest.raises(LearningError, match='pending.npz is unreadable'):
        store.load_pending()


def test_the_log_has_one_line_per_episode(tmp_path):
    store = LearnerStore(tmp_path)
    first, second = episode(3), episode(2, outcome='timeout', seed=1)
    store.append_log(first, True, 'trained', 1.5, 0)
    store.append_log(second, False, 'dropped', 0.25, 2)
    lines = [json.loads(line) for line in store.log.read_text().splitlines()]
    assert [(line['outcome'], line['trained'], line['note'], line['steps']) for line in lines] \
        == [('goal', True, 'trained', 3), ('timeout', False, 'dropped', 2)]
    assert lines[0]['actions'] == first.actions.tolist()
    assert lines[1]['scan_stamps'] == second.stamps.tolist() and lines[0]['total_reward'] == 3.0
    timing = [(line['learn_seconds'], line['queued_after']) for line in lines]
    assert timing == [(1.5, 0), (0.25, 2)]
