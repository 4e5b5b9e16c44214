"""
Policy checkpoints and resumable training states: safetensors with verified JSON metadata.

File format: one plain safetensors file (``*.safetensors``). Its header's ``__metadata__``
holds a single string entry, ``macn_nav``, a JSON object::

    {"format": "macn_nav.checkpoint", "format_version": 1,
     "kind": "policy" | "training_state",
     "variant": "ma_ac_ar", "model_config": {...}, "action_count": 5,
     "action_set": {...}, "scan_spec": {...}, "provenance": {...},
     "counters": {...}, "optimizer": {...},          # training_state only
     "sha256": "<hex>"}

``sha256`` covers the canonical JSON of every other metadata field and, in name order, each
tensor's name, dtype, shape and bytes, so one flipped byte anywhere is caught. Policy tensors
are the ``state_dict`` names; a training state prefixes them with ``policy/`` and stores the
optimizer state as ``optimizer/<parameter index>/<key>``.

Loading never unpickles (safetensors holds raw tensors only) and refuses with
:class:`CheckpointError` (one type, a message saying what is wrong): unreadable, truncated or
non-safetensors files (pickles, ``torch.save`` archives), a digest mismatch, NaN/Inf, unknown
format versions, inconsistent metadata, and tensor names, shapes or dtypes that do not match
the model the metadata describes. Nothing is changed by a refused load, so a running policy
keeps running. Saving is atomic (:func:`macn_nav.atomic.write_atomically`: a temporary file
beside the target, fsynced and renamed over it), so readers see the old or the new file, never
half a file.
"""

from dataclasses import dataclass, field
import hashlib
import json
import os
from pathlib import Path
import struct
from typing import Dict, NamedTuple, Tuple

from macn_nav.actions import ActionSet, ActionSetError
from macn_nav.atomic import write_atomically
from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.model.policy import build_policy, MACNPolicy
from macn_nav.scan import ScanError, ScanSpec
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors
import torch

FORMAT = 'macn_nav.checkpoint'
FORMAT_VERSION = 1
METADATA_KEY = 'macn_nav'
MAX_FILE_BYTES = 1 << 30
"""Files above 1 GiB are refused before reading (a policy is a few MiB)."""

POLICY_PREFIX = 'policy/'
OPTIMIZER_PREFIX = 'optimizer/'


class CheckpointError(Exception):
    """A checkpoint that cannot be saved or must not be loaded; the message says why."""


@dataclass(frozen=True)
class CheckpointMeta:
    """What a checkpoint records besides the weights."""

    action_set: ActionSet = ActionSet()
    """The discrete actions the policy's outputs index."""

    scan_spec: ScanSpec = ScanSpec()
    """The lidar resampling the policy was trained with."""

    provenance: dict = field(default_factory=dict)
    """Free JSON object: world, seed, steps, commit, date, parent checkpoint..."""


class TrainingState(NamedTuple):
    """A loaded training state, ready to resume."""

    policy: MACNPolicy
    meta: CheckpointMeta
    optimizer_state: dict
    """For ``optimizer.load_state_dict`` of an optimizer over ``policy.parameters()``."""

    counters: Dict[str, int]
    """Training counters (updates, environment steps, episodes...)."""


def _digest(metadata: dict, tensors: Dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256(json.dumps(metadata, sort_keys=True).encode())
    for name in sorted(tensors):
        tensor = tensors[name].contiguous()
        digest.update(f'\0{name}\0{tensor.dtype}\0{list(tensor.shape)}\0'.encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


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
        metadata = dict(metadata, sha256=_digest(metadata, tensors))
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


def _read(path) -> Tuple[dict, Dict[str, torch.Tensor]]:
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise CheckpointError(f'{path}: {size} bytes is too large for a checkpoint')
        data = Path(path).read_bytes()
    except OSError as error:
        raise CheckpointError(f'cannot read checkpoint {path}: {error}') from error
    try:
        if len(data) < 8:
            raise ValueError(f'{len(data)} bytes')
        (header_size,) = struct.unpack('<Q', data[:8])
        if header_size > len(data) - 8:
            raise ValueError('header longer than the file')
        header = json.loads(data[8:8 + header_size])
        metadata = json.loads(header['__metadata__'][METADATA_KEY])
        tensors = load_safetensors(data)
    except Exception as error:  # safetensors raises its own, undocumented error types.
        # Only a file that is not safetensors may be called a pickle: a safetensors header
        # length can itself start with the pickle protocol byte 0x80.
        if data[:4] == b'PK\x03\x04' or (data[:1] == b'\x80' and data[1:2] in b'\x02\x03\x04\x05'):
            raise CheckpointError(f'{path} looks like a pickle / torch.save file; checkpoints '
                                  'are safetensors and pickles are never loaded') from None
        raise CheckpointError(f'{path} is truncated or not a valid macn_nav checkpoint: '
                              f'{type(error).__name__}: {error}') from None
    if not isinstance(metadata, dict):
        raise CheckpointError(f'{path}: metadata is not a JSON object')
    return metadata, tensors


def _verified(path, kind: str) -> Tuple[dict, Dict[str, torch.Tensor]]:
    metadata, tensors = _read(path)
    if metadata.get('format') != FORMAT:
        raise CheckpointError(f'{path}: not a {FORMAT} file')
    if metadata.get('format_version') != FORMAT_VERSION:
        raise CheckpointError(f'{path}: unknown format version {metadata.get("format_version")!r}'
                              f' (this code reads version {FORMAT_VERSION})')
    recorded = metadata.pop('sha256', None)
    if recorded != _digest(metadata, tensors):
        raise CheckpointError(f'{path}: sha256 mismatch, the file is corrupted')
    if metadata.get('kind') != kind:
        raise CheckpointError(f'{path} holds a {metadata.get("kind")!r}, expected {kind!r}')
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f'{path}: tensor {name!r} has NaN or Inf values')
    return metadata, tensors


def _policy_from(path, metadata: dict, tensors: Dict[str, torch.Tensor]):
    try:
        config = ModelConfig.from_dict(metadata.get('model_config'))
        policy = build_policy(Variant.parse(metadata.get('variant')), config,
                              metadata.get('action_count'))
        meta = CheckpointMeta(ActionSet.from_dict(metadata.get('action_set')),
                              ScanSpec.from_dict(metadata.get('scan_spec')),
                              metadata.get('provenance'))
    except (ModelError, ActionSetError, ScanError, TypeError) as error:
        raise CheckpointError(f'{path}: bad metadata: {error}') from None
    if not isinstance(meta.provenance, dict):
        raise CheckpointError(f'{path}: provenance must be a JSON object')
    if len(meta.action_set) != policy.action_count or meta.scan_spec.beams != config.beams:
        raise CheckpointError(f'{path}: action set or scan spec do not fit the model')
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
    return policy.eval(), meta


def load_checkpoint(path) -> Tuple[MACNPolicy, CheckpointMeta]:
    """Verify and load a policy checkpoint; raises :class:`CheckpointError` if anything is off."""
    metadata, tensors = _verified(path, 'policy')
    return _policy_from(path, metadata, tensors)


def load_training_state(path) -> TrainingState:
    """Verify and load a training state written by :func:`save_training_state`."""
    metadata, tensors = _verified(path, 'training_state')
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


def weights_version(path, provenance: dict) -> str:
    """
    Name a checkpoint's weights: ``provenance['version']`` when set, else its content hash.

    The hash form (``sha256:`` and 12 hex digits of the file) identifies the exact bytes, so two
    different files never share a version.
    """
    version = provenance.get('version') if isinstance(provenance, dict) else None
    if isinstance(version, str) and version:
        return version
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return f'sha256:{digest[:12]}'
