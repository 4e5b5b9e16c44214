"""
The discrete action set: a constant forward speed plus one of N angular rates (paper §IV).

An action index ``i`` means the command ``(linear.x, angular.z) = (forward_speed,
angular_rates[i])``, held for one control period. Twists are handled as plain numbers here so that
the core stays free of rclpy; ``macn_nav.nodes.messages`` builds the message.
"""

from dataclasses import dataclass
import math
import operator
from typing import Tuple


class ActionSetError(ValueError):
    """An action set definition or an action index that cannot be used."""


@dataclass(frozen=True)
class ActionSet:
    """Constant forward speed and the discrete angular rates the policy chooses between."""

    forward_speed: float = 0.2
    """Linear velocity in m/s sent with every action (DESIGN §4: 0.2 m/s)."""

    angular_rates: Tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    """Angular velocities in rad/s, one per action, counter-clockwise positive (REP 103)."""

    def __post_init__(self):
        rates = tuple(float(rate) for rate in self.angular_rates)
        object.__setattr__(self, 'angular_rates', rates)
        if not math.isfinite(self.forward_speed) or abs(self.forward_speed) > 5.0:
            raise ActionSetError(f'forward_speed must be finite, |v| <= 5 m/s, got '
                                 f'{self.forward_speed!r}')
        if not 2 <= len(rates) <= 64:
            raise ActionSetError(f'need 2 to 64 angular rates, got {len(rates)}')
        if not all(math.isfinite(rate) and abs(rate) <= 10.0 for rate in rates):
            raise ActionSetError(f'angular rates must be finite, |w| <= 10 rad/s: {rates}')
        if len(set(rates)) != len(rates):
            raise ActionSetError(f'angular rates must be distinct: {rates}')

    def __len__(self) -> int:
        return len(self.angular_rates)

    def command(self, index: int) -> Tuple[float, float]:
        """``(linear_x, angular_z)`` for action ``index``."""
        try:
            index = operator.index(index)
        except TypeError as error:
            raise ActionSetError(f'action index must be an integer, got {index!r}') from error
        if not 0 <= index < len(self):
            raise ActionSetError(f'action {index} outside 0..{len(self) - 1}')
        return self.forward_speed, self.angular_rates[index]

    def nearest(self, linear_x: float, angular_z: float) -> int:
        """
        Index of the action closest to a commanded Twist (by angular rate; ties -> lower).

        The forward speed is the same for every action, so only the angular rate decides.
        Non-finite rates have no nearest action and raise :class:`ActionSetError`.
        """
        if not (math.isfinite(linear_x) and math.isfinite(angular_z)):
            raise ActionSetError(f'twist ({linear_x}, {angular_z}) is not finite')
        distances = [abs(rate - angular_z) for rate in self.angular_rates]
        return distances.index(min(distances))

    def to_dict(self) -> dict:
        """Plain-JSON form, for checkpoint metadata and parameters."""
        return {'forward_speed': self.forward_speed, 'angular_rates': list(self.angular_rates)}

    @classmethod
    def from_dict(cls, data: dict) -> 'ActionSet':
        """Inverse of :meth:`to_dict`; other keys raise :class:`ActionSetError`."""
        if not isinstance(data, dict) or set(data) != {'forward_speed', 'angular_rates'}:
            raise ActionSetError(f'action set must have forward_speed and angular_rates: {data!r}')
        return cls(float(data['forward_speed']), tuple(data['angular_rates']))
