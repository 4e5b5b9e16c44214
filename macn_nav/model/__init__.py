"""
The MACN actor-critic policy (paper §II-IV), ROS-free.

Usage (the ROS policy node, the sim trainer and the on-robot learner all use this)::

    from macn_nav.actions import ActionSet
    from macn_nav.model import build_policy, ModelConfig
    from macn_nav.scan import laserscan_fields, scan_to_input, ScanSpec

    actions = ActionSet()
    policy = build_policy('ma_ac_ar', ModelConfig(), len(actions), seed=0).eval()
    state = policy.initial_state(1)              # LSTMState or DNCState (NamedTuples)
    episode_start = True
    for message in scans:                        # one LaserScan-like per control period
        scan = scan_to_input(**laserscan_fields(message), spec=ScanSpec())   # (100,) in [0, 1]
        decision = policy.act(scan, state, episode_start, greedy=True)       # inference mode
        state, episode_start = decision.state, False
        linear_x, angular_z = actions.command(int(decision.actions[0]))

``act`` takes ``(B, beams)`` or one ``(beams,)`` scan and returns numpy ``actions`` ``(B,)``,
``values`` ``(B,)``, ``probabilities`` ``(B, A)`` and the next ``state``; sequences whose
``episode_start`` is true are reset first. Variants come from one flag: ``ac``, ``ac_ar``,
``ma_ac``, ``ma_ac_ar`` (:class:`Variant`). Bad input raises :class:`ModelError`.
Training uses :meth:`MACNPolicy.unroll` through :mod:`macn_nav.rl`; weights are saved and
loaded by :mod:`macn_nav.checkpoint`.
"""

from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.model.memory import DNCState, LSTMState, MemoryState
from macn_nav.model.policy import (ActResult, build_policy, detach_state, MACNPolicy,
                                   RecurrentState, reset_state, Unroll)

__all__ = ['ActResult', 'build_policy', 'detach_state', 'DNCState', 'LSTMState', 'MACNPolicy',
           'MemoryState', 'ModelConfig', 'ModelError', 'RecurrentState', 'reset_state', 'Unroll',
           'Variant']
