"""
The settings of one training run and the YAML presets that hold them.

``params/train_<world>.yaml`` (source tree or installed share directory) is a world's preset; its
keys are the fields of :class:`TrainSettings`, and ``macn_train``'s flags override them.
"""

from dataclasses import asdict, dataclass, field, fields
import math
from pathlib import Path
from typing import NamedTuple, Optional, Tuple
import warnings

from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.params_files import params_dirs, read_yaml
from macn_nav.rl.config import A2CConfig, RLError
from macn_nav.tasks import TASKS

INITIALISATIONS = ('default', 'orthogonal')
"""Values of :attr:`TrainSettings.initialisation`."""

SCHEDULES = ('constant', 'linear')
"""Values of :attr:`TrainSettings.learning_rate_schedule`."""


class Interval(NamedTuple):
    """The numbers a :class:`TrainSettings` field accepts: ``low``..``high``, ends as flagged."""

    low: float
    high: float
    low_open: bool = False
    """``low`` itself is refused."""
    high_open: bool = False
    """``high`` itself is refused."""
    nullable: bool = False
    """``None`` (null in a preset: the setting is off) is accepted too."""

    def check(self, name: str, value) -> None:
        """Raise :class:`TrainError` naming ``name`` unless ``value`` is such a number."""
        if value is None and self.nullable:
            return
        number = not isinstance(value, bool) and isinstance(value, (int, float))
        if not (number and (self.low < value if self.low_open else self.low <= value)
                and (value < self.high if self.high_open else value <= self.high)):
            interval = (f'{"(" if self.low_open else "["}{self.low:g}, {self.high:g}'
                        f'{")" if self.high_open else "]"}')
            null = 'null or ' if self.nullable else ''
            raise TrainError(f'{name} must be {null}a number in {interval}, got {value!r}')


SHARE = Interval(0.0, 1.0)
NUMBER_FIELDS = {
    'a2c_phase_learning_rate': Interval(0.0, math.inf, low_open=True, high_open=True,
                                        nullable=True),
    'success_annealing_from': Interval(0.0, 1.0, high_open=True, nullable=True),
    'reuse_until_success': Interval(0.0, 1.0, low_open=True, nullable=True),
    'collision_reward': Interval(-1e6, 0.0),
    'step_reward': Interval(-1e3, 1e3),
    'route_start_fraction': SHARE,
    'reverse_start_fraction': SHARE,
    'free_start_fraction': SHARE,
    'demonstration_fraction': SHARE,
}
"""The number-valued :class:`TrainSettings` fields and what each accepts."""

RENAMED_KEYS = {'fine_tune_learning_rate': 'a2c_phase_learning_rate'}
"""Old preset keys and their new names; an old key still works, with a deprecation warning."""


class TrainError(ValueError):
    """A training request that cannot be run (bad preset, flag, run directory or resume)."""


@dataclass(frozen=True)
class TrainSettings:
    """One training run; the YAML presets in ``params/train_<world>.yaml`` hold these keys."""

    world: str = 'circuit'
    """World name (:func:`sim_bridge.worlds.get_world`)."""

    start: Optional[Tuple[float, float, float]] = None
    """Map worlds: the start pose ``[x, y, yaw]``; None: the map YAML's ``start``."""

    goal: Optional[Tuple[float, float, float]] = None
    """Map worlds: the goal disc ``[x, y, radius]``; None: the map YAML's ``goal``."""

    variant: str = Variant.MA_AC_AR.value
    """``ac``, ``ac_ar``, ``ma_ac`` or ``ma_ac_ar`` (paper: AC, AC+AR, MA+AC, MA+AC+AR)."""

    episodes: Optional[int] = 4000
    """Stop after this many finished episodes (paper Table I: 4,000); None: use ``steps``."""

    steps: Optional[int] = None
    """Stop after this many environment steps (all envs together); None: use ``episodes``."""

    num_envs: int = 16
    """``B``, simulated robots stepped together (parallel actor-critic)."""

    seed: int = 0
    """Seeds the weights, the action sampling and env ``i`` with ``seed + i``."""

    random_start: bool = True
    """Draw each start pose from the world's start region instead of its fixed start."""

    randomization: str = 'nominal'
    """Simulator randomisation preset (``nominal``, ``reality_gap``, ...)."""

    episode_steps: int = 500
    """Step cap of an episode (paper §IV: 500); smaller only for smoke tests."""

    route_start_fraction: float = 0.0
    """Share of episodes that start at a uniformly drawn point of the world's ``route`` (its
    centre line from start to goal), heading along it: episodes near the goal let the goal
    reward be found and its value spread back (a start curriculum; 0 disables it)."""

    reverse_start_fraction: float = 0.0
    """Share of episodes that start in the world's start region with the heading turned by pi
    (a start curriculum, :class:`~macn_nav.training.starts.StartCurriculum`; 0 disables it):
    the route behind the start (circuit2's long way round, the way past the shelf) is driven
    from the first episodes. Left out of the rolling figures like route starts."""

    free_start_fraction: float = 0.0
    """Share of episodes that start anywhere on the world's free floor, at least 0.35 m from
    every obstacle (the blocker counted) and 0.5 m outside the goal, heading uniform
    (exploring starts, :class:`~macn_nav.training.starts.FreeStarts`; 0 disables it): every
    place and heading is visited without a drawn path. Left out of the rolling figures; the
    three start shares add up to at most 1."""

    imitation_episodes: int = 0
    """Episodes at the start of the run (the imitation phase) in which a privileged teacher
    (:class:`sim_bridge.scripted.PathTeacher`: pure pursuit on the world's teacher path, from
    the true pose) labels every state the policy visits with its action, for the imitation
    term of weight ``a2c.imitation_weight`` (DAgger); afterwards, in the A2C phase, training is
    A2C (+AR) alone. 0: no teacher (the paper's setting)."""

    demonstration_fraction: float = 0.0
    """Share of the imitation episodes that the teacher drives itself (DAgger's mixture
    ``beta``; the policy is labelled and trained on them all the same): they show the policy
    the far side of a detour that its own early mistakes never reach. Not counted in the
    rolling success rate."""

    a2c_phase_learning_rate: Optional[float] = None
    """Adam step size of the A2C phase, once the imitation episodes are over (the paper's 1e-4
    is gentler on a warm-started policy than a fast imitation rate); None keeps
    ``a2c.learning_rate``. Formerly ``fine_tune_learning_rate``."""

    collision_reward: float = 0.0
    """Reward of the step that ends in a collision (the simulator's ``collision_reward``; 0:
    the paper's text, where a crash only ends the episode and so forfeits the +1 per step)."""

    step_reward: float = 1.0
    """Reward of every step that ends without a collision (the simulator's ``step_reward``;
    1: the paper's +1 for staying alive; in [-1e3, 1e3]). With it, circling in place for ever
    is worth ``1 / (1 - gamma)``, 100 at gamma 0.99, against ~144 for circuit2's 300-step detour
    to its +1000 goal."""

    initialisation: str = 'default'
    """``default`` (torch's layer defaults) or ``orthogonal``: orthogonal weights, zero biases,
    the actor's output layer at gain 0.01 and the critic's at 1 (SB3 / PPO practice; not in the
    paper), so the first policy is near uniform and the heads start on the features' scale."""

    learning_rate_schedule: str = 'constant'
    """``constant`` (the paper) or ``linear``: the Adam step size falls linearly from the phase's
    rate to 0 at the end of the budget (episodes or steps; not in the paper), so that a policy
    that has converged is no longer pushed around by the noise of single rollouts."""

    success_annealing_from: Optional[float] = None
    """Rolling success rate above which the step size is scaled down (not in the paper): by
    ``min(1, (1 - s) / (1 - success_annealing_from))`` with ``s`` the rolling success over the
    last ``rolling_window`` start-region episodes (full rate until the window is full), on top
    of ``learning_rate_schedule``; so at 100 % success the weights stand still, and every
    failure gives the update its step size back. Meant for rollout reuse (``a2c.epochs``),
    whose extra steps keep moving a policy that already succeeds. None (default): off; else
    in [0, 1)."""

    reuse_until_success: Optional[float] = None
    """Rolling success rate from which each rollout is used for one plain step again (not in
    the paper): while the last ``rolling_window`` start-region episodes succeed at this rate or
    more, the update runs with ``a2c.epochs`` and ``a2c.minibatches`` 1 (the paper's one A2C step
    per rollout), below it (or before the window is full) as ``a2c`` says. Meant for rollout
    reuse, which learns sooner but whose single updates can swing a policy that already
    succeeds (BENCHMARKS.md, ``bench/update_swings.py``), where one pass per rollout does not.
    None (default): off; else in (0, 1]."""

    checkpoint_every: int = 500
    """Write ``last.safetensors`` and the training state every this many episodes."""

    rolling_window: int = 100
    """Episodes in the rolling success rate / reward (progress bar, CSV, best checkpoint)."""

    a2c: A2CConfig = field(default_factory=A2CConfig)
    """Update hyper-parameters (paper §IV.A: lr 1e-4, 30-step returns, gamma 0.95, ...)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """Model sizes (paper §IV.A: 100 beams as 10 x 10, DNC 64 x 8)."""

    def __post_init__(self):
        Variant.parse(self.variant)
        if (self.episodes is None) == (self.steps is None):
            raise TrainError('give exactly one of episodes and steps')
        for name in ('episodes', 'steps', 'num_envs', 'episode_steps', 'checkpoint_every',
                     'rolling_window'):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 1):
                raise TrainError(f'{name} must be a positive integer, got {value!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise TrainError(f'seed must be an integer >= 0, got {self.seed!r}')
        if isinstance(self.imitation_episodes, bool) or \
                not isinstance(self.imitation_episodes, int) or self.imitation_episodes < 0:
            raise TrainError('imitation_episodes must be an integer >= 0, got '
                             f'{self.imitation_episodes!r}')
        if self.imitation_episodes and self.world not in TASKS:
            raise TrainError(f'world {self.world} has no teacher path for imitation_episodes')
        if self.learning_rate_schedule not in SCHEDULES:
            raise TrainError(f'learning_rate_schedule must be one of {list(SCHEDULES)}, got '
                             f'{self.learning_rate_schedule!r}')
        if self.initialisation not in INITIALISATIONS:
            raise TrainError(f'initialisation must be one of {list(INITIALISATIONS)}, got '
                             f'{self.initialisation!r}')
        for name, interval in NUMBER_FIELDS.items():
            interval.check(name, getattr(self, name))

    def to_dict(self) -> dict:
        """Plain-JSON form (training provenance in the checkpoints)."""
        data = asdict(self)
        data['a2c'], data['model'] = self.a2c.to_dict(), self.model.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict) -> 'TrainSettings':
        """
        Build settings from a preset's mapping; unknown keys raise :class:`TrainError`.

        A key of :data:`RENAMED_KEYS` is read under its new name, with a ``FutureWarning``.
        """
        names = {item.name for item in fields(cls)}
        if not isinstance(data, dict) or not set(data) <= names | set(RENAMED_KEYS):
            raise TrainError(f'preset keys must be among {sorted(names)}, got {data!r}')
        data = dict(data)
        for old, new in RENAMED_KEYS.items():
            if old not in data:
                continue
            if new in data:
                raise TrainError(f'give {new} only (it replaces {old})')
            warnings.warn(f'preset key {old} is deprecated: it is now {new} (the A2C phase after '
                          'the imitation warm start, not on-robot fine-tuning)', FutureWarning,
                          stacklevel=2)
            data[new] = data.pop(old)
        data['a2c'] = A2CConfig.from_dict(data.get('a2c', {}))
        data['model'] = ModelConfig.from_dict({**ModelConfig().to_dict(),
                                               **data.get('model', {})})
        return cls(**data)


def load_preset(path) -> TrainSettings:
    """Read a YAML preset; any problem is a :class:`TrainError` naming the file."""
    data = read_yaml(path, TrainError, 'config')
    try:
        return TrainSettings.from_dict(data if data is not None else {})
    except (TypeError, ModelError, RLError, TrainError) as error:
        raise TrainError(f'config {path}: {error}') from None


def default_preset(world: str) -> Optional[Path]:
    """
    ``params/train_<world>.yaml`` from the source tree or the installed share directory.

    Every ``map:`` world shares ``params/train_map.yaml``.
    """
    name = 'map' if str(world).startswith('map:') else world
    candidates = (folder / f'train_{name}.yaml' for folder in params_dirs())
    return next((path for path in candidates if path.is_file()), None)
