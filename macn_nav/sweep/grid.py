"""
A sweep's grid: worlds x learners x seeds, read from one YAML file, and its trials.

A grid file::

    worlds: [circuit, circuit2]          # macn_train worlds (a map: world carries its task)
    variants: [ma_ac_ar, ac]             # our variants, each trained with its world's preset
    peers: [ppo]                         # optional: bench/peers.py peers on the same env
    seeds: [0, 1, 2]
    steps: 300000                        # env-step budget per trial (or episodes: N)
    num_envs: 16                         # optional: the preset's
    set: {a2c.epochs: 2}                 # optional: macn_train --set overrides, every trial
    eval_episodes: 50                    # macn_eval episodes, sampled and greedy

Every (world, learner, seed) is one trial with its own directory
``<out>/<world>/<learner>/seed_<seed>``.
"""

from dataclasses import asdict, dataclass, field
import json
from pathlib import Path
import re
from typing import Dict, List, NamedTuple, Optional, Tuple

from macn_nav.model.config import ModelError, Variant
from macn_nav.params_files import read_yaml

PEERS = ('a2c', 'ppo', 'recurrent_ppo')
"""The peers of ``bench/peers.py``."""

PEER_PREFIX = 'peer_'
"""A peer's learner name in a trial: ``peer_ppo``."""

PEER_SETTINGS = {'route_start_fraction': '--route-start-fraction',
                 'reverse_start_fraction': '--reverse-start-fraction',
                 'free_start_fraction': '--free-start-fraction',
                 'collision_reward': '--collision-reward', 'step_reward': '--step-reward',
                 'a2c.reward_scale': '--reward-scale'}
"""The ``set`` keys that are env settings, and the ``bench/peers.py`` flag that takes each:
peers get the same env as our learners; the other keys tune only our learner."""


def path_name(world: str) -> str:
    """``world`` as one file-name component (``map:maps/lab.yaml`` -> ``map_maps_lab.yaml``)."""
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', world)


class GridError(ValueError):
    """A grid file that cannot be run; the message says why."""


class Trial(NamedTuple):
    """One cell of the grid: one training run and its evaluation."""

    world: str
    """``macn_train`` world."""

    learner: str
    """A variant (``ma_ac_ar``) or a peer (``peer_ppo``)."""

    seed: int
    """The run's seed (also the evaluation's)."""

    @property
    def peer(self) -> Optional[str]:
        """Return the ``bench/peers.py`` peer, or None for one of our variants."""
        return self.learner[len(PEER_PREFIX):] if self.learner.startswith(PEER_PREFIX) else None

    def directory(self, out: Path) -> Path:
        """Return this trial's run directory under the sweep's ``out``."""
        return Path(out) / path_name(self.world) / self.learner / f'seed_{self.seed}'


@dataclass(frozen=True)
class SweepGrid:
    """The grid of a sweep and what every trial shares."""

    worlds: Tuple[str, ...]
    """Worlds, each trained with its ``params/train_<world>.yaml`` preset."""

    seeds: Tuple[int, ...]
    """Seeds; every learner runs every seed on every world."""

    variants: Tuple[str, ...] = ()
    """Our variants (``ac``, ``ac_ar``, ``ma_ac``, ``ma_ac_ar``)."""

    peers: Tuple[str, ...] = ()
    """``bench/peers.py`` peers (``a2c``, ``ppo``, ``recurrent_ppo``); they need ``steps``."""

    steps: Optional[int] = None
    """Env-step budget per trial; None: ``episodes`` or the preset's."""

    episodes: Optional[int] = None
    """Episode budget per trial instead of ``steps``."""

    num_envs: Optional[int] = None
    """Simulated robots per trial; None: the preset's (peers: 4, their usual count)."""

    overrides: Dict[str, object] = field(default_factory=dict)
    """``macn_train --set KEY=VALUE`` overrides applied to every trial (YAML key ``set``)."""

    eval_episodes: int = 50
    """Episodes of each trial's evaluation from the fixed start, sampled and greedy."""

    def trials(self) -> List[Trial]:
        """Every trial, world-major, then learner, then seed."""
        learners = list(self.variants) + [PEER_PREFIX + peer for peer in self.peers]
        return [Trial(world, learner, seed) for world in self.worlds for learner in learners
                for seed in self.seeds]

    def assignments(self) -> List[str]:
        """Return the overrides as ``KEY=VALUE`` texts, as ``macn_train --set`` takes them."""
        # JSON is YAML, which is how macn_train reads a --set value.
        return [f'{key}={json.dumps(value)}' for key, value in self.overrides.items()]

    def set_arguments(self) -> List[str]:
        """Return the overrides as ``macn_train`` arguments (``--set KEY=VALUE`` each)."""
        return [argument for assignment in self.assignments()
                for argument in ('--set', assignment)]

    def to_dict(self) -> dict:
        """Plain-JSON form (kept with each trial, compared on resume)."""
        return {**asdict(self), 'worlds': list(self.worlds), 'seeds': list(self.seeds),
                'variants': list(self.variants), 'peers': list(self.peers)}


KEYS = {'worlds', 'variants', 'peers', 'seeds', 'steps', 'episodes', 'num_envs', 'set',
        'eval_episodes'}


def _positive(data: dict, key: str) -> Optional[int]:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise GridError(f'{key} must be an integer >= 1, got {value!r}')
    return value


def _names(data: dict, key: str) -> Tuple[str, ...]:
    value = data.get(key, [])
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(name, str) and name for name in value):
        raise GridError(f'{key} must be a list of names, got {value!r}')
    if len(set(value)) != len(value):
        raise GridError(f'{key} lists a name twice: {value}')
    return tuple(value)


def grid_from_dict(data) -> SweepGrid:
    """Check a parsed grid file and build its :class:`SweepGrid`."""
    if not isinstance(data, dict):
        raise GridError('a grid file is a YAML mapping (worlds, variants, seeds, ...)')
    unknown = sorted(set(data) - KEYS)
    if unknown:
        raise GridError(f'unknown grid keys {unknown}; the keys are {sorted(KEYS)}')
    worlds = _names(data, 'worlds')
    if not worlds:
        raise GridError('worlds must name at least one world')
    variants = _names(data, 'variants')
    try:
        variants = tuple(Variant.parse(name).value for name in variants)
    except ModelError as error:
        raise GridError(str(error)) from None
    peers = _names(data, 'peers')
    if set(peers) - set(PEERS):
        raise GridError(f'unknown peers {sorted(set(peers) - set(PEERS))}; choose from {PEERS}')
    if not variants and not peers:
        raise GridError('a grid needs variants or peers to train')
    seeds = data.get('seeds')
    if not isinstance(seeds, list) or not seeds or len(set(map(repr, seeds))) != len(seeds) or \
            not all(isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0
                    for seed in seeds):
        raise GridError(f'seeds must be a list of distinct integers >= 0, got {seeds!r}')
    steps, episodes = _positive(data, 'steps'), _positive(data, 'episodes')
    if steps is not None and episodes is not None:
        raise GridError('give steps or episodes, not both')
    if peers and steps is None:
        raise GridError('peers train for an env-step budget: give steps')
    overrides = data.get('set', {}) or {}
    if not isinstance(overrides, dict) or not all(isinstance(key, str) for key in overrides):
        raise GridError(f'set must map preset keys to values, got {overrides!r}')
    eval_episodes = data.get('eval_episodes', 50)
    if isinstance(eval_episodes, bool) or not isinstance(eval_episodes, int) or eval_episodes < 0:
        raise GridError(f'eval_episodes must be an integer >= 0, got {eval_episodes!r}')
    return SweepGrid(worlds=worlds, seeds=tuple(seeds), variants=variants, peers=peers,
                     steps=steps, episodes=episodes, num_envs=_positive(data, 'num_envs'),
                     overrides=dict(overrides), eval_episodes=eval_episodes)


def load_grid(path: Path) -> SweepGrid:
    """Read and check the grid file at ``path``."""
    return grid_from_dict(read_yaml(path, GridError))
