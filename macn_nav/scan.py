"""
Lidar adapter: the fields of any ``sensor_msgs/LaserScan`` -> the model's fixed input.

The model always sees ``ScanSpec.beams`` numbers in ``[0, 1]`` (paper §IV.A: a 100-point scan later
reshaped to 10 x 10). Output beam ``i`` covers the angular bin centred on
``ScanSpec.angles()[i]`` (angles in the sensor frame, counter-clockwise, 0 straight ahead, as in
REP 103), of width ``fov / beams``. Each bin takes the *nearest* usable reading of the source
beams that fall into it, because a conservative (short) range is the safe error for a robot.

Reading classes (REP 117), per source beam:

* valid: finite and inside ``[range_min, range_max]`` of the message -> ``range / spec.range_max``;
* no return: ``+inf`` or a finite value above ``range_max`` -> ``1.0`` (nothing seen);
* too close: ``-inf`` or a non-negative value below ``range_min`` -> ``0.0`` (obstacle at the
  sensor);
* invalid: ``NaN`` or a negative value -> ignored; a bin with only invalid readings is
  "no return", since the sensor told us nothing there.

A bin with no source beam inside it takes the nearest source beam when that beam is within half a
source increment of the bin (sparse scanners); bins outside the sensor's field of view are
"no return". Unusable scans raise :class:`ScanError`; nothing else ever escapes. A scan is
unusable when its geometry is, and also when it is too blind to trust (:class:`ScanHealth`,
:class:`ScanLimits`): no reading inside the model's field of view; more than
``max_invalid_share`` of those readings invalid, since the "no return" they become would show a
dead lidar as open space; or more than ``max_too_close_share`` of them too close, since a covered
window or a driver that reports every reading as 0 would show walls at the sensor all around.
"""

from dataclasses import asdict, dataclass
import math
from typing import NamedTuple, Optional, Tuple

import numpy as np

NO_RETURN = 1.0
"""Normalised value of a beam that saw nothing within range."""

TOO_CLOSE = 0.0
"""Normalised value of a beam whose obstacle is closer than the sensor can measure."""

MIN_SOURCE_BEAMS = 10
MAX_SOURCE_BEAMS = 4000

MAX_INVALID_SHARE = 0.5
"""
Default largest share of invalid readings (NaN, negative) inside the model's field of view.

Measured on the real logs in ``../shared/data/real_scans``: the SICK logs (Intel lab, 910 scans;
MIT CSAIL, 686 scans) have no invalid reading, and neither has the Hokuyo URG-04LX bag (CCNY, 360
scans), but its driver passes errors through as 0 or error codes below ``range_min``: 5.4 % of the
readings on average, 13.7 % in its worst scan. A driver that reported those as NaN would show at
most 13.7 % invalid; 0.5 accepts that with a factor 3.6 to spare and refuses a lidar blind in half
its view or more (all NaN: a lost window, a dead or disconnected sensor).
"""

MAX_TOO_CLOSE_SHARE = 0.5
"""
Default largest share of too-close readings (``-inf``, below ``range_min``) in the model's view.

Measured on the same real logs: the SICK logs have no too-close reading; the Hokuyo URG-04LX bag
(CCNY), whose driver reports its errors as 0 or codes below ``range_min``, has 5.4 % on average,
13.0 % at the 99th percentile and 13.7 % in its worst scan. 0.5 accepts that with a factor 3.6 to
spare and refuses a lidar that sees a wall at the sensor in half its view or more (all 0 or all
``-inf``: a covered window, a driver fault), on which the robot would otherwise drive on.
"""


class ScanError(ValueError):
    """A scan that cannot be turned into model input; the message says what is wrong."""


@dataclass(frozen=True)
class ScanLimits:
    """How blind a scan may be before :meth:`ScanHealth.refusal` refuses it; shares in [0, 1]."""

    max_invalid_share: float = MAX_INVALID_SHARE
    """Largest share of the readings inside the model's field of view that may be invalid."""

    max_too_close_share: float = MAX_TOO_CLOSE_SHARE
    """Largest share of the readings inside the model's field of view that may be too close."""

    def __post_init__(self):
        for name, share in asdict(self).items():
            if not 0.0 <= share <= 1.0:
                raise ScanError(f'{name} must be in [0, 1], got {share!r}')


ACCEPT_EVERY_SCAN = ScanLimits(max_invalid_share=1.0, max_too_close_share=1.0)
"""
Limits for scans the policy already decided on (learner, learning from a bag, evaluating one).

The policy may have run with any limits, so these refuse only what it refuses under all of them:
a scan without one reading inside the model's view, or with only invalid readings there.
"""


@dataclass(frozen=True)
class ScanSpec:
    """What the model expects from the lidar; saved in every checkpoint."""

    beams: int = 100
    """Number of model input beams (paper: 100, reshaped to 10 x 10)."""

    fov: float = math.radians(240.0)
    """Field of view in radians, centred straight ahead (Hokuyo URG-04LX: 240 degrees)."""

    range_min: float = 0.02
    """Shortest measurable range in metres (URG-04LX: 0.02 m)."""

    range_max: float = 5.6
    """Range in metres that normalises to 1.0 (URG-04LX: 5.6 m)."""

    def __post_init__(self):
        if not (isinstance(self.beams, (int, np.integer)) and 1 <= self.beams <= 4096):
            raise ScanError(f'ScanSpec.beams must be an integer in [1, 4096], got {self.beams!r}')
        if not (math.isfinite(self.fov) and 0.0 < self.fov <= 2.0 * math.pi):
            raise ScanError(f'ScanSpec.fov must be in (0, 2*pi] radians, got {self.fov!r}')
        if not (math.isfinite(self.range_min) and math.isfinite(self.range_max)
                and 0.0 <= self.range_min < self.range_max):
            raise ScanError('ScanSpec needs finite 0 <= range_min < range_max, got '
                            f'{self.range_min!r}, {self.range_max!r}')

    @property
    def increment(self) -> float:
        """Angular width of one output bin in radians."""
        return self.fov / self.beams

    def angles(self) -> np.ndarray:
        """Bin centre angles, shape ``(beams,)``, ascending from ``-fov/2 + increment/2``."""
        return -0.5 * self.fov + (np.arange(self.beams) + 0.5) * self.increment

    @property
    def angle_min(self) -> float:
        """``angle_min`` of a LaserScan whose beams are exactly this spec's bins."""
        return float(-0.5 * self.fov + 0.5 * self.increment)

    def to_dict(self) -> dict:
        """Plain-JSON form, for checkpoint metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> 'ScanSpec':
        """Inverse of :meth:`to_dict`; unknown or missing keys raise :class:`ScanError`."""
        expected = set(cls.__dataclass_fields__)
        if not isinstance(data, dict) or set(data) != expected:
            raise ScanError(f'scan spec needs exactly the keys {sorted(expected)}: {data!r}')
        return cls(beams=int(data['beams']), fov=float(data['fov']),
                   range_min=float(data['range_min']), range_max=float(data['range_max']))


def _finite_number(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ScanError(f'{name} must be a number, got {value!r}') from error
    if not math.isfinite(number):
        raise ScanError(f'{name} must be finite, got {number!r}')
    return number


def _ranges_array(ranges) -> np.ndarray:
    try:
        values = np.asarray(ranges, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ScanError(f'ranges must be a sequence of numbers: {error}') from error
    if values.ndim != 1:
        raise ScanError(f'ranges must be one-dimensional, got shape {values.shape}')
    if not MIN_SOURCE_BEAMS <= values.size <= MAX_SOURCE_BEAMS:
        raise ScanError(f'scan has {values.size} beams; supported are {MIN_SOURCE_BEAMS} to '
                        f'{MAX_SOURCE_BEAMS}')
    return values


def _check_geometry(count, angle_min, angle_max, angle_increment, range_min, range_max):
    if angle_increment == 0.0:
        raise ScanError('angle_increment is 0: beam directions are undefined')
    if not 0.0 <= range_min < range_max:
        raise ScanError(f'need 0 <= range_min < range_max, got {range_min} and {range_max}')
    if abs(angle_increment) * (count - 1) > 2.0 * math.pi + 1e-6:
        raise ScanError(f'{count} beams at increment {angle_increment} span more than a turn')
    if angle_max is not None:
        # Drivers differ on whether angle_max is the last beam or one past it; allow both.
        spanned = (angle_max - angle_min) / angle_increment
        if not (count - 2.0 - 1e-3 <= spanned <= count + 1e-3):
            raise ScanError(
                f'{count} ranges do not match angle_min {angle_min}, angle_max {angle_max} and '
                f'angle_increment {angle_increment} (they imply {spanned + 1:.1f} beams)')


class ReadingClasses(NamedTuple):
    """Boolean masks, one entry per source reading, of the REP 117 classes (module docstring)."""

    valid: np.ndarray
    """Finite and inside the message's ``[range_min, range_max]``."""

    no_return: np.ndarray
    """``+inf``, or finite above ``range_max``."""

    too_close: np.ndarray
    """``-inf``, or non-negative below ``range_min``."""

    invalid: np.ndarray
    """``NaN`` or negative."""


def classify_readings(ranges, range_min, range_max) -> ReadingClasses:
    """Sort each reading of ``ranges`` into valid / no return / too close / invalid."""
    values = np.asarray(ranges, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        finite = np.isfinite(values)
        return ReadingClasses(
            valid=finite & (values >= range_min) & (values <= range_max),
            no_return=(values == np.inf) | (finite & (values > range_max)),
            too_close=(values == -np.inf) | (finite & (values >= 0.0) & (values < range_min)),
            invalid=np.isnan(values) | (finite & (values < 0.0)))


class ScanHealth(NamedTuple):
    """How much of the model's field of view one scan really measured."""

    readings: int
    """Source readings whose direction falls inside the model's field of view."""

    invalid: int
    """Of those, the invalid ones (``NaN`` or negative)."""

    too_close: int
    """Of those, the too close ones (Hokuyo drivers also report their errors as 0, "too close")."""

    coverage: float
    """Share of the model's bins that a source reading falls into or lends its value to."""

    @property
    def invalid_share(self) -> float:
        """Share of :attr:`readings` that are invalid; 1.0 when there is no reading."""
        return self.invalid / self.readings if self.readings else 1.0

    @property
    def too_close_share(self) -> float:
        """Share of :attr:`readings` that are too close; 0.0 when there is no reading."""
        return self.too_close / self.readings if self.readings else 0.0

    def refusal(self, limits: ScanLimits = ScanLimits()) -> Optional[str]:
        """
        Why the scan is too blind to drive on, or None when it can be trusted.

        Refused: no reading in view; invalid or too-close readings above their own limit; or both
        together above the larger of the two limits.
        """
        if not self.readings:
            return "no reading falls inside the model's field of view"
        if self.invalid == self.readings or self.invalid_share > limits.max_invalid_share:
            return (f'too many invalid readings: {self.invalid} of the {self.readings} inside the '
                    f"model's field of view ({self.invalid_share:.1%}) are NaN or negative, "
                    f'more than max_invalid_share {limits.max_invalid_share:g} allows')
        if self.too_close_share > limits.max_too_close_share:
            return (f'too many too-close readings: {self.too_close} of the {self.readings} inside '
                    f"the model's field of view ({self.too_close_share:.1%}) are below range_min "
                    f'or -inf, more than max_too_close_share {limits.max_too_close_share:g} '
                    'allows')
        # Each share within its limit can still leave little measured: 45 % NaN and 45 % zeros.
        unmeasured = self.invalid + self.too_close
        limit = max(limits.max_invalid_share, limits.max_too_close_share)
        if unmeasured / self.readings > limit:
            return (f'too few measured readings: {unmeasured} of the {self.readings} inside the '
                    f"model's field of view ({unmeasured / self.readings:.1%}) are invalid or too "
                    f'close, more than the larger limit {limit:g} allows')
        return None


def _normalise_readings(values, classes: ReadingClasses, spec):
    """Map each source reading to its normalised value, ``NaN`` for invalid ones."""
    normalised = np.full(values.shape, np.nan)
    normalised[classes.valid] = np.clip(values[classes.valid] / spec.range_max, 0.0, 1.0)
    normalised[classes.no_return] = NO_RETURN
    normalised[classes.too_close] = TOO_CLOSE
    return normalised


def adapt_scan(ranges, angle_min, angle_increment, range_min, range_max,
               spec: ScanSpec = ScanSpec(), angle_max=None) -> Tuple[np.ndarray, ScanHealth]:
    """
    Resample one scan onto ``spec``'s bins and measure its health, without judging it.

    Same arguments as :func:`scan_to_input`, which refuses what :meth:`ScanHealth.refusal`
    names; this form is for tools that report on a scan whatever its health (``scan_doctor``).

    :returns: the model input (as :func:`scan_to_input`) and the scan's :class:`ScanHealth`.
    :raises ScanError: for a scan whose geometry is unusable.
    """
    values = _ranges_array(ranges)
    angle_min = _finite_number('angle_min', angle_min)
    angle_increment = _finite_number('angle_increment', angle_increment)
    range_min = _finite_number('range_min', range_min)
    range_max = _finite_number('range_max', range_max)
    if angle_max is not None:
        angle_max = _finite_number('angle_max', angle_max)
    _check_geometry(values.size, angle_min, angle_max, angle_increment, range_min, range_max)

    classes = classify_readings(values, range_min, range_max)
    readings = _normalise_readings(values, classes, spec)
    source_angles = angle_min + angle_increment * np.arange(values.size)
    # Wrap into [-pi, pi) so that scanners reporting 0..2*pi still line up with the spec.
    source_angles = np.mod(source_angles + math.pi, 2.0 * math.pi) - math.pi

    bins = np.floor((source_angles + 0.5 * spec.fov) / spec.increment).astype(np.int64)
    inside = (bins >= 0) & (bins < spec.beams)
    # Nearest usable reading per bin: min over valid readings; NaN (invalid) readings skipped.
    nearest = np.full(spec.beams, np.inf)
    usable = inside & ~classes.invalid
    np.minimum.at(nearest, bins[usable], readings[usable])
    covered = np.zeros(spec.beams, dtype=bool)
    covered[bins[inside]] = True

    output = np.where(np.isfinite(nearest), nearest, NO_RETURN)
    # Bins no source beam fell into: borrow the nearest beam if it is close enough in angle.
    empty = np.flatnonzero(~covered)
    if empty.size:
        centres = spec.angles()[empty]
        gap = np.abs(np.angle(np.exp(1j * (centres[:, None] - source_angles[None, :]))))
        closest = np.argmin(gap, axis=1)
        close_enough = gap[np.arange(empty.size), closest] <= 0.5 * abs(angle_increment) + 1e-9
        borrowed = readings[closest]
        fill = close_enough & ~np.isnan(borrowed)
        output[empty[fill]] = borrowed[fill]
        covered[empty[close_enough]] = True
    health = ScanHealth(
        readings=int(np.count_nonzero(inside)),
        invalid=int(np.count_nonzero(inside & classes.invalid)),
        too_close=int(np.count_nonzero(inside & classes.too_close)),
        coverage=float(np.mean(covered)))
    return output.astype(np.float32), health


def scan_to_input(ranges, angle_min, angle_increment, range_min, range_max,
                  spec: ScanSpec = ScanSpec(), angle_max=None,
                  limits: ScanLimits = ScanLimits()) -> np.ndarray:
    """
    Resample one scan onto ``spec``'s bins and normalise it.

    :param ranges: the scan's ``ranges`` (any sequence of numbers, 10 to 4000 of them).
    :param angle_min: angle of ``ranges[0]`` in radians.
    :param angle_increment: angle between consecutive beams (negative for clockwise scanners).
    :param range_min: the message's ``range_min`` in metres.
    :param range_max: the message's ``range_max`` in metres.
    :param spec: what the model expects.
    :param angle_max: the message's ``angle_max``; when given it must agree with the beam count.
    :param limits: how many of the readings inside the model's field of view may be invalid or
        too close (see :data:`MAX_INVALID_SHARE`, :data:`MAX_TOO_CLOSE_SHARE`); a scan with no
        valid, no return or too close reading there is refused whatever the limits.
    :returns: float32 array, shape ``(spec.beams,)``, every value finite and in ``[0, 1]``.
    :raises ScanError: for an unusable scan, with a message that says what is wrong.
    """
    model_input, health = adapt_scan(ranges, angle_min, angle_increment, range_min, range_max,
                                     spec, angle_max)
    refusal = health.refusal(limits)
    if refusal is not None:
        raise ScanError(refusal)
    return model_input


def laserscan_fields(msg) -> dict:
    """Keyword arguments of :func:`scan_to_input` read off a LaserScan-like object."""
    return {
        'ranges': msg.ranges,
        'angle_min': msg.angle_min,
        'angle_max': msg.angle_max,
        'angle_increment': msg.angle_increment,
        'range_min': msg.range_min,
        'range_max': msg.range_max,
    }


def input_as_grid(model_input: np.ndarray, rows: int = 10) -> np.ndarray:
    """Reshape ``(..., beams)`` to ``(..., rows, beams // rows)`` for the paper's encoder."""
    beams = model_input.shape[-1]
    if beams % rows:
        raise ScanError(f'{beams} beams cannot be reshaped into {rows} rows')
    return model_input.reshape(*model_input.shape[:-1], rows, beams // rows)
