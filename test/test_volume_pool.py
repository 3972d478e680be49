"""The heads' fused read-out (model/volume_pool.py) equals the three autograd ops it replaces."""

import pytest
import torch

from gnfactor_ros.model.heads import SPATIAL_SOFTMAX_TEMPERATURE, spatial_softmax_3d
from gnfactor_ros.model.volume_pool import volume_readout


def reference_readout(volume: torch.Tensor, target: torch.Tensor | None) -> torch.Tensor:
    parts = [volume.amax(dim=(2, 3, 4)), spatial_softmax_3d(volume)]
    if target is not None:
        x, y, z = target.unbind(dim=1)
        parts.append(volume[torch.arange(len(volume)), :, x, y, z])
    return torch.cat(parts, dim=1)


@pytest.mark.parametrize('local', [False, True])
@pytest.mark.parametrize('shape', [(2, 5, 6, 7, 8), (1, 3, 1, 4, 5)])
def test_values_and_gradients_equal_the_reference(shape, local):
    torch.manual_seed(0)
    # Scaled so the temperature-0.01 softmax spreads over many voxels (a real test of its
    # gradient) while the max stays unique.
    volume = (torch.randn(*shape, dtype=torch.float64) * 0.02).requires_grad_()
    target = torch.stack([torch.randint(0, n, (shape[0],)) for n in shape[2:]], dim=1) \
        if local else None
    weights = torch.randn(shape[0], (5 if local else 4) * shape[1], dtype=torch.float64)
    fused_volume = volume.detach().clone().requires_grad_()
    expected = reference_readout(volume, target)
    got = volume_readout(fused_volume, target, SPATIAL_SOFTMAX_TEMPERATURE)
    assert got.shape == expected.shape
    torch.testing.assert_close(got.double(), expected, rtol=1e-5, atol=1e-6)
    (expected * weights).sum().backward()
    (got.double() * weights).sum().backward()
    torch.testing.assert_close(fused_volume.grad, volume.grad, rtol=1e-4, atol=1e-5)
    assert volume.grad.abs().sum() > 0


def test_gradcheck_in_double():
    torch.manual_seed(1)
    volume = (torch.randn(2, 2, 3, 3, 4, dtype=torch.float64) * 0.05).requires_grad_()
    target = torch.tensor([[0, 1, 2], [2, 2, 3]])
    # The float32 softmax inside limits precision: check against finite differences loosely.
    assert torch.autograd.gradcheck(
        lambda v: volume_readout(v, target, SPATIAL_SOFTMAX_TEMPERATURE).double(), (volume,),
        eps=1e-4, atol=1e-3, rtol=1e-2)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r'\(B, C, X, Y, Z\)'):
        volume_readout(torch.zeros(2, 3, 4, 5), None, 0.01)
    with pytest.raises(ValueError, match=r'target_index shape \(2, 2\)'):
        volume_readout(torch.zeros(2, 3, 4, 5, 6), torch.zeros(2, 2, dtype=torch.long), 0.01)


@pytest.mark.parametrize('local', [False, True])
@pytest.mark.parametrize('shape', [(2, 5, 6, 7, 8), (1, 4, 20, 20, 20)])
def test_the_streamed_inference_path_equals_the_stored_one(shape, local, monkeypatch):
    # Inference (no autograd) never stores the probabilities; chunks smaller than the volume
    # (3 per 8000 voxels here) must give the stored path's values, and the volume stays as it
    # was (the chunks are copies).
    from gnfactor_ros.model import volume_pool
    monkeypatch.setattr(volume_pool, 'STREAM_CHUNK', 3000)
    torch.manual_seed(2)
    volume = torch.randn(*shape) * 0.05
    before = volume.clone()
    target = torch.stack([torch.randint(0, n, (shape[0],)) for n in shape[2:]], dim=1) \
        if local else None
    stored = volume_readout(volume.clone().requires_grad_(), target,
                            SPATIAL_SOFTMAX_TEMPERATURE).detach()
    with torch.no_grad():
        streamed = volume_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE)
    # float32 softmax sums over 8000 voxels in another order (chunks, thread count): a few
    # 1e-6 apart on coordinates of about 0.25 (3.7e-6 between the paths and 5.2e-6 from the
    # float64 reference at one thread); a chunking bug is off by 1e-2 or more.
    torch.testing.assert_close(streamed, stored, rtol=1e-5, atol=1e-5)
    assert torch.equal(volume, before)
    torch.testing.assert_close(streamed, reference_readout(volume.double(), target).float(),
                               rtol=1e-5, atol=1e-5)
    # The bench's previous GEMM orientation computes the same moments.
    previous = volume_pool._streamed_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE,
                                             coords_first=False)
    torch.testing.assert_close(previous, streamed, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize('grad', [False, True])
def test_a_sharp_peak_reads_out_like_the_float64_softmax(grad):
    # (u - max) / T far below -87 for all but a few voxels: the exp arguments are clamped at
    # EXP_FLOOR (a denormal exp costs a microcode assist), which must not change the result.
    from gnfactor_ros.model.volume_pool import EXP_FLOOR
    torch.manual_seed(3)
    volume = torch.randn(2, 4, 9, 10, 11) * 3.0                       # spread / T ~ 1000
    volume[:, :, 2, 3, 4] = 20.0
    volume[:, :, 2, 3, 5] = 19.995                                    # a near-tie next to it
    assert ((volume - volume.amax(dim=(2, 3, 4), keepdim=True)) / SPATIAL_SOFTMAX_TEMPERATURE
            < EXP_FLOOR).float().mean() > 0.99
    expected = reference_readout(volume.double(), None)
    with torch.set_grad_enabled(grad):
        got = volume_readout(volume.clone().requires_grad_(grad), None,
                             SPATIAL_SOFTMAX_TEMPERATURE)
    assert torch.isfinite(got).all()
    torch.testing.assert_close(got.double(), expected, rtol=1e-5, atol=1e-5)
