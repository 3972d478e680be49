"""Perceiver IO and its attention blocks: oracle agreement, shapes, masking, gradients, errors."""

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from gnfactor_ros.model.attention import Attention, GEGLUFeedForward, PreNorm
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.perceiver import PerceiverIO

CPU = load_config('cpu')
PAPER = load_config('paper')


def make_inputs(cfg, batch, volume_channels, seed=0):
    g = torch.Generator().manual_seed(seed)
    n, p = cfg.scene.voxel_size, cfg.perceiver
    volume = torch.randn(batch, volume_channels, n, n, n, generator=g)
    proprio = torch.randn(batch, p.proprio_dim, generator=g)
    lang = torch.randn(batch, p.lang_tokens, p.lang_dim, generator=g)
    return volume, proprio, lang


def cpu_perceiver(impl='fused', seed=0):
    torch.manual_seed(seed)
    return PerceiverIO(CPU.perceiver, volume_channels=CPU.encoder.out_channels,
                       voxel_size=CPU.scene.voxel_size, attention_impl=impl).eval()


@pytest.mark.parametrize('cross', [False, True])
@pytest.mark.parametrize('masked', [False, True])
def test_fused_and_einsum_attention_agree(cross, masked):
    torch.manual_seed(0)
    ctx_dim = 24 if cross else 16
    einsum = Attention(query_dim=16, context_dim=ctx_dim, heads=4, dim_head=8, impl='einsum')
    fused = Attention(query_dim=16, context_dim=ctx_dim, heads=4, dim_head=8, impl='fused')
    fused.load_state_dict(einsum.state_dict())
    x = torch.randn(2, 7, 16)
    context = torch.randn(2, 11, ctx_dim) if cross else None
    mask = None
    if masked:
        mask = torch.rand(2, 11 if cross else 7) > 0.4
        mask[:, 0] = True  # every row keeps a key
    a = einsum(x, context=context, key_mask=mask)
    b = fused(x, context=context, key_mask=mask)
    assert a.shape == (2, 7, 16)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)


def test_key_mask_equals_dropping_the_keys():
    torch.manual_seed(0)
    for impl in ('fused', 'einsum'):
        attn = Attention(query_dim=8, context_dim=6, heads=2, dim_head=4, impl=impl)
        x, ctx = torch.randn(1, 5, 8), torch.randn(1, 9, 6)
        keep = torch.tensor([[True, False, True, True, False, False, True, True, False]])
        full = attn(x, context=ctx, key_mask=keep)
        subset = attn(x, context=ctx[:, keep[0]])
        torch.testing.assert_close(full, subset, rtol=0, atol=1e-6)


def test_prenorm_normalises_the_context_and_feedforward_shape():
    torch.manual_seed(0)
    block = PreNorm(8, Attention(query_dim=8, context_dim=6, heads=2, dim_head=4), context_dim=6)
    x, ctx = torch.randn(2, 3, 8), torch.randn(2, 5, 6)
    # LayerNorm removes an affine change of the context, so the output must not move.
    torch.testing.assert_close(block(x, context=ctx), block(x, context=3.0 * ctx + 1.0),
                               rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match='context'):
        block(x)
    ff = GEGLUFeedForward(8, 2)
    assert ff.net[0].out_features == 32 and ff.net[2].in_features == 16
    assert ff(x).shape == (2, 3, 8)


def test_cpu_config_output_shape_and_impls_agree():
    fused, einsum = cpu_perceiver('fused'), cpu_perceiver('einsum')
    einsum.load_state_dict(fused.state_dict())
    inputs = make_inputs(CPU, 2, CPU.encoder.out_channels)
    with torch.no_grad():
        out = fused(*inputs)
        ref = einsum(*inputs)
    n = CPU.scene.voxel_size
    assert out.shape == (2, CPU.perceiver.out_channels, n, n, n)
    assert torch.isfinite(out).all() and (out >= 0).all()  # ReLU output
    torch.testing.assert_close(out, ref, rtol=0, atol=1e-5)
    # The two batch elements got different inputs, so they must differ.
    assert not torch.allclose(out[0], out[1])


def expected_paper_parameters(p, volume_channels, n):
    """Count the parameters of the module described in perceiver.py in closed form."""
    d, lat, g = p.token_dim, p.latent_dim, n // p.patch_size
    cross_inner, self_inner = p.cross_heads * p.cross_dim_head, p.self_heads * p.self_dim_head
    ff = (lat * lat * p.ff_mult * 2 + lat * p.ff_mult * 2) + (lat * p.ff_mult * lat + lat) \
        + 2 * lat
    self_block = lat * self_inner * 3 + self_inner * lat + lat + 2 * lat + ff
    encoder = (lat * cross_inner + d * 2 * cross_inner + cross_inner * lat + lat
               + 2 * lat + 2 * d) + ff
    decoder = d * cross_inner + lat * 2 * cross_inner + cross_inner * d + d + 2 * d + 2 * lat
    inputs = (volume_channels * p.patch_channels * p.patch_size ** 3 + p.patch_channels
              + p.proprio_dim * p.patch_channels + p.patch_channels
              + p.lang_dim * d + d + (p.lang_tokens + g ** 3) * d + p.num_latents * lat)
    output = d * p.out_channels + p.out_channels
    return inputs + encoder + p.depth * self_block + decoder + output, p.depth * self_block


def test_paper_config_parameter_count():
    model = PerceiverIO(PAPER.perceiver, volume_channels=PAPER.encoder.out_channels,
                        voxel_size=PAPER.scene.voxel_size)
    total = sum(t.numel() for t in model.parameters())
    latent_blocks = sum(t.numel() for t in model.layers.parameters())
    want_total, want_blocks = expected_paper_parameters(
        PAPER.perceiver, PAPER.encoder.out_channels, PAPER.scene.voxel_size)
    assert (total, latent_blocks) == (want_total, want_blocks) == (33_889_920, 25_208_832)
    # REFERENCE's 25.2M is the latent self-attention stack (tolerance 0.1%); see perceiver.py.
    assert abs(latent_blocks - 25.2e6) / 25.2e6 < 1e-3
    assert model.num_tokens == PAPER.num_tokens == 8077
    assert model.pos_encoding.shape == (1, 8077, 256)


def test_paper_config_forward_batch_one():
    # One full paper-size forward (about 4 s and 2 GB on 2 CPU threads).
    torch.manual_seed(0)
    model = PerceiverIO(PAPER.perceiver, volume_channels=PAPER.encoder.out_channels,
                        voxel_size=PAPER.scene.voxel_size).eval()
    volume, proprio, lang = make_inputs(PAPER, 1, PAPER.encoder.out_channels)
    with torch.no_grad():
        seq = model.tokens(volume, proprio, lang)
        out = model(volume, proprio, lang)
    assert seq.shape == (1, 8077, 256)
    assert out.shape == (1, 128, 100, 100, 100)
    assert torch.isfinite(out).all()


def test_masked_language_token_cannot_change_the_output():
    model = cpu_perceiver()
    volume, proprio, lang = make_inputs(CPU, 2, CPU.encoder.out_channels)
    mask = torch.ones(2, CPU.perceiver.lang_tokens, dtype=torch.bool)
    mask[:, 5:] = False
    changed = lang.clone()
    changed[:, 10] += 5.0 * torch.randn_like(changed[:, 10])
    with torch.no_grad():
        a = model(volume, proprio, lang, lang_mask=mask)
        b = model(volume, proprio, changed, lang_mask=mask)
        c = model(volume, proprio, changed)  # unmasked: the change must show
    torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    assert (a - c).abs().max() > 1e-4


def test_gradients_reach_the_volume_and_the_language_projection():
    model = cpu_perceiver()
    model.train()
    volume, proprio, lang = make_inputs(CPU, 2, CPU.encoder.out_channels)
    volume.requires_grad_(True)
    model(volume, proprio, lang).square().mean().backward()
    assert volume.grad is not None and volume.grad.abs().sum() > 0
    assert model.lang_proj.weight.grad.abs().sum() > 0
    assert model.latents.grad.abs().sum() > 0


def test_projection_commutes_with_trilinear_upsample():
    # Why out_proj runs on the G^3 grid: a 1x1 conv commutes with the trilinear upsample.
    torch.manual_seed(0)
    conv = torch.nn.Conv3d(6, 4, kernel_size=1)
    grid = torch.randn(1, 6, 3, 3, 3)
    a = F.interpolate(conv(grid), size=(15, 15, 15), mode='trilinear', align_corners=False)
    b = conv(F.interpolate(grid, size=(15, 15, 15), mode='trilinear', align_corners=False))
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)


def test_bad_inputs_raise_naming_the_value():
    model = cpu_perceiver()
    p, n = CPU.perceiver, CPU.scene.voxel_size
    volume, proprio, lang = make_inputs(CPU, 1, CPU.encoder.out_channels)
    with pytest.raises(ValueError, match='lang_dim=384'):
        model(volume, proprio, torch.randn(1, p.lang_tokens, 512))
    with pytest.raises(ValueError, match='count 50'):
        model(volume, proprio, torch.randn(1, 50, p.lang_dim))
    with pytest.raises(ValueError, match='voxel_size=40'):
        model(torch.randn(1, volume.shape[1], 20, 20, 20), proprio, lang)
    with pytest.raises(ValueError, match=r'proprio shape \(1, 3\)'):
        model(volume, torch.randn(1, 3), lang)
    with pytest.raises(ValueError, match='lang_mask'):
        model(volume, proprio, lang, lang_mask=torch.ones(1, p.lang_tokens))
    with pytest.raises(ValueError, match='voxel_size=42'):
        PerceiverIO(p, volume_channels=32, voxel_size=42)
    with pytest.raises(ValueError, match="impl='flash'"):
        PerceiverIO(p, volume_channels=32, voxel_size=n, attention_impl='flash')
    small = dataclasses.replace(p, lang_tokens=3)
    assert PerceiverIO(small, volume_channels=32, voxel_size=n).num_tokens == 3 + 8 ** 3


def test_attention_bad_inputs_raise_naming_the_value():
    attn = Attention(query_dim=8, context_dim=6, heads=2, dim_head=4)
    x, ctx = torch.randn(1, 3, 8), torch.randn(1, 5, 6)
    with pytest.raises(ValueError, match=r'x shape \(1, 3, 7\)'):
        attn(torch.randn(1, 3, 7), context=ctx)
    with pytest.raises(ValueError, match=r'context shape \(1, 5, 8\)'):
        attn(x, context=torch.randn(1, 5, 8))
    with pytest.raises(ValueError, match='key_mask torch.float32'):
        attn(x, context=ctx, key_mask=torch.ones(1, 5))
    with pytest.raises(ValueError, match="impl='sdpa'"):
        Attention(query_dim=8, heads=2, dim_head=4, impl='sdpa')
    with pytest.raises(ValueError, match='heads=0'):
        Attention(query_dim=8, heads=0, dim_head=4)


@pytest.mark.parametrize('grid, size', [(20, 100), (8, 40), (3, 7), (5, 5)])
def test_separable_upsample_equals_torch_trilinear(grid, size):
    from gnfactor_ros.model.perceiver import trilinear_upsample
    x = torch.randn(2, 3, grid, grid, grid)
    expected = torch.nn.functional.interpolate(x, size=(size, size, size), mode='trilinear',
                                               align_corners=False)
    assert torch.allclose(trilinear_upsample(x, size), expected, atol=1e-5)
