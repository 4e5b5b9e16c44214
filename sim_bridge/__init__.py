"""
Headless pybullet Scarab simulator: lidar, worlds, Gymnasium envs (ROS-free core).

Importing the package registers the Gymnasium ids in :data:`ENV_IDS`, e.g.
``gymnasium.make('MacnCircuit2-v0')``.
"""

import gymnasium

ENV_IDS = {
    'MacnCircuit-v0': {'world': 'circuit'},
    'MacnCircuit2-v0': {'world': 'circuit2'},
    'MacnLevine-v0': {'world': 'levine_world'},
    'MacnCircuitRealityGap-v0': {'world': 'circuit', 'randomization': 'reality_gap'},
}
"""Registered ids and their :class:`sim_bridge.env.ScarabNavEnv` keyword arguments."""

for _env_id, _kwargs in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        # Truncation is the env's own (500 steps, paper §IV); no TimeLimit wrapper on top.
        gymnasium.register(_env_id, entry_point='sim_bridge.env:ScarabNavEnv', kwargs=_kwargs,
                           max_episode_steps=None)
