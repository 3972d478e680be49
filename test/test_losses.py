"""The action loss: one-hot (PerAct) and Gaussian label distributions."""

import pytest
import torch

from gnfactor_ros.model.config import LossConfig
from gnfactor_ros.model.heads import QOutput
from gnfactor_ros.model.losses import (action_loss, circular_bin_targets,
                                       gaussian_voxel_targets, reconstruction_loss)
from gnfactor_ros.model.renderer import RenderOutput, RenderPasses


def _q(translation: torch.Tensor, bins: int = 8) -> QOutput:
    batch = translation.shape[0]
    return QOutput(translation=translation, rotation=torch.zeros(batch, 3, bins),
                   gripper=torch.zeros(batch, 2), collision=torch.zeros(batch, 2))


def test_gaussian_voxel_targets_peak_at_the_label_and_sum_to_one():
    label = torch.tensor([[1, 2, 3], [0, 0, 0]])
    targets = gaussian_voxel_targets(label, (3, 4, 5), sigma=1.0).reshape(2, 3, 4, 5)
    assert torch.allclose(targets.sum(dim=(1, 2, 3)), torch.ones(2))
    assert targets[0].argmax().item() == (1 * 4 + 2) * 5 + 3
    # Neighbours on each axis weigh exp(-1/2) of the peak.
    ratio = targets[0, 1, 2, 4] / targets[0, 1, 2, 3]
    assert ratio.item() == pytest.approx(float(torch.exp(torch.tensor(-0.5))), rel=1e-5)
    assert targets[0, 1, 2, 4] == pytest.approx(targets[0, 1, 3, 3].item(), rel=1e-5)


def test_circular_bin_targets_wrap_around():
    targets = circular_bin_targets(torch.tensor([0]), bins=8, sigma=1.0)[0]
    assert targets.argmax().item() == 0
    assert targets[1].item() == pytest.approx(targets[7].item())   # bin 7 neighbours bin 0
    assert targets[4].item() < targets[3].item()


def test_soft_labels_prefer_a_near_miss_to_a_far_one():
    label = torch.tensor([[2, 2, 2]])
    near, far = torch.zeros(1, 6, 6, 6), torch.zeros(1, 6, 6, 6)
    near[0, 3, 2, 2] = far[0, 5, 5, 5] = 10.0                  # one confident wrong voxel each
    args = (torch.zeros(1, 3, dtype=torch.long), torch.zeros(1, dtype=torch.long),
            torch.zeros(1, dtype=torch.long))
    one_hot = [action_loss(_q(v), label, *args).translation for v in (near, far)]
    soft = [action_loss(_q(v), label, *args, translation_sigma=1.0).translation
            for v in (near, far)]
    assert one_hot[0].item() == pytest.approx(one_hot[1].item())  # one-hot: all misses alike
    assert soft[0].item() < soft[1].item() - 0.2


def test_sigma_zero_is_peract_cross_entropy():
    torch.manual_seed(0)
    q = QOutput(translation=torch.randn(2, 3, 4, 5), rotation=torch.randn(2, 3, 8),
                gripper=torch.randn(2, 2), collision=torch.randn(2, 2))
    targets = (torch.tensor([[0, 1, 2], [2, 3, 4]]), torch.tensor([[1, 2, 3], [0, 7, 5]]),
               torch.tensor([0, 1]), torch.tensor([1, 0]))
    plain = action_loss(q, *targets)
    flat = torch.tensor([(0 * 4 + 1) * 5 + 2, (2 * 4 + 3) * 5 + 4])
    expected = torch.nn.functional.cross_entropy(q.translation.reshape(2, -1), flat)
    assert plain.translation.item() == pytest.approx(expected.item())
    sharp = action_loss(q, *targets, translation_sigma=1e-3, rotation_sigma=1e-3)
    assert sharp.translation.item() == pytest.approx(plain.translation.item(), rel=1e-4)
    assert sharp.rotation.item() == pytest.approx(plain.rotation.item(), rel=1e-4)


def test_label_sigmas_must_not_be_negative():
    with pytest.raises(ValueError, match='translation_label_sigma=-1'):
        LossConfig(translation_label_sigma=-1.0)


def _passes(rgb: torch.Tensor, feature: torch.Tensor) -> RenderPasses:
    rays = rgb.shape[:2]
    return RenderPasses(coarse=RenderOutput(rgb=rgb, feature=feature, depth=torch.zeros(rays),
                                            opacity=torch.ones(rays),
                                            weights=torch.ones(*rays, 1), t=torch.ones(*rays, 1)),
                        fine=None)


def test_reconstruction_loss_counts_only_samples_with_views():
    torch.manual_seed(0)
    rgb, feature = torch.rand(3, 8, 3), torch.randn(3, 8, 5)
    target_rgb, target_feature = torch.rand(3, 8, 3), torch.randn(3, 8, 5)
    valid = torch.tensor([1.0, 0.0, 1.0])
    masked = reconstruction_loss(_passes(rgb, feature), target_rgb, target_feature, valid)
    keep = [0, 2]
    subset = reconstruction_loss(_passes(rgb[keep], feature[keep]), target_rgb[keep],
                                 target_feature[keep])
    assert masked.rgb.item() == pytest.approx(subset.rgb.item())
    assert masked.feature.item() == pytest.approx(subset.feature.item())
    assert masked.psnr.item() == pytest.approx(subset.psnr.item())
    none = reconstruction_loss(_passes(rgb, feature), target_rgb, target_feature,
                               torch.zeros(3))
    assert none.rgb.item() == 0.0 and torch.isnan(none.psnr)
