"""Quaternion helpers and the discrete action coding (translation voxel, rotation bins, flags).

Rotation helpers are checked against elementary rotation-matrix products written here (always)
and against scipy (a test dependency) where it is the natural oracle.
"""

import math

import numpy as np
import pytest

from gnfactor_ros.core import rotation
from gnfactor_ros.core.action_coding import ActionCoder, DiscreteAction, DiscreteActionBatch
from gnfactor_ros.core.scene import ConfigError, SceneConfig

SCENE = SceneConfig(voxel_size=20, bounds_min=(-0.3, -0.5, 0.6), bounds_max=(0.7, 0.3, 1.0))


def _rx(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_quaternions(count, seed):
    return np.random.default_rng(seed).normal(size=(count, 4))


def _wrap(deg):
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


# ---- rotation helpers -------------------------------------------------------------------------

def test_euler_is_extrinsic_xyz_by_direct_products():
    rng = np.random.default_rng(0)
    angles = np.column_stack([rng.uniform(-180, 180, 50), rng.uniform(-89, 89, 50),
                              rng.uniform(-180, 180, 50)])
    for a, b, c in angles:
        expected = _rz(c) @ _ry(b) @ _rx(a)
        np.testing.assert_allclose(rotation.euler_xyz_to_matrix([a, b, c]), expected, atol=1e-12)
        quat = rotation.euler_xyz_to_quaternion([a, b, c])
        np.testing.assert_allclose(rotation.quaternion_to_matrix(quat), expected, atol=1e-12)
        np.testing.assert_allclose(rotation.quaternion_to_euler_xyz(quat), [a, b, c], atol=1e-9)


def test_known_quaternion_rotates_x_onto_y():
    half = math.sqrt(0.5)
    matrix = rotation.quaternion_to_matrix([0.0, 0.0, half, half])  # 90 deg about z
    np.testing.assert_allclose(matrix @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rotation.quaternion_to_euler_xyz([0.0, 0.0, half, half]),
                               [0.0, 0.0, 90.0], atol=1e-12)


def test_matrix_quaternion_round_trip_and_composition():
    quats = rotation.canonicalize_quaternion(_random_quaternions(500, 1))
    matrices = rotation.quaternion_to_matrix(quats)
    np.testing.assert_allclose(matrices @ np.swapaxes(matrices, -1, -2),
                               np.broadcast_to(np.eye(3), (500, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(rotation.matrix_to_quaternion(matrices), quats, atol=1e-12)
    product = rotation.quaternion_multiply(quats[:-1], quats[1:])
    np.testing.assert_allclose(rotation.quaternion_to_matrix(product),
                               matrices[:-1] @ matrices[1:], atol=1e-12)


def test_batched_shapes():
    quats = _random_quaternions(10, 2).reshape(2, 5, 4)
    assert rotation.quaternion_to_matrix(quats).shape == (2, 5, 3, 3)
    assert rotation.quaternion_to_euler_xyz(quats).shape == (2, 5, 3)
    assert rotation.quaternion_angular_distance(quats, quats).shape == (2, 5)
    assert rotation.euler_xyz_to_quaternion(np.zeros((2, 5, 3))).shape == (2, 5, 4)


def test_gimbal_lock_reproduces_the_rotation():
    for pitch in (90.0, -90.0):
        quat = rotation.euler_xyz_to_quaternion([30.0, pitch, 40.0])
        back = rotation.euler_xyz_to_quaternion(rotation.quaternion_to_euler_xyz(quat))
        assert rotation.quaternion_angular_distance(quat, back) < 1e-7


def test_angular_distance():
    q = rotation.euler_xyz_to_quaternion([10.0, 20.0, 30.0])
    turn = rotation.euler_xyz_to_quaternion([0.0, 0.0, 30.0])
    assert rotation.quaternion_angular_distance(q, -q) == pytest.approx(0.0, abs=1e-12)
    moved = rotation.quaternion_multiply(turn, q)
    assert rotation.quaternion_angular_distance(q, moved) == pytest.approx(math.pi / 6)
    assert rotation.quaternion_angular_distance(
        [0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]) == pytest.approx(math.pi)


def test_rotation_helpers_agree_with_scipy():
    from scipy.spatial.transform import Rotation

    quats = _random_quaternions(300, 3)
    ref = Rotation.from_quat(quats)
    np.testing.assert_allclose(rotation.quaternion_to_matrix(quats), ref.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotation.quaternion_to_euler_xyz(quats),
                               ref.as_euler('xyz', degrees=True), atol=1e-9)
    angles = ref.as_euler('xyz', degrees=True)
    scipy_quat = Rotation.from_euler('xyz', angles, degrees=True).as_quat()
    scipy_quat *= np.where(scipy_quat[:, 3:] < 0, -1.0, 1.0)
    np.testing.assert_allclose(rotation.euler_xyz_to_quaternion(angles), scipy_quat, atol=1e-12)
    np.testing.assert_allclose(rotation.quaternion_angular_distance(quats[:-1], quats[1:]),
                               (ref[:-1].inv() * ref[1:]).magnitude(), atol=1e-9)


@pytest.mark.parametrize('quat, match', [
    ([0.0, 0.0, 0.0, 0.0], 'norm'),
    ([np.nan, 0.0, 0.0, 1.0], 'NaN'),
    ([0.0, 0.0, 1.0], r'shape \(3,\)'),
])
def test_normalize_rejects_bad_quaternions(quat, match):
    with pytest.raises(ValueError, match=match):
        rotation.normalize_quaternion(quat)


# ---- action coding ----------------------------------------------------------------------------

def test_round_trip_random_poses_within_bounds():
    coder = ActionCoder(SCENE)
    rng = np.random.default_rng(4)
    lo, hi, res = np.array(SCENE.bounds_min), np.array(SCENE.bounds_max), np.array(
        SCENE.resolution)
    positions = rng.uniform(lo, hi, size=(1000, 3))
    quats = _random_quaternions(1000, 5)
    flags = rng.integers(0, 2, size=(2, 1000)).astype(bool)
    encoded = coder.encode_batch(positions, quats, flags[0], flags[1])
    assert encoded.in_bounds.all()
    assert encoded.rotation_index.min() >= 0 and encoded.rotation_index.max() < 72
    decoded = coder.decode_batch(encoded)
    assert (np.abs(decoded.position - positions) <= res / 2 + 1e-12).all()
    # Per axis: the bin centres are within half a bin (2.5 deg) of the original angles mod 360.
    original = rotation.quaternion_to_euler_xyz(quats)
    centres = encoded.rotation_index * 5.0 - 180.0
    assert (np.abs(_wrap(centres - original)) <= 2.5 + 1e-9).all()
    # Re-extracted from the decoded quaternion (away from gimbal lock, where angles mix).
    away = np.abs(original[:, 1]) < 85.0
    redone = rotation.quaternion_to_euler_xyz(decoded.quaternion_xyzw[away])
    assert (np.abs(_wrap(redone - original[away])) <= 2.5 + 1e-9).all()
    # Geodesic: three per-axis errors of at most 2.5 deg compose to at most 7.5 deg.
    geodesic = rotation.quaternion_angular_distance(quats, decoded.quaternion_xyzw)
    assert geodesic.max() <= math.radians(7.5) + 1e-9
    assert (decoded.quaternion_xyzw[:, 3] >= 0).all()
    np.testing.assert_array_equal(decoded.gripper_open, flags[0])
    np.testing.assert_array_equal(decoded.ignore_collision, flags[1])


def _x_bin(coder, degrees):
    quat = rotation.euler_xyz_to_quaternion([degrees, 0.0, 0.0])
    return int(coder.encode([0.0, 0.0, 0.8], quat, True, False).rotation_index[0])


def test_rotation_bins_wrap_around_180():
    coder = ActionCoder(SCENE)
    assert _x_bin(coder, 180.0) == 0  # 360 / 5 = 72 wraps to 0
    assert _x_bin(coder, 179.9) == 0
    assert _x_bin(coder, 177.6) == 0  # 71.52 rounds to 72
    assert _x_bin(coder, 177.4) == 71
    assert _x_bin(coder, -179.9) == 0
    assert _x_bin(coder, -177.6) == 0
    assert _x_bin(coder, -177.4) == 1
    assert _x_bin(coder, 0.0) == 36
    assert _x_bin(coder, 92.0) == 54
    # Bin 0 decodes to -180 deg, the same rotation as +180.
    decoded = coder.decode(DiscreteAction(np.array([10, 10, 10]), np.array([0, 36, 36]), 1, 0))
    half_turn_x = np.array([1.0, 0.0, 0.0, 0.0])
    assert rotation.quaternion_angular_distance(decoded.quaternion_xyzw, half_turn_x) < 1e-9


def test_sign_and_scale_of_the_quaternion_do_not_matter():
    coder = ActionCoder(SCENE)
    quats = _random_quaternions(100, 6)
    quats[:50] *= np.where(quats[:50, 3:] > 0, -1.0, 1.0)  # half with w < 0
    pos = np.zeros((100, 3)) + [0.1, 0.0, 0.8]
    flags = np.zeros(100, dtype=bool)
    base = coder.encode_batch(pos, quats, flags, flags).rotation_index
    np.testing.assert_array_equal(coder.encode_batch(pos, -quats, flags, flags).rotation_index,
                                  base)
    np.testing.assert_array_equal(coder.encode_batch(pos, 3.0 * quats, flags, flags)
                                  .rotation_index, base)
    canonical = rotation.canonicalize_quaternion(quats)
    assert (canonical[:, 3] >= 0).all()
    np.testing.assert_allclose(np.abs(canonical), np.abs(rotation.normalize_quaternion(quats)))


def test_translation_clipping_and_bounds_flag():
    coder = ActionCoder(SCENE)
    ident = [0.0, 0.0, 0.0, 1.0]
    on_max = coder.encode(SCENE.bounds_max, ident, True, False)
    assert on_max.translation_index.tolist() == [19, 19, 19] and on_max.in_bounds
    on_min = coder.encode(SCENE.bounds_min, ident, True, False)
    assert on_min.translation_index.tolist() == [0, 0, 0] and on_min.in_bounds
    beyond = coder.encode([5.0, -5.0, 0.81], ident, True, False)
    assert beyond.translation_index.tolist() == [19, 0, 10] and not beyond.in_bounds
    assert beyond.translation_index.dtype == np.int64 and beyond.rotation_index.dtype == np.int64
    # res (0.05, 0.04, 0.02): floor(0.326 / 0.05) = 6, floor(0.01 / 0.04) = 0, floor(19.5) = 19.
    inside = coder.encode([0.026, -0.49, 0.99], ident, True, False)
    assert inside.translation_index.tolist() == [6, 0, 19]
    centre = coder.decode(inside).position
    np.testing.assert_allclose(centre, [-0.3 + 0.05 * 6.5, -0.5 + 0.04 * 0.5, 0.6 + 0.02 * 19.5])


def test_gripper_and_collision_classes():
    coder = ActionCoder(SCENE)
    ident = [0.0, 0.0, 0.0, 1.0]
    for gripper in (False, True):
        for collide in (False, True):
            action = coder.encode([0.0, 0.0, 0.8], ident, gripper, collide)
            assert (action.gripper_open, action.ignore_collision) == (int(gripper), int(collide))
            back = coder.decode(action)
            assert (back.gripper_open, back.ignore_collision) == (gripper, collide)
    assert coder.encode([0.0, 0.0, 0.8], ident, 1, 0).gripper_open == 1
    with pytest.raises(ValueError, match=r'gripper_open=\[2\]'):
        coder.encode([0.0, 0.0, 0.8], ident, 2, 0)


def test_other_bin_counts():
    coder = ActionCoder(SCENE, rotation_bins=36)
    assert coder.rotation_resolution == 10.0
    assert _x_bin(coder, 176.0) == 0 and _x_bin(coder, 174.0) == 35
    with pytest.raises(ConfigError, match='rotation_bins=1'):
        ActionCoder(SCENE, rotation_bins=1)


def test_encode_validation_names_the_value():
    coder = ActionCoder(SCENE)
    ident = [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match=r'position shape \(2,\)'):
        coder.encode([0.0, 0.0], ident, True, False)
    with pytest.raises(ValueError, match=r'position \[nan, 0.0, 0.8\]'):
        coder.encode([np.nan, 0.0, 0.8], ident, True, False)
    with pytest.raises(ValueError, match=r'quaternion_xyzw shape \(3,\)'):
        coder.encode([0.0, 0.0, 0.8], [0.0, 0.0, 1.0], True, False)
    with pytest.raises(ValueError, match='norm'):
        coder.encode([0.0, 0.0, 0.8], [0.0, 0.0, 0.0, 0.0], True, False)


def test_decode_validation_names_the_value():
    coder = ActionCoder(SCENE)
    with pytest.raises(ValueError, match=r'rotation_index=\[0, 72, 3\].*\[0, 72\)'):
        coder.decode(DiscreteAction(np.array([1, 2, 3]), np.array([0, 72, 3]), 1, 0))
    with pytest.raises(ValueError, match=r'translation_index=\[-1, 2, 3\].*\[0, 20\)'):
        coder.decode(DiscreteAction(np.array([-1, 2, 3]), np.array([0, 1, 3]), 1, 0))
    with pytest.raises(ValueError, match='rotation_index dtype float64'):
        coder.decode(DiscreteAction(np.array([1, 2, 3]), np.array([0.5, 1.0, 3.0]), 1, 0))
    batch = DiscreteActionBatch(np.zeros((2, 3), dtype=np.int64), np.zeros((3, 3), np.int64),
                                np.zeros(2, np.int64), np.zeros(2, np.int64), np.ones(2, bool))
    with pytest.raises(ValueError, match='same'):
        coder.decode_batch(batch)
