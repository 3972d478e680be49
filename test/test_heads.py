"""Q heads, the 3D spatial softmax and the translation decoding helpers."""

import dataclasses

import pytest
import torch

from gnfactor_ros.model.config import HeadsConfig, load_config
from gnfactor_ros.model.heads import (QHeads, QOutput, spatial_softmax_3d, top_voxels,
                                      translation_argmax)

CPU = load_config('cpu')


def test_cpu_config_output_shapes():
    torch.manual_seed(0)
    channels = CPU.encoder.out_channels + CPU.perceiver.out_channels   # (v, v_PT) = 64
    heads = QHeads(CPU.heads, in_channels=channels)
    n = CPU.scene.voxel_size
    out = heads(torch.randn(2, channels, n, n, n), torch.randn(2, 4))
    assert isinstance(out, QOutput)
    assert out.translation.shape == (2, n, n, n)
    assert out.rotation.shape == (2, 3, CPU.heads.rotation_bins)
    assert out.gripper.shape == (2, 2) and out.collision.shape == (2, 2)
    assert not torch.allclose(out.rotation[0], out.rotation[1])
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.gripper = out.collision


def test_paper_heads_on_a_non_cubic_volume():
    # Paper widths (256 -> 128 channels, 72 bins, 256 hidden) on a small non-cubic grid.
    torch.manual_seed(0)
    heads = QHeads(HeadsConfig(), in_channels=256)
    out = heads(torch.randn(1, 256, 6, 7, 8))
    assert out.translation.shape == (1, 6, 7, 8)
    assert out.rotation.shape == (1, 3, 72)
    assert heads.mlp[-1].out_features == 3 * 72 + 2 + 2


def test_logit_split_follows_peract_layout():
    torch.manual_seed(0)
    heads = QHeads(HeadsConfig(rotation_bins=4, mlp_hidden=8), in_channels=4)
    with torch.no_grad():
        heads.mlp[-1].weight.zero_()
        heads.mlp[-1].bias.copy_(torch.arange(3 * 4 + 4, dtype=torch.float32))
    out = heads(torch.randn(1, 4, 3, 3, 3))
    assert out.rotation[0].tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert out.gripper[0].tolist() == [12, 13] and out.collision[0].tolist() == [14, 15]


def test_spatial_softmax_of_one_hot_gives_the_voxel_coordinate():
    shape = (5, 8, 11)
    planted = [(2, 5, 7), (0, 7, 10), (4, 0, 3)]
    volume = torch.zeros(1, len(planted), *shape)
    for c, (i, j, k) in enumerate(planted):
        volume[0, c, i, j, k] = 1.0
    got = spatial_softmax_3d(volume).view(len(planted), 3)
    want = torch.tensor([[-1 + 2 * i / (shape[0] - 1), -1 + 2 * j / (shape[1] - 1),
                          -1 + 2 * k / (shape[2] - 1)] for i, j, k in planted])
    torch.testing.assert_close(got, want, rtol=0, atol=1e-5)
    # A flat volume has its expected coordinate at the centre.
    flat = spatial_softmax_3d(torch.zeros(2, 3, 4, 5, 6))
    assert flat.shape == (2, 9)
    torch.testing.assert_close(flat, torch.zeros(2, 9), rtol=0, atol=1e-6)


def test_translation_argmax_returns_the_planted_voxel_in_xyz_order():
    logits = torch.randn(2, 5, 8, 11)
    logits[0, 2, 5, 7] = 100.0
    logits[1, 4, 0, 10] = 100.0
    idx = translation_argmax(logits)
    assert idx.dtype == torch.int64
    assert idx.tolist() == [[2, 5, 7], [4, 0, 10]]


def test_top_voxels_ranks_planted_maxima():
    logits = torch.zeros(1, 5, 8, 11)
    logits[0, 2, 5, 7], logits[0, 1, 1, 1], logits[0, 4, 7, 0] = 3.0, 2.0, 1.0
    top = top_voxels(logits, 3)
    assert top.indices.shape == (1, 3, 3) and top.values.shape == (1, 3)
    assert top.indices[0].tolist() == [[2, 5, 7], [1, 1, 1], [4, 7, 0]]
    assert top.values[0].tolist() == [3.0, 2.0, 1.0]


def test_gradients_reach_the_input_volume():
    torch.manual_seed(0)
    heads = QHeads(HeadsConfig(rotation_bins=8, mlp_hidden=16), in_channels=6)
    volume = torch.randn(2, 6, 4, 5, 6, requires_grad=True)
    out = heads(volume)
    (out.translation.sum() + out.rotation.sum() + out.gripper.sum()
     + out.collision.sum()).backward()
    assert volume.grad.abs().sum() > 0
    assert heads.mlp[0].weight.grad.abs().sum() > 0


def test_bad_inputs_raise_naming_the_value():
    heads = QHeads(HeadsConfig(rotation_bins=8, mlp_hidden=16), in_channels=6)
    with pytest.raises(ValueError, match='channels 4'):
        heads(torch.randn(1, 4, 3, 3, 3))
    with pytest.raises(ValueError, match=r'shape \(6, 3, 3, 3\)'):
        heads(torch.randn(6, 3, 3, 3))
    with pytest.raises(ValueError, match='in_channels=1'):
        QHeads(HeadsConfig(), in_channels=1)
    with pytest.raises(ValueError, match='k=0'):
        top_voxels(torch.zeros(1, 2, 2, 2), 0)
    with pytest.raises(ValueError, match='k=9'):
        top_voxels(torch.zeros(1, 2, 2, 2), 9)
    with pytest.raises(ValueError, match=r'translation_logits shape \(2, 2\)'):
        translation_argmax(torch.zeros(2, 2))
    with pytest.raises(ValueError, match='temperature=0'):
        spatial_softmax_3d(torch.zeros(1, 1, 2, 2, 2), temperature=0)


def test_official_fuse_block_is_reachable_and_the_paper_default_has_none():
    paper = QHeads(HeadsConfig(), in_channels=256)
    official = QHeads(HeadsConfig(fuse_channels=128), in_channels=256)
    assert isinstance(paper.fuse, torch.nn.Identity)
    assert paper.translation.in_channels == 256 and official.translation.in_channels == 128
    # The official block is one 256 -> 128 k3 conv: 27 * 256 * 128 weights + 128 biases more,
    # while its smaller pooled features shrink the MLP's first layer.
    fuse_params = 27 * 256 * 128 + 128
    conv_delta = 27 * 128 + 1 - (27 * 256 + 1)
    mlp_delta = (4 * 128 - 4 * 256) * HeadsConfig().mlp_hidden
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(official) - count(paper) == fuse_params + conv_delta + mlp_delta
    out = official(torch.randn(1, 256, 5, 6, 7))
    assert out.translation.shape == (1, 5, 6, 7) and out.rotation.shape == (1, 3, 72)


def test_one_channel_conv_equals_torch_conv3d_forward_and_backward():
    from gnfactor_ros.model.heads import OneChannelConv3d
    torch.manual_seed(0)
    conv = OneChannelConv3d(6)
    x = torch.randn(2, 6, 5, 7, 4, requires_grad=True)
    out = conv(x)
    reference = torch.nn.functional.conv3d(x, conv.weight, conv.bias, padding=1)
    assert out.shape == reference.shape == (2, 1, 5, 7, 4)
    assert torch.allclose(out, reference, atol=1e-5)
    grads = torch.autograd.grad(out.square().sum(), (x, conv.weight, conv.bias))
    expected = torch.autograd.grad(reference.square().sum(), (x, conv.weight, conv.bias))
    for got, want in zip(grads, expected):
        assert torch.allclose(got, want, atol=1e-4)
    # The input gradient comes back in x's own layout: a transposed one made the autograd sum
    # with the read-out's gradient a strided add (73 ms of a 470 ms training step at 40^3).
    assert grads[0].is_contiguous()
    # Without autograd (inference), at batch 1 and 2: the same values.
    with torch.no_grad():
        for batch in (1, 2):
            x = torch.randn(batch, 6, 5, 7, 4)
            reference = torch.nn.functional.conv3d(x, conv.weight, conv.bias, padding=1)
            torch.testing.assert_close(conv(x), reference, rtol=1e-5, atol=1e-5)


def _local_heads(channels: int = 6) -> QHeads:
    torch.manual_seed(0)
    return QHeads(HeadsConfig(rotation_bins=72, mlp_hidden=16, action_features='local'),
                  in_channels=channels)


def test_local_heads_read_the_target_voxel_and_proprio():
    heads = _local_heads()
    volume, proprio = torch.randn(1, 6, 5, 5, 5), torch.zeros(1, 4)
    at = heads(volume, proprio, target_index=torch.tensor([[1, 2, 3]]))
    # Changing only that voxel's features changes the rotation; another voxel's does not
    # (beyond the pooled terms, which it also moves, so compare against a far voxel's change
    # under a target at the same place).
    changed = volume.clone()
    changed[0, :, 1, 2, 3] += 0.5
    assert not torch.allclose(heads(changed, proprio, target_index=torch.tensor([[1, 2, 3]])
                                    ).rotation, at.rotation)
    elsewhere = heads(volume, proprio, target_index=torch.tensor([[4, 0, 0]]))
    assert not torch.allclose(elsewhere.rotation, at.rotation)
    assert torch.equal(elsewhere.translation, at.translation)   # the voxel only feeds the MLP
    other_step = heads(volume, torch.tensor([[0.0, 0.0, 0.0, 0.5]]),
                       target_index=torch.tensor([[1, 2, 3]]))
    assert not torch.allclose(other_step.gripper, at.gripper)


def test_local_heads_default_to_the_masked_argmax():
    heads = _local_heads()
    volume, proprio = torch.randn(1, 6, 5, 5, 5), torch.zeros(1, 4)
    free = heads(volume, proprio)
    best = torch.nonzero(free.translation[0] == free.translation[0].max())[0]
    assert torch.allclose(free.rotation, heads(volume, proprio, target_index=best[None]).rotation)
    mask = torch.ones(5, 5, 5, dtype=torch.bool)
    mask[tuple(best.tolist())] = False                     # the best voxel is not allowed
    masked = heads(volume, proprio, voxel_mask=mask)
    runner_up = torch.nonzero(free.translation[0] == free.translation[0][mask].max())[0]
    assert torch.allclose(masked.rotation,
                          heads(volume, proprio, target_index=runner_up[None]).rotation)


def test_local_heads_refuse_missing_proprio_and_bad_index():
    heads = _local_heads()
    volume = torch.randn(2, 6, 5, 5, 5)
    with pytest.raises(ValueError, match='proprio'):
        heads(volume)
    with pytest.raises(ValueError, match='target_index shape'):
        heads(volume, torch.zeros(2, 4), target_index=torch.zeros(2, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="action_features='pooled'"):
        HeadsConfig(action_features='pooled')


def test_pointwise_fuse_gates_the_volume_per_voxel():
    heads = QHeads(HeadsConfig(fuse_channels=8, fuse_kernel_size=1), in_channels=16)
    conv = heads.fuse[0]
    assert conv.kernel_size == (1, 1, 1) and conv.padding == (0, 0, 0)
    volume = torch.randn(1, 16, 4, 5, 6)
    fused = heads.fuse(volume)
    # A per-voxel layer: changing one voxel changes the fused features of that voxel alone.
    changed = volume.clone()
    changed[0, :, 1, 2, 3] += 5.0
    moved = (heads.fuse(changed) - fused).abs().sum(dim=1)[0] > 0       # (X, Y, Z)
    assert moved[1, 2, 3] and moved.sum() == 1
    with pytest.raises(ValueError, match='fuse_kernel_size=2'):
        HeadsConfig(fuse_kernel_size=2)


def test_language_film_starts_as_identity_and_then_lets_the_instruction_gate_channels():
    from gnfactor_ros.model.heads import LanguageFiLM, masked_token_mean
    torch.manual_seed(0)
    film = LanguageFiLM(language_dim=8, channels=6)
    volume = torch.randn(2, 6, 3, 4, 5)
    tokens = torch.randn(2, 5, 8)
    mask = torch.tensor([[True, True, False, False, False], [True, True, True, True, False]])
    assert torch.equal(film(volume, tokens, mask), volume)            # zero-initialized
    pooled = masked_token_mean(tokens, mask)
    assert torch.allclose(pooled[0], tokens[0, :2].mean(0))           # padding left out
    assert torch.allclose(pooled[1], tokens[1, :4].mean(0))
    torch.nn.init.normal_(film.project.weight)
    out = film(volume, tokens, mask)
    gamma, beta = film.project(pooled).chunk(2, dim=1)
    assert torch.allclose(out, volume * (1 + gamma[:, :, None, None, None])
                          + beta[:, :, None, None, None], atol=1e-5)
    # A padded token's content does not reach the output.
    changed = tokens.clone()
    changed[0, 3] += 100.0
    assert torch.allclose(film(volume, changed, mask)[0], out[0])
    out.square().sum().backward()
    assert film.project.weight.grad.abs().sum() > 0


def test_the_policy_with_language_film_reads_the_instruction_in_the_heads():
    import dataclasses
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.model.policy import GNFactorPolicy
    cpu = load_config('cpu')
    assert load_config('paper').heads.language_film is False           # the paper's heads
    # Without the encoder's language filters (which read the FiLM's code): the heads alone.
    config = dataclasses.replace(
        cpu, use_neural_field=False,
        heads=dataclasses.replace(cpu.heads, language_film=True),
        encoder=dataclasses.replace(cpu.encoder, language_query_channels=0))
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).eval()
    assert policy.language_film is not None
    torch.nn.init.normal_(policy.language_film.project.weight, std=0.1)
    n = config.scene.voxel_size
    grid = torch.rand(1, config.scene.grid_channels, n, n, n)
    proprio = torch.zeros(1, 4)
    mask = torch.zeros(1, 77, dtype=torch.bool)
    mask[:, :6] = True
    a, b = torch.randn(1, 77, 384), torch.randn(1, 77, 384)
    with torch.no_grad():
        qa = policy.encode_and_act(grid, proprio, a, mask).q.translation
        qb = policy.encode_and_act(grid, proprio, b, mask).q.translation
        policy.language_film = None                                     # the heads without it
        qa_plain = policy.encode_and_act(grid, proprio, a, mask).q.translation
    assert not torch.allclose(qa, qa_plain)
    assert not torch.allclose(qa, qb)


def test_language_film_on_the_volume_parts_equals_film_on_their_cat():
    # The policy passes (v, v_PT) apart; without autograd they are written straight into one
    # output, with autograd they are cat first: both equal the FiLM of the cat, bit for bit.
    from gnfactor_ros.model.heads import LanguageFiLM
    torch.manual_seed(1)
    film = LanguageFiLM(language_dim=8, channels=7)
    torch.nn.init.normal_(film.project.weight)
    v, v_pt = torch.randn(2, 3, 4, 5, 6), torch.randn(2, 4, 4, 5, 6)
    tokens, mask = torch.randn(2, 5, 8), torch.ones(2, 5, dtype=torch.bool)
    whole = film(torch.cat([v, v_pt], dim=1), tokens, mask)
    with torch.no_grad():
        assert torch.equal(film((v, v_pt), tokens, mask), whole)
    assert torch.equal(film([v, v_pt], tokens, mask), whole)          # the autograd path
    with pytest.raises(ValueError, match='6 channels'):
        film((v, v_pt[:, :3]), tokens, mask)


def test_subvoxel_offset_is_the_local_mean_of_the_q_distribution():
    from gnfactor_ros.model.heads import subvoxel_offset
    n = 8
    axes = torch.arange(n, dtype=torch.float32)
    x, y, z = torch.meshgrid(axes, axes, axes, indexing='ij')

    def peak(cx: float, cy: float, cz: float) -> torch.Tensor:     # Gaussian log-density
        return -0.5 * ((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)[None]   # (1, N, N, N)
    index = torch.tensor([[4, 4, 4]])
    assert torch.allclose(subvoxel_offset(peak(4, 4, 4), index), torch.zeros(1, 3), atol=1e-6)
    offset = subvoxel_offset(peak(4.3, 4.0, 3.6), index)[0]
    assert 0.1 < offset[0] < 0.3 and abs(offset[1]) < 1e-6 and -0.4 < offset[2] < -0.1
    # A neighbour that may not be chosen (-inf) or lies outside the grid weighs nothing.
    logits = peak(4.3, 4.0, 4.0)
    logits[0, 5] = float('-inf')
    assert subvoxel_offset(logits, index)[0, 0] < 0            # never towards the x = 5 layer
    corner = subvoxel_offset(peak(-0.4, 0.0, 7.4), torch.tensor([[0, 0, 7]]))[0]
    assert torch.isfinite(corner).all() and corner[0] > 0 and corner[2] < 0  # only inwards
    batch = torch.cat([peak(4, 4, 4), peak(4.3, 4.0, 3.6)])
    assert torch.allclose(subvoxel_offset(batch, index.repeat(2, 1))[1], offset)


def test_rotation_candidates_rank_whole_rotations_by_their_joint_log_probability():
    from gnfactor_ros.model.heads import rotation_candidates
    torch.manual_seed(3)
    logits = torch.randn(2, 3, 72) * 3.0
    indices, log_p = rotation_candidates(logits, 3)
    assert indices.shape == (2, 27, 3) and log_p.shape == (2, 27)
    assert torch.equal(indices[:, 0], logits.argmax(dim=2))             # the argmax first
    assert bool((log_p[:, :-1] >= log_p[:, 1:]).all())                  # best first
    per_axis = torch.log_softmax(logits, dim=2)
    for b in range(2):                                                 # brute force
        top = per_axis[b].topk(3, dim=1).indices                        # (3, 3)
        combos = {(int(x), int(y), int(z)) for x in top[0] for y in top[1] for z in top[2]}
        assert {tuple(i) for i in indices[b].tolist()} == combos
        expected = per_axis[b, 0, indices[b, :, 0]] + per_axis[b, 1, indices[b, :, 1]] \
            + per_axis[b, 2, indices[b, :, 2]]
        torch.testing.assert_close(log_p[b], expected)
    with pytest.raises(ValueError, match=r'per_axis=73'):
        rotation_candidates(logits, 73)
    with pytest.raises(ValueError, match=r'shape \(2, 72\)'):
        rotation_candidates(logits[:, 0], 3)


def test_whitened_film_input_gives_near_identical_instructions_distinct_codes():
    # One task's instructions differ by a word (left vs right tap): their mean tokens have a
    # cosine near 0.98, so a linear map of them barely tells them apart. Whitened over the
    # training instructions, every instruction gets a code of the same length, equally far apart.
    from gnfactor_ros.model.heads import LanguageFiLM, masked_token_mean
    torch.manual_seed(2)
    film = LanguageFiLM(language_dim=16, channels=3, whitened=True)
    assert film.project.in_features == 32                              # pooled + whitened
    shared = torch.randn(16) * 5
    tokens = shared + 0.5 * torch.randn(4, 6, 16)                      # (I, L, D)
    mask = torch.ones(4, 6, dtype=torch.bool)
    mask[1, 4:] = False
    pooled = masked_token_mean(tokens, mask)                           # (I, D)
    cosine = torch.nn.functional.cosine_similarity(pooled[0], pooled[1], dim=0)
    assert cosine > 0.95
    before = film.film_input(pooled)
    assert torch.equal(before[:, 16:], torch.zeros(4, 16))            # not fitted: no extra input
    assert film.set_instruction_statistics(pooled) == 3               # I - 1 directions
    codes = film.film_input(pooled)[:, 16:]                            # (I, D)
    assert torch.equal(film.film_input(pooled)[:, :16], pooled)
    gram = codes @ codes.T / 4                                         # identity covariance
    assert torch.allclose(gram, torch.eye(4) - 0.25, atol=1e-4), gram
    raw_gap = (pooled[0] - pooled[1]).norm() / pooled.norm(dim=1).mean()
    code_gap = (codes[0] - codes[1]).norm() / codes.norm(dim=1).mean()
    assert code_gap > 5 * raw_gap, (raw_gap, code_gap)
    with pytest.raises(ValueError, match=r'\(1, 16\).*I >= 2'):
        film.set_instruction_statistics(pooled[:1])
    with pytest.raises(ValueError, match=r'\(4, 8\)'):
        film.set_instruction_statistics(pooled[:, :8])
    with pytest.raises(RuntimeError, match='film_input whitened'):
        LanguageFiLM(language_dim=16, channels=3).set_instruction_statistics(pooled)


def test_film_input_config_is_checked():
    import dataclasses
    from gnfactor_ros.model.config import ConfigError, load_config
    heads = load_config('cpu').heads
    with pytest.raises((ValueError, ConfigError), match="film_input='mean'"):
        dataclasses.replace(heads, film_input='mean')
    with pytest.raises((ValueError, ConfigError), match='needs heads.language_film'):
        dataclasses.replace(heads, language_film=False, film_input='whitened')
    assert load_config('paper').heads.film_input == 'pooled'
