"""Discretize keyframe actions into the policy's classes and back (REFERENCE section 3).

- Translation: index floor((p - min) / res) per axis, clipped to [0, N-1]; decoded to the voxel
  centre min + res (idx + 0.5). Note this is the voxelizer's padded index minus one, so the
  target voxel is the one the point would occupy in the cropped grid.
- Rotation (PerAct): normalize the quaternion, fix the sign so w >= 0, convert to extrinsic
  'xyz' Euler degrees (x, z in [-180, 180], y in [-90, 90]), add 180, divide by the bin width
  (360 / rotation_bins, 5 deg for 72 bins) and round half to even (numpy's round, as PerAct's
  np.around); bin rotation_bins (an angle of +180 deg) wraps to 0, i.e. to -180 deg, the same
  angle. Decoded to the bin centre idx * width - 180 per axis.
- Gripper open and ignore-collision: 2 classes each (0 = closed / avoid collisions, 1 = open /
  contact allowed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.core import rotation
from gnfactor_ros.core.scene import ConfigError, SceneConfig


@dataclass(frozen=True)
class DiscreteAction:
    """One keyframe as class indices; in_bounds is False when encode had to clip the position."""

    translation_index: np.ndarray  # (3,) int64 in [0, N-1]
    rotation_index: np.ndarray  # (3,) int64 in [0, rotation_bins)
    gripper_open: int  # 0 or 1
    ignore_collision: int  # 0 or 1
    in_bounds: bool = True


@dataclass(frozen=True)
class ContinuousAction:
    """One keyframe in the base frame: tcp position, orientation, gripper and collision flags."""

    position: np.ndarray  # (3,) float64 metres
    quaternion_xyzw: np.ndarray  # (4,) float64, w >= 0
    gripper_open: bool
    ignore_collision: bool


@dataclass(frozen=True)
class DiscreteActionBatch:
    """B keyframes as class indices (see DiscreteAction)."""

    translation_index: np.ndarray  # (B, 3) int64
    rotation_index: np.ndarray  # (B, 3) int64
    gripper_open: np.ndarray  # (B,) int64 0/1
    ignore_collision: np.ndarray  # (B,) int64 0/1
    in_bounds: np.ndarray  # (B,) bool


@dataclass(frozen=True)
class ContinuousActionBatch:
    """B keyframes in the base frame (see ContinuousAction)."""

    position: np.ndarray  # (B, 3) float64
    quaternion_xyzw: np.ndarray  # (B, 4) float64, w >= 0
    gripper_open: np.ndarray  # (B,) bool
    ignore_collision: np.ndarray  # (B,) bool


def _as_flags(value: object, name: str, count: int) -> np.ndarray:
    """A (count,) int64 array of 0/1 from bools or 0/1 integers, or ValueError naming value."""
    arr = np.asarray(value)
    if arr.shape != (count,):
        raise ValueError(f'{name} shape {arr.shape}: expected ({count},)')
    if arr.dtype != np.bool_:
        if not np.issubdtype(arr.dtype, np.integer) or not np.isin(arr, (0, 1)).all():
            raise ValueError(f'{name}={arr.tolist()}: expected bools or 0/1')
    return arr.astype(np.int64)


class ActionCoder:
    """Encode continuous keyframes to (translation, rotation, gripper, collision) classes."""

    def __init__(self, scene: SceneConfig, *, rotation_bins: int = 72) -> None:
        """Bind the coder to a scene's bounds and a number of rotation bins per Euler axis."""
        if isinstance(rotation_bins, bool) or not isinstance(rotation_bins, (int, np.integer)) \
                or rotation_bins < 2:
            raise ConfigError(f'rotation_bins={rotation_bins!r}: expected an int >= 2')
        self.scene = scene
        self.rotation_bins = int(rotation_bins)
        self.rotation_resolution = 360.0 / self.rotation_bins  # degrees per bin
        self._min = np.asarray(scene.bounds_min, dtype=np.float64)
        self._max = np.asarray(scene.bounds_max, dtype=np.float64)
        self._res = np.asarray(scene.resolution, dtype=np.float64)

    def encode(self, position: np.ndarray, quaternion_xyzw: np.ndarray, gripper_open: bool,
               ignore_collision: bool) -> DiscreteAction:
        """Classes of one keyframe: position (3,) metres, quaternion (4,) in (x, y, z, w).

        A position outside the scene bounds is clipped to the nearest edge voxel and the result
        says in_bounds=False (a position on the max face is in bounds and maps to N-1).
        """
        pos = np.asarray(position, dtype=np.float64)
        quat = np.asarray(quaternion_xyzw, dtype=np.float64)
        if pos.shape != (3,):
            raise ValueError(f'position shape {pos.shape}: expected (3,)')
        if quat.shape != (4,):
            raise ValueError(f'quaternion_xyzw shape {quat.shape}: expected (4,)')
        batch = self.encode_batch(pos[None], quat[None], np.array([gripper_open]),
                                  np.array([ignore_collision]))
        return DiscreteAction(translation_index=batch.translation_index[0],
                              rotation_index=batch.rotation_index[0],
                              gripper_open=int(batch.gripper_open[0]),
                              ignore_collision=int(batch.ignore_collision[0]),
                              in_bounds=bool(batch.in_bounds[0]))

    def encode_batch(self, positions: np.ndarray, quaternions_xyzw: np.ndarray,
                     gripper_open: np.ndarray, ignore_collision: np.ndarray
                     ) -> DiscreteActionBatch:
        """Classes of B keyframes: positions (B, 3), quaternions (B, 4), flags (B,) each."""
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f'positions shape {pos.shape}: expected (B, 3)')
        count = pos.shape[0]
        quat = np.asarray(quaternions_xyzw, dtype=np.float64)
        if quat.shape != (count, 4):
            raise ValueError(f'quaternions shape {quat.shape}: expected ({count}, 4)')
        bad = ~np.isfinite(pos).all(axis=1)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise ValueError(f'position {pos[first].tolist()} (index {first}) is not finite: '
                             'expected metres in the base frame')
        gripper = _as_flags(gripper_open, 'gripper_open', count)
        collision = _as_flags(ignore_collision, 'ignore_collision', count)

        in_bounds = ((pos >= self._min) & (pos <= self._max)).all(axis=1)  # (B,)
        trans = np.floor((pos - self._min) / self._res).astype(np.int64)  # (B, 3)
        trans = np.clip(trans, 0, self.scene.voxel_size - 1)

        # Matrix-based Euler extraction is sign-invariant; the w >= 0 fix keeps the documented
        # PerAct recipe explicit and the quaternion canonical for anything else reading it.
        unit = rotation.canonicalize_quaternion(quat)  # (B, 4)
        euler = rotation.quaternion_to_euler_xyz(unit, degrees=True) + 180.0  # (B, 3) in [0, 360]
        rot = np.round(euler / self.rotation_resolution).astype(np.int64)  # (B, 3)
        rot[rot == self.rotation_bins] = 0  # +180 deg is -180 deg
        return DiscreteActionBatch(translation_index=trans, rotation_index=rot,
                                   gripper_open=gripper, ignore_collision=collision,
                                   in_bounds=in_bounds)

    def decode(self, action: DiscreteAction) -> ContinuousAction:
        """The voxel-centre position, bin-centre rotation and flags of one discrete action."""
        batch = DiscreteActionBatch(
            translation_index=np.asarray(action.translation_index)[None],
            rotation_index=np.asarray(action.rotation_index)[None],
            gripper_open=np.asarray([action.gripper_open]),
            ignore_collision=np.asarray([action.ignore_collision]),
            in_bounds=np.asarray([action.in_bounds]))
        out = self.decode_batch(batch)
        return ContinuousAction(position=out.position[0], quaternion_xyzw=out.quaternion_xyzw[0],
                                gripper_open=bool(out.gripper_open[0]),
                                ignore_collision=bool(out.ignore_collision[0]))

    def decode_batch(self, batch: DiscreteActionBatch) -> ContinuousActionBatch:
        """Decode B discrete actions; indices out of range raise ValueError naming them."""
        trans = self._check_indices(batch.translation_index, 'translation_index',
                                    self.scene.voxel_size)
        rot = self._check_indices(batch.rotation_index, 'rotation_index', self.rotation_bins)
        if trans.shape != rot.shape:
            raise ValueError(f'translation_index shape {trans.shape} and rotation_index shape '
                             f'{rot.shape}: expected the same (B, 3)')
        count = trans.shape[0]
        gripper = _as_flags(batch.gripper_open, 'gripper_open', count)
        collision = _as_flags(batch.ignore_collision, 'ignore_collision', count)
        position = self._min + self._res * (trans + 0.5)  # (B, 3)
        euler = rot * self.rotation_resolution - 180.0  # (B, 3) degrees
        quat = rotation.euler_xyz_to_quaternion(euler, degrees=True)  # (B, 4), w >= 0
        return ContinuousActionBatch(position=position, quaternion_xyzw=quat,
                                     gripper_open=gripper.astype(bool),
                                     ignore_collision=collision.astype(bool))

    @staticmethod
    def _check_indices(value: np.ndarray, name: str, limit: int) -> np.ndarray:
        arr = np.asarray(value)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f'{name} shape {arr.shape}: expected (B, 3)')
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f'{name} dtype {arr.dtype}: expected integers')
        bad = ((arr < 0) | (arr >= limit)).any(axis=1)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise ValueError(f'{name}={arr[first].tolist()} (index {first}): expected each '
                             f'in [0, {limit})')
        return arr.astype(np.int64)
