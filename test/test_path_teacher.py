"""The privileged path teacher used for imitation: it reaches every goal, blocked or not."""

import math

from macn_nav.actions import ActionSet
from macn_nav.tasks import TASKS
import numpy as np
import pytest
from sim_bridge.env import ScarabNavEnv
from sim_bridge.scripted import PathTeacher


def drive(teacher, env, seed, blocker=None):
    _, info = env.reset(seed=seed, options=None if blocker is None else {'blocker': blocker})
    for step in range(env.batch.max_steps):
        action = teacher.act(0, env.batch.poses[0], env.batch.blocker[0], step == 0)
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info


@pytest.mark.parametrize('world, blocker', [('circuit', None), ('levine_world', None),
                                            ('lab', None), ('circuit2', False),
                                            ('circuit2', True)])
def test_the_teacher_reaches_the_goal_from_random_starts(world, blocker):
    env = ScarabNavEnv(world, random_start=True)
    teacher = PathTeacher(TASKS[world].teacher_paths)
    outcomes = [drive(teacher, env, seed, blocker) for seed in range(3)]
    env.close()
    assert [info['outcome'] for info in outcomes] == ['goal'] * 3, outcomes
    assert all(info['steps'] < 480 for info in outcomes)


def test_pure_pursuit_steers_towards_the_path_and_turns_hard_when_it_is_behind():
    actions = ActionSet()
    teacher = PathTeacher(((0.0, 0.0), (10.0, 0.0)), lookahead=0.4, action_set=actions)
    rates = actions.angular_rates
    assert rates[teacher.act(0, (1.0, 0.0, 0.0), False, True)] == 0.0
    # Left of the path, heading along it: steer right (negative rate), and harder further off.
    slight = rates[teacher.act(1, (1.0, 0.15, 0.0), False, True)]
    strong = rates[teacher.act(2, (1.0, 0.5, 0.0), False, True)]
    assert strong < slight < 0.0
    # Facing away from the path, turning the shorter way round at the full rate.
    assert rates[teacher.act(3, (1.0, 0.0, math.pi - 0.2), False, True)] == min(rates)
    assert rates[teacher.act(4, (1.0, 0.0, -math.pi + 0.2), False, True)] == max(rates)


def test_progress_only_moves_forward_so_a_doubled_back_path_is_followed_out_and_back():
    teacher = PathTeacher(((0.0, 0.0), (2.0, 0.0), (2.0, 0.6), (0.0, 0.6)), lookahead=0.4)
    assert teacher.act(0, (1.0, 0.0, 0.0), False, True) == 2  # on the way out: straight
    for x in np.linspace(1.2, 2.0, 5):
        teacher.act(0, (x, 0.0, 0.0), False, False)
    teacher.act(0, (2.0, 0.3, math.pi / 2), False, False)
    turned = teacher.progress[0]
    assert turned > 2.2
    # Back over the outbound leg, heading home: progress does not fall back onto it.
    teacher.act(0, (1.0, 0.05, math.pi), False, False)
    assert teacher.progress[0] >= turned


def test_blocked_and_free_paths_agree_until_the_bookshelf_is_in_view():
    free, blocked = (np.asarray(TASKS['circuit2'].teacher_paths[key]) for key in (False, True))
    assert np.array_equal(free[0], blocked[0])
    # Both run straight north up the west hallway to y = 2.05; the shelf shows in a beam from
    # y ~ 1.5 and in four from ~ 1.7, and the pursuit turns 0.4 m before the bend.
    assert free[0][0] == blocked[1][0] and blocked[1][1] - 0.4 >= 1.6
