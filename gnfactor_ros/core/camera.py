"""Pinhole camera model and depth deprojection to the robot base frame.

Optical frame convention (OpenCV, ROS camera_info): z forward, x right, y down; pixel (u, v) is
column u, row v, and integer pixel coordinates are pixel centres, so pixel (u, v) at depth z is
the point ((u - cx) z / fx, (v - cy) z / fy, z) in the camera's optical frame.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

# How far R @ R.T may be from I (and det R from 1) for camera_to_base to count as rigid. Loose
# enough for extrinsics stored with 6 decimals in a YAML calibration file.
RIGID_TOLERANCE = 1e-4


def _is_finite_number(value: object) -> bool:
    # bool is an int subclass but never a sensible size or focal length.
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, bool) and math.isfinite(value))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of one image stream, without distortion (rectified images)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ('width', 'height'):
            value = getattr(self, name)
            if not _is_finite_number(value) or int(value) != value or value <= 0:
                raise ValueError(f'CameraIntrinsics.{name}={value!r}: expected a positive int')
            object.__setattr__(self, name, int(value))
        for name in ('fx', 'fy', 'cx', 'cy'):
            value = getattr(self, name)
            if not _is_finite_number(value):
                raise ValueError(f'CameraIntrinsics.{name}={value!r}: expected a finite number')
            object.__setattr__(self, name, float(value))
        for name in ('fx', 'fy'):
            if getattr(self, name) <= 0:
                raise ValueError(f'CameraIntrinsics.{name}={getattr(self, name)}: expected > 0')

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics from a (3, 3) matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        k = np.asarray(K, dtype=np.float64)
        if k.shape != (3, 3):
            raise ValueError(f'intrinsic matrix shape {k.shape}: expected (3, 3)')
        if not np.isfinite(k).all():
            raise ValueError(f'intrinsic matrix {k.tolist()}: expected finite values')
        # Skew and a non-canonical last row are not modelled; refusing them beats silently
        # deprojecting with the wrong geometry.
        if k[0, 1] != 0.0 or k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
            raise ValueError(f'intrinsic matrix {k.tolist()}: expected '
                             '[[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)')
        return cls(width=width, height=height, fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2])

    @property
    def matrix(self) -> np.ndarray:
        """The (3, 3) float64 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx],
                         [0.0, self.fy, self.cy],
                         [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class DepthClip:
    """The depth readings a cloud keeps: within [min_depth_m, max_depth_m], metres.

    The one home of these numbers: deproject_depth's defaults, the keyframe pipeline's
    frame -> cloud stage (evaluation, demo, bench, training extraction) and camera_ingest's
    parameters (config/camera_ingest.yaml, checked equal by a test) all read them from here.
    Closer readings are the sensor's noise floor, farther ones are beyond any cell.
    """

    min_depth_m: float = 0.01
    max_depth_m: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_depth_m) and math.isfinite(self.max_depth_m)
                and 0 < self.min_depth_m < self.max_depth_m):
            raise ValueError(f'min_depth_m={self.min_depth_m}, max_depth_m={self.max_depth_m}:'
                             ' expected 0 < min < max')


DEPTH_CLIP = DepthClip()


@dataclass(frozen=True)
class Deprojection:
    """Points of the valid depth pixels in the base frame, in row-major pixel order.

    The invalid-pixel counts are disjoint: num_invalid = num_zero + num_nonfinite +
    num_out_of_range, and valid_mask.sum() = len(points).
    """

    points: np.ndarray  # (M, 3) float32, base frame, metres
    colors: np.ndarray | None  # (M, 3) uint8 or None when no image was given
    valid_mask: np.ndarray  # (H, W) bool
    num_invalid: int
    num_zero: int  # depth exactly 0: the sensor's "no return"
    num_nonfinite: int  # NaN or +-inf
    num_out_of_range: int  # finite, non-zero, but < min_depth or > max_depth (negatives too)


def validate_rigid_transform(transform: np.ndarray, name: str = 'camera_to_base') -> np.ndarray:
    """The (4, 4) float64 transform, or ValueError if it is not a finite rigid motion."""
    t = np.asarray(transform, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f'{name} shape {t.shape}: expected (4, 4)')
    if not np.isfinite(t).all():
        raise ValueError(f'{name} contains NaN/inf: {t.tolist()}')
    if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f'{name} last row {t[3].tolist()}: expected [0, 0, 0, 1]')
    rot = t[:3, :3]
    err = float(np.abs(rot @ rot.T - np.eye(3)).max())
    det = float(np.linalg.det(rot))
    if err > RIGID_TOLERANCE or abs(det - 1.0) > RIGID_TOLERANCE:
        raise ValueError(f'{name} rotation block is not a rotation: max |R R^T - I| = {err:.3g}, '
                         f'det = {det:.6g}; expected orthonormal with det 1 '
                         f'(tolerance {RIGID_TOLERANCE})')
    return t


def depth_from_millimetres(depth_u16: np.ndarray) -> np.ndarray:
    """Metres (H, W) float32 from a RealSense 16UC1 depth image in millimetres (0 -> 0.0)."""
    depth = np.asarray(depth_u16)
    if depth.dtype != np.uint16:
        raise ValueError(f'depth dtype {depth.dtype}: expected uint16 millimetres (16UC1)')
    if depth.ndim != 2:
        raise ValueError(f'depth shape {depth.shape}: expected (H, W)')
    return depth.astype(np.float32) / np.float32(1000.0)


def deproject_depth(depth: np.ndarray, intrinsics: CameraIntrinsics,
                    camera_to_base: np.ndarray, *,
                    min_depth: float = DEPTH_CLIP.min_depth_m,
                    max_depth: float = DEPTH_CLIP.max_depth_m,
                    colors: np.ndarray | None = None) -> Deprojection:
    """Deproject a (H, W) float depth image in metres to base-frame points (M, 3).

    camera_to_base maps optical-frame points to the base frame: p_base = R p_cam + t. A pixel
    is kept when its depth is finite, non-zero and within [min_depth, max_depth]; the others
    are dropped and counted by reason. colors, when given, is the registered (H, W, 3) uint8
    RGB image and its valid pixels come back in the same order as the points.
    """
    d = np.asarray(depth)
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f'depth dtype {d.dtype}: expected float metres '
                         '(convert 16UC1 millimetres with depth_from_millimetres)')
    if d.ndim != 2:
        raise ValueError(f'depth shape {d.shape}: expected (H, W)')
    expected = (intrinsics.height, intrinsics.width)
    if d.shape != expected:
        raise ValueError(f'depth shape {d.shape} does not match the intrinsics (H, W) = '
                         f'{expected}')
    if not (math.isfinite(min_depth) and math.isfinite(max_depth) and 0 < min_depth < max_depth):
        raise ValueError(f'min_depth={min_depth}, max_depth={max_depth}: expected finite '
                         '0 < min_depth < max_depth')
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != (*d.shape, 3):
            raise ValueError(f'colors shape {colors.shape} does not match depth shape {d.shape}:'
                             f' expected {(*d.shape, 3)}')
        if colors.dtype != np.uint8:
            raise ValueError(f'colors dtype {colors.dtype}: expected uint8 RGB')
    transform = validate_rigid_transform(camera_to_base)

    finite = np.isfinite(d)
    zero = d == 0.0
    # Comparisons with NaN are False, so the in-range test only sees finite values.
    in_range = finite & (d >= min_depth) & (d <= max_depth)
    valid = in_range & ~zero
    num_zero = int(zero.sum())
    num_nonfinite = int((~finite).sum())
    num_out_of_range = int((finite & ~zero & ~in_range).sum())

    rows, cols = np.nonzero(valid)  # row-major order
    z = d[rows, cols].astype(np.float64)
    cam = np.stack([(cols - intrinsics.cx) * z / intrinsics.fx,
                    (rows - intrinsics.cy) * z / intrinsics.fy,
                    z], axis=-1)  # (M, 3)
    base = cam @ transform[:3, :3].T + transform[:3, 3]  # (M, 3)
    return Deprojection(
        points=base.astype(np.float32),
        colors=None if colors is None else colors[rows, cols].copy(),
        valid_mask=valid,
        num_invalid=num_zero + num_nonfinite + num_out_of_range,
        num_zero=num_zero,
        num_nonfinite=num_nonfinite,
        num_out_of_range=num_out_of_range,
    )
