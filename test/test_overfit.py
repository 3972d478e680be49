"""A cpu-config GNFactor overfits a handful of real voxelized frames: the whole graph learns.

Three generated tabletop frames go through deprojection and the voxelizer; each gets its own
keyframe target and rays through its own pixels (RGB targets) with fixed random teacher
features. With LAMB (the paper config's optimizer) the action loss must come close to its floor
and the RGB loss must fall within 30 steps. This is a wiring check of the LAMB path through the
whole graph, so the learning rate is 10x the paper's; the cpu config's own optimizer fitting a
real set to >= 95% is test_training_fit's. Measured here (seed 0, 1 run): at step 30 the
action loss is 12% of its initial distance above the floor, the RGB loss 35% of its start, the
gripper and collision heads exact; every head is exact by step 55.
"""

import dataclasses

import numpy as np
import pytest
import torch

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.model.batch import BatchKey, make_proprio
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.lamb import build_optimizer
from gnfactor_ros.model.losses import circular_bin_targets, gaussian_voxel_targets
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.model.rays import sample_ray_batch

pytestmark = pytest.mark.slow      # minutes on 2 cores

NUM_SAMPLES = 3
STEPS = 30


def _real_batch(config):
    voxelizer = Voxelizer(config.scene)
    coder = ActionCoder(config.scene, rotation_bins=config.heads.rotation_bins)
    rng = np.random.default_rng(0)
    gen = torch.Generator().manual_seed(0)
    grids, targets, ray_batches = [], [], []
    for seed in range(NUM_SAMPLES):
        frame = render_tabletop(64, 64, seed=seed, scene=config.scene)
        intrinsics = CameraIntrinsics.from_matrix(frame.intrinsics, width=64, height=64)
        cloud = deproject_depth(frame.depth, intrinsics, frame.camera_to_base, colors=frame.rgb)
        grids.append(voxelizer.voxelize(cloud.points, cloud.colors).grid)
        quaternion = rng.normal(size=4)
        targets.append(coder.encode(frame.boxes[0].centre, quaternion / np.linalg.norm(quaternion),
                                    gripper_open=bool(seed % 2), ignore_collision=seed == 1))
        ray_batches.append(sample_ray_batch(
            torch.as_tensor(frame.rgb, dtype=torch.float32)[None] / 255,
            torch.as_tensor(frame.intrinsics, dtype=torch.float32)[None],
            torch.as_tensor(frame.camera_to_base, dtype=torch.float32)[None],
            config.render.rays_per_step, generator=gen))
    return {
        BatchKey.GRID: torch.stack(grids),
        BatchKey.PROPRIO: torch.stack([make_proprio(True, (0.04, 0.04), i, 25)
                                       for i in range(NUM_SAMPLES)]),
        BatchKey.LANG_TOKENS: torch.randn(NUM_SAMPLES, 77, config.perceiver.lang_dim,
                                          generator=gen),
        BatchKey.LANG_MASK: torch.ones(NUM_SAMPLES, 77, dtype=torch.bool),
        BatchKey.TRANSLATION_INDEX: torch.as_tensor(np.stack([t.translation_index
                                                              for t in targets])),
        BatchKey.ROTATION_INDEX: torch.as_tensor(np.stack([t.rotation_index for t in targets])),
        BatchKey.GRIPPER_OPEN: torch.tensor([t.gripper_open for t in targets]),
        BatchKey.IGNORE_COLLISION: torch.tensor([t.ignore_collision for t in targets]),
        BatchKey.RAY_ORIGINS: torch.cat([r.rays.origins for r in ray_batches]),
        BatchKey.RAY_DIRECTIONS: torch.cat([r.rays.directions for r in ray_batches]),
        BatchKey.RAY_RGB: torch.cat([r.rgb for r in ray_batches]),
        BatchKey.RAY_FEATURE: torch.randn(NUM_SAMPLES, config.render.rays_per_step,
                                          config.field.feature_dim, generator=gen),
    }


def _label_entropy(config, batch) -> float:
    """The lowest action loss there is: the entropy of the (Gaussian) label distributions,
    0 for one-hot labels (loss.translation_label_sigma, rotation_label_sigma)."""
    def entropy(p):
        return float(-(p * p.clamp_min(1e-30).log()).sum(dim=1).mean())
    n, loss = config.scene.voxel_size, config.loss
    total = 0.0
    if loss.translation_label_sigma > 0:
        total += entropy(gaussian_voxel_targets(batch[BatchKey.TRANSLATION_INDEX], (n, n, n),
                                                loss.translation_label_sigma))
    if loss.rotation_label_sigma > 0:
        total += sum(entropy(circular_bin_targets(batch[BatchKey.ROTATION_INDEX][:, axis],
                                                  config.heads.rotation_bins,
                                                  loss.rotation_label_sigma))
                     for axis in range(3))
    return total


def test_lamb_fits_a_handful_of_samples_through_the_whole_graph():
    config = load_config('cpu')
    torch.manual_seed(0)
    policy = GNFactorPolicy(config)
    batch = _real_batch(config)
    optimizer = build_optimizer(policy.parameters(),
                                dataclasses.replace(config.optim, optimizer='lamb', lr=5e-3))
    history = []
    for _ in range(STEPS):
        optimizer.zero_grad(set_to_none=True)
        loss, logs = policy(batch)
        loss.backward()
        optimizer.step()
        history.append(logs)
    final = history[-1]
    assert final['acc_gripper'] == 1.0 and final['acc_collision'] == 1.0, final
    # Measured above the loss's floor: Gaussian labels cannot be fitted below their entropy.
    floor = _label_entropy(config, batch)
    assert final['loss_action'] - floor < 0.25 * (history[0]['loss_action'] - floor), \
        (floor, history[0], final)
    assert final['loss_rgb'] < 0.6 * history[0]['loss_rgb'], (history[0], final)
