"""Pinhole intrinsics, depth conversion and deprojection to the base frame."""

import math

import numpy as np
import pytest

from gnfactor_ros.core.camera import (CameraIntrinsics, deproject_depth, depth_from_millimetres,
                                      validate_rigid_transform)

INTR = CameraIntrinsics(width=8, height=6, fx=10.0, fy=12.0, cx=3.5, cy=2.25)


def _rot_z(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rigid(rot, trans):
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = trans
    return t


def test_intrinsics_matrix_round_trip():
    k = INTR.matrix
    assert k.shape == (3, 3)
    assert k.tolist() == [[10.0, 0.0, 3.5], [0.0, 12.0, 2.25], [0.0, 0.0, 1.0]]
    assert CameraIntrinsics.from_matrix(k, 8, 6) == INTR


@pytest.mark.parametrize('kwargs, match', [
    ({'width': 0}, 'width=0'),
    ({'height': 4.5}, 'height=4.5'),
    ({'width': True}, 'width=True'),
    ({'fx': -1.0}, 'fx=-1.0'),
    ({'fy': 0.0}, 'fy=0.0'),
    ({'cx': float('nan')}, 'cx=nan'),
    ({'cy': 'a'}, "cy='a'"),
])
def test_intrinsics_validation(kwargs, match):
    args = dict(width=8, height=6, fx=10.0, fy=12.0, cx=3.5, cy=2.25)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        CameraIntrinsics(**args)


def test_from_matrix_rejects_skew_and_bad_shape():
    k = INTR.matrix
    k[0, 1] = 0.5
    with pytest.raises(ValueError, match='no skew'):
        CameraIntrinsics.from_matrix(k, 8, 6)
    with pytest.raises(ValueError, match=r'shape \(2, 3\)'):
        CameraIntrinsics.from_matrix(np.zeros((2, 3)), 8, 6)


def test_pixels_follow_the_optical_convention():
    depth = np.full((6, 8), 2.0, dtype=np.float32)
    out = deproject_depth(depth, INTR, np.eye(4))
    assert out.points.shape == (48, 3) and out.points.dtype == np.float32
    assert out.colors is None and out.num_invalid == 0 and out.valid_mask.all()
    pts = out.points.reshape(6, 8, 3)  # row-major pixel order
    # Pixel (u=5, v=4): x = (5 - 3.5) * 2 / 10, y = (4 - 2.25) * 2 / 12, z = 2.
    np.testing.assert_allclose(pts[4, 5], [0.3, 3.5 / 12.0, 2.0], rtol=1e-6)
    # x grows to the right (columns), y grows downwards (rows), z is forward.
    assert (np.diff(pts[..., 0], axis=1) > 0).all()
    assert (np.diff(pts[..., 1], axis=0) > 0).all()
    np.testing.assert_allclose(pts[..., 2], 2.0)


def test_transform_applies_rotation_then_translation_and_reprojects():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, size=(6, 8))
    cam_to_base = _rigid(_rot_z(30.0) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
                         [0.4, -0.2, 1.1])
    out = deproject_depth(depth, INTR, cam_to_base)
    # Back to the optical frame and through K: every point lands on its own pixel centre.
    base_to_cam = np.linalg.inv(cam_to_base)
    cam = out.points.astype(np.float64) @ base_to_cam[:3, :3].T + base_to_cam[:3, 3]
    uvw = cam @ INTR.matrix.T
    uv = uvw[:, :2] / uvw[:, 2:]
    rows, cols = np.nonzero(np.ones((6, 8), dtype=bool))
    np.testing.assert_allclose(uv, np.stack([cols, rows], axis=1), atol=1e-4)
    np.testing.assert_allclose(cam[:, 2], depth.reshape(-1), rtol=1e-6)


def test_camera_looking_down_sees_a_flat_table():
    # Camera 1 m above the base origin looking straight down: optical z -> base -z.
    down = _rigid(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 1.0])
    out = deproject_depth(np.full((6, 8), 1.0), INTR, down)
    np.testing.assert_allclose(out.points[:, 2], 0.0, atol=1e-6)


def test_invalid_depth_is_dropped_and_counted_by_reason():
    depth = np.full((6, 8), 1.5, dtype=np.float32)
    depth[0, 0] = 0.0
    depth[0, 1] = 0.0
    depth[1, 0] = np.nan
    depth[1, 1] = np.inf
    depth[1, 2] = -np.inf
    depth[2, 0] = 0.005  # below min_depth
    depth[2, 1] = 20.0  # above max_depth
    depth[2, 2] = -1.0  # negative: out of range
    colors = np.zeros((6, 8, 3), dtype=np.uint8)
    colors[..., 0] = np.arange(8)[None, :]  # red = column
    colors[..., 1] = np.arange(6)[:, None]  # green = row
    out = deproject_depth(depth, INTR, np.eye(4), colors=colors)
    assert (out.num_zero, out.num_nonfinite, out.num_out_of_range) == (2, 3, 3)
    assert out.num_invalid == 8
    assert out.valid_mask.sum() == 40 == len(out.points) == len(out.colors)
    assert not out.valid_mask[0, 0] and not out.valid_mask[2, 2] and out.valid_mask[3, 3]
    assert np.isfinite(out.points).all()
    # Colours stay aligned with their points: the colour encodes the pixel.
    rows, cols = np.nonzero(out.valid_mask)
    assert out.colors.dtype == np.uint8
    np.testing.assert_array_equal(out.colors[:, 0], cols)
    np.testing.assert_array_equal(out.colors[:, 1], rows)
    np.testing.assert_allclose(out.points[:, 0], (cols - INTR.cx) * 1.5 / INTR.fx, rtol=1e-6)


def test_depth_range_limits_are_inclusive_and_configurable():
    depth = np.array([[0.2, 0.5, 0.8, 1.2]] * 2)
    intr = CameraIntrinsics(width=4, height=2, fx=1.0, fy=1.0, cx=1.5, cy=0.5)
    out = deproject_depth(depth, intr, np.eye(4), min_depth=0.5, max_depth=0.8)
    assert out.valid_mask.tolist() == [[False, True, True, False]] * 2
    assert out.num_out_of_range == 4


def test_depth_from_millimetres():
    raw = np.array([[0, 1000], [1, 65535]], dtype=np.uint16)
    metres = depth_from_millimetres(raw)
    assert metres.dtype == np.float32
    np.testing.assert_allclose(metres, [[0.0, 1.0], [0.001, 65.535]], rtol=1e-6)
    with pytest.raises(ValueError, match='dtype float32'):
        depth_from_millimetres(metres)
    with pytest.raises(ValueError, match=r'shape \(4,\)'):
        depth_from_millimetres(np.zeros(4, dtype=np.uint16))


def test_millimetre_depth_deprojects_after_conversion():
    raw = np.full((6, 8), 1500, dtype=np.uint16)
    raw[0, 0] = 0  # no return
    with pytest.raises(ValueError, match='depth_from_millimetres'):
        deproject_depth(raw, INTR, np.eye(4))
    out = deproject_depth(depth_from_millimetres(raw), INTR, np.eye(4))
    assert out.num_zero == 1 and len(out.points) == 47
    np.testing.assert_allclose(out.points[:, 2], 1.5, rtol=1e-6)


def test_shape_mismatches_name_both_shapes():
    with pytest.raises(ValueError, match=r'depth shape \(5, 8\).*\(6, 8\)'):
        deproject_depth(np.ones((5, 8)), INTR, np.eye(4))
    with pytest.raises(ValueError, match=r'colors shape \(6, 7, 3\).*depth shape \(6, 8\)'):
        deproject_depth(np.ones((6, 8)), INTR, np.eye(4),
                        colors=np.zeros((6, 7, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match='colors dtype float64'):
        deproject_depth(np.ones((6, 8)), INTR, np.eye(4), colors=np.zeros((6, 8, 3)))
    with pytest.raises(ValueError, match='min_depth=2.0, max_depth=1.0'):
        deproject_depth(np.ones((6, 8)), INTR, np.eye(4), min_depth=2.0, max_depth=1.0)


def _bad_transforms():
    nan = np.eye(4)
    nan[0, 3] = np.nan
    scaled = _rigid(2.0 * np.eye(3), [0, 0, 0])
    mirror = _rigid(np.diag([1.0, 1.0, -1.0]), [0, 0, 0])
    row = np.eye(4)
    row[3, 0] = 0.1
    return [(np.eye(4)[:3], r'shape \(3, 4\)'), (nan, 'NaN'), (scaled, 'not a rotation'),
            (mirror, 'det = -1'), (row, 'last row')]


@pytest.mark.parametrize('transform, match', _bad_transforms())
def test_camera_to_base_must_be_rigid(transform, match):
    with pytest.raises(ValueError, match=match):
        deproject_depth(np.ones((6, 8)), INTR, transform)


def test_nearly_orthonormal_calibration_is_accepted():
    rot = np.round(_rot_z(17.0), 6)  # a YAML file with 6 decimals
    out = validate_rigid_transform(_rigid(rot, [1.0, 2.0, 3.0]))
    assert out.shape == (4, 4) and out[2, 3] == 3.0
