"""Checkpoints: bit-exact round trips, refusal of every kind of bad file, the atomic write."""

import json
import os
from pathlib import Path
import pickle
import stat
import struct

from macn_nav import checkpoint_file
from macn_nav.actions import ActionSet
from macn_nav.atomic import write_atomically
from macn_nav.checkpoint import (CheckpointError, CheckpointMeta, load_checkpoint,
                                 load_training_state, save_checkpoint, save_training_state)
from macn_nav.control import load_weights
from macn_nav.model.config import ModelConfig
from macn_nav.model.policy import build_policy
from macn_nav.rl.config import A2CConfig
from macn_nav.rl.update import make_optimizer
from macn_nav.scan import ScanSpec
import numpy as np
import pytest
from safetensors.torch import save_file
import torch

SMALL = ModelConfig(encoder_channels=4, feature_size=8, vi_iterations=2, controller_size=16,
                    memory_slots=8, word_size=4, read_heads=1, dense_size=16, auxiliary_size=8)
LOADERS = (load_checkpoint, load_weights)
"""The torch model's loader (training, the learner) and the robot's (the policy node)."""

META = CheckpointMeta(ActionSet(0.3, (-1.0, 0.0, 1.0)), ScanSpec(range_max=4.0),
                      {'world': 'circuit2', 'updates': 12})


@pytest.fixture
def policy():
    return build_policy('ma_ac_ar', SMALL, 3, seed=3)


@pytest.fixture
def saved(tmp_path, policy):
    return save_checkpoint(tmp_path / 'policy.safetensors', policy, META)


def assert_same_weights(first, second):
    first_state, second_state = first.state_dict(), second.state_dict()
    assert first_state.keys() == second_state.keys()
    for name in first_state:
        assert torch.equal(first_state[name], second_state[name]), name


@pytest.mark.parametrize('variant', ['ac', 'ac_ar', 'ma_ac', 'ma_ac_ar'])
def test_round_trip_is_bit_exact(tmp_path, variant):
    policy = build_policy(variant, SMALL, 3, seed=1)
    path = save_checkpoint(tmp_path / 'p.safetensors', policy, META)
    loaded, meta = load_checkpoint(path)
    assert loaded.variant == policy.variant and loaded.config == SMALL
    assert meta == META
    assert_same_weights(policy, loaded)
    scans = np.random.default_rng(0).random((2, 100), dtype=np.float32)
    first = policy.act(scans, policy.initial_state(2), True, greedy=True)
    second = loaded.act(scans, loaded.initial_state(2), True, greedy=True)
    np.testing.assert_array_equal(first.probabilities, second.probabilities)


def test_save_is_atomic_and_leaves_no_temporary_files(tmp_path, policy, saved):
    other = build_policy('ma_ac_ar', SMALL, 3, seed=4)
    save_checkpoint(saved, other, META)
    assert [path.name for path in tmp_path.iterdir()] == ['policy.safetensors']
    assert_same_weights(load_checkpoint(saved)[0], other)


def test_a_failed_save_is_a_checkpoint_error_and_keeps_the_old_file(
        tmp_path, policy, saved, monkeypatch):
    before = saved.read_bytes()
    monkeypatch.setattr('macn_nav.atomic.os.replace', fail_with_disk_full)
    with pytest.raises(CheckpointError, match=f'cannot write {saved}: .*No space left'):
        save_checkpoint(saved, build_policy('ma_ac_ar', SMALL, 3, seed=4), META)
    assert saved.read_bytes() == before
    assert [path.name for path in tmp_path.iterdir()] == ['policy.safetensors']
    with pytest.raises(CheckpointError, match='cannot write'):
        save_checkpoint(tmp_path / 'missing' / 'p.safetensors', policy, META)


def fail_with_disk_full(*args):
    raise OSError(28, 'No space left on device')


def test_the_atomic_write_syncs_the_file_renames_it_then_syncs_the_directory(
        tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(descriptor):
        kind = 'dir' if stat.S_ISDIR(os.fstat(descriptor).st_mode) else 'file'
        events.append(f'fsync {kind}')
        real_fsync(descriptor)

    def replace(source, target):
        beside = Path(source).parent == Path(target).parent
        events.append('rename from the same folder' if beside else 'rename from elsewhere')
        real_replace(source, target)
    monkeypatch.setattr('macn_nav.atomic.os.fsync', fsync)
    monkeypatch.setattr('macn_nav.atomic.os.replace', replace)
    target = write_atomically(tmp_path / 'state.json', '{"é": 1}')
    assert events == ['fsync file', 'rename from the same folder', 'fsync dir']
    assert target == tmp_path / 'state.json' and target.read_text() == '{"é": 1}'
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask


@pytest.mark.parametrize('content', [b'\x00bytes', 'text', lambda handle: handle.write(b'fn')])
def test_the_atomic_write_takes_bytes_text_or_a_writer(tmp_path, content):
    path = write_atomically(tmp_path / 'f', content)
    assert path.read_bytes() in (b'\x00bytes', b'text', b'fn')
    assert [item.name for item in tmp_path.iterdir()] == ['f']


def test_a_failing_writer_leaves_the_old_file_and_no_temporary_one(tmp_path):
    path = write_atomically(tmp_path / 'f', b'old')

    def half_then_fail(handle):
        handle.write(b'ne')
        raise ValueError('cannot serialise')
    with pytest.raises(ValueError, match='cannot serialise'):
        write_atomically(path, half_then_fail)
    assert path.read_bytes() == b'old' and [item.name for item in tmp_path.iterdir()] == ['f']


def test_truncated_files_are_refused(saved):
    data = saved.read_bytes()
    for length in (0, 7, 100, len(data) // 2, len(data) - 1):
        saved.write_bytes(data[:length])
        for load in LOADERS:
            with pytest.raises(CheckpointError):
                load(saved)


def test_flipped_bytes_are_refused(saved):
    data = saved.read_bytes()
    header_size = struct.unpack('<Q', data[:8])[0]
    # Header length, inside the JSON header, first tensor byte, middle and last byte.
    for position in (0, 8 + header_size // 2, 8 + header_size, len(data) // 2, len(data) - 1):
        corrupted = bytearray(data)
        corrupted[position] ^= 0xFF
        saved.write_bytes(bytes(corrupted))
        for load in LOADERS:
            with pytest.raises(CheckpointError):
                load(saved)


def test_non_finite_tensors_are_refused(tmp_path, policy):
    with torch.no_grad():
        policy.actor.bias[0] = float('nan')
    with pytest.raises(CheckpointError, match='non-finite'):
        save_checkpoint(tmp_path / 'nan.safetensors', policy, META)
    # Written by someone else, with a matching digest: still refused at load.
    path = tmp_path / 'forged.safetensors'
    rewrite(path, build_policy('ma_ac_ar', SMALL, 3, seed=3), META,
            lambda tensors: tensors['actor.bias'].fill_(float('inf')))
    with pytest.raises(CheckpointError, match='NaN or Inf'):
        load_checkpoint(path)


def rewrite(path, policy, meta, change_tensors=None, change_metadata=None):
    """Save, then rewrite with changed tensors / metadata and a *correct* digest."""
    save_checkpoint(path, policy, meta)
    metadata, arrays = checkpoint_file._read(path)
    tensors = {name: torch.from_numpy(array) for name, array in arrays.items()}
    metadata.pop('sha256')
    if change_tensors:
        change_tensors(tensors)
    if change_metadata:
        change_metadata(metadata)
    metadata['sha256'] = checkpoint_file.digest(
        metadata, {name: tensor.numpy() for name, tensor in tensors.items()})
    save_file(tensors, str(path), metadata={'macn_nav': json.dumps(metadata)})


def test_wrong_shapes_and_names_are_refused_by_the_model_and_the_robot(tmp_path, policy):
    """The torch model (training, the learner) and the numpy step (the policy node) alike."""
    path = tmp_path / 'shape.safetensors'

    def widen(tensors):
        tensors['actor.bias'] = torch.zeros(7)
    rewrite(path, policy, META, change_tensors=widen)
    with pytest.raises(CheckpointError, match='actor.bias'):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match='actor.bias'):
        load_weights(path)

    def drop(tensors):
        del tensors['critic.bias']
    rewrite(path, policy, META, change_tensors=drop)
    with pytest.raises(CheckpointError, match='missing'):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="needs parameter 'critic.bias'"):
        load_weights(path)

    def other_size(metadata):
        metadata['model_config']['dense_size'] = 32
    rewrite(path, policy, META, change_metadata=other_size)
    with pytest.raises(CheckpointError, match='tensor'):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="'dense.0.weight'"):
        load_weights(path)

    def huge_memory(metadata):  # sizes no parameter, only the state: N x N links, 40 GB
        metadata['model_config']['memory_slots'] = 100_000
    rewrite(path, policy, META, change_metadata=huge_memory)
    for load in (load_weights, load_checkpoint):  # before either makes anything of that size
        with pytest.raises(CheckpointError, match=r'memory_slots 100000 is more than 2048'):
            load(path)


def test_unknown_versions_and_bad_metadata_are_refused(tmp_path, policy):
    path = tmp_path / 'meta.safetensors'
    changes = [
        lambda metadata: metadata.update(format_version=2),
        lambda metadata: metadata.update(format='other'),
        lambda metadata: metadata.update(variant='dqn'),
        lambda metadata: metadata.update(action_count=4),
        lambda metadata: metadata.update(action_count='5'),
        lambda metadata: metadata.update(action_count=True),
        lambda metadata: metadata['scan_spec'].update(beams=50),
        lambda metadata: metadata.update(kind='training_state'),
    ]
    for change in changes:
        rewrite(path, policy, META, change_metadata=change)
        for load in LOADERS:
            with pytest.raises(CheckpointError):
                load(path)


def test_pickles_and_foreign_files_are_refused(tmp_path, policy):
    cases = {
        'torch.pt': lambda path: torch.save(policy.state_dict(), path),
        'pickle.pkl': lambda path: path.write_bytes(pickle.dumps({'weights': [1.0]})),
        'plain.safetensors': lambda path: save_file(policy.state_dict(), str(path)),
        'text.json': lambda path: path.write_text('{"a": 1}'),
    }
    for name, write in cases.items():
        path = tmp_path / name
        write(path)
        for load in LOADERS:
            with pytest.raises(CheckpointError):
                load(path)
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / 'missing.safetensors')


def test_saving_checks_the_metadata_against_the_policy(tmp_path, policy):
    with pytest.raises(CheckpointError, match='actions'):
        save_checkpoint(tmp_path / 'x.safetensors', policy, CheckpointMeta())
    with pytest.raises(CheckpointError):
        save_checkpoint(tmp_path / 'x.safetensors', policy,
                        CheckpointMeta(META.action_set, META.scan_spec, {'bad': object()}))
    assert list(tmp_path.iterdir()) == []


def test_training_state_resumes_identically(tmp_path, policy):
    optimizer = make_optimizer(policy, A2CConfig(learning_rate=1e-2))

    def descend(model, opt):
        opt.zero_grad()
        sum(parameter.square().sum() for parameter in model.parameters()).backward()
        opt.step()

    descend(policy, optimizer)
    path = save_training_state(tmp_path / 'train.safetensors', policy, optimizer,
                               {'updates': 1, 'env_steps': 480}, META)
    state = load_training_state(path)
    assert state.counters == {'updates': 1, 'env_steps': 480} and state.meta == META
    resumed = make_optimizer(state.policy, A2CConfig(learning_rate=1e-2))
    resumed.load_state_dict(state.optimizer_state)
    descend(policy, optimizer)
    descend(state.policy, resumed)
    assert_same_weights(policy, state.policy)
    with pytest.raises(CheckpointError, match='expected'):
        load_checkpoint(path)

    data = bytearray(path.read_bytes())
    data[-3] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match='sha256'):
        load_training_state(path)


def test_a_safetensors_header_that_starts_like_a_pickle_still_loads(tmp_path, policy):
    # The first byte is the header length's low byte: 0x80 for one header size in 256.
    path = tmp_path / 'weights.safetensors'
    for length in range(256):
        meta = CheckpointMeta(META.action_set, META.scan_spec,
                              {'version': 'v', 'note': 'n' * length})
        if save_checkpoint(path, policy, meta).read_bytes()[:1] == b'\x80':
            break
    assert path.read_bytes()[:1] == b'\x80'
    assert load_checkpoint(path)[1].provenance['version'] == 'v'
