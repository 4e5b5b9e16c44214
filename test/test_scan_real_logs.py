"""Real lidar logs (``../shared/data/real_scans``) through the adapter: every scan is usable."""

import math

from macn_nav.scan import adapt_scan, classify_readings, MAX_INVALID_SHARE, MAX_TOO_CLOSE_SHARE
from macn_nav.scan import scan_to_input, ScanSpec
import numpy as np
import pytest

SPEC = ScanSpec()


def carmen_scans(path):
    """
    Read the scans of a CARMEN log as ``scan_to_input`` keyword arguments.

    ``FLASER n r...`` gives no angles: the CARMEN convention is 1 degree per beam from -90.
    ``ROBOTLASER1`` names its start angle, resolution and maximum range.
    """
    for line in path.read_text().splitlines():
        fields = line.split()
        if fields[:1] == ['FLASER']:
            count = int(fields[1])
            yield {'ranges': np.array(fields[2:2 + count], dtype=float),
                   'angle_min': -math.pi / 2, 'angle_increment': math.radians(1.0),
                   'range_min': 0.0, 'range_max': 80.0}
        elif fields[:1] == ['ROBOTLASER1']:
            count = int(fields[8])
            yield {'ranges': np.array(fields[9:9 + count], dtype=float),
                   'angle_min': float(fields[2]), 'angle_increment': float(fields[4]),
                   'range_min': 0.0, 'range_max': float(fields[5])}


def hokuyo_scans(shared_dir):
    """Read the 360 LaserScans of the CCNY Hokuyo URG-04LX bag, as extracted to ``scans.npz``."""
    with np.load(shared_dir / 'data/real_scans/ccny_hokuyo_demo/scans.npz',
                 allow_pickle=False) as data:
        geometry = {name: float(data[name]) for name in
                    ('angle_min', 'angle_max', 'angle_increment', 'range_min', 'range_max')}
        return [dict(geometry, ranges=row.astype(np.float64)) for row in data['ranges']]


@pytest.fixture(params=['intel', 'csail', 'hokuyo'])
def real_log(request, shared_dir):
    logs = shared_dir / 'data/real_scans'
    if request.param == 'hokuyo':
        return hokuyo_scans(shared_dir)
    path = {'intel': 'intel_research_lab/intel.gfs.log',
            'csail': 'mit_csail_3rd_floor/csail.log'}[request.param]
    return list(carmen_scans(logs / path))


def test_every_real_scan_is_usable(real_log):
    assert len(real_log) >= 360
    for scan in real_log:
        out = scan_to_input(spec=SPEC, **scan)
        assert out.shape == (SPEC.beams,) and np.all(np.isfinite(out))


def test_the_hokuyo_errors_as_nan_would_still_be_usable_with_margin(shared_dir):
    # The URG driver passes its errors through as 0 and small codes below range_min. Were they
    # reported as NaN (invalid), every scan must still pass, with the margin the default claims.
    worst = 0.0
    for scan in hokuyo_scans(shared_dir):
        errors = classify_readings(scan['ranges'], scan['range_min'], scan['range_max']).too_close
        scan['ranges'][errors] = math.nan
        _, health = adapt_scan(spec=SPEC, **scan)
        assert health.refusal() is None
        worst = max(worst, health.invalid_share)
    assert 0.13 < worst < MAX_INVALID_SHARE / 3.5


def test_the_hokuyo_too_close_errors_stay_far_below_the_limit(shared_dir):
    # The same errors as they are recorded, too close: the default refuses none of the scans.
    shares = [adapt_scan(spec=SPEC, **scan)[1].too_close_share
              for scan in hokuyo_scans(shared_dir)]
    assert 0.05 < np.mean(shares) < 0.06 and 0.13 < max(shares) < MAX_TOO_CLOSE_SHARE / 3.5


@pytest.mark.parametrize('blind, reason', [(math.nan, 'invalid'), (0.0, 'too-close'),
                                           (-math.inf, 'too-close')])
def test_a_real_scan_whose_lidar_goes_blind_is_refused(shared_dir, blind, reason):
    scan = hokuyo_scans(shared_dir)[0]
    scan['ranges'][:] = blind
    _, health = adapt_scan(spec=SPEC, **scan)
    assert f'too many {reason} readings: 681 of the 681' in health.refusal()
