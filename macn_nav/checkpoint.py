"""
Policy checkpoints and resumable training states of torch models, saved and loaded.

The file format, read without torch, is :mod:`macn_nav.checkpoint_file`'s.

:func:`save_checkpoint` / :func:`load_checkpoint` write and read a policy,
:func:`save_training_state` / :func:`load_training_state` a policy with its optimizer state
and counters. Loading refuses with :class:`CheckpointError` everything the file module does,
and tensor names, shapes or dtypes that do not match the model the metadata describes. Nothing
is changed by a refused load, so a running policy keeps running. Saving is atomic
(:func:`macn_nav.atomic.write_atomically`: a temporary file beside the target, fsynced and
renamed over it), so readers see the old or the new file, never half a file.
"""

import json
from pathlib import Path
from typing import Dict, NamedTuple, Tuple

from macn_nav.atomic import write_atomically
from macn_nav.checkpoint_file import (CheckpointError, CheckpointMeta, describe_policy, digest,
                                      FORMAT, FORMAT_VERSION, METADATA_KEY, read_verified,
                                      weights_version)
from macn_nav.model.config import ModelError
from macn_nav.model.policy import build_policy, MACNPolicy
import numpy as np
from safetensors.torch import save as save_safetensors
import torch

__all__ = ['CheckpointError', 'CheckpointMeta', 'load_checkpoint', 'load_training_state',
           'save_checkpoint', 'save_training_state', 'TrainingState', 'weights_version']

POLICY_PREFIX = 'policy/'
OPTIMIZER_PREFIX = 'optimizer/'


class TrainingState(NamedTuple):
    """A loaded training state, ready to resume."""

    policy: MACNPolicy
    meta: CheckpointMeta
    optimizer_state: dict
    """For ``optimizer.load_state_dict`` of an optimizer over ``policy.parameters()``."""

    counters: Dict[str, int]
    """Training counters (updates, environment steps, episodes...)."""


def _base_metadata(kind: str, policy: MACNPolicy, meta: CheckpointMeta) -> dict:
    if not isinstance(policy, MACNPolicy):
        raise CheckpointError(f'can only save a MACNPolicy, got {type(policy).__name__}')
    if not isinstance(meta, CheckpointMeta):
        raise CheckpointError(f'meta must be a CheckpointMeta, got {type(meta).__name__}')
    if len(meta.action_set) != policy.action_count:
        raise CheckpointError(f'action set has {len(meta.action_set)} actions, the policy '
                              f'{policy.action_count}')
    if meta.scan_spec.beams != policy.config.beams:
        raise CheckpointError(f'scan spec has {meta.scan_spec.beams} beams, the policy '
                              f'expects {policy.config.beams}')
    return {
        'format': FORMAT, 'format_version': FORMAT_VERSION, 'kind': kind,
        'variant': policy.variant.value, 'model_config': policy.config.to_dict(),
        'action_count': policy.action_count, 'action_set': meta.action_set.to_dict(),
        'scan_spec': meta.scan_spec.to_dict(), 'provenance': meta.provenance,
    }


def _policy_tensors(policy: MACNPolicy, prefix: str = '') -> Dict[str, torch.Tensor]:
    return {prefix + name: tensor.detach().cpu().contiguous().clone()
            for name, tensor in policy.state_dict().items()}


def _write(path, metadata: dict, tensors: Dict[str, torch.Tensor]) -> Path:
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f'refusing to save non-finite tensor {name!r}')
    try:
        arrays = {name: tensor.numpy() for name, tensor in tensors.items()}
        metadata = dict(metadata, sha256=digest(metadata, arrays))
        blob = save_safetensors(tensors, metadata={METADATA_KEY: json.dumps(metadata)})
    except (TypeError, ValueError) as error:
        raise CheckpointError(f'cannot serialise checkpoint: {error}') from error
    try:
        return write_atomically(path, blob)
    except OSError as error:
        raise CheckpointError(f'cannot write {path}: {error}') from error


def save_checkpoint(path, policy: MACNPolicy, meta: CheckpointMeta = CheckpointMeta()) -> Path:
    """Atomically write ``policy`` and ``meta`` to ``path``; returns the path."""
    return _write(path, _base_metadata('policy', policy, meta), _policy_tensors(policy))


def save_training_state(path, policy: MACNPolicy, optimizer: torch.optim.Optimizer,
                        counters: Dict[str, int],
                        meta: CheckpointMeta = CheckpointMeta()) -> Path:
    """Atomically write policy, optimizer state and integer counters, for resuming training."""
    metadata = _base_metadata('training_state', policy, meta)
    if not (isinstance(counters, dict) and all(
            isinstance(key, str) and isinstance(value, int) and not isinstance(value, bool)
            for key, value in counters.items())):
        raise CheckpointError(f'counters must map names to integers, got {counters!r}')
    state = optimizer.state_dict()
    tensors = _policy_tensors(policy, POLICY_PREFIX)
    for index, entries in state['state'].items():
        for key, value in entries.items():
            value = value if isinstance(value, torch.Tensor) else torch.tensor(value)
            tensors[f'{OPTIMIZER_PREFIX}{index}/{key}'] = value.detach().cpu().contiguous()
    metadata['counters'] = dict(counters)
    metadata['optimizer'] = {'type': type(optimizer).__name__,
                             'param_groups': state['param_groups']}
    return _write(path, metadata, tensors)


def _tensors(arrays: Dict[str, np.ndarray]) -> Dict[str, torch.Tensor]:
    return {name: torch.from_numpy(array) for name, array in arrays.items()}


def _policy_from(path, metadata: dict, tensors: Dict[str, torch.Tensor]):
    description = describe_policy(path, metadata)
    try:
        policy = build_policy(description.variant, description.config,
                              description.action_count)
    except ModelError as error:
        raise CheckpointError(f'{path}: bad metadata: {error}') from None
    expected = policy.state_dict()
    if set(tensors) != set(expected):
        missing, extra = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
        raise CheckpointError(f'{path}: tensors do not match the model (missing {missing}, '
                              f'unexpected {extra})')
    for name, tensor in tensors.items():
        if tensor.shape != expected[name].shape or tensor.dtype != expected[name].dtype:
            raise CheckpointError(f'{path}: tensor {name!r} is {tensor.dtype} '
                                  f'{list(tensor.shape)}, the model needs '
                                  f'{expected[name].dtype} {list(expected[name].shape)}')
    policy.load_state_dict(tensors, strict=True)
    return policy.eval(), description.meta


def load_checkpoint(path) -> Tuple[MACNPolicy, CheckpointMeta]:
    """Verify and load a policy checkpoint; raises :class:`CheckpointError` if anything is off."""
    metadata, arrays = read_verified(path, 'policy')
    return _policy_from(path, metadata, _tensors(arrays))


def load_training_state(path) -> TrainingState:
    """Verify and load a training state written by :func:`save_training_state`."""
    metadata, arrays = read_verified(path, 'training_state')
    tensors = _tensors(arrays)
    policy_tensors = {name[len(POLICY_PREFIX):]: tensor for name, tensor in tensors.items()
                      if name.startswith(POLICY_PREFIX)}
    policy, meta = _policy_from(path, metadata, policy_tensors)
    parameters = list(policy.parameters())
    optimizer = metadata.get('optimizer')
    counters = metadata.get('counters')
    if not (isinstance(optimizer, dict) and isinstance(optimizer.get('param_groups'), list)
            and isinstance(counters, dict)
            and all(isinstance(value, int) for value in counters.values())):
        raise CheckpointError(f'{path}: optimizer or counters metadata missing or malformed')
    grouped = sorted(index for group in optimizer['param_groups']
                     for index in (group.get('params', []) if isinstance(group, dict) else []))
    if grouped != list(range(len(parameters))):
        raise CheckpointError(f'{path}: optimizer parameter groups do not cover the model')
    state = {}
    for name, tensor in tensors.items():
        if name.startswith(POLICY_PREFIX):
            continue
        parts = name.split('/')
        if len(parts) != 3 or parts[0] + '/' != OPTIMIZER_PREFIX or not parts[1].isdigit():
            raise CheckpointError(f'{path}: unexpected tensor {name!r}')
        index = int(parts[1])
        if index >= len(parameters) or tensor.dim() and tensor.shape != parameters[index].shape:
            raise CheckpointError(f'{path}: optimizer tensor {name!r} does not fit the model')
        state.setdefault(index, {})[parts[2]] = tensor
    policy.train()
    return TrainingState(policy, meta, {'state': state, 'param_groups': optimizer['param_groups']},
                         dict(counters))
