"""The VI module with hand-set kernels equals plain value iteration (paper §III.A, eq. (15))."""

from macn_nav.model.config import ModelError
from macn_nav.model.value_iteration import ValueIteration
import numpy as np
import pytest
import torch

MOVES = {'north': (-1, 0), 'south': (1, 0), 'west': (0, -1), 'east': (0, 1), 'stay': (0, 0)}
DISCOUNT = 0.9


def transitions(slip: float):
    """Per action, ``[(probability, dy, dx)]``: intended move, or a perpendicular slip."""
    table = []
    for dy, dx in MOVES.values():
        if (dy, dx) == (0, 0):
            table.append([(1.0, 0, 0)])
        else:
            table.append([(1.0 - slip, dy, dx), (slip / 2, dx, dy), (slip / 2, -dx, -dy)])
    return table


def numpy_value_iteration(reward, table, iterations):
    """Textbook VI over the cells; stepping off the grid ends the episode with value 0."""
    actions, height, width = reward.shape
    values = np.zeros((height, width))
    for _ in range(iterations):
        q_values = np.empty((actions, height, width))
        for action in range(actions):
            for y in range(height):
                for x in range(width):
                    expected = sum(probability * values[y + dy, x + dx]
                                   for probability, dy, dx in table[action]
                                   if 0 <= y + dy < height and 0 <= x + dx < width)
                    q_values[action, y, x] = reward[action, y, x] + DISCOUNT * expected
        values = q_values.max(axis=0)
    return values, q_values


def kernel(table):
    weights = np.zeros((len(table), 3, 3))
    for action, outcomes in enumerate(table):
        for probability, dy, dx in outcomes:
            weights[action, 1 + dy, 1 + dx] += probability
    return weights


@pytest.mark.parametrize('iterations', [1, 3, 10, 25])
def test_matches_numpy_value_iteration(iterations):
    rng = np.random.default_rng(iterations)
    slips = (0.0, 0.2)
    rewards = rng.uniform(-1.0, 0.2, size=(len(slips), len(MOVES), 6, 7))
    rewards[0, :, 4, 5] = 2.0
    module = ValueIteration(iterations, DISCOUNT)
    result = module(torch.tensor(rewards, dtype=torch.float64),
                    torch.tensor(np.stack([kernel(transitions(slip)) for slip in slips])))
    for sample, slip in enumerate(slips):
        values, q_values = numpy_value_iteration(rewards[sample], transitions(slip), iterations)
        np.testing.assert_allclose(result.values[sample, 0].numpy(), values, atol=1e-10)
        np.testing.assert_allclose(result.q_values[sample].numpy(), q_values, atol=1e-10)
        ordered = np.sort(q_values, axis=0)
        clear = ordered[-1] - ordered[-2] > 1e-6
        greedy = result.q_values[sample].argmax(dim=0).numpy()
        np.testing.assert_array_equal(greedy[clear], q_values.argmax(axis=0)[clear])


def test_state_reward_broadcasts_over_actions():
    rng = np.random.default_rng(0)
    reward = rng.normal(size=(1, 1, 5, 5))
    weights = torch.tensor(kernel(transitions(0.1)))[None]
    single = ValueIteration(4, DISCOUNT)(torch.tensor(reward), weights)
    full = ValueIteration(4, DISCOUNT)(torch.tensor(np.repeat(reward, len(MOVES), axis=1)),
                                       weights)
    torch.testing.assert_close(single.values, full.values)


def test_needs_at_least_one_iteration():
    with pytest.raises(ModelError):
        ValueIteration(0, DISCOUNT)
