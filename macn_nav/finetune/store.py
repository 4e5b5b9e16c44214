"""
The files of one fine-tuning run (ROS-free): :class:`LearnerStore`.

The learner state and the checkpoints are written by :mod:`macn_nav.checkpoint`, the queue of
episodes not learned from yet (``pending.npz``) here; each atomically, so a learner killed at
any moment leaves every file whole (the fine-tuner's resume reconciles the state with the
queue).
"""

import json
from pathlib import Path
from typing import List, Optional, Tuple
import zipfile

from macn_nav.atomic import write_atomically
from macn_nav.finetune.config import LearningError
from macn_nav.finetune.episodes import EpisodeData
import numpy as np


class LearnerStore:
    """
    Files of one fine-tuning run under ``directory``.

    ``learner_state.safetensors`` (weights, Adam state, counters, gate), ``pending.npz``
    (finished episodes not learned from yet), ``checkpoints/ftNNNN.safetensors`` (each published
    version), ``best.safetensors`` (the last good weights), ``learned.safetensors`` (the weights
    after the newest episode, written by ``macn_learn_bag``) and ``episodes.jsonl`` (one line per
    episode: version, outcome, reward, actions and scan stamps, whether it was trained on,
    the learning's wall time and the episodes queued behind it).
    Every file but the append-only log is replaced atomically
    (:func:`macn_nav.atomic.write_atomically`, through ``save_checkpoint`` for the weights).
    """

    def __init__(self, directory):
        self.directory = Path(directory).expanduser().resolve()
        self.checkpoints = self.directory / 'checkpoints'
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        self.state = self.directory / 'learner_state.safetensors'
        self.pending = self.directory / 'pending.npz'
        self.best = self.directory / 'best.safetensors'
        self.learned = self.directory / 'learned.safetensors'
        self.log = self.directory / 'episodes.jsonl'

    def checkpoint(self, number: int) -> Path:
        """Path of the ``number``-th published checkpoint."""
        return self.checkpoints / f'ft{number:04d}.safetensors'

    def save_pending(self, episodes: List[EpisodeData], learned: int):
        """Atomically write the episodes waiting, after ``learned`` episodes were learned."""
        arrays = {'learned': np.array(learned, dtype=np.int64)}
        header = []
        for index, episode in enumerate(episodes):
            header.append({'version': episode.version, 'outcome': episode.outcome,
                           'problem': episode.problem,
                           'final_scan': episode.final_scan is not None})
            for name in ('scans', 'actions', 'stamps', 'rewards'):
                arrays[f'{index}/{name}'] = getattr(episode, name)
            if episode.final_scan is not None:
                arrays[f'{index}/final_scan'] = episode.final_scan
            if episode.behaviour is not None:
                arrays[f'{index}/behaviour'] = episode.behaviour
        arrays['header'] = np.array(json.dumps(header))
        write_atomically(self.pending, lambda handle: np.savez(handle, **arrays))

    def load_pending(self) -> Tuple[int, List[EpisodeData]]:
        """``(learned, episodes)`` as saved by :meth:`save_pending`; ``(0, [])`` without one."""
        if not self.pending.exists():
            return 0, []
        try:
            with np.load(self.pending, allow_pickle=False) as data:
                header = json.loads(str(data['header']))
                return int(data['learned']), [EpisodeData(
                    entry['version'], entry['outcome'], data[f'{i}/scans'],
                    data[f'{i}/final_scan'] if entry['final_scan'] else None,
                    data[f'{i}/actions'], data[f'{i}/stamps'], data[f'{i}/rewards'],
                    entry['problem'], data.get(f'{i}/behaviour'))
                    for i, entry in enumerate(header)]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
            raise LearningError(f'{self.pending} is unreadable: {error}') from None

    def append_log(self, episode: EpisodeData, trained: bool, note: str, seconds: float,
                   waiting: int, weights: Optional[str] = None, updates: Optional[dict] = None):
        """
        Add one line to ``episodes.jsonl`` (``seconds`` learning it, ``waiting`` after).

        ``weights`` is the reason of the weights published after the episode (one of
        :data:`macn_nav.events.WEIGHTS_REASONS`: ``update``, ``rollback``), None if none were;
        ``updates`` the episode's updates in brief (:func:`macn_nav.rl.update.summarise_updates`).
        """
        line = json.dumps({'version': episode.version, 'outcome': episode.outcome,
                           'total_reward': episode.total_reward, 'steps': len(episode.actions),
                           'trained': trained, 'note': note, 'weights': weights,
                           'updates': updates,
                           'learn_seconds': seconds,
                           'queued_after': waiting,
                           'actions': episode.actions.tolist(),
                           'scan_stamps': episode.stamps.tolist()})
        with open(self.log, 'a') as log:
            log.write(line + '\n')

    def read_log(self) -> List[dict]:
        """Read ``episodes.jsonl``, one dict per line :meth:`append_log` wrote; [] before any."""
        if not self.log.exists():
            return []
        return [json.loads(line) for line in self.log.read_text().splitlines()]
