"""
The simulated lidar: one ray per model input bin, cast with pybullet ``rayTestBatch``.

Beam ``i`` points at ``ScanSpec.angles()[i]`` relative to the robot heading, so a simulated
LaserScan has ``angle_min = spec.angle_min``, ``angle_increment = spec.increment`` and
``spec.beams`` ranges, and the model input is exactly
``scan_to_input(ranges, spec.angle_min, spec.increment, spec.range_min, spec.range_max, spec)``;
:func:`normalise_ranges` computes the same numbers for a whole batch at once.

Ranges follow REP 117: a hit within ``[range_min, range_max]`` is its distance, ``+inf`` means no
return within ``range_max``, ``-inf`` a hit closer than ``range_min``.
"""

from operator import itemgetter

from macn_nav.scan import NO_RETURN, ScanSpec, TOO_CLOSE
import numpy as np

HIT_FRACTION = itemgetter(2)  # rayTestBatch result: (object, link, fraction, position, normal)
MAX_RAYS_PER_CALL = 16383
"""One less than pybullet's ``MAX_RAY_INTERSECTION_BATCH_SIZE`` (16384), the most rays one
``rayTestBatch`` casts: a batch of 16384 returns no result at all. Larger batches are split."""


class Lidar:
    """Casts ``spec.beams`` rays per robot pose in one pybullet client."""

    def __init__(self, client, spec: ScanSpec, height: float, forward: float, threads: int = 1):
        """Rays start ``forward`` m ahead of the pose, ``height`` m above the floor."""
        self.spec = spec
        self._client = client
        self._reach_cos = spec.range_max * np.cos(spec.angles())
        self._reach_sin = spec.range_max * np.sin(spec.angles())
        self._height = height
        self._forward = forward
        self._threads = threads
        self._rays = np.full((2, 0, spec.beams, 3), height)  # start/end buffers, per batch size

    def cast(self, poses: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """
        REP 117 ranges ``(B, beams)`` for ``poses`` ``(B, 3)``.

        ``masks`` ``(B,)``: the pybullet collision groups each robot's rays may hit (that is how a
        robot sees its episode's optional obstacles and never another robot).
        """
        count, beams = len(poses), self.spec.beams
        if self._rays.shape[1] != count:
            self._rays = np.full((2, count, beams, 3), self._height)
        starts, ends = self._rays
        cos, sin = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        origin_x = poses[:, 0:1] + self._forward * cos
        origin_y = poses[:, 1:2] + self._forward * sin
        starts[:, :, 0] = origin_x
        starts[:, :, 1] = origin_y
        # Beam directions rotated by the heading: cos(yaw + a), sin(yaw + a) by the sum rule.
        ends[:, :, 0] = origin_x + cos * self._reach_cos - sin * self._reach_sin
        ends[:, :, 1] = origin_y + sin * self._reach_cos + cos * self._reach_sin
        if (masks == masks[0]).all():
            fractions = self._fractions(starts.reshape(-1, 3), ends.reshape(-1, 3),
                                        int(masks[0])).reshape(count, beams)
        else:
            fractions = np.empty((count, beams))
            for mask in np.unique(masks):
                rows = np.flatnonzero(masks == mask)
                fractions[rows] = self._fractions(starts[rows].reshape(-1, 3),
                                                  ends[rows].reshape(-1, 3),
                                                  int(mask)).reshape(len(rows), beams)
        range_max = self.spec.range_max
        ranges = np.where(fractions < 1.0, fractions * range_max, np.inf)
        ranges[ranges < self.spec.range_min] = -np.inf
        return ranges

    def _fractions(self, starts, ends, mask):
        """Hit fraction of each ray; 1.0 for a miss."""
        out = np.empty(len(starts))
        for first in range(0, len(starts), MAX_RAYS_PER_CALL):
            last = min(first + MAX_RAYS_PER_CALL, len(starts))
            results = self._client.rayTestBatch(starts[first:last], ends[first:last],
                                                numThreads=self._threads,
                                                collisionFilterMask=mask)
            # A miss reports fraction 1.0 (object -1); a hit exactly at range_max is as good as
            # no return, so the fraction alone decides and the tuples are read only once.
            out[first:last] = np.fromiter(map(HIT_FRACTION, results), dtype=np.float64,
                                          count=last - first)
        return out


def normalise_ranges(ranges: np.ndarray, spec: ScanSpec) -> np.ndarray:
    """
    Model input of scans whose beams are exactly ``spec``'s bins, float32 ``(..., beams)``.

    Identical to :func:`macn_nav.scan.scan_to_input` with ``spec``'s own geometry, beam by beam:
    ``r / range_max`` for ``r`` in ``[range_min, range_max]``, 1.0 for no return (``+inf``, above
    ``range_max``, or invalid: NaN, negative), 0.0 for too close (``-inf``, below ``range_min``).
    """
    values = np.asarray(ranges, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        valid = (values >= spec.range_min) & (values <= spec.range_max)
        too_close = (values == -np.inf) | ((values >= 0.0) & (values < spec.range_min))
        normalised = np.where(valid, np.clip(values / spec.range_max, 0.0, 1.0), NO_RETURN)
    normalised[too_close] = TOO_CLOSE
    return normalised.astype(np.float32)
