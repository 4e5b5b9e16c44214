"""Test helper: small real checkpoints of untrained policies."""

from macn_nav.checkpoint import CheckpointMeta, save_checkpoint
from macn_nav.model.policy import build_policy
import torch


def write_checkpoint(path, version, seed=0, variant='ma_ac_ar'):
    """Save a freshly initialised policy (``seed``) whose weights are named ``version``."""
    torch.manual_seed(seed)
    policy = build_policy(variant, action_count=5)
    return save_checkpoint(path, policy, CheckpointMeta(provenance={'version': version}))
