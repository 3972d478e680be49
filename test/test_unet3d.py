"""The 3D UNet voxel encoder: shapes for any N, the paper's parameter budget, gradients, errors."""

import pytest
import torch

from gnfactor_ros.model.config import EncoderConfig, load_config
from gnfactor_ros.model.unet3d import count_parameters, VoxelEncoder

PAPER_PARAMS = 0.3e6
# The paper says "0.3M"; ours is 294,192 (1x1 output conv). 10 % allows for that rounding and
# still rejects the official code's ~0.58M or an accidentally doubled block.
PARAM_TOLERANCE = 0.10


def _encoder(seed: int = 0, **kwargs) -> VoxelEncoder:
    torch.manual_seed(seed)
    return VoxelEncoder(load_config('paper').encoder, in_channels=10, **kwargs)


@pytest.mark.parametrize('n', [40, 37])
def test_output_shape_any_resolution(n: int) -> None:
    encoder = _encoder()
    grid = torch.randn(2, 10, n, n, n)
    out = encoder(grid)
    assert out.shape == (2, 128, n, n, n)
    assert torch.isfinite(out).all()


def test_output_shape_paper_resolution() -> None:
    # 100 -> 50 -> 25 -> 13 -> 25: the transposed convs must land exactly on the skips' sizes.
    encoder = _encoder().eval().to(memory_format=torch.channels_last_3d)
    grid = torch.randn(1, 10, 100, 100, 100).to(memory_format=torch.channels_last_3d)
    with torch.no_grad():
        out = encoder(grid)
    assert out.shape == (1, 128, 100, 100, 100)


def test_non_cubic_grid_keeps_each_axis() -> None:
    encoder = VoxelEncoder(EncoderConfig(channels=(2, 3, 4, 5), out_channels=6), in_channels=10)
    out = encoder(torch.randn(2, 10, 9, 12, 5))
    assert out.shape == (2, 6, 9, 12, 5)


def test_paper_parameter_count_near_paper_value() -> None:
    count = count_parameters(_encoder())
    assert count == 294_192           # the number in the module docstring
    assert abs(count - PAPER_PARAMS) / PAPER_PARAMS < PARAM_TOLERANCE


def test_cpu_parameter_count_matches_docstring() -> None:
    config = load_config('cpu')
    encoder = VoxelEncoder(config.encoder, in_channels=config.scene.grid_channels)
    assert count_parameters(encoder) == 92_656


def test_channels_last_matches_contiguous() -> None:
    encoder = _encoder().eval()
    grid = torch.randn(1, 10, 21, 21, 21)
    with torch.no_grad():
        reference = encoder(grid)
        fast = encoder.to(memory_format=torch.channels_last_3d)(
            grid.to(memory_format=torch.channels_last_3d))
        mixed = encoder(grid)          # channels_last weights, contiguous input
    assert torch.allclose(fast, reference, atol=1e-5)
    assert torch.allclose(mixed, reference, atol=1e-5)


def test_gradient_reaches_input_layer() -> None:
    encoder = _encoder()
    grid = torch.randn(2, 10, 17, 17, 17, requires_grad=True)
    encoder(grid).square().mean().backward()
    assert encoder.conv0.conv.weight.grad is not None
    assert encoder.conv0.conv.weight.grad.abs().sum() > 0
    # The deepest block is reached too (through conv7's up path, not only the skips).
    assert encoder.conv6.conv.weight.grad.abs().sum() > 0
    assert grid.grad is not None and grid.grad.abs().sum() > 0


def test_skips_make_output_depend_on_local_input() -> None:
    # A change to one voxel must change the output near it more than far away (full-resolution
    # skip from conv0), which a model that dropped the skips would not guarantee.
    encoder = _encoder().eval()
    grid = torch.zeros(1, 10, 24, 24, 24)
    bumped = grid.clone()
    bumped[0, :, 3, 3, 3] = 5.0
    with torch.no_grad():
        diff = (encoder(bumped) - encoder(grid)).abs().sum(dim=1)[0]    # (X, Y, Z)
    assert diff[3, 3, 3] > 0
    assert diff[3, 3, 3] > diff[20, 20, 20]


def test_bad_inputs_raise_value_error() -> None:
    encoder = _encoder()
    with pytest.raises(ValueError, match='expected 5-D'):
        encoder(torch.randn(10, 8, 8, 8))
    with pytest.raises(ValueError, match='has 9 channels'):
        encoder(torch.randn(1, 9, 8, 8, 8))
    with pytest.raises(ValueError, match='in_channels=0'):
        VoxelEncoder(EncoderConfig(), in_channels=0)


def test_a_3x3_output_conv_is_reachable_by_config() -> None:
    import dataclasses
    config = dataclasses.replace(load_config('paper').encoder, out_kernel_size=3)
    encoder = VoxelEncoder(config, in_channels=10)
    assert count_parameters(encoder) == 294_192 + 26 * 8 * 128
    assert encoder(torch.randn(1, 10, 9, 8, 7)).shape == (1, 128, 9, 8, 7)


@pytest.mark.parametrize('stride', [1, 2])
def test_the_onednn_conv_equals_torch_conv3d_at_batch_one(stride: int) -> None:
    # Batch 1 with few channels is where torch's heuristic picks its slow native kernel and
    # OneDnnConv3d calls oneDNN instead: same values and gradients, and autocast still casts.
    from gnfactor_ros.model.unet3d import OneDnnConv3d
    torch.manual_seed(0)
    fast = OneDnnConv3d(10, 8, kernel_size=3, stride=stride, padding=1, bias=False)
    plain = torch.nn.Conv3d(10, 8, kernel_size=3, stride=stride, padding=1, bias=False)
    plain.load_state_dict(fast.state_dict())
    x = torch.randn(1, 10, 9, 10, 11)
    x_fast, x_plain = x.clone().requires_grad_(), x.clone().requires_grad_()
    y_fast, y_plain = fast(x_fast), plain(x_plain)
    torch.testing.assert_close(y_fast, y_plain, rtol=1e-4, atol=1e-4)
    weights = torch.randn_like(y_plain)
    (y_fast * weights).sum().backward()
    (y_plain * weights).sum().backward()
    torch.testing.assert_close(x_fast.grad, x_plain.grad, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(fast.weight.grad, plain.weight.grad, rtol=1e-4, atol=1e-3)
    with torch.autocast('cpu', dtype=torch.bfloat16), torch.no_grad():
        assert fast(x).dtype == plain(x).dtype == torch.bfloat16
