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


def action_loss(q: QOutput, translation_index: torch.Tensor, rotation_index: torch.Tensor,
                gripper_open: torch.Tensor, ignore_collision: torch.Tensor) -> ActionLoss:
    """Cross-entropies of the four heads against the keyframe's discrete action.

    translation_index (B, 3), rotation_index (B, 3), gripper_open (B,), ignore_collision (B,).
    The rotation loss sums the three axes' cross-entropies (PerAct), each averaged over the batch.
    """
    batch, nx, ny, nz = q.translation.shape
    if translation_index.shape != (batch, 3) or rotation_index.shape != (batch, 3):
        raise ValueError(f'action targets translation {tuple(translation_index.shape)}, rotation '
                         f'{tuple(rotation_index.shape)}: expected ({batch}, 3) each')
    flat_index = (translation_index[:, 0] * ny + translation_index[:, 1]) * nz \
        + translation_index[:, 2]                                          # (B,)
    translation = F.cross_entropy(q.translation.reshape(batch, -1), flat_index)  # (B, N^3)
    rotation = sum(F.cross_entropy(q.rotation[:, axis], rotation_index[:, axis])
                   for axis in range(3))
    return ActionLoss(translation=translation, rotation=rotation,
                      gripper=F.cross_entropy(q.gripper, gripper_open),
                      collision=F.cross_entropy(q.collision, ignore_collision))


def _pass_losses(output: RenderOutput, rgb: torch.Tensor,
                 feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    rgb_mse = F.mse_loss(output.rgb, rgb)
    feature_mse = F.mse_loss(output.feature, feature) if output.feature is not None \
        else rgb.new_zeros(())
    return rgb_mse, feature_mse


def reconstruction_loss(passes: RenderPasses, rgb: torch.Tensor,
                        feature: torch.Tensor) -> ReconstructionLoss:
    """MSE of rendered colour (B, R, 3) and teacher features (B, R, F), coarse + fine."""
    rgb_loss, feature_loss = _pass_losses(passes.coarse, rgb, feature)
    if passes.fine is not None:
        fine_rgb, fine_feature = _pass_losses(passes.fine, rgb, feature)
        rgb_loss, feature_loss = rgb_loss + fine_rgb, feature_loss + fine_feature
    with torch.no_grad():
        mse = F.mse_loss(passes.final.rgb.clamp(0, 1), rgb)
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
