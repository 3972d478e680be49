"""One training sample before augmentation and voxelization (what the dataset cache stores).

A sample is a keyframe step of a demo: the observation at the step's first frame (the front
camera's cloud in the base frame, proprioception, instruction) and the action at the step's
keyframe (TCP pose, gripper, collision flag); for the neural field, the extra views recorded at
the same instant with their camera poses and the teacher's feature maps. Augmentation moves
points, target cameras and the keyframe pose together (training/augment.py); the dataset then
voxelizes and codes the action (core.voxelizer, core.action_coding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TargetViews:
    """V extra views of the same instant, for the neural field's reconstruction loss."""

    images: np.ndarray                  # (V, H, W, 3) uint8 rgb
    intrinsics: np.ndarray              # (V, 3, 3) float64 K (OpenCV pixel centres)
    camera_to_base: np.ndarray          # (V, 4, 4) float64 optical frame -> base
    features: np.ndarray | None         # (V, h, w, F) float16 teacher features, or None
    names: tuple[str, ...]              # camera names, e.g. ('left', 'orbit_03')


@dataclass(frozen=True)
class RawSample:
    points: np.ndarray                  # (M, 3) float32 metres, base frame (front camera)
    colors: np.ndarray                  # (M, 3) uint8
    gripper_open: bool                  # proprioception at the observation frame
    finger_positions: tuple[float, float]
    step: int                           # keyframe step index in its episode (0-based)
    episode_keyframes: int              # keyframes in the episode
    instruction: str
    keyframe_position: np.ndarray       # (3,) metres, base frame: the action's TCP position
    keyframe_quaternion: np.ndarray     # (4,) x, y, z, w
    keyframe_gripper_open: bool
    keyframe_ignore_collision: bool
    views: TargetViews | None           # None when the bag has no extra views at this frame
    bag: str                            # where it came from (bag folder name)
    frame: int                          # observation frame index in the bag's front frames
