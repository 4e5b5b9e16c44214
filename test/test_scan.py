"""The lidar adapter: REP 117 cases by name, geometry, resampling, and property tests."""

import math

from hypothesis import given, settings, strategies as st
from macn_nav.scan import input_as_grid, NO_RETURN, scan_to_input, ScanError, ScanSpec, TOO_CLOSE
import numpy as np
import pytest

SPEC = ScanSpec()


def spec_scan(ranges, range_min=0.02, range_max=5.6, spec=SPEC):
    """Adapt a scan whose beams are exactly the spec's bins."""
    return scan_to_input(ranges, spec.angle_min, spec.increment, range_min, range_max, spec)


def test_identity_geometry_normalises_by_range_max():
    ranges = np.linspace(0.5, 5.0, SPEC.beams)
    out = spec_scan(ranges)
    assert out.dtype == np.float32 and out.shape == (100,)
    np.testing.assert_allclose(out, ranges / 5.6, rtol=1e-6)


def test_rep117_positive_infinity_is_no_return():
    ranges = np.full(100, 2.0)
    ranges[7] = math.inf
    out = spec_scan(ranges)
    assert out[7] == NO_RETURN
    assert out[6] == pytest.approx(2.0 / 5.6)


def test_rep117_negative_infinity_is_too_close():
    ranges = np.full(100, 2.0)
    ranges[3] = -math.inf
    assert spec_scan(ranges)[3] == TOO_CLOSE


def test_rep117_nan_is_invalid_and_alone_means_no_return():
    ranges = np.full(100, 2.0)
    ranges[50] = math.nan
    assert spec_scan(ranges)[50] == NO_RETURN


def test_rep117_nan_beside_a_valid_reading_in_the_same_bin_is_ignored():
    # 200 source beams over the same FOV: two per bin.
    increment = SPEC.fov / 200
    ranges = np.full(200, 3.0)
    ranges[0] = math.nan
    ranges[1] = 1.0
    out = scan_to_input(ranges, -SPEC.fov / 2 + increment / 2, increment, 0.02, 5.6, SPEC)
    assert out[0] == pytest.approx(1.0 / 5.6)


def test_above_range_max_is_no_return():
    ranges = np.full(100, 2.0)
    ranges[10] = 9.0
    assert spec_scan(ranges, range_max=4.0)[10] == NO_RETURN


def test_below_range_min_is_too_close():
    ranges = np.full(100, 2.0)
    ranges[11] = 0.05
    assert spec_scan(ranges, range_min=0.1)[11] == TOO_CLOSE


def test_negative_value_is_invalid():
    ranges = np.full(100, 2.0)
    ranges[12] = -1.0
    assert spec_scan(ranges)[12] == NO_RETURN


def test_finite_range_beyond_spec_range_max_saturates():
    ranges = np.full(100, 2.0)
    ranges[13] = 8.0
    assert spec_scan(ranges, range_max=10.0)[13] == 1.0


def test_negative_increment_gives_the_same_input_as_reversed_scan():
    ranges = np.linspace(0.3, 5.0, SPEC.beams)
    forward = spec_scan(ranges)
    backward = scan_to_input(ranges[::-1], -SPEC.angle_min, -SPEC.increment, 0.02, 5.6, SPEC)
    np.testing.assert_array_equal(forward, backward)


def test_dense_scan_takes_nearest_reading_per_bin():
    # 1081 beams over 270 degrees (a UST-10LX): every bin inside 240 degrees gets several beams.
    fov = math.radians(270.0)
    increment = fov / 1080
    angles = -fov / 2 + increment * np.arange(1081)
    ranges = np.full(1081, 4.0)
    target = 37
    ranges[np.argmin(np.abs(angles - SPEC.angles()[target]))] = 0.5
    out = scan_to_input(ranges, -fov / 2, increment, 0.02, 30.0, SPEC)
    assert out[target] == pytest.approx(0.5 / 5.6)
    assert np.count_nonzero(out < 0.5) == 1


def test_narrow_sensor_leaves_outside_bins_as_no_return():
    fov = math.radians(90.0)
    increment = fov / 99
    out = scan_to_input(np.full(100, 1.0), -fov / 2, increment, 0.02, 5.6, SPEC)
    inside = np.abs(SPEC.angles()) <= fov / 2 + increment / 2
    np.testing.assert_allclose(out[inside], 1.0 / 5.6, rtol=1e-6)
    assert np.all(out[~inside] == NO_RETURN)


def test_sparse_sensor_fills_bins_from_nearest_beam():
    increment = SPEC.fov / 20
    ranges = np.arange(1, 21) * 0.2
    out = scan_to_input(ranges, SPEC.angle_min + increment / 2 - SPEC.increment / 2, increment,
                        0.02, 5.6, SPEC)
    assert np.all(out < NO_RETURN)
    assert np.all(np.diff(out) >= 0)


def test_full_turn_scanner_from_zero_to_two_pi():
    increment = 2 * math.pi / 360
    ranges = np.full(360, 2.0)
    ranges[0] = 0.3  # straight ahead: the lower edge of bin 50
    ranges[299] = 0.4  # 61 degrees to the right, reported at 299 degrees
    out = scan_to_input(ranges, 0.0, increment, 0.1, 12.0, SPEC)
    assert out[50] == pytest.approx(0.3 / 5.6)
    assert out[24] == pytest.approx(0.4 / 5.6)  # bin 24 spans -62.4 to -60.0 degrees


@pytest.mark.parametrize('kwargs, message', [
    ({'ranges': []}, 'beams'),
    ({'ranges': [1.0] * 9}, 'beams'),
    ({'ranges': [1.0] * 4001}, 'beams'),
    ({'ranges': [[1.0] * 20] * 2}, 'one-dimensional'),
    ({'ranges': ['a'] * 20}, 'numbers'),
    ({'angle_increment': 0.0}, 'angle_increment is 0'),
    ({'angle_increment': math.nan}, 'angle_increment must be finite'),
    ({'angle_min': math.inf}, 'angle_min must be finite'),
    ({'range_min': 3.0, 'range_max': 1.0}, 'range_min < range_max'),
    ({'range_max': math.nan}, 'range_max must be finite'),
    ({'angle_max': 3.0}, 'do not match'),
    ({'angle_increment': 0.2}, 'more than a turn'),
    ({'angle_min': None}, 'angle_min must be a number'),
])
def test_unusable_scans_raise_scan_error_saying_why(kwargs, message):
    args = {'ranges': [1.0] * 100, 'angle_min': SPEC.angle_min, 'angle_increment': SPEC.increment,
            'range_min': 0.02, 'range_max': 5.6, 'angle_max': None}
    args.update(kwargs)
    with pytest.raises(ScanError, match=message):
        scan_to_input(spec=SPEC, **args)


def test_angle_max_consistent_with_count_is_accepted():
    ranges = [1.0] * 100
    last = SPEC.angle_min + 99 * SPEC.increment
    for angle_max in (last, last + SPEC.increment):  # both driver conventions
        scan_to_input(ranges, SPEC.angle_min, SPEC.increment, 0.02, 5.6, SPEC, angle_max)


def test_grid_reshape_is_the_paper_10_by_10():
    grid = input_as_grid(np.arange(100, dtype=np.float32))
    assert grid.shape == (10, 10) and grid[1, 0] == 10
    with pytest.raises(ScanError):
        input_as_grid(np.zeros(99))


def test_spec_round_trip_and_rejects_bad_specs():
    assert ScanSpec.from_dict(SPEC.to_dict()) == SPEC
    for bad in ({'beams': 0}, {'fov': -1.0}, {'range_min': 2.0, 'range_max': 1.0},
                {'fov': math.nan}):
        with pytest.raises(ScanError):
            ScanSpec(**bad)
    with pytest.raises(ScanError):
        ScanSpec.from_dict({'beams': 100})


any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(ranges=st.lists(any_float, min_size=0, max_size=4100),
       angle_min=any_float, angle_increment=any_float,
       range_min=any_float, range_max=any_float)
def test_arbitrary_scans_give_finite_input_or_scan_error(ranges, angle_min, angle_increment,
                                                         range_min, range_max):
    try:
        out = scan_to_input(ranges, angle_min, angle_increment, range_min, range_max, SPEC)
    except ScanError:
        return
    assert out.shape == (SPEC.beams,) and out.dtype == np.float32
    assert np.all(np.isfinite(out)) and np.all((out >= 0.0) & (out <= 1.0))


@settings(max_examples=200, deadline=None)
@given(count=st.integers(10, 4000),
       fov=st.floats(0.1, 2 * math.pi),
       clockwise=st.booleans(),
       ahead_at=st.floats(0.0, 1.0),
       data=st.data())
def test_plausible_scans_facing_ahead_are_always_usable(count, fov, clockwise, ahead_at, data):
    # The scan spans straight ahead (at ahead_at of its span), so at least half of its readings lie
    # inside the model's 240 degrees; with at most an eighth of all readings invalid and an eighth
    # too close, at most a quarter of those inside are either, well under the default limits.
    increment = fov / max(count - 1, 1) * (-1 if clockwise else 1)
    ranges = data.draw(st.lists(st.one_of(st.floats(0.05, 40.0), st.just(math.inf)),
                                min_size=count, max_size=count))
    for blind in ([0.0, 0.01, -math.inf], [math.nan, -1.0]):
        for index in data.draw(st.lists(st.integers(0, count - 1), max_size=count // 8)):
            ranges[index] = data.draw(st.sampled_from(blind))
    out = scan_to_input(ranges, -ahead_at * (count - 1) * increment, increment, 0.05, 30.0, SPEC)
    assert out.shape == (SPEC.beams,)
    assert np.all(np.isfinite(out)) and np.all((out >= 0.0) & (out <= 1.0))
