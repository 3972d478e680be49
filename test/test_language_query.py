"""The instruction-chosen grid filters (encoder.language_query_channels, language_query.py)."""

import dataclasses

import pytest
import torch
from torch import nn

from gnfactor_ros.model.config import EncoderConfig, load_config
from gnfactor_ros.model.language_query import LanguageVoxelQuery
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.sim.objects import COLOURS


def test_query_is_the_instruction_chosen_half_space_and_zero_in_empty_voxels():
    torch.manual_seed(0)
    query = LanguageVoxelQuery(grid_channels=10, code_dim=5, channels=3, slope=0.1)
    grid = torch.randn(2, 10, 4, 5, 6)
    grid[:, -1] = (torch.rand(2, 4, 5, 6) < 0.5).float()            # occupancy
    code = torch.randn(2, 5)
    out = query(grid, code)
    assert out.shape == (2, 3, 4, 5, 6)
    params = query.hyper(code).view(2, 3, 11)
    b, k, (x, y, z) = 1, 2, (3, 1, 4)
    pre = params[b, k, :10] @ grid[b, :, x, y, z] + params[b, k, 10]
    expected = torch.nn.functional.leaky_relu(pre, 0.1) * grid[b, -1, x, y, z]
    torch.testing.assert_close(out[b, k, x, y, z], expected)
    assert (out.permute(1, 0, 2, 3, 4)[:, grid[:, -1] == 0] == 0).all()   # empty stays empty
    other = query(grid, torch.randn(2, 5))
    assert not torch.allclose(out, other)                            # the instruction chooses


def test_bad_shapes_and_sizes_are_named():
    query = LanguageVoxelQuery(grid_channels=10, code_dim=8, channels=2)
    with pytest.raises(ValueError, match=r'grid shape \(1, 9, 4, 4, 4\).*\(B, 10, X, Y, Z\)'):
        query(torch.zeros(1, 9, 4, 4, 4), torch.zeros(1, 8))
    with pytest.raises(ValueError, match=r'code shape \(1, 7\).*\(1, 8\)'):
        query(torch.zeros(1, 10, 4, 4, 4), torch.zeros(1, 7))
    with pytest.raises(ValueError, match='channels=0'):
        LanguageVoxelQuery(grid_channels=10, code_dim=8, channels=0)
    with pytest.raises(ValueError, match='language_query_channels=-1'):
        EncoderConfig(language_query_channels=-1)


def _colour_scenes(count: int, generator: torch.Generator):
    """count grids (B, 10, 6, 6, 6) with 3 occupied voxels of 3 distinct cell colours, the
    index of the voxel whose colour is named (B,), and the named colour's id (B,)."""
    palette = torch.tensor(list(COLOURS.values()), dtype=torch.float32)      # (12, 3) in [0, 1]
    colours = torch.rand(count, len(palette), generator=generator).argsort(1)[:, :3]  # (B, 3)
    cells = torch.rand(count, 216, generator=generator).argsort(1)[:, :3]            # (B, 3)
    shade = 0.85 + 0.15 * torch.rand(count, 3, 1, generator=generator)       # lighting
    xyz = torch.stack([cells // 36, (cells // 6) % 6, cells % 6], dim=-1).float()  # (B, 3, 3)
    values = torch.cat([xyz * 0.02, palette[colours] * shade * 2 - 1, xyz / 6.0,
                        torch.ones(count, 3, 1)], dim=-1)                  # (B, 3, 10)
    grids = torch.zeros(count, 216, 10)
    grids.scatter_(1, cells[..., None].expand(-1, -1, 10), values)
    pick = torch.randint(0, 3, (count, 1), generator=generator)
    grids = grids.transpose(1, 2).reshape(count, 10, 6, 6, 6)
    return grids, cells.gather(1, pick)[:, 0], colours.gather(1, pick)[:, 0]


def _fit_colour_readout(codes: torch.Tensor) -> float:
    """Train the query (codes (12, 12): colour id -> instruction code) and a language-blind
    per-voxel readout to pick the named colour's voxel; return the held-out accuracy."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    query = LanguageVoxelQuery(grid_channels=10, code_dim=12, channels=6)
    readout = nn.Sequential(nn.Conv3d(6, 16, 1), nn.LeakyReLU(0.02), nn.Conv3d(16, 1, 1))
    optimizer = torch.optim.Adam([*query.parameters(), *readout.parameters()], lr=1e-2)

    def logits(grids, named):
        scores = readout(query(grids, codes[named])).flatten(1)     # (B, 216)
        return scores.masked_fill(grids[:, 9].flatten(1) == 0, float('-inf'))

    for _ in range(400):
        grids, targets, named = _colour_scenes(32, gen)
        loss = nn.functional.cross_entropy(logits(grids, named), targets)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    grids, targets, named = _colour_scenes(600, torch.Generator().manual_seed(1))
    with torch.no_grad():
        return float((logits(grids, named).argmax(1) == targets).float().mean())


def test_a_language_blind_readout_learns_to_pick_the_named_colour_among_the_cells_12():
    """The point of the query: with it, one per-voxel readout whose weights know no language
    finds the voxel of the named colour among three (purple lies between magenta and black,
    navy between blue and black: bands, not single half-spaces). Without an instruction
    (zero codes) the same training stays at chance."""
    named = _fit_colour_readout(torch.eye(12))
    assert named >= 0.95, f'named colour picked in {named:.1%} of 600 held-out scenes'
    blind = _fit_colour_readout(torch.zeros(12, 12))
    assert blind <= 0.45, f'without the instruction {blind:.1%}: expected chance (1/3)'


def test_the_policy_feeds_the_query_to_the_encoder_and_it_round_trips():
    cpu = load_config('cpu')
    config = dataclasses.replace(cpu, use_neural_field=False, encoder=dataclasses.replace(
        cpu.encoder, language_query_channels=4))
    assert load_config('paper').encoder.language_query_channels == 0   # the paper's encoder
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).eval()
    assert policy.encoder.in_channels == config.scene.grid_channels + 4
    assert policy.language_query.code_dim == 2 * config.perceiver.lang_dim   # whitened FiLM input
    n = config.scene.voxel_size
    grid = torch.zeros(1, config.scene.grid_channels, n, n, n)
    grid[:, :, 10:20, 10:20, 2:6] = torch.rand(1, config.scene.grid_channels, 10, 10, 4)
    grid[:, -1, 10:20, 10:20, 2:6] = 1.0
    mask = torch.zeros(1, 77, dtype=torch.bool)
    mask[:, :6] = True
    a, b = torch.randn(1, 77, 384), torch.randn(1, 77, 384)
    with torch.no_grad():
        encoder_in = policy.encoder_input(grid, a, mask)
        assert encoder_in.shape == (1, config.scene.grid_channels + 4, n, n, n)
        assert torch.equal(encoder_in[:, :config.scene.grid_channels], grid)
        va, vb = policy.encode(grid, a, mask), policy.encode(grid, b, mask)
        assert not torch.allclose(va, vb)                             # the volume reads language
        assert policy.encode(grid, a, mask, precision='bf16').shape == va.shape
        restored = GNFactorPolicy(config).eval()
        restored.load_state_dict(policy.state_dict())
        torch.testing.assert_close(restored.encode(grid, a, mask), va)
