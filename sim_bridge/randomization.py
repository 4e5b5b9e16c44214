"""
Domain randomisation of actuators and lidar, and the named presets.

Per episode a :class:`Randomization` draws an :class:`EpisodeDynamics` (gains, biases,
latencies); per step it adds wheel slip and scan noise/dropouts. ``nominal`` changes nothing.
``reality_gap`` is a fixed-direction mismatch that stands in for the real Scarab in fine-tuning
(sluggish, under-turning actuators with a drift, one step of command latency, a noisy lidar with
dropouts, wheel slip). ``domain_randomization`` spreads the same effects around nominal for
training robust policies.
"""

from dataclasses import asdict, dataclass, fields
import math
from typing import NamedTuple, Tuple

import numpy as np
from sim_bridge.geometry import SimError


class EpisodeDynamics(NamedTuple):
    """Actuator and sensor parameters drawn for one episode."""

    linear_gain: float
    """Factor on the commanded linear speed."""

    angular_gain: float
    """Factor on the commanded angular rate."""

    linear_bias: float
    """Added to the linear speed, m/s."""

    angular_bias: float
    """Added to the angular rate, rad/s (a drift)."""

    command_latency: int
    """Control steps between a command and its effect."""

    scan_latency: int
    """Control steps between a scan and its delivery."""


@dataclass(frozen=True)
class Randomization:
    """Ranges (uniform, inclusive) of actuator and lidar effects; defaults change nothing."""

    linear_gain: Tuple[float, float] = (1.0, 1.0)
    """Per-episode factor on linear speed."""

    angular_gain: Tuple[float, float] = (1.0, 1.0)
    """Per-episode factor on angular rate."""

    linear_bias: Tuple[float, float] = (0.0, 0.0)
    """Per-episode offset on linear speed in m/s."""

    angular_bias: Tuple[float, float] = (0.0, 0.0)
    """Per-episode offset on angular rate in rad/s."""

    command_latency: Tuple[int, int] = (0, 0)
    """Per-episode command delay in control steps (integers)."""

    scan_latency: Tuple[int, int] = (0, 0)
    """Per-episode scan delay in control steps (integers)."""

    scan_noise: float = 0.0
    """Standard deviation of Gaussian range noise in metres, per beam and scan."""

    dropout: float = 0.0
    """Probability that a beam reports no return (+inf), per beam and scan."""

    wheel_slip: float = 0.0
    """Largest fraction of the commanded motion lost per step (uniform per step)."""

    def __post_init__(self):
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, tuple):
                if len(value) != 2 or not all(math.isfinite(v) for v in value) \
                        or value[0] > value[1]:
                    raise SimError(f'{field.name} must be a (low, high) range, got {value!r}')
                if field.name.endswith('latency') and not (
                        all(float(v).is_integer() and 0 <= v <= 50 for v in value)):
                    raise SimError(f'{field.name} must be integers in [0, 50], got {value!r}')
            elif not (math.isfinite(value) and value >= 0.0):
                raise SimError(f'{field.name} must be finite and >= 0, got {value!r}')
        if self.dropout > 1.0 or self.wheel_slip > 1.0:
            raise SimError('dropout and wheel_slip are probabilities/fractions in [0, 1]')

    @property
    def max_command_latency(self) -> int:
        """Longest command delay this randomisation can draw."""
        return int(self.command_latency[1])

    @property
    def max_scan_latency(self) -> int:
        """Longest scan delay this randomisation can draw."""
        return int(self.scan_latency[1])

    def sample(self, rng) -> EpisodeDynamics:
        """Draw one episode's parameters with the numpy generator ``rng``."""
        return EpisodeDynamics(
            float(rng.uniform(*self.linear_gain)), float(rng.uniform(*self.angular_gain)),
            float(rng.uniform(*self.linear_bias)), float(rng.uniform(*self.angular_bias)),
            int(rng.integers(self.command_latency[0], self.command_latency[1] + 1)),
            int(rng.integers(self.scan_latency[0], self.scan_latency[1] + 1)))

    def slip_factor(self, rng) -> float:
        """Fraction of this step's motion that happens (1 without slip)."""
        return 1.0 - float(rng.uniform(0.0, self.wheel_slip)) if self.wheel_slip else 1.0

    def corrupt(self, ranges: np.ndarray, rng, spec) -> np.ndarray:
        """Noisy copy of REP 117 ``ranges`` ``(beams,)`` as the lidar would report them."""
        if not (self.scan_noise or self.dropout):
            return ranges
        noisy = ranges.copy()
        finite = np.isfinite(noisy)
        if self.scan_noise:
            noisy[finite] += rng.normal(0.0, self.scan_noise, int(finite.sum()))
            noisy[finite & (noisy > spec.range_max)] = np.inf
            noisy[finite & (noisy < spec.range_min)] = -np.inf
        if self.dropout:
            noisy[rng.random(noisy.shape) < self.dropout] = np.inf
        return noisy

    def to_dict(self) -> dict:
        """Plain form for logs and checkpoint metadata."""
        return asdict(self)


PRESETS = {
    'nominal': Randomization(),
    'reality_gap': Randomization(
        linear_gain=(0.85, 0.92), angular_gain=(0.75, 0.85), angular_bias=(0.03, 0.06),
        command_latency=(1, 1), scan_latency=(0, 1), scan_noise=0.015, dropout=0.02,
        wheel_slip=0.1),
    'domain_randomization': Randomization(
        linear_gain=(0.8, 1.1), angular_gain=(0.7, 1.2), linear_bias=(-0.02, 0.02),
        angular_bias=(-0.08, 0.08), command_latency=(0, 2), scan_latency=(0, 1),
        scan_noise=0.02, dropout=0.03, wheel_slip=0.15),
}
"""Named randomisations; ``reality_gap`` is the stand-in real robot of the fine-tuning work."""


def get_randomization(value) -> Randomization:
    """Return a preset by name, a :class:`Randomization` as is, or one made from a dict."""
    if isinstance(value, Randomization):
        return value
    if isinstance(value, str):
        if value not in PRESETS:
            raise SimError(f'unknown randomization {value!r}; presets: {sorted(PRESETS)}')
        return PRESETS[value]
    if isinstance(value, dict):
        known = {field.name for field in fields(Randomization)}
        if not set(value) <= known:
            raise SimError(f'unknown randomization fields {sorted(set(value) - known)}')
        return Randomization(**{key: tuple(item) if isinstance(item, list) else item
                                for key, item in value.items()})
    raise SimError(f'randomization must be a preset name, a Randomization or a dict, got '
                   f'{value!r}')
