"""The 3D UNet voxel encoder: shapes for any N, the paper's parameter budget, gradients, errors."""

import pytest
import torch

from gnfactor_ros.model.config import EncoderConfig, load_config
from gnfactor_ros.model.unet3d import count_parameters, plain_forward, VoxelEncoder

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
    encoder = _encoder().eval()
    grid = torch.randn(1, 10, 100, 100, 100)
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


def _trained_looking(encoder: VoxelEncoder) -> VoxelEncoder:
    for module in encoder.modules():                 # BatchNorm statistics away from 0 / 1
        if isinstance(module, torch.nn.BatchNorm3d):
            module.running_mean.normal_()
            module.running_var.uniform_(0.5, 2.0)
    return encoder.eval()


@pytest.mark.parametrize('config,batch,n', [('paper', 1, 21), ('cpu', 1, 40), ('cpu', 2, 19)])
@pytest.mark.parametrize('layout', ['contiguous', 'channels_last'])
def test_every_input_layout_gives_the_plain_torch_values_contiguous(
        config: str, batch: int, n: int, layout: str) -> None:
    # Batch 1 takes the oneDNN convs, transposed convs and the GEMM conv_out on a channels-last
    # body; batch 2 torch's own kernels on the same body. Both must equal plain NCDHW torch
    # (plain_forward, the bench's reference).
    torch.manual_seed(0)
    model = load_config(config)
    encoder = _trained_looking(VoxelEncoder(model.encoder, in_channels=10))
    grid = (torch.rand(batch, 10, n, n, n) < 0.2) * torch.rand(batch, 10, n, n, n)
    if layout == 'channels_last':
        grid = grid.contiguous(memory_format=torch.channels_last_3d)
    with torch.no_grad():
        out = encoder(grid)
        reference = plain_forward(encoder, grid)
    assert out.is_contiguous()                       # what every consumer of v expects
    torch.testing.assert_close(out, reference, rtol=1e-4, atol=1e-4)


def test_a_loaded_contiguous_state_dict_gives_the_same_volume() -> None:
    # Checkpoints written before the body went channels-last hold contiguous weights.
    source = _trained_looking(_encoder(seed=3))
    state = {k: v.contiguous() for k, v in source.state_dict().items()}
    loaded = _trained_looking(_encoder(seed=4))
    loaded.load_state_dict(state)
    assert loaded.conv0.conv.weight.is_contiguous(memory_format=torch.channels_last_3d)
    grid = torch.randn(1, 10, 13, 13, 13)
    with torch.no_grad():
        torch.testing.assert_close(loaded(grid), source(grid))


def test_the_onednn_transposed_conv_equals_torch_at_batch_one() -> None:
    from gnfactor_ros.model.unet3d import OneDnnConvTranspose3d, _onednn_transposed_conv
    assert _onednn_transposed_conv() is not None, 'this torch build has no oneDNN deconv'
    torch.manual_seed(0)
    fast = OneDnnConvTranspose3d(16, 8, kernel_size=3, stride=2, padding=1, bias=False)
    plain = torch.nn.ConvTranspose3d(16, 8, kernel_size=3, stride=2, padding=1, bias=False)
    plain.load_state_dict(fast.state_dict())
    for size in ([19, 20, 19], [20, 19, 20]):          # output_padding 0 and 1 per axis
        x = torch.randn(1, 16, 10, 10, 10)
        with torch.no_grad():
            torch.testing.assert_close(fast(x, size), plain(x, size), rtol=1e-4, atol=1e-4)
            channels_last = x.contiguous(memory_format=torch.channels_last_3d)
            torch.testing.assert_close(fast(channels_last, size), plain(x, size), rtol=1e-4,
                                       atol=1e-4)
    # With autograd it is torch's own op (oneDNN's has no backward): gradients flow.
    x = torch.randn(1, 16, 5, 5, 5, requires_grad=True)
    fast(x, [10, 10, 10]).square().sum().backward()
    assert x.grad is not None and fast.weight.grad is not None


def _assert_same_values_and_gradients(fast: torch.nn.Module, plain: torch.nn.Module,
                                      x: torch.Tensor, *, tolerance: float,
                                      weight_tolerance: float) -> torch.Tensor:
    """fast(x) == plain(x), and so are the input and weight gradients; returns fast(x)."""
    x_fast, x_plain = x.clone().requires_grad_(), x.clone().requires_grad_()
    y_fast, y_plain = fast(x_fast), plain(x_plain)
    torch.testing.assert_close(y_fast, y_plain, rtol=tolerance, atol=tolerance)
    weights = torch.randn_like(y_plain)
    (y_fast * weights).sum().backward()
    (y_plain * weights).sum().backward()
    torch.testing.assert_close(x_fast.grad, x_plain.grad, rtol=tolerance, atol=tolerance)
    torch.testing.assert_close(fast.weight.grad, plain.weight.grad, rtol=1e-4,
                               atol=weight_tolerance)
    return y_fast


@pytest.mark.parametrize('layout', ['contiguous', 'channels_last'])
def test_the_gemm_pointwise_conv_equals_conv3d_with_gradients(layout: str) -> None:
    from gnfactor_ros.model.unet3d import PointwiseConv3d
    torch.manual_seed(0)
    fast = PointwiseConv3d(8, 12)
    plain = torch.nn.Conv3d(8, 12, kernel_size=1)
    plain.load_state_dict(fast.state_dict())
    x = torch.randn(2, 8, 6, 7, 5)
    if layout == 'channels_last':
        x = x.contiguous(memory_format=torch.channels_last_3d)
    y_fast = _assert_same_values_and_gradients(fast, plain, x, tolerance=1e-5,
                                               weight_tolerance=1e-4)
    assert y_fast.is_contiguous()
    torch.testing.assert_close(fast.bias.grad, plain.bias.grad, rtol=1e-4, atol=1e-4)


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
    grid = torch.randn(1, 10, 9, 8, 7)
    out = encoder(grid)
    assert out.shape == (1, 128, 9, 8, 7) and out.is_contiguous()
    with torch.no_grad():
        torch.testing.assert_close(encoder.eval()(grid), plain_forward(encoder, grid),
                                   rtol=1e-4, atol=1e-4)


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
    _assert_same_values_and_gradients(fast, plain, x, tolerance=1e-4, weight_tolerance=1e-3)
    with torch.autocast('cpu', dtype=torch.bfloat16), torch.no_grad():
        assert fast(x).dtype == plain(x).dtype == torch.bfloat16


def test_the_direct_onednn_calls_step_aside_under_torch_compile() -> None:
    # torch.compile's tracer has no fake-tensor kernel for torch.mkldnn_convolution: under
    # compilation the oneDNN-calling modules take torch's own ops (same values).
    from gnfactor_ros.model.unet3d import onednn_applies, OneDnnConv3d
    torch.manual_seed(0)
    conv = OneDnnConv3d(4, 8, kernel_size=3, padding=1, bias=False).eval()
    x = torch.randn(1, 4, 6, 6, 6)
    assert onednn_applies(x, conv.weight)                  # eager: the direct call
    with torch.no_grad():
        compiled = torch.compile(conv, backend='eager')    # dynamo's tracing, no codegen
        torch.testing.assert_close(compiled(x), conv(x), rtol=1e-5, atol=1e-5)
