"""Weight hot-swaps from another thread while the controller decides: no decision mixes two."""

import threading

from macn_nav.control import Controller
from macn_nav.model import build_policy
import numpy as np
import torch

from test_control import weights  # noqa: I100 - test helper module

DECISIONS = 400
"""Decisions at least; more until the swapper has swapped :data:`SWAPS` times."""

SWAPS = 10

MAX_DECISIONS = 50_000
"""Give up there: a swapper that cannot get between decisions at all is a failure."""


def replay(policies, inputs, steps):
    """Probabilities of each step recomputed by the torch model, episode by episode."""
    recomputed = []
    state = None
    for model_input, step in zip(inputs, steps):
        policy = policies[step.version]
        if step.episode_start:
            state = policy.initial_state(1)
        result = policy.act(model_input, state, episode_start=step.episode_start, greedy=True)
        state = result.state
        recomputed.append(result.probabilities[0])
    return np.array(recomputed)


def test_every_decision_is_computed_by_the_weights_it_names_with_their_own_memory():
    policies = {version: build_policy('ma_ac_ar', action_count=5, seed=seed).eval()
                for version, seed in (('a', 0), ('b', 1))}
    candidates = {version: weights(version, policy=policy) for version, policy in policies.items()}
    controller = Controller(candidates['a'])
    swaps_done = [0]
    stop = threading.Event()

    def swap_forever():
        # A `when: now` update from policy_node's loader thread, every few milliseconds.
        version = 'a'
        while not stop.wait(0.002):
            version = 'b' if version == 'a' else 'a'
            controller.offer(candidates[version], now=True)
            swaps_done[0] += 1

    swapper = threading.Thread(target=swap_forever)
    rng = np.random.default_rng(0)
    inputs, steps, swaps_before, swaps_after = [], [], [], []
    swapper.start()
    try:
        # How often the swapper gets the lock between two decisions depends on the machine:
        # decide until it has swapped enough, not for a fixed time.
        while (len(steps) < DECISIONS or swaps_done[0] < SWAPS) and len(steps) < MAX_DECISIONS:
            inputs.append(rng.uniform(0.0, 1.0, 100).astype(np.float32))
            swaps_before.append(swaps_done[0])
            steps.append(controller.decide(inputs[-1]))
            swaps_after.append(swaps_done[0])
    finally:
        stop.set()
        swapper.join()

    assert swaps_done[0] >= SWAPS, 'the stress test did not swap often enough to mean anything'
    for index in range(1, len(steps)):
        if swaps_before[index] > swaps_after[index - 1]:  # a swap ended between two decisions
            assert steps[index].episode_start, f'decision {index} after a swap kept the memory'
        if swaps_after[index - 1] > swaps_before[index - 1]:  # one ended during a decision
            assert steps[index - 1].episode_start or steps[index].episode_start, (
                f'a swap during decision {index - 1} reset neither it nor the next')
        if steps[index].version != steps[index - 1].version:
            assert steps[index].episode_start, f'decision {index} changed weights mid-episode'
    reported = np.array([step.probabilities for step in steps])
    with torch.no_grad():
        np.testing.assert_allclose(reported, replay(policies, inputs, steps), rtol=1e-5,
                                   atol=1e-7)
