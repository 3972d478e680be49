"""The `gnfactor bench` suite: each case is timed next to a reference measured in the same run.

- voxelizer: the keyframe pipeline's cloud -> grid stage vs the plain reference, on 128x128 and
  640x480 clouds of its frame -> cloud stage, per config; and the CPU's numpy path vs the torch
  path (the previous implementation) at 640x480, interleaved; the same against PerAct's
  algorithm (voxelizer_reference.DenseScatterVoxelizer), interleaved; the voxelizer node's step
  (cloud -> grid message) from the occupied voxels vs through the dense grid, interleaved; the
  policy's input (grid message -> checked dense grid), check_grid's short proof vs its
  detailed checks, interleaved;
- attention: fused scaled_dot_product_attention vs einsum attention of the Perceiver's shapes;
- policy forward (select_action's network pass) at the paper and cpu configs, fp32 and bf16
  (`gnfactor bench precision`, bench/precision.py: bf16's agreement with fp32 on bags);
- one training step (forward, backward, LAMB) at both configs;
- achieved GFLOP/s of the policy forward vs a large matmul.
"""

from __future__ import annotations

import dataclasses
import logging

import torch

from gnfactor_ros.bench.flops import forward_flops
from gnfactor_ros.bench.motion import bench_motion
from gnfactor_ros.bench.sim import bench_sim
from gnfactor_ros.bench.timing import (BenchSettings, measure, measure_interleaved, Row,
                                       Timing)
from gnfactor_ros.core.camera import CameraIntrinsics
from gnfactor_ros.core.grid_check import check_grid
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.core.voxelizer_reference import DenseScatterVoxelizer, reference_voxelize
from gnfactor_ros.data import clouds
from gnfactor_ros.data.clouds import grid_to_cloud, sparse_to_cloud
from gnfactor_ros.model.attention import Attention
from gnfactor_ros.model.batch import BatchKey, random_batch
from gnfactor_ros.model.config import GNFactorConfig, load_config
from gnfactor_ros.model.lamb import build_optimizer
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.suite.keyframe_pipeline import CloudToGrid, FrameToCloud

LOG = logging.getLogger(__name__)
CAMERA_HZ = 30.0


def _interleaved_row(case: str, current, reference, reference_name: str, note: str,
                     repeats: int) -> Row:
    """A voxelizer row: current() against reference(), run alternately (same load)."""
    now, before = measure_interleaved(current, reference, repeats=repeats)
    return Row('voxelizer', case, now, f'{reference_name}, interleaved', before, note)


def bench_voxelizer(settings: BenchSettings) -> list[Row]:
    """Per config (paper 100^3, cpu 40^3): the keyframe pipeline's cloud -> grid stage vs the
    plain reference at each cloud size, and at the largest the CPU's numpy path vs the torch
    path (the previous implementation), interleaved in one loop."""
    frame_to_cloud = FrameToCloud()
    sizes = ((64, 48),) if settings.quick else ((128, 128), (640, 480))
    rows = []
    for name in settings.configs:
        scene = load_config(name).scene
        cloud_to_grid = CloudToGrid(scene, device=settings.device)
        for width, height in sizes:
            frame = render_tabletop(width, height, scene=scene)
            intrinsics = CameraIntrinsics.from_matrix(frame.intrinsics, width=width,
                                                      height=height)
            cloud = frame_to_cloud.deproject(frame.rgb, frame.depth, intrinsics,
                                             frame.camera_to_base)
            points = torch.as_tensor(cloud.points, device=settings.device)           # (M, 3)
            colors = torch.as_tensor(cloud.colors, device=settings.device)           # (M, 3)
            case = f'{width}x{height} ({len(points)} pts, N={scene.voxel_size})'
            fast = measure(lambda: cloud_to_grid.voxelize(points, colors),
                           repeats=settings.repeats)
            slow = measure(lambda: reference_voxelize(cloud.points, cloud.colors, scene),
                           repeats=settings.slow_repeats, warmup=0)
            rate = 1.0 / fast.median_s
            verdict = 'keeps up' if rate >= CAMERA_HZ else 'TOO SLOW'
            rows.append(Row('voxelizer', case, fast, 'plain reference', slow,
                            f'{rate:.0f} Hz: {verdict} with a {CAMERA_HZ:.0f} Hz camera'))
        repeats, threads = 4 * settings.repeats, torch.get_num_threads()
        if cloud_to_grid.voxelizer.backend == 'numpy':
            torch_path = Voxelizer(scene, device=settings.device, backend='torch')
            rows.append(_interleaved_row(
                f'{case}, numpy path', lambda: cloud_to_grid.voxelize(points, colors),
                lambda: torch_path.voxelize(points, colors), 'torch path (previous)',
                f'bit-identical grids; torch {threads} threads', repeats))
        # The peer: PerAct's VoxelGrid algorithm (a dense scatter over the whole padded grid),
        # the same grid (test_voxelizer); issue 15's goal is >= 3x it.
        peer = DenseScatterVoxelizer(scene, device=settings.device)
        rows.append(_interleaved_row(
            f'{case}, vs PerAct', lambda: cloud_to_grid.voxelize(points, colors),
            lambda: peer.voxelize(points, colors), "PerAct's algorithm (dense scatter)",
            f'same grid; torch {threads} threads', repeats))
        # The voxelizer node's whole step: cloud -> grid message, from the occupied voxels
        # (voxelize_sparse) vs through the dense grid (the previous node), interleaved.
        rows.append(_interleaved_row(
            f'{case}, node: cloud -> grid message',
            lambda: sparse_to_cloud(cloud_to_grid.voxelize_sparse(points, colors), scene, 1),
            lambda: grid_to_cloud(cloud_to_grid.voxelize(points, colors).grid, scene, 1),
            'via the dense grid (previous)',
            'identical message bytes; only occupied voxels are built', repeats))
        # The policy runner's input: grid message -> dense grid -> check_grid, whose short
        # proof (two passes) against the detailed checks alone (the previous check_grid).
        message = sparse_to_cloud(cloud_to_grid.voxelize_sparse(points, colors), scene, 1)
        rows.append(_interleaved_row(
            f'{case}, policy: grid message -> checked grid',
            lambda: check_grid(clouds.cloud_to_grid(message, scene), scene),
            lambda: check_grid(clouds.cloud_to_grid(message, scene), scene, short_proof=False),
            'detailed checks only (previous)', 'same verdicts (test_grid_check)', repeats))
    return rows


def bench_attention(settings: BenchSettings) -> list[Row]:
    config = load_config('cpu' if settings.quick else 'paper')
    p = config.perceiver
    device = torch.device(settings.device)
    latents = torch.randn(1, p.num_latents, p.latent_dim, device=device)
    tokens = torch.randn(1, config.num_tokens, p.token_dim, device=device)
    cases = {
        f'latent self-attention ({p.num_latents}x{p.latent_dim}, {p.self_heads} heads)':
            (dict(query_dim=p.latent_dim, heads=p.self_heads, dim_head=p.self_dim_head),
             latents, None),
        f'cross-attention latents <- {config.num_tokens} tokens':
            (dict(query_dim=p.latent_dim, context_dim=p.token_dim, heads=p.cross_heads,
                  dim_head=p.cross_dim_head), latents, tokens),
    }
    rows = []
    for name, (kwargs, query, context) in cases.items():
        timings = {}
        for impl in ('fused', 'einsum'):
            torch.manual_seed(0)
            module = Attention(**kwargs, dropout=0.0, impl=impl).to(device).eval()
            with torch.no_grad():
                timings[impl] = measure(lambda: module(query, context), repeats=settings.repeats)
        rows.append(Row('attention', name, timings['fused'], 'einsum attention',
                        timings['einsum'], 'forward, batch 1'))
    return rows


def _policy_and_batch(config: GNFactorConfig, settings: BenchSettings, batch_size: int):
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).to(settings.device)
    return policy, random_batch(config, batch_size, torch.device(settings.device))


def _matmul_reference(settings: BenchSettings,
                      dtype: torch.dtype = torch.float32) -> tuple[Timing, float]:
    """A square matmul in dtype: the machine's peak for that precision, in the same run."""
    size = 512 if settings.quick else 2048
    a = torch.randn(size, size, device=settings.device).to(dtype)
    b = torch.randn(size, size, device=settings.device).to(dtype)
    timing = measure(lambda: a @ b, repeats=settings.repeats)
    return timing, 2 * size ** 3 / timing.median_s / 1e9


def bench_policy(settings: BenchSettings) -> list[Row]:
    rows = []
    matmul, matmul_gflops = _matmul_reference(settings)
    _, bf16_matmul_gflops = _matmul_reference(settings, torch.bfloat16)
    for name in settings.configs:
        config = load_config(name)
        policy, batch = _policy_and_batch(config, settings, 1)
        policy.eval()
        inputs = (batch[BatchKey.GRID], batch[BatchKey.PROPRIO], batch[BatchKey.LANG_TOKENS],
                  batch[BatchKey.LANG_MASK])
        with torch.no_grad():
            forward = measure(lambda: policy.encode_and_act(*inputs), repeats=settings.repeats)
        # Under autograd (FlopCounterMode's module tracker needs it); forward-only anyway.
        flops = forward_flops(lambda: policy.encode_and_act(*inputs))     # attention included
        gflops = flops / forward.median_s / 1e9
        rows.append(Row('policy forward', f'{name} (batch 1, no grad)', forward,
                        f'matmul at {matmul_gflops:.0f} GFLOP/s', matmul,
                        f'{flops / 1e9:.1f} GFLOP at {gflops:.1f} GFLOP/s; '
                        'ratio = achieved / matmul GFLOP/s',
                        ratio_override=gflops / matmul_gflops))
        with torch.no_grad():
            bf16 = measure(lambda: policy.encode_and_act(*inputs, precision='bf16'),
                           repeats=settings.repeats)
        bf16_gflops = flops / bf16.median_s / 1e9
        # A CPU without bf16 units (no AMX, no AVX-512 BF16) runs bf16 matmuls far below fp32.
        hardware = ('' if bf16_matmul_gflops >= matmul_gflops or settings.device != 'cpu' else
                    f'; no bf16 hardware here ({torch.backends.cpu.get_cpu_capability()}: '
                    'the bf16 matmul is slower than fp32)')
        rows.append(Row('policy forward', f'{name} bf16 (batch 1, no grad)', bf16,
                        'the fp32 forward above', forward,
                        f"select_action's bf16 path (the encoder's conv0 in bf16): "
                        f'{bf16_gflops:.1f} GFLOP/s = {bf16_gflops / bf16_matmul_gflops:.0%} of '
                        f'the bf16 matmul ({bf16_matmul_gflops:.1f} GFLOP/s){hardware}; '
                        'ratio = speed-up; agreement: bench precision'))
        rows.append(_inference_readout_row(config, settings))
        rows += _batch_one_kernel_rows(config, settings)
    return rows


def _batch_one_kernel_rows(config: GNFactorConfig, settings: BenchSettings) -> list[Row]:
    """The batch-1 inference kernels the cpu forward was slow in, each against its previous
    form, interleaved: the voxel encoder's layout, the first conv (torch's heuristic picks its
    native kernel there), the
    read-out's exp on a real volume's spread (denormals), the read-out's moments GEMM, FiLM
    after a cat."""
    from gnfactor_ros.model.heads import LanguageFiLM, SPATIAL_SOFTMAX_TEMPERATURE
    from gnfactor_ros.model.unet3d import OneDnnConv3d, plain_forward, VoxelEncoder
    from gnfactor_ros.model.volume_pool import _streamed_readout
    n, device = config.scene.voxel_size, settings.device
    repeats = settings.slow_repeats if config.name == 'paper' else settings.repeats
    c_in = config.scene.grid_channels + config.encoder.language_query_channels
    c0 = config.encoder.channels[0]
    fast = OneDnnConv3d(c_in, c0, kernel_size=3, padding=1, bias=False).to(device)
    plain = torch.nn.Conv3d(c_in, c0, kernel_size=3, padding=1, bias=False).to(device)
    plain.load_state_dict(fast.state_dict())
    grid = torch.rand(1, c_in, n, n, n, device=device)
    c_v, c_pt = config.encoder.out_channels, config.perceiver.out_channels
    encoder = VoxelEncoder(config.encoder, in_channels=c_in).to(device).eval()
    sparse_grid = grid * (grid < 0.05)                   # a scene's few occupied voxels
    # A trained volume's spread: (u - max) / T reaches -1000 and below at T = 0.01.
    volume = torch.randn(1, c_v + c_pt, n, n, n, device=device) * 3.0
    target = torch.randint(0, n, (1, 3), device=device)
    film = LanguageFiLM(config.perceiver.lang_dim, c_v + c_pt,
                        whitened=config.heads.film_input == 'whitened').to(device)
    tokens = torch.randn(1, 4, config.perceiver.lang_dim, device=device)
    v, v_pt = volume[:, :c_v].contiguous(), volume[:, c_v:].contiguous()
    with torch.no_grad():
        cases = [
            (f'{config.name} voxel encoder (batch 1, {c_in} -> {c_v}, {n}^3)',
             lambda: encoder(sparse_grid), lambda: plain_forward(encoder, sparse_grid),
             'NCDHW body (previous), interleaved', 'channels-last body: oneDNN convs and '
             'transposed convs read NDHWC, a GEMM conv_out writes v NCDHW'),
            (f'{config.name} first conv (batch 1, {c_in} -> {c0}, {n}^3)',
             lambda: fast(grid), lambda: plain(grid), 'nn.Conv3d (previous), interleaved',
             "oneDNN called directly; torch's heuristic picks its native kernel at batch 1"),
            (f'{config.name} heads read-out on a spread volume (batch 1, {c_v + c_pt} x {n}^3)',
             lambda: _streamed_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE),
             lambda: _streamed_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE,
                                       exp_floor=float('-inf')),
             'no exp floor (previous), interleaved', 'exp arguments clamped at -80: no '
             'denormal results'),
            (f'{config.name} heads read-out moments (batch 1, {c_v + c_pt} x {n}^3)',
             lambda: _streamed_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE),
             lambda: _streamed_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE,
                                       coords_first=False),
             'chunk @ [c, 1] (previous), interleaved', 'the moments as [c, 1]^T @ chunk^T: '
             'the same products into a (4, C) output, a layout BLAS runs faster'),
            (f'{config.name} language FiLM (batch 1, {c_v} + {c_pt} x {n}^3)',
             lambda: film((v, v_pt), tokens, None),
             lambda: film(torch.cat([v, v_pt], dim=1), tokens, None),
             'cat, then FiLM (previous), interleaved', 'the parts written into one output'),
        ]
        rows = []
        for case, current, previous, reference_name, note in cases:
            now, before = measure_interleaved(current, previous, repeats=repeats)
            rows.append(Row('policy forward', case, now, reference_name, before, note))
    return rows


def _inference_readout_row(config: GNFactorConfig, settings: BenchSettings) -> Row:
    """The heads' read-out at inference (batch 1, no grad): streamed in cache-sized chunks vs
    the stored-probabilities path (the previous inference path, still the training one)."""
    from gnfactor_ros.model.heads import SPATIAL_SOFTMAX_TEMPERATURE
    from gnfactor_ros.model.volume_pool import _VolumeReadout, volume_readout
    n = config.scene.voxel_size
    channels = config.encoder.out_channels + config.perceiver.out_channels
    volume = torch.randn(1, channels, n, n, n, device=settings.device) * 0.05
    target = torch.randint(0, n, (1, 3), device=settings.device)
    with torch.no_grad():
        streamed, stored = measure_interleaved(
            lambda: volume_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE),
            lambda: _VolumeReadout.apply(volume, target, SPATIAL_SOFTMAX_TEMPERATURE),
            repeats=settings.slow_repeats if config.name == 'paper' else settings.repeats)
    return Row('policy forward', f'{config.name} heads read-out (batch 1, {channels} x {n}^3, '
               'no grad)', streamed, 'stored probabilities (previous), interleaved', stored,
               'same values to float32 summation order (test_volume_pool)')


def bench_training_step(settings: BenchSettings) -> list[Row]:
    rows = []
    for name in settings.configs:
        config = load_config(name)
        timings = {}
        for with_field in (True, False):
            variant = dataclasses.replace(config, use_neural_field=with_field)
            policy, batch = _policy_and_batch(variant, settings, config.optim.batch_size)
            policy.train()
            optimizer = build_optimizer(policy.parameters(), config.optim)

            def step() -> None:
                optimizer.zero_grad(set_to_none=True)
                loss, _ = policy(batch)
                loss.backward()
                optimizer.step()
            repeats = settings.slow_repeats if name == 'paper' else settings.repeats
            timings[with_field] = measure(step, repeats=repeats)
        rows.append(Row('training step', f'{name} GNFactor (batch {config.optim.batch_size})',
                        timings[True], 'PerAct baseline (no field)', timings[False],
                        'speed-up < 1 = cost of the neural field'))
        if name == 'cpu':
            rows += [_translation_head_row(config, settings), _readout_row(config, settings)]
    return rows


def _readout_row(config: GNFactorConfig, settings: BenchSettings) -> Row:
    """The heads' read-out (max, spatial softmax, target voxel) forward + backward: the fused
    autograd function vs the three autograd ops it replaced (same values and gradients)."""
    from gnfactor_ros.model.heads import SPATIAL_SOFTMAX_TEMPERATURE, spatial_softmax_3d
    from gnfactor_ros.model.volume_pool import volume_readout
    n, batch = config.scene.voxel_size, config.optim.batch_size
    channels = config.encoder.out_channels + config.perceiver.out_channels
    volume = torch.randn(batch, channels, n, n, n, requires_grad=True)
    target = torch.randint(0, n, (batch, 3))
    x, y, z = target.unbind(dim=1)

    def fused() -> None:
        volume_readout(volume, target, SPATIAL_SOFTMAX_TEMPERATURE).sum().backward()

    def three_ops() -> None:
        torch.cat([volume.amax(dim=(2, 3, 4)), spatial_softmax_3d(volume),
                   volume[torch.arange(batch), :, x, y, z]], dim=1).sum().backward()
    return Row('training step', f'{config.name} heads read-out forward + backward (batch '
               f'{batch}, {channels} x {n}^3)', measure(fused, repeats=settings.repeats),
               'max + spatial softmax + gather as autograd ops (previous)',
               measure(three_ops, repeats=settings.repeats),
               'one in-place gradient volume instead of four')


def _slice_autograd_tap_sum(taps: torch.Tensor) -> torch.Tensor:
    """The previous Q_trans tap sum: autograd through 27 slices of one padded tensor."""
    b, _, nx, ny, nz = taps.shape
    padded = torch.nn.functional.pad(taps, (1, 1, 1, 1, 1, 1))
    out = taps.new_zeros(b, nx, ny, nz)
    for k in range(27):
        dx, dy, dz = k // 9, (k // 3) % 3, k % 3
        out = out + padded[:, k, dx:dx + nx, dy:dy + ny, dz:dz + nz]
    return out


def _translation_head_row(config: GNFactorConfig, settings: BenchSettings) -> Row:
    """Q_trans forward + backward at the training batch: the head's tap sum vs the previous."""
    from gnfactor_ros.model.heads import OneChannelConv3d
    n, batch = config.scene.voxel_size, config.optim.batch_size
    channels = config.encoder.out_channels + config.perceiver.out_channels
    head = OneChannelConv3d(channels)
    volume = torch.randn(batch, channels, n, n, n, requires_grad=True)

    def current() -> None:
        head(volume).sum().backward()

    def previous() -> None:
        taps = torch.matmul(head.weight.reshape(channels, 27).t(), volume.reshape(
            batch, channels, -1)).reshape(batch, 27, n, n, n)
        (_slice_autograd_tap_sum(taps) + head.bias).sum().backward()
    return Row('training step', f'{config.name} Q_trans forward + backward (batch {batch}, '
               f'{channels} x {n}^3)', measure(current, repeats=settings.repeats),
               'autograd through 27 slices (previous)', measure(previous,
                                                                repeats=settings.repeats),
               'custom backward gathers the 27 windows of one padded gradient')


def bench_suite_latency(settings: BenchSettings) -> list[Row]:
    """The node suite through DDS vs in process (gnfactor_ros/bench/suite_dds.py)."""
    from gnfactor_ros.bench.suite_dds import bench_node_suite
    rows = []
    for index, name in enumerate(settings.configs):
        frames = settings.repeats * 4 if name == 'cpu' else settings.slow_repeats + 1
        rows += bench_node_suite((name,), frames=frames, quick=settings.quick,
                                 include_executor=index == len(settings.configs) - 1)
    return rows


CASES = {'voxelizer': bench_voxelizer, 'attention': bench_attention, 'policy': bench_policy,
         'train': bench_training_step, 'motion': bench_motion, 'sim': bench_sim,
         'suite': bench_suite_latency}


def run_suite(settings: BenchSettings, only: tuple[str, ...] = ()) -> list[Row]:
    rows: list[Row] = []
    for name, case in CASES.items():
        if only and name not in only:
            continue
        LOG.info('benchmark %s ...', name)
        rows.extend(case(settings))
    return rows
