"""
The checkpoint file: safetensors with verified JSON metadata, read without torch.

File format: one plain safetensors file (``*.safetensors``). Its header's ``__metadata__``
holds a single string entry, ``macn_nav``, a JSON object::

    {"format": "macn_nav.checkpoint", "format_version": 1,
     "kind": "policy" | "training_state",
     "variant": "ma_ac_ar", "model_config": {...}, "action_count": 5,
     "action_set": {...}, "scan_spec": {...}, "provenance": {...},
     "counters": {...}, "optimizer": {...},          # training_state only
     "sha256": "<hex>"}

``sha256`` covers the canonical JSON of every other metadata field and, in name order, each
tensor's name, dtype (torch's name for it), shape and bytes, so one flipped byte anywhere is
caught. Policy tensors are the ``state_dict`` names; a training state prefixes them with
``policy/`` and stores the optimizer state as ``optimizer/<parameter index>/<key>``.

Reading never unpickles (safetensors holds raw arrays only) and refuses with
:class:`CheckpointError` (one type, a message saying what is wrong): unreadable, truncated or
non-safetensors files (pickles, ``torch.save`` archives), a digest mismatch, NaN/Inf, unknown
format versions and inconsistent metadata. This module gives the verified arrays and what the
metadata says; :mod:`macn_nav.checkpoint` builds and saves torch models from and into it, and
:func:`macn_nav.control.load_weights` drives from the arrays directly (the policy node imports
no torch).
"""

from dataclasses import dataclass, field
import hashlib
import json
import os
from pathlib import Path
import struct
import time
from typing import Dict, NamedTuple, Tuple

from macn_nav.actions import ActionSet, ActionSetError
from macn_nav.model.config import ModelConfig, ModelError, Variant
from macn_nav.scan import ScanError, ScanSpec
import numpy as np
from safetensors.numpy import load as load_safetensors

FORMAT = 'macn_nav.checkpoint'
FORMAT_VERSION = 1
METADATA_KEY = 'macn_nav'
MAX_FILE_BYTES = 1 << 30
"""Files above 1 GiB are refused before reading (a policy is a few MiB)."""

DIGEST_DTYPES = {np.dtype(name): f'torch.{torch_name}' for name, torch_name in (
    ('float16', 'float16'), ('float32', 'float32'), ('float64', 'float64'),
    ('int8', 'int8'), ('int16', 'int16'), ('int32', 'int32'), ('int64', 'int64'),
    ('uint8', 'uint8'), ('bool', 'bool'))}
"""The dtype names the digest covers: torch's, as the first checkpoints were hashed."""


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


class PolicyDescription(NamedTuple):
    """What a checkpoint's metadata says about its policy, checked for consistency."""

    variant: Variant
    config: ModelConfig
    action_count: int
    meta: CheckpointMeta


def let_other_threads_run():
    """
    Give the GIL to a thread that waits for it, if one does (``time.sleep(0)`` releases it).

    CPython passes the GIL to a waiting thread when its holder blocks, or else only after the
    switch interval (5 ms). Called between the stages of a load, so that the policy node's
    control thread waits for one stage rather than the whole load: a 1 ms ticker beside a
    loader thread was up to 4.4 ms late without, 1.3 ms with (``bench/load_stall.py``;
    BENCHMARKS.md, "Control loop over DDS").
    """
    time.sleep(0)


def digest(metadata: dict, arrays: Dict[str, np.ndarray]) -> str:
    """Hash ``metadata`` (without its own ``sha256``) and ``arrays``: the file's ``sha256``."""
    hashed = hashlib.sha256(json.dumps(metadata, sort_keys=True).encode())
    for name in sorted(arrays):
        array = arrays[name]
        dtype = DIGEST_DTYPES.get(array.dtype)
        if dtype is None:
            raise CheckpointError(f'tensor {name!r} has dtype {array.dtype}, which checkpoints '
                                  'do not hold')
        hashed.update(f'\0{name}\0{dtype}\0{list(array.shape)}\0'.encode())
        hashed.update(np.ascontiguousarray(array).tobytes())
    return hashed.hexdigest()


def _read(path) -> Tuple[dict, Dict[str, np.ndarray]]:
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise CheckpointError(f'{path}: {size} bytes is too large for a checkpoint')
        data = Path(path).read_bytes()
    except OSError as error:
        raise CheckpointError(f'cannot read checkpoint {path}: {error}') from error
    let_other_threads_run()
    try:
        if len(data) < 8:
            raise ValueError(f'{len(data)} bytes')
        (header_size,) = struct.unpack('<Q', data[:8])
        if header_size > len(data) - 8:
            raise ValueError('header longer than the file')
        header = json.loads(data[8:8 + header_size])
        metadata = json.loads(header['__metadata__'][METADATA_KEY])
        arrays = load_safetensors(data)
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
    return metadata, arrays


def read_verified(path, kind: str) -> Tuple[dict, Dict[str, np.ndarray]]:
    """
    Read ``path``, check its format, digest, ``kind`` and finiteness; metadata and arrays.

    The metadata comes back without its ``sha256``.
    """
    metadata, arrays = _read(path)
    let_other_threads_run()
    if metadata.get('format') != FORMAT:
        raise CheckpointError(f'{path}: not a {FORMAT} file')
    if metadata.get('format_version') != FORMAT_VERSION:
        raise CheckpointError(f'{path}: unknown format version {metadata.get("format_version")!r}'
                              f' (this code reads version {FORMAT_VERSION})')
    recorded = metadata.pop('sha256', None)
    if recorded != digest(metadata, arrays):
        raise CheckpointError(f'{path}: sha256 mismatch, the file is corrupted')
    let_other_threads_run()
    if metadata.get('kind') != kind:
        raise CheckpointError(f'{path} holds a {metadata.get("kind")!r}, expected {kind!r}')
    for name, array in arrays.items():
        if np.issubdtype(array.dtype, np.floating) and not np.isfinite(array).all():
            raise CheckpointError(f'{path}: tensor {name!r} has NaN or Inf values')
    let_other_threads_run()
    return metadata, arrays


def describe_policy(path, metadata: dict) -> PolicyDescription:
    """Parse the policy's variant, sizes, actions and scan spec; refuse them inconsistent."""
    try:
        config = ModelConfig.from_dict(metadata.get('model_config'))
        variant = Variant.parse(metadata.get('variant'))
        meta = CheckpointMeta(ActionSet.from_dict(metadata.get('action_set')),
                              ScanSpec.from_dict(metadata.get('scan_spec')),
                              metadata.get('provenance'))
    except (ModelError, ActionSetError, ScanError, TypeError) as error:
        raise CheckpointError(f'{path}: bad metadata: {error}') from None
    if not isinstance(meta.provenance, dict):
        raise CheckpointError(f'{path}: provenance must be a JSON object')
    action_count = metadata.get('action_count')
    if (isinstance(action_count, bool) or not isinstance(action_count, int)
            or len(meta.action_set) != action_count or meta.scan_spec.beams != config.beams):
        raise CheckpointError(f'{path}: action set or scan spec do not fit the model')
    return PolicyDescription(variant, config, action_count, meta)


def weights_version(path, provenance: dict) -> str:
    """
    Name a checkpoint's weights: ``provenance['version']`` when set, else its content hash.

    The hash form (``sha256:`` and 12 hex digits of the file) identifies the exact bytes, so two
    different files never share a version.
    """
    version = provenance.get('version') if isinstance(provenance, dict) else None
    if isinstance(version, str) and version:
        return version
    file_digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return f'sha256:{file_digest[:12]}'
