"""
Where circuit2's blocked episodes are lost: what the critic sees, and what one turn would do.

Plays weights greedily from circuit2's fixed start twice with the same seed, once with the
bookshelf blocking the short route and once without, and prints every ``--every``-th step:
pose, the critic's ``V(s_t)`` (scaled returns, as trained) and ``pi(. | s_t)``. Then, for each
step ``k`` of ``--turn-at`` in the blocked episode, it replays the same episode, forces the
fastest left (``a = A - 1``) and right (``a = 0``) turn for ``--turn-steps`` steps from ``k``,
lets the weights drive again, and reports the outcome and ``V`` before, during (its lowest)
and after the turn. So
one run tells apart: a critic that does not see the shelf (``V`` the same with and without),
a policy that cannot drive the detour once turned (forced turns end in collisions), and a turn
that is never chosen (forced turns reach the goal while the greedy episode crashes).

The last stdout line is one JSON object with the greedy episodes and the forced turns.

Example: ``python bench/circuit2_turn.py runs/circuit2/rev03_s0/last.safetensors``.
"""

import argparse
import json
import math

from macn_nav.checkpoint import load_checkpoint
import numpy as np
from sim_bridge.env import ScarabNavEnv
import torch


def play(policy, blocker: bool, seed: int, forced=None) -> dict:
    """
    One greedy episode from the fixed start; ``forced``: ``(first step, action, steps)``.

    Returns the outcome, its length and per step ``(x, y, yaw, V, pi)``.
    """
    env = ScarabNavEnv('circuit2')
    try:
        observation, info = env.reset(seed=seed, options={'blocker': blocker})
        state, start, trace = policy.initial_state(1), True, []
        while True:
            decision = policy.act(observation[None], state, start, greedy=True)
            action = int(decision.actions[0])
            if forced is not None and forced[0] <= len(trace) < forced[0] + forced[2]:
                action = forced[1]
            trace.append((*(float(value) for value in info['pose']),
                          float(decision.values[0]), decision.probabilities[0].tolist()))
            state, start = decision.state, False
            observation, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                return {'outcome': info['outcome'], 'steps': info['steps'], 'trace': trace}
    finally:
        env.close()


def describe(step: int, row) -> str:
    x, y, yaw, value, probabilities = row
    shares = ' '.join(f'{share:.2f}' for share in probabilities)
    return (f'| {step} | {x:.2f}, {y:.2f} | {math.degrees(yaw):.0f} | {value:.2f} | '
            f'{shares} |')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('checkpoint', help='weights trained on circuit2 (.safetensors)')
    parser.add_argument('--seed', type=int, default=3, help='episode seed (both episodes)')
    parser.add_argument('--every', type=int, default=10, help='print every N-th step')
    parser.add_argument('--turn-at', type=int, nargs='+', default=list(range(10, 80, 10)),
                        help='steps of the blocked episode at which a forced turn starts')
    parser.add_argument('--turn-steps', type=int, default=32,
                        help='steps of the forced turn (32 x 0.1 s at 1 rad/s: ~180 degrees)')
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    policy, _ = load_checkpoint(args.checkpoint)
    policy.eval()
    episodes = {blocked: play(policy, blocked, args.seed) for blocked in (False, True)}
    for blocked, episode in episodes.items():
        print(f'\nshelf {"blocking" if blocked else "absent"}: {episode["outcome"]} after '
              f'{episode["steps"]} steps\n\n| step | x, y (m) | yaw (deg) | V | pi |\n'
              '|---:|---|---:|---:|---|')
        for step in range(0, len(episode['trace']), args.every):
            print(describe(step, episode['trace'][step]))
    blocked = episodes[True]['trace']
    actions = len(blocked[0][4])
    print('\n| forced turn from step | at x, y (m) | V before | turn | V lowest while turning | '
          'V after | outcome |\n|---:|---|---:|---|---:|---:|---|')
    turns = []
    for first in (step for step in args.turn_at if step < len(blocked)):
        for name, action in (('left', actions - 1), ('right', 0)):
            episode = play(policy, True, args.seed, (first, action, args.turn_steps))
            turning = [row[3] for row in episode['trace'][first:first + args.turn_steps + 1]]
            x, y, _, before, _ = blocked[first]
            turns.append({'step': first, 'turn': name, 'value_before': before,
                          'value_lowest': min(turning), 'value_after': turning[-1],
                          'outcome': episode['outcome'], 'steps': episode['steps']})
            print(f'| {first} | {x:.2f}, {y:.2f} | {before:.2f} | {name} | {min(turning):.2f} '
                  f'| {turning[-1]:.2f} | {episode["outcome"]} after {episode["steps"]} steps |')
    goals = sum(turn['outcome'] == 'goal' for turn in turns)
    print(f'\n{goals} of {len(turns)} forced turns reach the goal')
    print(json.dumps({
        'checkpoint': args.checkpoint, 'seed': args.seed,
        'episodes': {('blocked' if key else 'open'): {
            'outcome': value['outcome'], 'steps': value['steps'],
            'values': [round(row[3], 3) for row in value['trace']],
            'max_probability': float(np.max([row[4] for row in value['trace']]))}
            for key, value in episodes.items()},
        'forced_turns': turns}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
