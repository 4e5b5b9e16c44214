"""Blind scans: too many invalid readings inside the model's field of view are refused."""

import math

from hypothesis import given, settings, strategies as st
from macn_nav.scan import adapt_scan, scan_to_input, ScanError, ScanSpec
import numpy as np
import pytest

SPEC = ScanSpec()
URG = {'angle_min': -2.0862138, 'angle_increment': 0.0061359233, 'range_min': 0.02,
       'range_max': 5.6}
"""Geometry of the Hokuyo URG-04LX in ``real_scans/ccny_hokuyo_demo``: 681 beams, 239 degrees."""


def urg_scan(ranges, **kwargs):
    return scan_to_input(ranges, spec=SPEC, **URG, **kwargs)


@pytest.mark.parametrize('value', [math.nan, -1.0, -math.nan])
def test_a_scan_of_only_invalid_readings_is_refused_with_the_reason(value):
    with pytest.raises(ScanError, match=r'too many invalid readings: 681 of the 681 .*100\.0%'):
        urg_scan(np.full(681, value))


def test_ninety_percent_invalid_is_refused_wherever_the_invalid_readings_are():
    rng = np.random.default_rng(0)
    for invalid in (np.arange(681) < 613, rng.permutation(681) < 613):
        ranges = np.where(invalid, math.nan, 2.0)
        with pytest.raises(ScanError, match=r'613 of the 681 .*\(90\.0%\).*share 0\.5 allows'):
            urg_scan(ranges)


def test_the_limit_is_inclusive_and_configurable():
    ranges = np.full(100, 2.0)
    ranges[:50] = math.nan
    spec_geometry = (SPEC.angle_min, SPEC.increment, 0.02, 5.6, SPEC)
    assert scan_to_input(ranges, *spec_geometry).shape == (100,)  # 50 % at the 0.5 default
    ranges[50] = -1.0
    with pytest.raises(ScanError, match='51 of the 100'):
        scan_to_input(ranges, *spec_geometry)
    assert scan_to_input(ranges, *spec_geometry, max_invalid_share=0.6).shape == (100,)
    with pytest.raises(ScanError, match='max_invalid_share 0.2'):
        scan_to_input(np.where(np.arange(100) < 21, math.nan, 2.0), *spec_geometry,
                      max_invalid_share=0.2)


def test_no_limit_still_refuses_a_scan_without_one_usable_reading():
    with pytest.raises(ScanError, match='too many invalid readings'):
        urg_scan(np.full(681, math.nan), max_invalid_share=1.0)
    assert urg_scan(np.where(np.arange(681) < 680, math.nan, 2.0),
                    max_invalid_share=1.0).shape == (100,)


@pytest.mark.parametrize('share', [-0.1, 1.5, math.nan])
def test_a_limit_outside_zero_to_one_is_refused(share):
    with pytest.raises(ScanError, match=r'max_invalid_share must be in \[0, 1\]'):
        urg_scan(np.full(681, 2.0), max_invalid_share=share)


def test_a_sensor_looking_only_outside_the_models_view_is_refused():
    # 60 degrees straight behind the robot: nothing of the model's 240 degrees is measured.
    increment = math.radians(60.0) / 99
    with pytest.raises(ScanError, match="no reading falls inside the model's field of view"):
        scan_to_input(np.full(100, 2.0), math.radians(150.0), increment, 0.02, 5.6, SPEC)


def test_invalid_readings_outside_the_models_view_do_not_count():
    # A 360 degree scanner blind behind the robot (a mount in the way), fine within 240 degrees.
    increment = 2 * math.pi / 360
    angles = np.degrees(-math.pi + increment * np.arange(360))
    ranges = np.where(np.abs(angles) > 121.0, math.nan, 2.0)
    assert np.count_nonzero(np.isnan(ranges)) > 100
    out = scan_to_input(ranges, -math.pi, increment, 0.1, 12.0, SPEC)
    np.testing.assert_allclose(out, 2.0 / 5.6, rtol=1e-6)


def test_health_counts_readings_inside_the_view_and_the_coverage():
    # A 180 degree SICK at 1 degree under the 240 degree model (the Intel lab geometry).
    ranges = np.full(180, 3.0)
    ranges[:9] = 0.0
    ranges[100:118] = math.nan
    out, health = adapt_scan(ranges, -math.pi / 2, math.radians(1.0), 0.1, 80.0, SPEC)
    assert health.readings == 180 and health.invalid == 18 and health.too_close == 9
    assert health.invalid_share == pytest.approx(0.1) and health.too_close_share == 0.05
    assert health.coverage == pytest.approx(0.76)  # bins 12 to 87 of 100
    assert health.refusal() is None and out.shape == (100,)


def test_health_of_a_blind_scan_names_the_refusal_without_raising():
    _, health = adapt_scan(np.full(681, math.nan), spec=SPEC, **URG)
    assert health.invalid_share == 1.0 and health.coverage == 1.0
    assert 'too many invalid readings' in health.refusal()


@settings(max_examples=200, deadline=None)
@given(count=st.integers(10, 4000),
       fov=st.floats(0.1, math.radians(239.0)),
       clockwise=st.booleans(),
       limit=st.floats(0.0, 1.0),
       seed=st.integers(0, 2 ** 32 - 1),
       data=st.data())
def test_a_scan_inside_the_view_is_refused_exactly_when_too_many_readings_are_invalid(
        count, fov, clockwise, limit, seed, data):
    invalid = data.draw(st.integers(0, count))
    rng = np.random.default_rng(seed)
    ranges = rng.choice([0.01, 2.0, 7.0, math.inf, -math.inf], size=count)
    ranges[rng.permutation(count)[:invalid]] = rng.choice([math.nan, -0.5], size=invalid)
    increment = fov / (count - 1) * (-1 if clockwise else 1)
    try:
        scan_to_input(ranges, -(count - 1) * increment / 2, increment, 0.02, 5.6, SPEC,
                      max_invalid_share=limit)
    except ScanError as error:
        assert invalid == count or invalid / count > limit, str(error)
    else:
        assert invalid < count and invalid / count <= limit
