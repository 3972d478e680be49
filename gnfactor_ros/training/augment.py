"""SE(3) augmentation of a training sample: the cloud, the target cameras and the keyframe move
together, as one rigid motion of the whole world relative to the robot base.

The official GNFactor/PerAct recipe (REFERENCE 4): a yaw about the base +z axis in [-45, 45] deg,
then a shift of up to +-0.125 m on EVERY axis, z included (aug_xyz = [0.125, 0.125, 0.125], as a
fraction of the 1 m scene box); a draw whose keyframe leaves the scene bounds is redrawn, at most
10 times, then the sample is used unperturbed. The official code moves the input camera's pose
with the cloud but not the neural field's target camera (`nerf_target_pose` is loaded from file
and never transformed): the field is then asked to render the moved scene from where the camera
was, which is a different picture than the target image. Here every target view's
camera_to_base moves with the cloud, so what each camera sees (its image, its teacher features,
its intrinsics) is still exactly what it sees: those stay untouched.

Two deliberate differences from the official code, same ranges: the rotation pivots about the
scene box's centre (the official code pivots about the keyframe position, so there the keyframe
only ever shifts; here it also turns about the centre, and the in-bounds redraw covers that), and
the yaw is continuous instead of 5 deg steps.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from gnfactor_ros.core import rotation
from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.model.config import AugmentConfig  # noqa: F401 - re-exported
from gnfactor_ros.training.sample import RawSample

LOG = logging.getLogger(__name__)


def scene_centre(scene: SceneConfig) -> np.ndarray:
    """(3,) centre of the scene box, the rotation pivot."""
    lo, hi = np.asarray(scene.bounds_min, np.float64), np.asarray(scene.bounds_max, np.float64)
    return (lo + hi) / 2


def random_transform(rng: np.random.Generator, config: AugmentConfig,
                     pivot: np.ndarray) -> np.ndarray:
    """(4, 4) float64 rigid motion: yaw about the +z axis through pivot, then a shift.

    Draw order (fixed, so a seed reproduces the motion): yaw, then the (x, y, z) shift.
    """
    centre = np.asarray(pivot, dtype=np.float64)
    if centre.shape != (3,) or not np.isfinite(centre).all():
        raise ValueError(f'pivot {np.asarray(pivot).tolist()}: expected 3 finite numbers')
    yaw = math.radians(rng.uniform(-config.yaw_deg, config.yaw_deg))
    shift = rng.uniform(-config.translation_m, config.translation_m, size=3)  # (3,)
    cos, sin = math.cos(yaw), math.sin(yaw)
    rot = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    transform = np.eye(4)
    transform[:3, :3] = rot
    # p' = R (p - c) + c + shift: the pivot moves only by the shift.
    transform[:3, 3] = centre - rot @ centre + shift
    return transform


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 3) points moved by transform, computed in float64 and returned in points' dtype."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points shape {pts.shape}: expected (M, 3)')
    t = np.asarray(transform, dtype=np.float64)
    moved = pts.astype(np.float64) @ t[:3, :3].T + t[:3, 3]  # (M, 3)
    return moved.astype(pts.dtype if np.issubdtype(pts.dtype, np.floating) else np.float64)


def transform_cameras(transform: np.ndarray, camera_to_base: np.ndarray) -> np.ndarray:
    """(V, 4, 4) camera poses moved with the world: T @ camera_to_base."""
    poses = np.asarray(camera_to_base, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f'camera_to_base shape {poses.shape}: expected (V, 4, 4)')
    return np.asarray(transform, dtype=np.float64)[None] @ poses  # (V, 4, 4)


def transform_pose(transform: np.ndarray, position: np.ndarray,
                   quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose moved by transform: position (3,) and quaternion (4,) x, y, z, w with w >= 0."""
    pos = np.asarray(position, dtype=np.float64)
    if pos.shape != (3,):
        raise ValueError(f'position shape {pos.shape}: expected (3,)')
    t = np.asarray(transform, dtype=np.float64)
    rot = t[:3, :3] @ rotation.quaternion_to_matrix(quaternion_xyzw)  # (3, 3)
    return t[:3, :3] @ pos + t[:3, 3], rotation.matrix_to_quaternion(rot)


def _in_bounds(position: np.ndarray, scene: SceneConfig) -> bool:
    # Inclusive on both faces, as ActionCoder.encode's in_bounds; inside the keyframe box too
    # when the scene has one (a label the policy may never predict teaches nothing).
    lo, hi = np.asarray(scene.bounds_min), np.asarray(scene.bounds_max)
    if scene.keyframe_min is not None:
        lo, hi = np.maximum(lo, scene.keyframe_min), np.minimum(hi, scene.keyframe_max)
    return bool(((position >= lo) & (position <= hi)).all())


def augment_sample(sample: RawSample, rng: np.random.Generator, config: AugmentConfig,
                   scene: SceneConfig) -> RawSample:
    """A copy of sample with the cloud, the target cameras and the keyframe pose moved rigidly.

    Redraws up to config.max_tries times until the moved keyframe position is inside the scene
    bounds (PerAct); if none is, returns sample itself, unperturbed. The input is never modified.
    """
    pivot = scene_centre(scene)
    for _ in range(config.max_tries):
        transform = random_transform(rng, config, pivot)
        position, quaternion = transform_pose(transform, sample.keyframe_position,
                                              sample.keyframe_quaternion)
        if _in_bounds(position, scene):
            break
    else:
        LOG.debug('augmentation: no draw kept the keyframe of %s frame %d in bounds after %d '
                  'tries; using the sample unperturbed', sample.bag, sample.frame,
                  config.max_tries)
        return sample
    views = sample.views
    if views is not None:
        views = dataclasses.replace(
            views, camera_to_base=transform_cameras(transform, views.camera_to_base))
    return dataclasses.replace(
        sample, points=transform_points(transform, sample.points), views=views,
        keyframe_position=position, keyframe_quaternion=quaternion)
