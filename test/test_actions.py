"""The discrete action set and its Twist conversions."""

import math

from geometry_msgs.msg import Twist
from macn_nav.actions import ActionSet, ActionSetError
from macn_nav.nodes.messages import action_for_twist, twist_for_action
import pytest

ACTIONS = ActionSet()


def test_default_is_constant_forward_speed_and_five_rates():
    assert len(ACTIONS) == 5
    assert {ACTIONS.command(i)[0] for i in range(5)} == {0.2}
    assert ACTIONS.command(0) == (0.2, -1.0) and ACTIONS.command(4) == (0.2, 1.0)


@pytest.mark.parametrize('action_set', [ACTIONS, ActionSet(0.35, (-0.7, 0.0, 0.7)),
                                        ActionSet(0.1, tuple(0.1 * k for k in range(-6, 7)))])
def test_round_trip_through_twist_message_is_exact(action_set):
    for index in range(len(action_set)):
        twist = twist_for_action(action_set, index)
        assert isinstance(twist, Twist)
        assert (twist.linear.x, twist.angular.z) == action_set.command(index)
        assert (twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y) == (0, 0, 0, 0)
        assert action_for_twist(action_set, twist) == index


@pytest.mark.parametrize('angular_z, expected', [
    (-5.0, 0), (-0.8, 0), (-0.74, 1), (-0.1, 2), (0.0, 2), (0.26, 3), (0.76, 4), (3.0, 4),
    (-0.75, 0),  # exactly between two rates: the lower index wins
])
def test_unknown_twists_map_to_nearest_action(angular_z, expected):
    twist = Twist()
    twist.linear.x = 0.05
    twist.angular.z = angular_z
    assert action_for_twist(ACTIONS, twist) == expected


def test_bad_indices_and_twists_are_refused():
    for bad in (-1, 5, 1.5, 'a', None):
        with pytest.raises(ActionSetError):
            ACTIONS.command(bad)
    with pytest.raises(ActionSetError):
        ACTIONS.nearest(0.2, math.nan)


@pytest.mark.parametrize('kwargs', [
    {'angular_rates': (0.5,)}, {'angular_rates': (0.5, 0.5)}, {'angular_rates': (0.0, math.inf)},
    {'forward_speed': math.nan}, {'forward_speed': 1e9}, {'angular_rates': tuple(range(65))},
])
def test_bad_action_sets_are_refused(kwargs):
    with pytest.raises(ActionSetError):
        ActionSet(**kwargs)


def test_dict_round_trip():
    assert ActionSet.from_dict(ACTIONS.to_dict()) == ACTIONS
    with pytest.raises(ActionSetError):
        ActionSet.from_dict({'forward_speed': 0.2})
