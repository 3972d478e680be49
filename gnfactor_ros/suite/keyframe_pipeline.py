"""One path from an RGB-D frame to a keyframe: three stages, composed or run one by one.

    frame -> cloud     FrameToCloud: deproject an aligned RGB-D frame with its intrinsics and
                       camera_to_base, keep depth within the DepthClip ('empty_depth' if none)
    cloud -> grid      CloudToGrid: the Voxelizer over the model config's scene, on a device
    grid -> keyframe   GridToKeyframe: check_grid, instruction tokens (cached per instruction),
                       gripper proprioception and step, select_action -> PredictedKeyframe

Why one path: the nodes (camera_ingest -> voxelizer -> policy, which talk over topics), the
closed-loop and offline evaluation (training.evaluate.CheckpointPolicy), `gnfactor demo`, the
benchmarks and the training extraction each used to build their own deprojection, Voxelizer
and policy call, so evaluation never ran the code the policy node runs. Now the three nodes
wrap these stage objects and the others call them (KeyframePipeline.predict, or a stage):
the message path and the direct path give the same keyframe (test/test_keyframe_pipeline.py).

No rclpy here (nodes/ convert messages); training/ may import this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, TYPE_CHECKING

import numpy as np
import torch

from gnfactor_ros.core.camera import (CameraIntrinsics, DEPTH_CLIP, deproject_depth,
                                      Deprojection, DepthClip)
from gnfactor_ros.core.device import resolve_device
from gnfactor_ros.core.grid_check import check_grid
from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.core.voxelizer import SparseVoxels, Voxelizer, VoxelGrid
from gnfactor_ros.data.calibration import CameraCalibration
from gnfactor_ros.model.batch import PolicyObservation

if TYPE_CHECKING:
    from gnfactor_ros.model.policy import GNFactorPolicy, PredictedKeyframe

__all__ = ['CloudToGrid', 'DepthClip', 'FrameToCloud', 'GridToKeyframe', 'KeyframePipeline',
           'KeyframeQuery', 'KeyframeStep', 'language_encoder']
_ENCODERS: dict[tuple[str, int, str, str], object] = {}  # (backend, tokens, model, device)


@dataclass(frozen=True)
class KeyframeQuery:
    """One keyframe step's input, from the cell, a bag or a test (one camera, metres)."""

    rgb: np.ndarray                       # (H, W, 3) uint8, registered to the depth
    depth_m: np.ndarray                   # (H, W) float metres, 0 = invalid
    camera: CameraCalibration             # intrinsics and camera_to_base of that camera
    instruction: str
    gripper_open: bool
    finger_positions: tuple[float, float]
    step: int
    bag: str = ''                         # offline only: the bag and its step index


@dataclass(frozen=True)
class KeyframeStep:
    """What each stage made of one query (the demo shows them; predict keeps the last)."""

    cloud: Deprojection                   # points (M, 3) float32 base frame, colors (M, 3)
    voxels: VoxelGrid                     # grid (10, N, N, N) on the pipeline's device
    prediction: PredictedKeyframe


class InstructionEmbedding(Protocol):
    """One encoded instruction (foundation.LanguageEmbedding is one)."""

    tokens: torch.Tensor                  # (T, D) float32 token features
    mask: torch.Tensor                    # (T,) bool, True at real tokens


class InstructionEncoder(Protocol):
    """What GridToKeyframe needs of a language encoder (foundation.LanguageEncoder is one)."""

    dim: int
    max_tokens: int
    model_name: str

    def encode(self, text: str) -> InstructionEmbedding: ...


def language_encoder(dim: int, max_tokens: int, *, backend: str = '', model: str = '',
                     device: str = 'auto') -> InstructionEncoder:
    """The instruction encoder whose width matches perceiver.lang_dim, one per process and
    (backend, max_tokens, model, device): loading one takes seconds, and it caches its
    embeddings per instruction. backend '' = the one lang_dim names (384 minilm, 512 clip)."""
    from gnfactor_ros.foundation import (build_language_encoder, language_backend_for_width,
                                         LanguageEncoderConfig)
    key = (backend or language_backend_for_width(dim), max_tokens, model, device)
    if key not in _ENCODERS:
        _ENCODERS[key] = build_language_encoder(LanguageEncoderConfig(
            backend=key[0], model=model, max_tokens=max_tokens, device=device))
    return _ENCODERS[key]


class FrameToCloud:
    """Stage 1: an aligned RGB-D frame -> a base-frame cloud, depth within the clip."""

    def __init__(self, clip: DepthClip = DEPTH_CLIP) -> None:
        self.clip = clip

    def deproject(self, rgb: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics,
                  camera_to_base: np.ndarray, *, where: str = 'frame',
                  allow_empty: bool = False) -> Deprojection:
        """rgb (H, W, 3) uint8, depth_m (H, W) float metres (0 / NaN = no return),
        camera_to_base (4, 4) -> points (M, 3) float32 and colors (M, 3) uint8.

        Rejected 'empty_depth' when no pixel is left (nothing to act on), unless allow_empty:
        the training extraction keeps such a frame as an empty sample, as it always has.
        """
        clip = self.clip
        cloud = deproject_depth(depth_m, intrinsics, camera_to_base, min_depth=clip.min_depth_m,
                                max_depth=clip.max_depth_m, colors=rgb)
        if len(cloud.points) == 0 and not allow_empty:
            raise Rejected('empty_depth', f'{where}: no depth pixel within '
                           f'[{clip.min_depth_m}, {clip.max_depth_m}] m')
        return cloud


class CloudToGrid:
    """Stage 2: a base-frame cloud -> the policy's (10, N, N, N) grid over the model's scene."""

    def __init__(self, scene: SceneConfig, *, device: str | torch.device = 'cpu') -> None:
        self.scene = scene
        self.voxelizer = Voxelizer(scene, device=device)

    def voxelize(self, points: np.ndarray | torch.Tensor,
                 colors: np.ndarray | torch.Tensor) -> VoxelGrid:
        """points (M, 3) metres, colors (M, 3) uint8 -> the grid and its point counts
        (num_out_of_bounds: points outside the scene, the voxelizer node reports them).
        Rejected 'bad_cloud' for a cloud the voxelizer cannot read (a foreign publisher)."""
        try:
            return self.voxelizer.voxelize(points, colors)
        except ValueError as error:
            raise Rejected('bad_cloud', str(error)) from None

    def voxelize_sparse(self, points: np.ndarray | torch.Tensor,
                        colors: np.ndarray | torch.Tensor) -> SparseVoxels:
        """voxelize() as the occupied voxels only (what the voxelizer node publishes)."""
        try:
            return self.voxelizer.voxelize_sparse(points, colors)
        except ValueError as error:
            raise Rejected('bad_cloud', str(error)) from None


class GridToKeyframe:
    """Stage 3: grid + instruction + gripper state + step -> the policy's keyframe."""

    def __init__(self, policy: GNFactorPolicy, encoder: InstructionEncoder, *,
                 top_k: int = 10) -> None:
        """policy: in eval mode on its device; encoder: tokens of the model's shape
        (ValueError otherwise); top_k: translation voxels kept in the prediction."""
        p = policy.config.perceiver
        if encoder.dim != p.lang_dim or encoder.max_tokens != p.lang_tokens:
            raise ValueError(f'language encoder {encoder.model_name!r} gives {encoder.max_tokens}'
                             f' x {encoder.dim} tokens: the model expects perceiver.lang_tokens'
                             f' x lang_dim = {p.lang_tokens} x {p.lang_dim}')
        self.policy = policy
        self.encoder = encoder
        self.scene = policy.config.scene
        self.top_k = top_k
        self._tokens: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def tokens(self, instruction: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(L, D) token features and (L,) bool mask of the instruction, encoded once."""
        if instruction not in self._tokens:
            embedding = self.encoder.encode(instruction)
            self._tokens[instruction] = (embedding.tokens, embedding.mask)
        return self._tokens[instruction]

    def reset(self) -> None:
        """A new episode: the policy's proprioception time restarts."""
        self.policy.reset()

    @staticmethod
    def checked(grid: torch.Tensor, scene: SceneConfig) -> torch.Tensor:
        """The (10, N, N, N) grid if the policy may act on it, else Rejected (core.grid_check):
        the network turns any tensor, NaN or empty, into a keyframe."""
        check_grid(grid, scene)
        return grid

    def predict(self, grid: torch.Tensor, *, instruction: str, gripper_open: bool,
                finger_positions: tuple[float, float], step: int) -> PredictedKeyframe:
        """grid (10, N, N, N) on any device -> the keyframe of this step (no rendering)."""
        grid = self.checked(grid, self.scene).to(self.policy.device)
        tokens, mask = self.tokens(instruction)                           # (L, D), (L,)
        return self.policy.select_action(PolicyObservation(
            grid=grid, lang_tokens=tokens, lang_mask=mask, gripper_open=bool(gripper_open),
            finger_positions=finger_positions, step=step), top_k=self.top_k)


class KeyframePipeline:
    """The three stages composed: KeyframeQuery -> PredictedKeyframe, as the nodes compute it."""

    def __init__(self, policy: GNFactorPolicy, *, encoder: InstructionEncoder | None = None,
                 device: str | torch.device | None = None, clip: DepthClip = DEPTH_CLIP,
                 top_k: int = 10) -> None:
        """encoder None = language_encoder() of the model's width; device None = the
        policy's (where the grid is built)."""
        device = policy.device if device is None else resolve_device(str(device))
        if encoder is None:
            p = policy.config.perceiver
            encoder = language_encoder(p.lang_dim, p.lang_tokens)
        self.frame_to_cloud = FrameToCloud(clip)
        self.cloud_to_grid = CloudToGrid(policy.config.scene, device=device)
        self.grid_to_keyframe = GridToKeyframe(policy, encoder, top_k=top_k)

    def reset(self) -> None:
        self.grid_to_keyframe.reset()

    def run(self, query: KeyframeQuery) -> KeyframeStep:
        """Every stage's output for one query (Rejected from any stage)."""
        camera = query.camera
        cloud = self.frame_to_cloud.deproject(query.rgb, query.depth_m, camera.intrinsics,
                                              camera.camera_to_base)
        voxels = self.cloud_to_grid.voxelize(cloud.points, cloud.colors)
        prediction = self.grid_to_keyframe.predict(
            voxels.grid, instruction=query.instruction, gripper_open=query.gripper_open,
            finger_positions=query.finger_positions, step=query.step)
        return KeyframeStep(cloud, voxels, prediction)

    def predict(self, query: KeyframeQuery) -> PredictedKeyframe:
        """The keyframe of one query: frame -> cloud -> grid -> keyframe."""
        return self.run(query).prediction
