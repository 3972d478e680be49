"""Augmentation of a training sample: the cloud, the target cameras and the keyframe move
together, as one motion of the whole world relative to the robot base (rigid, or rigid after a
uniform scale).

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

The optional scale (AugmentConfig.scale, not in the official recipe) grows or shrinks the world
about a point on the table plane: the cloud, the keyframe position and each target camera's
position scale together, while orientations stay. A pinhole camera scaled with its scene sees the
same picture (every ray keeps its direction and only its depth scales), so images, teacher
features and intrinsics stay valid, as under the rigid motion; the arm does not scale, so the
keyframe's rotation and gripper stay too. What it teaches: the same task on larger or smaller
objects, whose grasp and place heights scale with them.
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
    """(4, 4) float64 motion: a scale about the table point under pivot (when config.scale >
    1), then a yaw about the +z axis through pivot, then a shift. Rigid without the scale.

    Draw order (fixed, so a seed reproduces the motion): yaw, the (x, y, z) shift, then the
    scale, drawn only when there is one (so scale 1 draws exactly the rigid recipe's numbers).
    """
    centre = np.asarray(pivot, dtype=np.float64)
    if centre.shape != (3,) or not np.isfinite(centre).all():
        raise ValueError(f'pivot {np.asarray(pivot).tolist()}: expected 3 finite numbers')
    yaw = math.radians(rng.uniform(-config.yaw_deg, config.yaw_deg))
    shift = rng.uniform(-config.translation_m, config.translation_m, size=3)  # (3,)
    scale = math.exp(rng.uniform(-math.log(config.scale), math.log(config.scale))) \
        if config.scale > 1 else 1.0
    cos, sin = math.cos(yaw), math.sin(yaw)
    rot = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    # q = s (p - t) + t about the table point t below the pivot, then p' = R (q - c) + c +
    # shift: the pivot moves only by the shift (and the scale's lift of it off the table).
    table = np.array([centre[0], centre[1], config.scale_pivot_z])
    transform = np.eye(4)
    transform[:3, :3] = scale * rot
    transform[:3, 3] = rot @ ((1 - scale) * table - centre) + centre + shift
    return transform


def transform_scale(transform: np.ndarray) -> float:
    """The uniform scale of a similarity transform (1 for a rigid one): det(linear part)^(1/3)."""
    linear = np.asarray(transform, dtype=np.float64)[:3, :3]
    scale = float(np.cbrt(np.linalg.det(linear)))
    if not scale > 0 or not np.allclose(linear @ linear.T, scale ** 2 * np.eye(3), atol=1e-9):
        raise ValueError(f'transform linear part {linear.round(6).tolist()}: expected a '
                         'rotation times a positive uniform scale')
    return scale


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 3) points moved by transform, computed in float64 and returned in points' dtype."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points shape {pts.shape}: expected (M, 3)')
    t = np.asarray(transform, dtype=np.float64)
    moved = pts.astype(np.float64) @ t[:3, :3].T + t[:3, 3]  # (M, 3)
    return moved.astype(pts.dtype if np.issubdtype(pts.dtype, np.floating) else np.float64)


def _rigid_part(transform: np.ndarray) -> np.ndarray:
    """(4, 4) the motion of a frame: the transform's rotation, with the transform's action on
    the frame's origin (a scaled world moves a camera's position, never turns or scales it)."""
    t = np.asarray(transform, dtype=np.float64)
    rigid = t.copy()
    rigid[:3, :3] = t[:3, :3] / transform_scale(t)
    return rigid


def transform_cameras(transform: np.ndarray, camera_to_base: np.ndarray) -> np.ndarray:
    """(V, 4, 4) camera poses moved with the world, still rigid: the position by T, the
    orientation by T's rotation (T @ camera_to_base when T is rigid)."""
    poses = np.asarray(camera_to_base, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f'camera_to_base shape {poses.shape}: expected (V, 4, 4)')
    t = np.asarray(transform, dtype=np.float64)
    moved = _rigid_part(t)[None] @ poses                                 # (V, 4, 4)
    moved[:, :3, 3] = poses[:, :3, 3] @ t[:3, :3].T + t[:3, 3]
    return moved


def transform_pose(transform: np.ndarray, position: np.ndarray,
                   quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose moved by transform (its position by T, its orientation by T's rotation):
    position (3,) and quaternion (4,) x, y, z, w with w >= 0."""
    pos = np.asarray(position, dtype=np.float64)
    if pos.shape != (3,):
        raise ValueError(f'position shape {pos.shape}: expected (3,)')
    t = np.asarray(transform, dtype=np.float64)
    rot = _rigid_part(t)[:3, :3] @ rotation.quaternion_to_matrix(quaternion_xyzw)  # (3, 3)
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
