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

UNBOUNDED = ('far_range', 'angular_limit')
"""Fields whose default, ``inf``, means that the effect never sets in."""

FAILED_ECHO = 0.0
"""
The range a Hokuyo URG driver reports for a beam whose echo failed (CCNY log: 12,699 readings of 0
and 643 error codes of 6-15 mm, all below ``range_min``). Too close to a REP 117 reader, yet not
``-inf``, the value that says a real obstacle is closer than ``range_min``: ``goal_checker``
counts only ``-inf`` and trusted readings as collisions, as it would on the real robot.
"""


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

    scan_noise_per_metre: float = 0.0
    """Growth of the range noise with range: a beam at true range ``r`` gets Gaussian noise of
    standard deviation ``scan_noise + scan_noise_per_metre * r`` metres."""

    too_close: float = 0.0
    """Probability that a beam whose true range is below ``far_range`` reads 0 m, per beam and
    scan: a Hokuyo URG driver reports a failed echo as 0 m (:data:`FAILED_ECHO`), which the
    policy's adapter (:mod:`macn_nav.scan`) reads as too close, an obstacle at the sensor."""

    far_too_close: float = 0.0
    """The same probability for beams at or beyond ``far_range``, no returns (``+inf``)
    included: weak echoes from far surfaces fail more often."""

    far_range: float = math.inf
    """True range in metres from which ``far_too_close`` applies instead of ``too_close``."""

    angular_deadband: float = 0.0
    """Dead zone of the executed angular rate in rad/s, after gain and bias: ``|w|`` shrinks
    by this much and rates inside it are not executed, ``w -> sign(w) max(|w| - deadband, 0)``
    (a stepper drive that needs a least step-rate difference between its wheels to turn)."""

    angular_limit: float = math.inf
    """Largest executed ``|angular rate|`` in rad/s (saturation), after the dead zone."""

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
            elif field.name in UNBOUNDED:
                if not (value > 0.0):
                    raise SimError(f'{field.name} must be > 0 (inf: none), got {value!r}')
            elif not (math.isfinite(value) and value >= 0.0):
                raise SimError(f'{field.name} must be finite and >= 0, got {value!r}')
        if max(self.dropout, self.wheel_slip, self.too_close, self.far_too_close) > 1.0:
            raise SimError('dropout, wheel_slip, too_close and far_too_close are '
                           'probabilities/fractions in [0, 1]')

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

    def turn(self, angular: np.ndarray) -> np.ndarray:
        """Return the rates executed for ``angular`` (after gain and bias): dead zone, limit."""
        if self.angular_deadband:
            angular = np.sign(angular) * np.maximum(np.abs(angular) - self.angular_deadband,
                                                    0.0)
        if self.angular_limit < math.inf:
            angular = np.clip(angular, -self.angular_limit, self.angular_limit)
        return angular

    @property
    def corrupts_scans(self) -> bool:
        """Whether :meth:`corrupt` changes a scan at all."""
        return bool(self.scan_noise or self.scan_noise_per_metre or self.dropout
                    or self.too_close or self.far_too_close)

    def corrupt(self, ranges: np.ndarray, rng, spec) -> np.ndarray:
        """
        Noisy copy of REP 117 ``ranges`` ``(beams,)`` as the lidar would report them.

        In this order: range noise, dropouts (``+inf``), failed echoes (:data:`FAILED_ECHO`, by
        the true range in ``ranges``); each draws from ``rng`` only when its field is set.
        """
        if not self.corrupts_scans:
            return ranges
        noisy = ranges.copy()
        finite = np.isfinite(noisy)
        if self.scan_noise or self.scan_noise_per_metre:
            noisy[finite] += rng.normal(
                0.0, self.scan_noise + self.scan_noise_per_metre * ranges[finite])
            noisy[finite & (noisy > spec.range_max)] = np.inf
            noisy[finite & (noisy < spec.range_min)] = -np.inf
        if self.dropout:
            noisy[rng.random(noisy.shape) < self.dropout] = np.inf
        if self.too_close or self.far_too_close:
            chance = np.where(ranges >= self.far_range, self.far_too_close, self.too_close)
            noisy[rng.random(noisy.shape) < chance] = FAILED_ECHO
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
    'real_scarab': Randomization(
        command_latency=(1, 2), wheel_slip=0.1, angular_deadband=0.1, angular_limit=0.8,
        scan_noise=0.009, too_close=0.055, far_too_close=0.72, far_range=3.5),
}
"""
Named randomisations; ``real_scarab`` (with the ``lab`` world) is the stand-in real robot of the
fine-tuning work, ``reality_gap`` the older, milder one.

``real_scarab``, the paper's Scarab (§V.C: stepper motors, a Hokuyo URG, 30 x 28 x 20 cm and
8 kg, the body of :class:`macn_nav.robot.ScarabConfig`), number by number:

* lidar, measured on the CCNY Hokuyo URG-04LX log (``python bench/hokuyo_errors.py``,
  :mod:`sim_bridge.lidar_errors`): ``scan_noise`` 0.009 m, the fitted intercept of the beams'
  spread while the robot stood still (medians 4-14 mm per 0.5 m range bin over 0.5-3 m);
  ``scan_noise_per_metre`` stays 0, the fitted slope being -0.0003; ``dropout`` stays 0, the log
  has no reading above ``range_max`` and none infinite (the driver reports a failed echo as 0 m,
  which the adapter reads as too close); ``too_close`` 0.055 and ``far_too_close`` 0.72 with
  ``far_range`` 3.5 m, the too-close rates of the model's 100 bins (7.2 % of all of them) below
  and from the range where every 0.5 m bin fails more than half the time;
* command latency 1-2 steps: 100-200 ms between a command and the wheels (an assumption, the
  issue's figure; the paper gives only the 10 Hz command and scan rates);
* stepper drive, assumptions (the paper names stepper motors, no figures): a 0.1 rad/s dead zone
  of the turn rate, turning limited to 0.8 rad/s, up to 10 % of a step's motion lost to slip.

Not modelled: the log's too-close bins persist (82 % are too close again in the next scan, in
runs of ~2 bins); here each bin fails independently in each scan.
"""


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
