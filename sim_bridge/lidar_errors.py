"""
Lidar error figures measured on real scans: where the ``real_scarab`` preset's lidar comes from.

:func:`measure` reads a log of LaserScans (the CCNY Hokuyo URG-04LX bag in
``../shared/data/real_scans/ccny_hokuyo_demo/scans.npz``: 360 scans of 681 beams over 239 degrees)
and returns :class:`LidarErrors`:

* the raw readings' classes (REP 117, :func:`macn_nav.scan.classify_readings`): too close (the
  URG driver's 0 m and error codes) and no return;
* what the model sees of them: each scan through the adapter (:func:`macn_nav.scan.adapt_scan`,
  the nearest reading of ~7 source beams per bin) and the share of its bins that read too close,
  and how often a too-close bin is too close again in the next scan;
* the too-close rate of the model's bins by true range, the true range of a run of too-close bins
  taken as the farther of its two neighbouring bins (the far side of the edge it sits on), and
  from it a near rate, a far rate and the range between them (:data:`RANGE_STEP` bins);
* range noise by range: the standard deviation of each beam over the longest run of scans in which
  the robot stood still (median change of a reading from the previous scan at most
  :data:`STILL`), the median per 0.5 m range bin and a straight line through them.

The simulator casts one ray per model bin, so the preset takes the too-close rates at the model's
resolution, and the noise as measured per source beam.
"""

from dataclasses import asdict, dataclass
from typing import Tuple

from macn_nav.scan import adapt_scan, classify_readings, ScanSpec, TOO_CLOSE
import numpy as np

STILL = 0.005
"""Largest median change (m) of a reading from the previous scan for a scan to count as still."""

RANGE_STEP = 0.5
"""Width (m) of the range bins of the noise and too-close figures."""

FAR_SHARE = 0.5
"""``far_range`` is the first range bin edge from which every bin is too close more often."""


@dataclass(frozen=True)
class LidarErrors:
    """Error figures of one lidar log; rates are shares in [0, 1], ranges in metres."""

    scans: int
    """Number of scans in the log."""

    beams: int
    """Readings per scan."""

    fov_degrees: float
    """Field of view from the first to the last beam, degrees."""

    too_close_share: float
    """Share of all raw readings that are too close (below ``range_min``, the driver's 0 m)."""

    no_return_share: float
    """Share of all raw readings that report no return (``+inf`` or above ``range_max``)."""

    model_too_close_share: float
    """Share of the model's bins (all scans through the adapter) that read too close."""

    model_too_close_persistence: float
    """Share of the model's too-close bins that are too close again in the next scan."""

    too_close_by_range: Tuple[Tuple[float, float, int], ...]
    """Per range bin of the model's bins: ``(bin start, too-close rate, bins counted)``."""

    far_range: float
    """First range bin start from which every range bin is too close more than half the time."""

    near_too_close: float
    """Too-close rate of the model's bins whose true range is below ``far_range``."""

    far_too_close: float
    """Too-close rate of the model's bins whose true range is ``far_range`` or beyond."""

    still_scans: int
    """Scans in the longest run of still scans, over which the noise is measured."""

    noise_by_range: Tuple[Tuple[float, float, int], ...]
    """Per range bin: ``(bin start, median standard deviation of a beam, beams counted)``."""

    noise: float
    """Intercept of the straight line through ``noise_by_range`` (weighted by beams), m."""

    noise_per_metre: float
    """Slope of that line, m of standard deviation per m of range."""

    def to_dict(self) -> dict:
        """Plain form for JSON."""
        return asdict(self)


def load_scans(path):
    """Return ``(ranges (scans, beams), geometry)`` of a ``scans.npz`` LaserScan log."""
    with np.load(path, allow_pickle=False) as data:
        geometry = {name: float(data[name]) for name in
                    ('angle_min', 'angle_max', 'angle_increment', 'range_min', 'range_max')}
        return data['ranges'].astype(np.float64), geometry


def measure(ranges: np.ndarray, geometry: dict, spec: ScanSpec = ScanSpec()) -> LidarErrors:
    """Measure the :class:`LidarErrors` of ``ranges`` ``(scans, beams)`` with ``geometry``."""
    classes = classify_readings(ranges, geometry['range_min'], geometry['range_max'])
    bins = np.array([adapt_scan(row, spec=spec, **geometry)[0] for row in ranges])
    too_close = bins == TOO_CLOSE
    far_range, near, far, by_range = _too_close_by_range(bins * spec.range_max, too_close)
    still, noise_by_range = _noise_by_range(ranges, classes.valid)
    starts, sigmas, counts = (np.array(column, dtype=np.float64) for column in
                              zip(*noise_by_range))
    slope, intercept = np.polyfit(starts + 0.5 * RANGE_STEP, sigmas, 1, w=np.sqrt(counts))
    return LidarErrors(
        scans=int(ranges.shape[0]), beams=int(ranges.shape[1]),
        fov_degrees=float(np.degrees(geometry['angle_increment'] * (ranges.shape[1] - 1))),
        too_close_share=float(classes.too_close.mean()),
        no_return_share=float(classes.no_return.mean()),
        model_too_close_share=float(too_close.mean()),
        model_too_close_persistence=float((too_close[1:] & too_close[:-1]).sum()
                                          / too_close[:-1].sum()),
        too_close_by_range=by_range, far_range=far_range, near_too_close=near,
        far_too_close=far, still_scans=still, noise_by_range=noise_by_range,
        noise=float(intercept), noise_per_metre=float(slope))


def _too_close_by_range(bin_ranges, too_close):
    """``(far_range, near rate, far rate, per range bin)`` of the model's bins."""
    true = np.where(too_close, np.nan, bin_ranges)
    for scan, row in enumerate(too_close):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
        for first, last in zip(edges[::2], edges[1::2]):
            sides = [bin_ranges[scan, side] for side in (first - 1, last)
                     if 0 <= side < row.size]
            true[scan, first:last] = max(sides) if sides else np.nan
    known = np.isfinite(true)
    index = np.floor(true[known] / RANGE_STEP).astype(np.int64)
    hits = np.bincount(index, weights=too_close[known])
    counts = np.bincount(index, minlength=hits.size)
    rows = tuple((float(i * RANGE_STEP), float(hits[i] / counts[i]), int(counts[i]))
                 for i in range(hits.size) if counts[i])
    rates = np.array([rate for _, rate, _ in rows])
    first_far = next(i for i in range(len(rows)) if (rates[i:] > FAR_SHARE).all())
    far_range = rows[first_far][0]
    near = true[known] < far_range
    hit = too_close[known]
    return far_range, float(hit[near].mean()), float(hit[~near].mean()), rows


def _noise_by_range(ranges, valid):
    """``(still scans, per range bin)``: beam spread over the longest run of still scans."""
    both = valid[1:] & valid[:-1]
    change = np.abs(np.diff(ranges, axis=0))
    still = np.array([np.median(step[ok]) <= STILL for step, ok in zip(change, both)])
    best, run, end = 0, 0, 0
    for index, flag in enumerate(still):
        run = run + 1 if flag else 0
        if run > best:
            best, end = run, index + 1
    window = slice(end - best, end + 1)  # ``best`` changes join ``best + 1`` scans
    steady = valid[window].all(axis=0)
    spread = ranges[window][:, steady].std(axis=0, ddof=1)
    index = np.floor(ranges[window][:, steady].mean(axis=0) / RANGE_STEP).astype(np.int64)
    rows = tuple((float(i * RANGE_STEP), float(np.median(spread[index == i])),
                  int((index == i).sum())) for i in np.unique(index) if (index == i).sum() >= 10)
    return best + 1, rows
