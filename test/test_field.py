"""The neural feature field: positional encoding, ResnetFC, volume sampling axes, the MLP."""

import math

import pytest
import torch

from gnfactor_ros.model.config import FieldConfig, load_config
from gnfactor_ros.model.field import (FieldOutput, NeuralFeatureField, normalize_points,
                                      PositionalEncoding, ResnetFCBlock, sample_volume)
from gnfactor_ros.model.unet3d import count_parameters

# Non-cubic on purpose: a swapped axis shows up as a wrong value, not a lucky coincidence.
BOUNDS_MIN = torch.tensor([-0.3, -0.5, 0.6])
BOUNDS_MAX = torch.tensor([0.7, 0.3, 2.1])
SHAPE = (5, 7, 9)          # X, Y, Z voxels


def _coordinate_volume() -> torch.Tensor:
    """Build (1, 3, X, Y, Z): channel a holds each voxel centre's a-coordinate (align corners)."""
    axes = [torch.linspace(float(BOUNDS_MIN[a]), float(BOUNDS_MAX[a]), SHAPE[a]) for a in range(3)]
    xs, ys, zs = torch.meshgrid(*axes, indexing='ij')                 # (X, Y, Z) each
    return torch.stack([xs, ys, zs]).unsqueeze(0)                     # (1, 3, X, Y, Z)


def test_positional_encoding_dims_and_order() -> None:
    encoding = PositionalEncoding(6, 1.5)
    p = torch.tensor([[0.1, -0.4, 0.7]])
    out = encoding(p)
    assert out.shape == (1, 36) and encoding.out_dim(3) == 36
    for k in range(6):
        for d in range(3):
            arg = 2.0 ** k * 1.5 * math.pi * float(p[0, d])
            assert out[0, (2 * k) * 3 + d] == pytest.approx(math.sin(arg), abs=1e-5)
            assert out[0, (2 * k + 1) * 3 + d] == pytest.approx(math.cos(arg), abs=1e-5)


def test_positional_encoding_zero_frequencies_is_empty() -> None:
    assert PositionalEncoding(0)(torch.randn(4, 3)).shape == (4, 0)
    with pytest.raises(ValueError, match='num_frequencies=-1'):
        PositionalEncoding(-1)


def test_resnet_block_formula_and_identity_init() -> None:
    torch.manual_seed(0)
    block = ResnetFCBlock(8)
    x = torch.randn(3, 8)
    assert torch.equal(block(x), x)          # fc_1 starts at zero: the block is the identity
    torch.nn.init.normal_(block.fc_1.weight)
    expected = x + block.fc_1(torch.relu(block.fc_0(torch.relu(x))))
    assert torch.allclose(block(x), expected)
    assert not torch.allclose(block(x), x)


def test_sample_volume_orientation_per_axis() -> None:
    volume = _coordinate_volume()
    torch.manual_seed(0)
    points = BOUNDS_MIN + torch.rand(1, 4, 6, 3) * (BOUNDS_MAX - BOUNDS_MIN)   # (1, 4, 6, 3)
    values = sample_volume(volume, points, BOUNDS_MIN, BOUNDS_MAX)             # (1, 4, 6, 3)
    assert values.shape == (1, 4, 6, 3)
    # Each channel is linear in one coordinate, so trilinear interpolation is exact.
    assert torch.allclose(values, points, atol=1e-5)


def test_sample_volume_corners_hit_corner_voxels() -> None:
    volume = torch.zeros(1, 1, *SHAPE)
    volume[0, 0, -1, 0, 0] = 7.0            # x max, y min, z min
    corner = torch.tensor([[[float(BOUNDS_MAX[0]), float(BOUNDS_MIN[1]),
                             float(BOUNDS_MIN[2])]]])                         # (1, 1, 3)
    assert float(sample_volume(volume, corner, BOUNDS_MIN, BOUNDS_MAX)) == pytest.approx(7.0)


def test_sample_volume_outside_is_zero_and_accepts_sequences() -> None:
    volume = torch.ones(2, 4, *SHAPE)
    outside = torch.tensor([[[5.0, 0.0, 1.0]], [[0.0, 0.0, -3.0]]])          # (2, 1, 3)
    values = sample_volume(volume, outside, BOUNDS_MIN.tolist(), BOUNDS_MAX.tolist())
    assert values.shape == (2, 1, 4)
    assert torch.all(values == 0)


def test_sample_volume_rejects_bad_shapes() -> None:
    volume = torch.zeros(1, 2, *SHAPE)
    with pytest.raises(ValueError, match='expected'):
        sample_volume(volume[0], torch.zeros(1, 3, 3), BOUNDS_MIN, BOUNDS_MAX)
    with pytest.raises(ValueError, match=r'\(B, \.\.\., 3\)'):
        sample_volume(volume, torch.zeros(1, 3, 2), BOUNDS_MIN, BOUNDS_MAX)
    with pytest.raises(ValueError, match='bounds_min'):
        sample_volume(volume, torch.zeros(1, 3, 3), [0.0, 0.0], BOUNDS_MAX)
    with pytest.raises(ValueError, match='min < max'):
        normalize_points(torch.zeros(2, 3), BOUNDS_MAX, BOUNDS_MIN)


@pytest.mark.parametrize('name, in_dim, params', [('paper', 170, 2_978_820),
                                                  ('cpu', 74, 125_700)])
def test_field_shapes_ranges_and_size(name: str, in_dim: int, params: int) -> None:
    config = load_config(name)
    torch.manual_seed(0)
    field = NeuralFeatureField(config.field, volume_channels=config.encoder.out_channels)
    assert field.in_dim == in_dim
    assert count_parameters(field) == params      # the numbers in the module docstring
    n = 6
    volume = torch.randn(2, config.encoder.out_channels, n, n, n)
    lo, hi = torch.tensor(config.scene.bounds_min), torch.tensor(config.scene.bounds_max)
    points = lo + torch.rand(2, 3, 4, 3) * (hi - lo)                          # (B, R, S, 3)
    out = field(points, torch.randn(2, 3, 3), volume, lo, hi)
    assert isinstance(out, FieldOutput)
    assert out.rgb.shape == (2, 3, 4, 3)
    assert out.density.shape == (2, 3, 4)
    assert out.feature.shape == (2, 3, 4, config.field.feature_dim)
    assert torch.all((out.rgb >= 0) & (out.rgb <= 1))
    assert torch.all(out.density >= 0)
    assert out.feature.std() > 0


def _small_field(**overrides) -> NeuralFeatureField:
    torch.manual_seed(0)
    config = FieldConfig(hidden_dim=16, num_blocks=1, feature_dim=5, **overrides)
    return NeuralFeatureField(config, volume_channels=4)


def test_field_uses_view_dirs_and_volume() -> None:
    field = _small_field()
    volume = torch.randn(1, 4, *SHAPE)
    points = torch.full((1, 2, 3, 3), 0.2) + torch.tensor([0.0, -0.1, 0.9])   # inside the box
    dirs = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])                 # (1, 2, 3)
    out = field(points, dirs, volume, BOUNDS_MIN, BOUNDS_MAX)
    # Same points, different directions: view-dependent outputs differ between the two rays.
    assert not torch.allclose(out.rgb[0, 0], out.rgb[0, 1])
    other = field(points, dirs, volume + 1.0, BOUNDS_MIN, BOUNDS_MAX)
    assert not torch.allclose(out.feature, other.feature)
    # Direction length does not matter: they are normalized inside.
    scaled = field(points, 3.0 * dirs, volume, BOUNDS_MIN, BOUNDS_MAX)
    assert torch.allclose(out.rgb, scaled.rgb)


def test_field_without_view_dirs_and_softplus() -> None:
    field = _small_field(use_view_dirs=False, density_activation='softplus')
    assert field.in_dim == 3 + 36 + 4
    points = torch.zeros(1, 2, 3, 3) + torch.tensor([0.0, 0.0, 1.0])
    out = field(points, None, torch.randn(1, 4, *SHAPE), BOUNDS_MIN, BOUNDS_MAX)
    assert torch.all(out.density > 0)         # softplus is strictly positive


def test_field_rejects_bad_inputs() -> None:
    field = _small_field()
    points = torch.zeros(1, 2, 3, 3)
    volume = torch.zeros(1, 4, *SHAPE)
    with pytest.raises(ValueError, match=r'\(B, R, S, 3\)'):
        field(points[0], torch.zeros(1, 2, 3), volume, BOUNDS_MIN, BOUNDS_MAX)
    with pytest.raises(ValueError, match=r'expected \(B, 4, X, Y, Z\)'):
        field(points, torch.zeros(1, 2, 3), volume[:, :3], BOUNDS_MIN, BOUNDS_MAX)
    with pytest.raises(ValueError, match='view_dirs shape None'):
        field(points, None, volume, BOUNDS_MIN, BOUNDS_MAX)
    with pytest.raises(ValueError, match='volume_channels=0'):
        NeuralFeatureField(FieldConfig(), volume_channels=0)
