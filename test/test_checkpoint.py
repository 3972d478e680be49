"""Checkpoints round-trip the exact network and refuse files that do not fit, by name."""

import dataclasses

import pytest
import torch

from gnfactor_ros.model.batch import BatchKey, random_batch
from gnfactor_ros.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.lamb import build_optimizer
from gnfactor_ros.model.policy import GNFactorPolicy


@pytest.fixture(scope='module')
def config():
    return load_config('cpu')


def test_round_trip_gives_the_same_outputs(tmp_path, config):
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).eval()
    optimizer = build_optimizer(policy.parameters(), config.optim)
    path = save_checkpoint(tmp_path / 'run' / 'step_7.pt', policy, step=7,
                           data_manifest_hash='abc123', optimizer=optimizer,
                           extra={'note': 'test'})
    assert not path.with_suffix('.pt.partial').exists()
    loaded, info = load_checkpoint(path)
    assert (info.step, info.data_manifest_hash, info.extra) == (7, 'abc123', {'note': 'test'})
    assert info.config == config and not loaded.training
    batch = random_batch(config, 1, torch.device('cpu'))
    inputs = (batch[BatchKey.GRID], batch[BatchKey.PROPRIO], batch[BatchKey.LANG_TOKENS],
              batch[BatchKey.LANG_MASK])
    with torch.no_grad():
        assert torch.equal(policy.encode_and_act(*inputs).q.translation,
                           loaded.encode_and_act(*inputs).q.translation)


def test_missing_and_foreign_files_are_named(tmp_path):
    with pytest.raises(CheckpointError, match='does not exist'):
        load_checkpoint(tmp_path / 'nope.pt')
    foreign = tmp_path / 'foreign.pt'
    torch.save({'weights': torch.zeros(1)}, foreign)
    with pytest.raises(CheckpointError, match='not a gnfactor_ros checkpoint'):
        load_checkpoint(foreign)
    garbage = tmp_path / 'garbage.pt'
    garbage.write_bytes(b'not a zip')
    with pytest.raises(CheckpointError, match='not readable'):
        load_checkpoint(garbage)


def test_a_checkpoint_for_another_config_is_refused(tmp_path, config):
    path = save_checkpoint(tmp_path / 'c.pt', GNFactorPolicy(config), step=0)
    baseline = dataclasses.replace(config, use_neural_field=False)
    with pytest.raises(CheckpointError, match=r"differs .* in \['use_neural_field'\]"):
        load_checkpoint(path, expected_config=baseline)
