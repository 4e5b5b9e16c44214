"""Goal regions of the core: inside, outside and on the boundary; validation; the dict form."""

import math

from macn_nav.goal import as_region, CircleRegion, goal_reached, GoalError, inside, RectRegion
from macn_nav.goal import region_bounds, region_from_dict, region_to_dict, validate_region
import numpy as np
import pytest

CIRCLE = CircleRegion(1.0, 2.0, 0.5)
RECT = RectRegion(0.0, 0.0, 2.0, 1.0)


@pytest.mark.parametrize('pose, reached', [
    ((1.0, 2.0, 0.0), True),  # centre
    ((1.0, 2.5, 3.0), True),  # on the circle: the boundary counts, whatever the heading
    ((0.5, 2.0), True), ((1.5, 2.0), True), ((1.0, 1.5), True),
    ((1.0, 2.51, 0.0), False),
    ((1.36, 2.36), False),  # inside the bounding square, outside the disc
])
def test_circle_inside_outside_and_boundary(pose, reached):
    assert goal_reached(pose, CIRCLE) is reached


@pytest.mark.parametrize('pose, reached', [
    ((1.0, 0.5), True),
    ((0.0, 0.0), True), ((2.0, 1.0), True), ((2.0, 0.3), True), ((0.7, 0.0), True),  # edges
    ((2.01, 0.5), False), ((-0.01, 0.5), False), ((1.0, 1.01), False), ((1.0, -1e-9), False),
])
def test_rect_inside_outside_and_boundary(pose, reached):
    assert goal_reached(pose, RECT) is reached


def test_inside_takes_arrays():
    xs, ys = np.array([1.0, 1.6, 1.0]), np.array([2.0, 2.0, 2.5])
    assert inside(xs, ys, CIRCLE).tolist() == [True, False, True]
    assert inside(np.array([0.0, 2.5]), np.array([1.0, 0.5]), RECT).tolist() == [True, False]


def test_bounds_and_the_dict_form():
    assert region_bounds(CIRCLE) == (0.5, 1.5, 1.5, 2.5)
    assert region_bounds(RECT) == (0.0, 0.0, 2.0, 1.0)
    assert region_to_dict(CIRCLE) == {'type': 'circle', 'x': 1.0, 'y': 2.0, 'radius': 0.5}
    for region in (CIRCLE, RECT):
        assert region_from_dict(region_to_dict(region)) == region


@pytest.mark.parametrize('data', [
    {'type': 'circle', 'x': 0, 'y': 0, 'radius': -1},
    {'type': 'polygon'},
    {'type': 'rect', 'x_min': 0, 'y_min': 0, 'x_max': 1},
    {'type': 'circle', 'x': 'a', 'y': 0, 'radius': 1},
])
def test_bad_dicts_are_goal_errors(data):
    with pytest.raises(GoalError):
        region_from_dict(data)


def test_validation_and_three_numbers():
    assert as_region((1.0, 2.0, 0.5)) == CIRCLE and as_region(RECT) is RECT
    for bad in (CircleRegion(0.0, 0.0, 0.0), CircleRegion(math.nan, 0.0, 1.0),
                RectRegion(1.0, 0.0, 1.0, 1.0), (0.0, 0.0, 1.0)):
        with pytest.raises(GoalError):
            validate_region(bad)
    with pytest.raises(GoalError, match='three numbers'):
        as_region((1.0, 2.0))
    assert issubclass(GoalError, ValueError)  # the goal checker refuses a goal pose by ValueError
