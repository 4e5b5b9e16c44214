"""
The evaluation gate of the on-robot learner: new weights must not do worse (ROS-free).

:class:`Gate` keeps the scores of the last good weights and of the candidates published since,
says when to promote or roll back (:class:`~macn_nav.finetune.config.GateConfig`), and is
persisted in the learner state as plain JSON.
"""

from dataclasses import asdict, dataclass, field
from typing import List, Optional, Tuple

from macn_nav.finetune.config import GateConfig, LearningError
import numpy as np


@dataclass
class GateRecord:
    """Scores of the episodes driven by one set of weights (for the evaluation gate)."""

    returns: List[float] = field(default_factory=list)
    """Episode rewards ``sum_t r_t``."""

    successes: List[bool] = field(default_factory=list)
    """Whether each episode reached the goal."""

    def add(self, total_reward: float, success: bool, keep: int):
        """Append one episode; keep the newest ``keep``."""
        self.returns = (self.returns + [float(total_reward)])[-keep:]
        self.successes = (self.successes + [bool(success)])[-keep:]

    @property
    def mean_return(self) -> float:
        """Mean episode reward."""
        return float(np.mean(self.returns))

    @property
    def success_rate(self) -> float:
        """Fraction of episodes that reached the goal."""
        return float(np.mean(self.successes))


@dataclass
class Gate:
    """
    Evaluation gate: new weights must not do worse than the last good ones.

    The last good weights (at first: the initial ones) keep the scores of ``K`` episodes.
    Candidates are the versions published since; once ``K`` episodes were driven by
    candidates, their mean return and success rate are compared with the good ones'. Worse by
    more than the margins -> ``rollback``; otherwise the newest candidate that drove is
    promoted and the window becomes its record.
    """

    good_version: str
    """Version of the last good weights."""

    good_checkpoint: str
    """Their checkpoint file (what a rollback publishes)."""

    good: GateRecord = field(default_factory=GateRecord)
    """Scores of the last good weights."""

    candidates: List[Tuple[str, str]] = field(default_factory=list)
    """``(version, checkpoint)`` published since the last good, oldest first."""

    window: GateRecord = field(default_factory=GateRecord)
    """Scores of the episodes driven by candidates."""

    newest_driven: Optional[str] = None
    """Newest candidate version that drove an episode of ``window``."""

    @property
    def versions(self) -> List[str]:
        """Every version whose data may be trained on (good first)."""
        return [self.good_version] + [version for version, _ in self.candidates]

    def checkpoint_of(self, version: str) -> str:
        """Checkpoint file of a good or candidate version."""
        return dict([(self.good_version, self.good_checkpoint)] + self.candidates)[version]

    def record(self, version: str, total_reward: float, success: bool, keep: int) -> bool:
        """Score one episode of ``version``; False when the version is neither good nor new."""
        if version == self.good_version:
            self.good.add(total_reward, success, keep)
        elif version in dict(self.candidates):
            self.window.add(total_reward, success, keep)
            order = [v for v, _ in self.candidates]
            if self.newest_driven is None or order.index(version) > order.index(
                    self.newest_driven):
                self.newest_driven = version
        else:
            return False
        return True

    def verdict(self, config: GateConfig) -> Optional[str]:
        """``'rollback'``, ``'promote'`` or None (not enough episodes of candidates yet)."""
        if len(self.window.returns) < config.episodes or not self.good.returns:
            return None
        margin = config.return_margin * max(abs(self.good.mean_return), 1.0)
        if (self.window.mean_return < self.good.mean_return - margin
                or self.window.success_rate < self.good.success_rate - config.success_margin):
            return 'rollback'
        return 'promote'

    def promote(self):
        """Make the newest candidate that drove the last good; the window becomes its record."""
        order = [v for v, _ in self.candidates]
        index = order.index(self.newest_driven)
        self.good_version, self.good_checkpoint = self.candidates[index]
        self.candidates = self.candidates[index + 1:]
        self.good, self.window, self.newest_driven = self.window, GateRecord(), None

    def roll_back(self):
        """Forget every candidate; the last good weights stay good."""
        self.candidates, self.window, self.newest_driven = [], GateRecord(), None

    def to_dict(self) -> dict:
        """Plain JSON, for the persisted learner state."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'Gate':
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(data['good_version'], data['good_checkpoint'], GateRecord(**data['good']),
                       [tuple(pair) for pair in data['candidates']],
                       GateRecord(**data['window']), data['newest_driven'])
        except (KeyError, TypeError) as error:
            raise LearningError(f'saved gate state is malformed: {error}') from None
