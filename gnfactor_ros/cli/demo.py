"""`gnfactor demo`: the main job on the embedded default, the simulated cell and a shipped bag.

1. Replay: a shipped demo bag is read back and PerAct's keyframe discovery runs on its joint
   states and gripper (what training will do).
2. Expert: the task's scripted keyframes run in the simulated cell through the motion core.
3. Policy: closed loop in the same episode: front RGB-D -> deprojection with the calibration ->
   voxel grid -> GNFactor (MiniLM instruction tokens) -> keyframe -> linear planner -> the arm,
   for a few steps; every stage timed. The three stages are the keyframe pipeline's
   (suite.keyframe_pipeline), the ones the perception and policy nodes wrap. The cpu config
   runs the shipped checkpoint (models/cpu/gnfactor.pt); --untrained or the paper config run
   seeded random weights, and the output says so.
Writes out/demo/demo.png: the front camera, the voxel grid from above and the best voxels.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gnfactor_ros.core.keyframes import discover_keyframes
from gnfactor_ros.model.checkpoint import load_checkpoint
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy, PRECISIONS
from gnfactor_ros.paths import share_dir
from gnfactor_ros.suite.keyframe_pipeline import (InstructionEncoder, KeyframePipeline,
                                                  language_encoder)

HELP = ('run the main job: replay a shipped bag, the expert and the policy closed loop in the '
        'simulated cell')
LOG = logging.getLogger(__name__)
SHIPPED_CHECKPOINT = 'package://gnfactor_ros/models/cpu/gnfactor.pt'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--task', default='push_button',
                        help='simulated task (see gnfactor sim tasks)')
    parser.add_argument('--variation', type=int, default=0, help='task variation index')
    parser.add_argument('--seed', type=int, default=0, help='episode and weight seed')
    parser.add_argument('--steps', type=int, default=3, help='policy keyframe steps to run')
    parser.add_argument('--config', default='cpu', help="model config: 'cpu', 'paper' or a path")
    parser.add_argument('--checkpoint',
                        help=f'trained checkpoint (default with --config cpu: the shipped '
                             f'{SHIPPED_CHECKPOINT})')
    parser.add_argument('--untrained', action='store_true',
                        help='seeded random weights instead of a checkpoint')
    parser.add_argument('--language', choices=('minilm', 'clip', 'hashed'), default='minilm',
                        help='instruction encoder: minilm (offline, ships its weights; 384-d, '
                             'the cpu config), clip (512-d, the paper config; needs its '
                             'weights), hashed (seeded per-word vectors, no semantics: runs the '
                             'paper config offline)')
    parser.add_argument('--language-model', default='',
                        help='hub id or local folder of the language model (clip)')
    parser.add_argument('--bag', type=Path,
                        help='demo bag to replay (default: the shipped bag of --task)')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')
    parser.add_argument('--precision', choices=PRECISIONS, default='fp32',
                        help="network precision (bf16: the encoder's first conv; AMX on CPU)")
    parser.add_argument('--out', type=Path, default=Path('out/demo'),
                        help='folder for demo.png')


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


@dataclass(frozen=True)
class HashedEmbedding:
    tokens: torch.Tensor                  # (L, D)
    mask: torch.Tensor                    # (L,) bool


class HashedEncoder:
    """hashed_language_tokens as an encoder the pipeline's grid -> keyframe stage takes."""

    model_name = 'hashed'

    def __init__(self, max_tokens: int, dim: int) -> None:
        self.max_tokens, self.dim = max_tokens, dim

    def encode(self, text: str) -> HashedEmbedding:
        return HashedEmbedding(*hashed_language_tokens(text, self.max_tokens, self.dim))


def instruction_encoder(args: argparse.Namespace, num_tokens: int,
                        dim: int) -> InstructionEncoder:
    """The chosen encoder of (num_tokens, dim) instruction tokens (ValueError: another width)."""
    if args.language == 'hashed':
        return HashedEncoder(num_tokens, dim)
    encoder = language_encoder(dim, num_tokens, backend=args.language, model=args.language_model)
    if encoder.dim != dim:
        raise ValueError(f'language encoder {args.language!r} gives {encoder.dim}-d tokens but '
                         f'the model config expects perceiver.lang_dim={dim}: use --language '
                         f"{'minilm' if dim == 384 else 'clip'} (or hashed)")
    return encoder


def replay_shipped_bag(args: argparse.Namespace) -> str:
    """Keyframe discovery on a demo bag's joint states and gripper: one summary line."""
    from gnfactor_ros.data.bag_reader import load_episode
    bag = args.bag
    if bag is None:
        candidates = sorted(share_dir('bags').glob(f'{args.task}_v*'))
        if not candidates:
            return f'replay: no shipped bag for task {args.task!r} in {share_dir("bags")}'
        bag = candidates[0]
    episode = load_episode(bag)
    keyframes = discover_keyframes(episode.joint_velocities, episode.gripper_open)
    return (f'replay {bag.name}: {len(episode.stamps_ns)} frames of "{episode.instruction}", '
            f'PerAct keyframe discovery finds {len(keyframes)} keyframes at frames {keyframes}')


def _policy(args: argparse.Namespace, device: torch.device):
    checkpoint = args.checkpoint
    if checkpoint is None and args.config == 'cpu' and not args.untrained:
        checkpoint = SHIPPED_CHECKPOINT
    if checkpoint is not None and not args.untrained:
        policy, info = load_checkpoint(checkpoint, device=device)
        return policy, f'checkpoint {checkpoint} (step {info.step})'
    torch.manual_seed(args.seed)
    config = load_config(args.config)
    return (GNFactorPolicy(config).to(device).eval(),
            f'config {config.name!r}, UNTRAINED seeded weights (no checkpoint): the '
            'keyframes show the pipeline, not a skill')


def _save_figure(path: Path, rgb: np.ndarray, grid: torch.Tensor, prediction, scene) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    occupancy = grid[-1].cpu().numpy() > 0                              # (N, N, N)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    axes[0].imshow(rgb)
    axes[0].set_title('front camera (the policy input, with depth)')
    # Height map: the top occupied voxel of every (x, y) column, in metres; NaN = empty column.
    z_index = occupancy.shape[2] - 1 - np.argmax(occupancy[:, :, ::-1], axis=2)   # (X, Y)
    z_top = scene.bounds_min[2] + (z_index + 0.5) * scene.resolution[2]
    height = np.where(occupancy.any(axis=2), z_top, np.nan).T                      # (Y, X)
    extent = (scene.bounds_min[0], scene.bounds_max[0], scene.bounds_min[1], scene.bounds_max[1])
    image = axes[1].imshow(height, origin='lower', extent=extent, cmap='viridis')
    fig.colorbar(image, ax=axes[1], label='top of occupied voxels z (m)')
    centres = prediction.top_voxel_centres
    axes[1].scatter(centres[:, 0], centres[:, 1], c='orange', s=25, label='best voxels')
    axes[1].scatter(*prediction.position[:2], marker='*', s=200, c='red', label='keyframe')
    axes[1].set_title('voxel grid from above (x, y in m, base frame)')
    axes[1].legend(loc='lower right', fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from gnfactor_ros.sim.cell import SimCell
    if args.steps < 1:
        raise ValueError(f'--steps {args.steps}: expected >= 1')
    device = torch.device(args.device)
    print(replay_shipped_bag(args))

    cell = SimCell(render='front')
    try:
        cell.reset(args.task, args.variation, args.seed)
        expert = cell.expert_keyframes()
        for i, keyframe in enumerate(expert):
            cell.execute(keyframe, final=i == len(expert) - 1)
        print(f'expert in the simulated cell: {len(expert)} keyframes, '
              f'success {cell.success()}')

        policy, described = _policy(args, device)
        policy.precision = args.precision
        config = policy.config
        pipeline = KeyframePipeline(policy, device=device, encoder=instruction_encoder(
            args, config.perceiver.lang_tokens, config.perceiver.lang_dim))
        obs = cell.reset(args.task, args.variation, args.seed)
        _, mask = pipeline.grid_to_keyframe.tokens(obs.instruction)          # (L,)
        print(f'policy: {described}; instruction "{obs.instruction}" ({args.language}, '
              f'{int(mask.sum())} tokens)')
        pipeline.reset()
        timings: dict[str, list[float]] = {}

        def timed(stage: str, fn):
            start = time.perf_counter()
            value = fn()
            timings.setdefault(stage, []).append(time.perf_counter() - start)
            return value

        front = cell.rig.policy.name
        for step in range(args.steps):
            image = obs.images[front]
            camera = obs.calibration.cameras[front]
            # The pipeline's stages one by one (KeyframePipeline.run, timed per stage).
            cloud = timed('deproject', lambda: pipeline.frame_to_cloud.deproject(
                image.rgb, image.depth, camera.intrinsics, camera.camera_to_base))
            voxels = timed('voxelize', lambda: pipeline.cloud_to_grid.voxelize(
                cloud.points, cloud.colors))                    # grid (10, N, N, N)
            prediction = timed('policy', lambda: pipeline.grid_to_keyframe.predict(
                voxels.grid, instruction=obs.instruction, gripper_open=obs.gripper_open,
                finger_positions=tuple(float(f) for f in obs.finger_positions), step=step))
            if step == 0:
                _save_figure(args.out / 'demo.png', image.rgb, voxels.grid, prediction,
                             config.scene)
            result = timed('plan + execute', lambda: cell.execute(prediction))
            outcome = 'executed' if result.executed else f'refused ({result.refusal})'
            print(f'  step {step}: {cloud.points.shape[0]} points ({cloud.num_invalid} invalid '
                  f'dropped), {voxels.num_occupied} voxels -> keyframe at '
                  f'{np.round(prediction.position, 3).tolist()} m, gripper '
                  f'{"open" if prediction.gripper_open else "closed"} -> {outcome}: '
                  f'{result.message}')
            obs = result.observation
        print(f'policy episode success: {cell.success()}')
    finally:
        cell.close()
    print('timing (median per step):')
    for stage, seconds in timings.items():
        print(f'  {stage:<16} {np.median(seconds) * 1e3:9.1f} ms')
    print(f'wrote {args.out / "demo.png"}')
    return 0
