"""The cpu config as shipped (AdamW + warmup + cosine, 'local' heads, the field with
standardized teacher features) fits a small REAL set: demo bags -> dataset cache -> the trainer
-> the policy's own select_action on every training sample.

Two shipped bags (open_drawer and turn_tap: 10 keyframe steps, different rotations within one
scene, gripper changes), no augmentation. The paper's LAMB reached 57% translation and 33%
rotation on such a set at step 200 (issue 12); the cpu optimizer and heads must reach >= 95% on
translation voxel and gripper, and >= 95% of the rotations within one 5-degree bin on every axis.
The cpu config's Gaussian rotation labels (loss.rotation_label_sigma 1.5 bins) put a neighbour
bin close to the label: at step 240, 6-8 of 10 rotations were exact in three runs and the rest
one bin off; the exact share must stay >= 50% (chance is 1 in 72 per axis). 300 steps since
the batch-1 oneDNN conv and the exp floor (2026-12-22): their float sums differ from the
previous kernels', and at 240 steps one sample of 10 then landed a voxel off.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.model.batch import PolicyObservation
from gnfactor_ros.model.checkpoint import load_checkpoint, read_checkpoint
from gnfactor_ros.model.config import load_config
from gnfactor_ros.training.dataset import build_dataset, DatasetConfig, TrainingDataset
from gnfactor_ros.training.trainer import train, TrainConfig

pytestmark = pytest.mark.slow      # minutes on 2 cores

BAGS = [Path(__file__).resolve().parents[1] / 'bags' / name
        for name in ('open_drawer_v00_s0000', 'turn_tap_v00_s0000')]
STEPS = 300


@pytest.fixture(scope='module')
def fitted(tmp_path_factory):
    root = tmp_path_factory.mktemp('fit')
    cache = build_dataset(BAGS, root / 'cache', DatasetConfig(), progress=False)
    model = load_config('cpu')
    dataset = TrainingDataset(cache, model, augment=None, seed=0)
    # One thread: the steps are then the same on every run here (2 threads reorder the
    # float sums, and a fit this short lands a sample or two differently).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    config = TrainConfig(model_config=model, out=root / 'run', steps=STEPS, augment=False,
                         checkpoint_every=STEPS, render_every=0, log_every=20)
    try:
        result = train(config, dataset, progress=False)
    finally:
        torch.set_num_threads(threads)
    return cache, dataset, result


def test_cpu_config_fits_a_small_real_set(fitted):
    cache, dataset, result = fitted
    policy, _ = load_checkpoint(result.checkpoint)
    coder = ActionCoder(policy.config.scene, rotation_bins=policy.config.heads.rotation_bins)
    hits = {'translation': [], 'rotation': [], 'gripper': []}
    exact_rotation = []
    bins = policy.config.heads.rotation_bins
    for index in range(len(dataset)):
        sample = cache.load(dataset.indices[index], views=[])
        item = dataset[index]
        prediction = policy.select_action(PolicyObservation(
            grid=item['grid'], lang_tokens=item['lang_tokens'], lang_mask=item['lang_mask'],
            gripper_open=sample.gripper_open, finger_positions=sample.finger_positions,
            step=sample.step))
        label = coder.encode(sample.keyframe_position, sample.keyframe_quaternion,
                             sample.keyframe_gripper_open, sample.keyframe_ignore_collision)
        discrete = prediction.discrete
        hits['translation'].append(np.array_equal(discrete.translation_index,
                                                  label.translation_index))
        offset = np.abs(np.asarray(discrete.rotation_index) - np.asarray(label.rotation_index))
        hits['rotation'].append(bool((np.minimum(offset, bins - offset) <= 1).all()))
        exact_rotation.append(np.array_equal(discrete.rotation_index, label.rotation_index))
        hits['gripper'].append(discrete.gripper_open == label.gripper_open)
    accuracy = {k: float(np.mean(v)) for k, v in hits.items()}
    assert len(dataset) >= 10
    assert all(a >= 0.95 for a in accuracy.values()), (accuracy, result.logs)
    assert np.mean(exact_rotation) >= 0.5, (exact_rotation, result.logs)


def test_training_logs_the_field_share_and_stores_feature_statistics(fitted):
    _, dataset, result = fitted
    share = result.logs['field_grad_share']
    assert 0.0 < share < 1.0, result.logs
    payload = read_checkpoint(result.checkpoint)
    mean, std = dataset.feature_statistics()
    assert torch.allclose(payload['model']['feature_mean'], mean)
    assert torch.allclose(payload['model']['feature_std'], std)
    # Unit-norm teacher vectors: a per-channel std far below 1, which standardizing undoes.
    assert float(std.median()) < 0.2
    assert result.logs['lr'] < load_config('cpu').optim.lr      # cosine-decayed at the end


def test_a_whitened_film_is_fitted_to_the_training_instructions_and_travels_in_the_checkpoint(
        fitted, tmp_path):
    import dataclasses
    from gnfactor_ros.model.heads import masked_token_mean
    cache, _, _ = fitted
    cpu = load_config('cpu')
    model = dataclasses.replace(cpu, heads=dataclasses.replace(
        cpu.heads, language_film=True, film_input='whitened'))
    dataset = TrainingDataset(cache, model, augment=None, seed=0)
    tokens, mask = dataset.instruction_tokens()                       # (I, L, D), (I, L)
    assert tokens.shape[0] == 2                                       # the drawer's and the tap's
    config = TrainConfig(model_config=model, out=tmp_path / 'run', steps=2, augment=False,
                         checkpoint_every=2, render_every=0, log_every=1)
    result = train(config, dataset, progress=False)
    policy, _ = load_checkpoint(result.checkpoint)
    film = policy.language_film
    pooled = masked_token_mean(tokens, mask)
    assert torch.allclose(film.instruction_mean, pooled.mean(0), atol=1e-6)
    codes = film.film_input(pooled)[:, pooled.shape[1]:]              # (2, D)
    # Two instructions: one direction, each one standard deviation from their mean.
    assert torch.allclose(codes.norm(dim=1), torch.ones(2), atol=1e-4), codes.norm(dim=1)
    assert torch.allclose(codes[0], -codes[1], atol=1e-5)
