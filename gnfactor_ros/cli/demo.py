"""`gnfactor demo`: the main job's end-to-end path on the embedded default, no hardware.

RGB-D frame -> deprojection into the base frame -> voxel grid -> GNFactor policy -> keyframe,
with the time of every stage and a PNG of what the policy saw and where it wants to go.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import time
from pathlib import Path

import numpy as np
import torch

from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.model.batch import PolicyObservation
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy

HELP = 'voxelize a generated RGB-D frame, run the policy, print the predicted keyframe'
LOG = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', default='cpu', help="model config: 'cpu', 'paper' or a path")
    parser.add_argument('--width', type=int, default=128, help='camera image width (pixels)')
    parser.add_argument('--height', type=int, default=128, help='camera image height (pixels)')
    parser.add_argument('--seed', type=int, default=0, help='scene and weight seed')
    parser.add_argument('--instruction', default='stack the red block on the green block')
    parser.add_argument('--language', choices=('minilm', 'clip', 'hashed'), default='minilm',
                        help="instruction encoder: minilm (offline, ships its weights; 384-d, the "
                             "cpu config), clip (512-d, the paper config; needs its weights), "
                             "hashed (seeded per-word vectors, no semantics: for running the "
                             "paper config offline)")
    parser.add_argument('--language-model', default='',
                        help='hub id or local folder of the language model (clip)')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--out', type=Path, default=Path('out/demo'),
                        help='folder for demo.png (what the policy saw and predicted)')


def hashed_language_tokens(instruction: str, num_tokens: int,
                           dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded per-word random vectors: lets the paper config (CLIP, 512-d) run offline.

    Deterministic per word, so the same instruction always gives the same tokens. It carries no
    semantics and is never the default. # (L, D), (L,)
    """
    words = instruction.lower().split()[:num_tokens]
    tokens = torch.zeros(num_tokens, dim)
    for i, word in enumerate(words):
        seed = int.from_bytes(hashlib.sha256(word.encode()).digest()[:8], 'little')
        tokens[i] = torch.randn(dim, generator=torch.Generator().manual_seed(seed))
    mask = torch.zeros(num_tokens, dtype=torch.bool)
    mask[:len(words)] = True
    return tokens, mask


def encode_instruction(args: argparse.Namespace, num_tokens: int,
                       dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The instruction's (L, D) tokens and (L,) mask from the chosen encoder."""
    if args.language == 'hashed':
        return hashed_language_tokens(args.instruction, num_tokens, dim)
    from gnfactor_ros.teachers import build_language_encoder, LanguageEncoderConfig
    encoder = build_language_encoder(LanguageEncoderConfig(
        backend=args.language, model=args.language_model, max_tokens=num_tokens))
    if encoder.dim != dim:
        raise ValueError(f'language encoder {args.language!r} gives {encoder.dim}-d tokens but '
                         f'the model config expects perceiver.lang_dim={dim}: use --language '
                         f"{'minilm' if dim == 384 else 'clip'} (or hashed)")
    embedding = encoder.encode(args.instruction)
    return embedding.tokens, embedding.mask


def _save_figure(path: Path, frame, grid: torch.Tensor, prediction, scene) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    occupancy = grid[-1].cpu().numpy() > 0                              # (N, N, N)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    axes[0].imshow(frame.rgb)
    axes[0].set_title('front camera RGB')
    axes[1].imshow(np.where(frame.depth > 0, frame.depth, np.nan), cmap='viridis')
    axes[1].set_title('depth (m), white = no return')
    # Height map: the top occupied voxel of every (x, y) column, in metres; NaN = empty column.
    z_index = occupancy.shape[2] - 1 - np.argmax(occupancy[:, :, ::-1], axis=2)   # (X, Y)
    z_top = scene.bounds_min[2] + (z_index + 0.5) * scene.resolution[2]
    height = np.where(occupancy.any(axis=2), z_top, np.nan).T                      # (Y, X)
    extent = (scene.bounds_min[0], scene.bounds_max[0], scene.bounds_min[1], scene.bounds_max[1])
    image = axes[2].imshow(height, origin='lower', extent=extent, cmap='viridis')
    fig.colorbar(image, ax=axes[2], label='top of occupied voxels z (m)')
    centres = prediction.top_voxel_centres
    axes[2].scatter(centres[:, 0], centres[:, 1], c='orange', s=25, label='best voxels')
    axes[2].scatter(*prediction.position[:2], marker='*', s=200, c='red', label='keyframe')
    axes[2].set_title('voxel grid seen from above (x, y in m)')
    axes[2].legend(loc='lower right', fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    device = torch.device(args.device)
    torch.manual_seed(args.seed)
    timings: dict[str, float] = {}

    start = time.perf_counter()
    frame = render_tabletop(args.width, args.height, seed=args.seed, scene=config.scene)
    timings['render RGB-D frame'] = time.perf_counter() - start

    intrinsics = CameraIntrinsics.from_matrix(frame.intrinsics, width=args.width,
                                              height=args.height)
    start = time.perf_counter()
    cloud = deproject_depth(frame.depth, intrinsics, frame.camera_to_base, colors=frame.rgb)
    timings['deproject'] = time.perf_counter() - start

    voxelizer = Voxelizer(config.scene, device=device)
    start = time.perf_counter()
    voxels = voxelizer.voxelize(cloud.points, cloud.colors)
    timings['voxelize'] = time.perf_counter() - start

    policy = GNFactorPolicy(config).to(device).eval()
    tokens, mask = encode_instruction(args, config.perceiver.lang_tokens,
                                      config.perceiver.lang_dim)
    obs = PolicyObservation(grid=voxels.grid, lang_tokens=tokens, lang_mask=mask,
                            gripper_open=True, finger_positions=(0.04, 0.04), step=0)
    policy.select_action(obs)                                            # warm-up
    start = time.perf_counter()
    prediction = policy.select_action(obs)
    timings['policy select_action'] = time.perf_counter() - start

    n = config.scene.voxel_size
    print(f'gnfactor demo: config {config.name!r} ({n}^3 voxels), device {device}, '
          'UNTRAINED weights (seeded): the keyframe shows the pipeline, not a skill')
    print(f'frame {args.width}x{args.height}: {cloud.points.shape[0]} points, '
          f'{cloud.num_invalid} invalid depth pixels dropped; {voxels.num_occupied} occupied '
          f'voxels, {voxels.num_out_of_bounds} points outside the scene bounds')
    print(f'instruction: {args.instruction!r} ({args.language} encoder, '
          f'{int(mask.sum())} tokens)')
    print('predicted keyframe:')
    print(f'  position (m)     {np.array2string(prediction.position, precision=3)}')
    print(f'  quaternion xyzw  {np.array2string(prediction.quaternion_xyzw, precision=3)}')
    print(f'  gripper open     {prediction.gripper_open}')
    print(f'  ignore collision {prediction.ignore_collision}')
    print(f'  voxel index      {prediction.discrete.translation_index.tolist()}')
    print('timing:')
    for stage, seconds in timings.items():
        print(f'  {stage:<22} {seconds * 1e3:9.1f} ms')
    figure = args.out / 'demo.png'
    _save_figure(figure, frame, voxels.grid, prediction, config.scene)
    print(f'wrote {figure}')
    return 0
