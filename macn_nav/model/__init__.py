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

The names below load their module on first use, so that the torch-free parts (``config``,
``state``, ``numpy_step``: what the policy node drives with) import without torch.
"""

import importlib

_HOMES = {
    'ModelConfig': 'config', 'ModelError': 'config', 'Variant': 'config',
    'DNCState': 'state', 'LSTMState': 'state', 'MemoryState': 'state',
    'RecurrentState': 'state',
    'ActResult': 'policy', 'build_policy': 'policy', 'detach_state': 'policy',
    'MACNPolicy': 'policy', 'reset_state': 'policy', 'Unroll': 'policy',
}

__all__ = sorted(_HOMES)


def __getattr__(name):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(f'{__name__}.{home}'), name)
