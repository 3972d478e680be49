"""Quaternion helpers in the ROS / geometry_msgs component order (x, y, z, w).

Everything is numpy float64 and batched over leading dimensions: a (..., 4) quaternion array maps
to (..., 3, 3) matrices or (..., 3) Euler angles. Euler angles are EXTRINSIC x-y-z (scipy's
lowercase 'xyz'): rotate about the fixed x axis by a, then fixed y by b, then fixed z by c, so
R = Rz(c) @ Ry(b) @ Rx(a). This is the convention PerAct's rotation bins use.
"""

from __future__ import annotations

import numpy as np

# Below this norm a quaternion carries no direction; normalizing it would amplify noise.
_MIN_NORM = 1e-12
# cos(pitch) below this is treated as gimbal lock (pitch = +-90 deg), where roll and yaw mix.
_GIMBAL_EPS = 1e-9


def _as_quaternions(q: np.ndarray) -> np.ndarray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 4:
        raise ValueError(f'quaternion shape {arr.shape}: expected (..., 4) in (x, y, z, w) order')
    return arr


def normalize_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4); raises ValueError on NaN/inf or zero-norm quaternions."""
    arr = _as_quaternions(q)
    flat = arr.reshape(-1, 4)  # (B, 4)
    bad = ~np.isfinite(flat).all(axis=-1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(f'{int(bad.sum())} quaternion(s) contain NaN/inf (first at flat index '
                         f'{first}: {flat[first].tolist()}); expected finite (x, y, z, w)')
    norm = np.linalg.norm(arr, axis=-1, keepdims=True)  # (..., 1)
    small = norm.reshape(-1) < _MIN_NORM
    if small.any():
        first = int(np.flatnonzero(small)[0])
        raise ValueError(f'{int(small.sum())} quaternion(s) have norm < {_MIN_NORM} (first at '
                         f'flat index {first}: {flat[first].tolist()}); expected a rotation')
    return arr / norm


def canonicalize_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) signed so that w >= 0 (q and -q are the same rotation)."""
    unit = normalize_quaternion(q)
    sign = np.where(unit[..., 3:4] < 0.0, -1.0, 1.0)  # (..., 1)
    return unit * sign


def quaternion_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product q1 * q2 (..., 4), i.e. the rotation q2 followed by q1."""
    a = _as_quaternions(q1)
    b = _as_quaternions(q2)
    x1, y1, z1, w1 = np.moveaxis(a, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(b, -1, 0)
    return np.stack([
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ], axis=-1)  # (..., 4)


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """The conjugate (-x, -y, -z, w) (..., 4): the inverse rotation for unit quaternions."""
    arr = _as_quaternions(q)
    return arr * np.array([-1.0, -1.0, -1.0, 1.0])


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in (x, y, z, w) order."""
    x, y, z, w = np.moveaxis(normalize_quaternion(q), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)  # (..., 3, 3)


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4), (x, y, z, w) with w >= 0, of rotation matrices (..., 3, 3).

    Shepperd's method: pick the largest of w, x, y, z to divide by, so no branch loses precision.
    The input is assumed to be a rotation (not checked: callers validate where it matters).
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f'rotation matrix shape {m.shape}: expected (..., 3, 3)')
    if not np.isfinite(m).all():
        raise ValueError('rotation matrix contains NaN/inf: expected finite values')
    lead = m.shape[:-2]
    flat = m.reshape(-1, 3, 3)  # (B, 3, 3)
    trace = flat[:, 0, 0] + flat[:, 1, 1] + flat[:, 2, 2]
    # Four times the squares of w, x, y, z; the largest one is the safe divisor.
    cand = np.stack([1 + trace,
                     1 + 2 * flat[:, 0, 0] - trace,
                     1 + 2 * flat[:, 1, 1] - trace,
                     1 + 2 * flat[:, 2, 2] - trace], axis=-1)  # (B, 4)
    pick = cand.argmax(axis=-1)
    s = np.sqrt(np.maximum(cand[np.arange(len(flat)), pick], 0.0))  # (B,) = 2 * |component|
    d = {
        'zy': flat[:, 2, 1] - flat[:, 1, 2], 'xz': flat[:, 0, 2] - flat[:, 2, 0],
        'yx': flat[:, 1, 0] - flat[:, 0, 1], 'xy': flat[:, 0, 1] + flat[:, 1, 0],
        'xz+': flat[:, 0, 2] + flat[:, 2, 0], 'yz': flat[:, 1, 2] + flat[:, 2, 1],
    }
    s2 = 2.0 * s  # = 4 * |component|: the divisor for the other three
    options = np.stack([
        np.stack([d['zy'] / s2, d['xz'] / s2, d['yx'] / s2, s / 2], axis=-1),
        np.stack([s / 2, d['xy'] / s2, d['xz+'] / s2, d['zy'] / s2], axis=-1),
        np.stack([d['xy'] / s2, s / 2, d['yz'] / s2, d['xz'] / s2], axis=-1),
        np.stack([d['xz+'] / s2, d['yz'] / s2, s / 2, d['yx'] / s2], axis=-1),
    ], axis=1)  # (B, 4 options, 4)
    quat = options[np.arange(len(flat)), pick]  # (B, 4)
    return canonicalize_quaternion(quat).reshape(*lead, 4)


def euler_xyz_to_matrix(angles: np.ndarray, *, degrees: bool = True) -> np.ndarray:
    """Rotation matrices (..., 3, 3) R = Rz(c) @ Ry(b) @ Rx(a) of extrinsic angles (..., 3)."""
    ang = np.asarray(angles, dtype=np.float64)
    if ang.ndim < 1 or ang.shape[-1] != 3:
        raise ValueError(f'euler angles shape {ang.shape}: expected (..., 3) as (x, y, z)')
    if degrees:
        ang = np.deg2rad(ang)
    ca, cb, cc = np.cos(ang[..., 0]), np.cos(ang[..., 1]), np.cos(ang[..., 2])
    sa, sb, sc = np.sin(ang[..., 0]), np.sin(ang[..., 1]), np.sin(ang[..., 2])
    rows = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)  # (..., 3, 3)


def matrix_to_euler_xyz(matrix: np.ndarray, *, degrees: bool = True) -> np.ndarray:
    """Extrinsic x-y-z angles (..., 3) of rotation matrices (..., 3, 3).

    Ranges: x and z in [-180, 180], y in [-90, 90]. At gimbal lock (y = +-90) only x -+ z is
    defined; x is set to 0 and z carries the rotation, which reproduces the same matrix.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f'rotation matrix shape {m.shape}: expected (..., 3, 3)')
    cos_b = np.hypot(m[..., 0, 0], m[..., 1, 0])
    b = np.arctan2(-m[..., 2, 0], cos_b)
    locked = cos_b < _GIMBAL_EPS
    a = np.where(locked, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    c = np.where(locked, np.arctan2(-m[..., 0, 1], m[..., 1, 1]),
                 np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    out = np.stack([a, b, c], axis=-1)  # (..., 3)
    return np.rad2deg(out) if degrees else out


def quaternion_to_euler_xyz(q: np.ndarray, *, degrees: bool = True) -> np.ndarray:
    """Extrinsic x-y-z Euler angles (..., 3) of quaternions (..., 4) (x, y, z, w)."""
    return matrix_to_euler_xyz(quaternion_to_matrix(q), degrees=degrees)


def euler_xyz_to_quaternion(angles: np.ndarray, *, degrees: bool = True) -> np.ndarray:
    """Quaternions (..., 4), (x, y, z, w) with w >= 0, of extrinsic x-y-z angles (..., 3)."""
    ang = np.asarray(angles, dtype=np.float64)
    if ang.ndim < 1 or ang.shape[-1] != 3:
        raise ValueError(f'euler angles shape {ang.shape}: expected (..., 3) as (x, y, z)')
    half = (np.deg2rad(ang) if degrees else ang) / 2.0
    zeros = np.zeros(ang.shape[:-1])
    qx = np.stack([np.sin(half[..., 0]), zeros, zeros, np.cos(half[..., 0])], axis=-1)
    qy = np.stack([zeros, np.sin(half[..., 1]), zeros, np.cos(half[..., 1])], axis=-1)
    qz = np.stack([zeros, zeros, np.sin(half[..., 2]), np.cos(half[..., 2])], axis=-1)
    # Extrinsic x then y then z: the later rotations multiply on the left.
    return canonicalize_quaternion(quaternion_multiply(qz, quaternion_multiply(qy, qx)))


def quaternion_angular_distance(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Geodesic angle (...,) in radians, in [0, pi], between rotations q1 and q2 (x, y, z, w).

    Uses atan2 of the relative rotation's vector and scalar parts, which stays accurate for tiny
    angles where 2 * arccos(|dot|) loses precision; q and -q are distance 0.
    """
    rel = quaternion_multiply(quaternion_conjugate(normalize_quaternion(q1)),
                              normalize_quaternion(q2))  # (..., 4)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))
