"""GNFactor's objective: L = w_action * L_action + lambda_recon * L_recon (paper eq. 3-4).

L_action is the sum of four cross-entropies (translation over all N^3 voxels, three rotation axes,
gripper open, ignore-collision), each with weight 1. L_recon = MSE_rgb + lambda_feat * MSE_feat,
summed over the coarse and the fine rendering passes as NeRF does.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gnfactor_ros.model.heads import QOutput
from gnfactor_ros.model.renderer import RenderOutput, RenderPasses


@dataclass(frozen=True)
class ActionLoss:
    """Per-head cross-entropies (scalars) and their sum."""

    translation: torch.Tensor
    rotation: torch.Tensor
    gripper: torch.Tensor
    collision: torch.Tensor

    @property
    def total(self) -> torch.Tensor:
        return self.translation + self.rotation + self.gripper + self.collision


@dataclass(frozen=True)
class ReconstructionLoss:
    """Rendering losses summed over passes; psnr of the last pass for logging."""

    rgb: torch.Tensor
    feature: torch.Tensor
    psnr: torch.Tensor

    def total(self, lambda_feat: float) -> torch.Tensor:
        return self.rgb + lambda_feat * self.feature


def gaussian_voxel_targets(translation_index: torch.Tensor, shape: tuple[int, int, int],
                           sigma: float) -> torch.Tensor:
    """(B, X*Y*Z) label distributions: a Gaussian of sigma voxels around each (B, 3) label."""
    axes = [torch.arange(n, device=translation_index.device, dtype=torch.float32)
            for n in shape]
    squared = sum(((axis[None, :] - translation_index[:, i, None].float()) ** 2)
                  .reshape(-1, *[shape[i] if j == i else 1 for j in range(3)])
                  for i, axis in enumerate(axes))                          # (B, X, Y, Z)
    weights = torch.exp(-0.5 * squared / sigma ** 2).reshape(len(translation_index), -1)
    return weights / weights.sum(dim=1, keepdim=True)


def circular_bin_targets(index: torch.Tensor, bins: int, sigma: float) -> torch.Tensor:
    """(B, bins) label distributions: a wrapped Gaussian of sigma bins around each (B,) label."""
    offset = (torch.arange(bins, device=index.device)[None, :] - index[:, None]).abs()
    distance = torch.minimum(offset, bins - offset).float()                # (B, bins)
    weights = torch.exp(-0.5 * distance ** 2 / sigma ** 2)
    return weights / weights.sum(dim=1, keepdim=True)


def action_loss(q: QOutput, translation_index: torch.Tensor, rotation_index: torch.Tensor,
                gripper_open: torch.Tensor, ignore_collision: torch.Tensor, *,
                translation_sigma: float = 0.0, rotation_sigma: float = 0.0) -> ActionLoss:
    """Cross-entropies of the four heads against the keyframe's discrete action.

    translation_index (B, 3), rotation_index (B, 3), gripper_open (B,), ignore_collision (B,).
    The rotation loss sums the three axes' cross-entropies (PerAct), each averaged over the batch.
    translation_sigma (voxels) / rotation_sigma (bins) > 0 replace the one-hot labels by
    Gaussians around them (loss.translation_label_sigma, loss.rotation_label_sigma): a voxel
    or a bin next to the label is then less wrong than one across the scene.
    """
    batch, nx, ny, nz = q.translation.shape
    if translation_index.shape != (batch, 3) or rotation_index.shape != (batch, 3):
        raise ValueError(f'action targets translation {tuple(translation_index.shape)}, rotation '
                         f'{tuple(rotation_index.shape)}: expected ({batch}, 3) each')
    logits = q.translation.reshape(batch, -1)                              # (B, N^3)
    if translation_sigma > 0:
        target = gaussian_voxel_targets(translation_index, (nx, ny, nz), translation_sigma)
        translation = F.cross_entropy(logits, target)
    else:
        flat_index = (translation_index[:, 0] * ny + translation_index[:, 1]) * nz \
            + translation_index[:, 2]                                      # (B,)
        translation = F.cross_entropy(logits, flat_index)
    bins = q.rotation.shape[2]
    rotation = sum(F.cross_entropy(q.rotation[:, axis],
                                   circular_bin_targets(rotation_index[:, axis], bins,
                                                        rotation_sigma)
                                   if rotation_sigma > 0 else rotation_index[:, axis])
                   for axis in range(3))
    return ActionLoss(translation=translation, rotation=rotation,
                      gripper=F.cross_entropy(q.gripper, gripper_open),
                      collision=F.cross_entropy(q.collision, ignore_collision))


def _masked_mse(prediction: torch.Tensor, target: torch.Tensor,
                weights: torch.Tensor | None) -> torch.Tensor:
    """MSE over (B, R, C), averaged over the samples whose weight (B,) is 1 (0 if none)."""
    if weights is None:
        return F.mse_loss(prediction, target)
    per_sample = ((prediction - target) ** 2).mean(dim=(1, 2))            # (B,)
    return (per_sample * weights).sum() / weights.sum().clamp_min(1.0)


def _pass_losses(output: RenderOutput, rgb: torch.Tensor, feature: torch.Tensor,
                 weights: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    rgb_mse = _masked_mse(output.rgb, rgb, weights)
    feature_mse = _masked_mse(output.feature, feature, weights) \
        if output.feature is not None else rgb.new_zeros(())
    return rgb_mse, feature_mse


def reconstruction_loss(passes: RenderPasses, rgb: torch.Tensor, feature: torch.Tensor,
                        valid: torch.Tensor | None = None) -> ReconstructionLoss:
    """MSE of rendered colour (B, R, 3) and teacher features (B, R, F), coarse + fine.

    valid (B,) 0/1: only samples with target views count (placeholder rays of a sample without
    views give no loss, yet every parameter still gets a gradient, as DDP needs); psnr is NaN
    when no sample is valid.
    """
    weights = None if valid is None else valid.to(rgb.dtype)
    rgb_loss, feature_loss = _pass_losses(passes.coarse, rgb, feature, weights)
    if passes.fine is not None:
        fine_rgb, fine_feature = _pass_losses(passes.fine, rgb, feature, weights)
        rgb_loss, feature_loss = rgb_loss + fine_rgb, feature_loss + fine_feature
    with torch.no_grad():
        final = passes.final.rgb.clamp(0, 1)
        if weights is None:
            mse = F.mse_loss(final, rgb)
        else:
            mse = _masked_mse(final, rgb, weights) if bool(weights.sum() > 0) \
                else rgb.new_tensor(float('nan'))
        psnr = -10.0 * torch.log10(mse.clamp_min(1e-10))
    return ReconstructionLoss(rgb=rgb_loss, feature=feature_loss, psnr=psnr)


@torch.no_grad()
def action_accuracy(q: QOutput, translation_index: torch.Tensor, rotation_index: torch.Tensor,
                    gripper_open: torch.Tensor,
                    ignore_collision: torch.Tensor) -> dict[str, float]:
    """Fraction of the batch whose argmax matches the target, per head."""
    batch = q.translation.shape[0]
    ny, nz = q.translation.shape[2:]
    flat = q.translation.reshape(batch, -1).argmax(dim=1)                  # (B,)
    predicted = torch.stack([flat // (ny * nz), (flat // nz) % ny, flat % nz], dim=1)
    return {
        'acc_translation': (predicted == translation_index).all(dim=1).float().mean().item(),
        'acc_rotation': (q.rotation.argmax(dim=2) == rotation_index).all(dim=1)
        .float().mean().item(),
        'acc_gripper': (q.gripper.argmax(dim=1) == gripper_open).float().mean().item(),
        'acc_collision': (q.collision.argmax(dim=1) == ignore_collision).float().mean().item(),
    }
