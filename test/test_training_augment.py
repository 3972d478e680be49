"""SE(3) augmentation: the target cameras move with the cloud, so renders stay consistent.

The renderer here is a soft z-buffer splat of the cloud: each point is a small compact kernel in
the image, weighted towards the front by its depth. It is a continuous function of the points and
the camera, so a rigid motion of both changes the picture only by float rounding (a hard z-buffer
would flip whole pixels on rounding); moving the cloud without the camera changes it grossly.
"""

import copy
import dataclasses

import numpy as np
import pytest

from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth, validate_rigid_transform
from gnfactor_ros.core.rotation import euler_xyz_to_quaternion, quaternion_to_matrix
from gnfactor_ros.core.scene import ConfigError, SceneConfig
from gnfactor_ros.core.synthetic_scene import TableLayout, look_at, render_tabletop
from gnfactor_ros.training.augment import (
    AugmentConfig, augment_sample, random_transform, scene_centre, transform_cameras,
    transform_points, transform_pose)
from gnfactor_ros.training.sample import RawSample, TargetViews

SCENE = SceneConfig()          # the official 1 m cube: x [-0.3, 0.7], y [-0.5, 0.5], z [0.6, 1.6]
SIZE = 64
CONFIG = AugmentConfig()


def splat(points, colors, K, camera_to_base, radius=1.5, tau=0.01):
    """Soft z-buffer render (SIZE, SIZE): rgb (float 0-255), depth (m), kernel coverage."""
    base_to_camera = np.linalg.inv(camera_to_base)
    cam = points.astype(np.float64) @ base_to_camera[:3, :3].T + base_to_camera[:3, 3]  # (M, 3)
    front = cam[:, 2] > 0.05
    cam, rgb = cam[front], colors[front].astype(np.float64)
    z = cam[:, 2]
    u = K[0, 0] * cam[:, 0] / z + K[0, 2]
    v = K[1, 1] * cam[:, 1] / z + K[1, 2]
    # Every pixel within the radius lies in this window, so the cut is the kernel's own zero.
    reach = int(np.ceil(radius + 0.5))
    du, dv = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1))
    px = np.round(u)[:, None] + du.ravel()                              # (M, W)
    py = np.round(v)[:, None] + dv.ravel()
    kernel = np.clip(1 - ((px - u[:, None]) ** 2 + (py - v[:, None]) ** 2) / radius ** 2,
                     0, None) ** 2                                      # (M, W)
    weight = kernel * np.exp(-(z - z.min()) / tau)[:, None]
    inside = (px >= 0) & (px < SIZE) & (py >= 0) & (py < SIZE) & (kernel > 0)
    flat = (py * SIZE + px)[inside].astype(np.int64)
    sums = np.zeros((SIZE * SIZE, 6))
    np.add.at(sums, flat, np.concatenate([
        weight[inside][:, None], (weight * z[:, None])[inside][:, None],
        (weight[..., None] * rgb[:, None])[inside], kernel[inside][:, None]], axis=1))
    total = np.maximum(sums[:, 0], 1e-300)
    return ((sums[:, 2:5] / total[:, None]).reshape(SIZE, SIZE, 3),
            (sums[:, 1] / total).reshape(SIZE, SIZE), sums[:, 5].reshape(SIZE, SIZE))


@pytest.fixture(scope='module')
def sample():
    frame = render_tabletop(SIZE, SIZE, seed=3, scene=SCENE)
    cloud = deproject_depth(frame.depth, CameraIntrinsics.from_matrix(frame.intrinsics, SIZE,
                                                                      SIZE),
                            frame.camera_to_base, colors=frame.rgb)
    layout = TableLayout.for_scene(SCENE)
    side = look_at(np.array([0.2, -0.9, 1.4]), np.asarray(layout.target))
    side_rgb, _, _ = splat(cloud.points, cloud.colors, frame.intrinsics, side)
    views = TargetViews(
        images=np.stack([frame.rgb, np.round(side_rgb).astype(np.uint8)]),
        intrinsics=np.stack([frame.intrinsics] * 2),
        camera_to_base=np.stack([frame.camera_to_base, side]),
        features=np.zeros((2, 8, 8, 4), np.float16), names=('front', 'side'))
    box = frame.boxes[0]
    return RawSample(
        points=cloud.points, colors=cloud.colors, gripper_open=True,
        finger_positions=(0.04, 0.04), step=1, episode_keyframes=4, instruction='pick red',
        keyframe_position=np.array([box.centre[0], box.centre[1], box.centre[2] + 0.1]),
        keyframe_quaternion=euler_xyz_to_quaternion(np.array([180.0, 0.0, 30.0])),
        keyframe_gripper_open=False, keyframe_ignore_collision=False, views=views,
        bag='synthetic', frame=0)


def _pose(position, quaternion):
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = quaternion_to_matrix(quaternion), position
    return pose


def _augment(sample, seed, config=CONFIG):
    return augment_sample(sample, np.random.default_rng(seed), config, SCENE)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_render_of_augmented_sample_equals_the_original_render(sample, seed):
    moved = _augment(sample, seed)
    assert moved is not sample and not np.allclose(moved.points, sample.points, atol=0.02)
    for view in range(2):
        K = sample.views.intrinsics[view]
        rgb, depth, cover = splat(sample.points, sample.colors, K,
                                  sample.views.camera_to_base[view])
        rgb_m, depth_m, cover_m = splat(moved.points, moved.colors, K,
                                        moved.views.camera_to_base[view])
        seen = cover > 0.05
        assert seen.mean() > 0.3
        np.testing.assert_allclose(cover_m, cover, atol=1e-4)
        np.testing.assert_allclose(rgb_m[seen], rgb[seen], atol=0.01)       # of 255
        np.testing.assert_allclose(depth_m[seen], depth[seen], atol=5e-6)   # metres
        # The official bug: the moved cloud seen from where the target camera was.
        rgb_b, depth_b, cover_b = splat(moved.points, moved.colors, K,
                                        sample.views.camera_to_base[view])
        assert np.abs(cover_b - cover).max() > 0.5
        both = seen & (cover_b > 0.05)
        assert np.abs(depth_b - depth)[both].mean() > 0.01
        assert np.abs(rgb_b - rgb)[seen].mean() > 5.0


def test_augmented_front_render_is_the_stored_front_image(sample):
    # radius 0.9: each deprojected point lands on its own pixel centre and touches no neighbour,
    # so the render of the augmented sample from its moved front camera IS the stored image.
    image, valid = sample.views.images[0].astype(float), render_tabletop(
        SIZE, SIZE, seed=3, scene=SCENE).depth > 0
    moved = _augment(sample, 4)
    for cloud, poses in ((sample, sample.views), (moved, moved.views)):
        rgb, _, _ = splat(cloud.points, cloud.colors, poses.intrinsics[0],
                          poses.camera_to_base[0], radius=0.9)
        np.testing.assert_allclose(rgb[valid], image[valid], atol=0.05)
    rgb, _, _ = splat(moved.points, moved.colors, sample.views.intrinsics[0],
                      sample.views.camera_to_base[0], radius=0.9)
    assert (np.abs(rgb - image).max(axis=-1)[valid] > 10).mean() > 0.2


def test_keyframe_moves_rigidly_with_cloud_and_cameras(sample):
    moved = _augment(sample, 5)
    before = _pose(sample.keyframe_position, sample.keyframe_quaternion)
    after = _pose(moved.keyframe_position, moved.keyframe_quaternion)
    assert not np.allclose(before, after, atol=0.01)
    assert moved.keyframe_quaternion[3] >= 0
    # The keyframe as seen from each target camera and the cloud as seen from the keyframe.
    for view in range(2):
        np.testing.assert_allclose(
            np.linalg.inv(moved.views.camera_to_base[view]) @ after,
            np.linalg.inv(sample.views.camera_to_base[view]) @ before, atol=1e-9)
    local = (sample.points - before[:3, 3]) @ before[:3, :3]
    local_m = (moved.points - after[:3, 3]) @ after[:3, :3]
    np.testing.assert_allclose(local_m, local, atol=2e-6)
    # What the cameras see is untouched; so are proprioception and the labels' flags.
    for name in ('images', 'intrinsics', 'features', 'names'):
        assert np.array_equal(getattr(moved.views, name), getattr(sample.views, name))
    for name in ('colors', 'gripper_open', 'finger_positions', 'step', 'instruction',
                 'keyframe_gripper_open', 'keyframe_ignore_collision', 'bag', 'frame'):
        assert np.array_equal(getattr(moved, name), getattr(sample, name))
    assert moved.points.dtype == np.float32


def test_input_sample_is_not_modified(sample):
    snapshot = copy.deepcopy(sample)
    moved = _augment(sample, 6)
    for name in ('points', 'keyframe_position', 'keyframe_quaternion'):
        assert np.array_equal(getattr(sample, name), getattr(snapshot, name))
        assert not np.shares_memory(getattr(moved, name), getattr(sample, name))
    assert np.array_equal(sample.views.camera_to_base, snapshot.views.camera_to_base)
    assert not np.shares_memory(moved.views.camera_to_base, sample.views.camera_to_base)


def test_out_of_bounds_keyframes_are_redrawn_or_left_unperturbed(sample):
    # At the box's corner a pure shift keeps the keyframe in bounds 1 time in 8.
    corner = dataclasses.replace(sample, keyframe_position=np.array(SCENE.bounds_max))
    shift_only = AugmentConfig(yaw_deg=0.0, max_tries=1)
    unchanged = {}
    for tries in (1, 10):
        config = dataclasses.replace(shift_only, max_tries=tries)
        results = [_augment(corner, seed, config) for seed in range(60)]
        for result in results:
            assert result is corner or (
                (result.keyframe_position >= np.array(SCENE.bounds_min)).all()
                and (result.keyframe_position <= np.array(SCENE.bounds_max)).all())
        unchanged[tries] = sum(result is corner for result in results)
    assert unchanged[1] > 40 and 3 <= unchanged[10] < 30
    outside = dataclasses.replace(sample, keyframe_position=np.array([5.0, 0.0, 1.0]))
    assert _augment(outside, 0) is outside
    # In the middle of the box every first draw is kept.
    middle = dataclasses.replace(sample, keyframe_position=scene_centre(SCENE))
    assert all(_augment(middle, seed, shift_only) is not middle for seed in range(20))


def test_random_transform_is_a_bounded_yaw_and_shift():
    pivot = scene_centre(SCENE)
    shifts, yaws = [], []
    for seed in range(200):
        T = validate_rigid_transform(random_transform(np.random.default_rng(seed), CONFIG, pivot))
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(T[2, :3], [0, 0, 1], atol=1e-12)    # yaw about +z only
        yaws.append(np.degrees(np.arctan2(T[1, 0], T[0, 0])))
        shifts.append(T[:3, :3] @ pivot + T[:3, 3] - pivot)            # the pivot only shifts
    yaws, shifts = np.array(yaws), np.array(shifts)
    assert np.abs(yaws).max() <= 45 and np.abs(yaws).max() > 40
    assert np.abs(shifts).max() <= 0.125 and (np.abs(shifts).max(axis=0) > 0.11).all()
    assert (shifts.min(axis=0) < 0).all() and (shifts.max(axis=0) > 0).all()   # z shifts too
    still = AugmentConfig(translation_m=0.0, yaw_deg=30.0)
    T = random_transform(np.random.default_rng(0), still, pivot)
    np.testing.assert_allclose(T[:3, :3] @ pivot + T[:3, 3], pivot, atol=1e-12)


def test_augmentation_is_reproducible_for_a_seed(sample):
    a, b, c = _augment(sample, 7), _augment(sample, 7), _augment(sample, 8)
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.views.camera_to_base, b.views.camera_to_base)
    assert np.array_equal(a.keyframe_quaternion, b.keyframe_quaternion)
    assert not np.allclose(a.points, c.points)


def test_transform_helpers_and_views_none(sample):
    T = random_transform(np.random.default_rng(1), CONFIG, scene_centre(SCENE))
    points = sample.points[:10]
    moved = transform_points(T, points)
    assert moved.dtype == np.float32 and moved.shape == (10, 3)
    np.testing.assert_allclose(moved, points @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    cams = transform_cameras(T, sample.views.camera_to_base)
    np.testing.assert_allclose(cams[1], T @ sample.views.camera_to_base[1], atol=1e-12)
    position, quaternion = transform_pose(T, sample.keyframe_position,
                                          sample.keyframe_quaternion)
    np.testing.assert_allclose(_pose(position, quaternion),
                               T @ _pose(sample.keyframe_position, sample.keyframe_quaternion),
                               atol=1e-12)
    bare = dataclasses.replace(sample, views=None)
    assert _augment(bare, 0).views is None
    with pytest.raises(ValueError, match='points shape'):
        transform_points(T, points[:, :2])


@pytest.mark.parametrize('kwargs, match', [
    ({'translation_m': -0.1}, 'translation_m'), ({'translation_m': float('nan')}, 'translation_m'),
    ({'yaw_deg': 200.0}, 'yaw_deg'), ({'max_tries': 0}, 'max_tries'),
    ({'max_tries': True}, 'max_tries'), ({'max_tries': 2.5}, 'max_tries')])
def test_config_is_validated(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        AugmentConfig(**kwargs)


def test_zero_ranges_train_on_the_exact_samples(sample, tmp_path):
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.training.pipeline import sample_augmentation
    from gnfactor_ros.training.trainer import TrainConfig
    paper = load_config('paper')
    shifted = sample_augmentation(TrainConfig(model_config=paper, out=tmp_path))
    moved = shifted(sample, np.random.default_rng(0))
    assert not np.allclose(moved.keyframe_position, sample.keyframe_position)
    assert sample_augmentation(TrainConfig(model_config=paper, out=tmp_path,
                                           augment=False)) is None
    still = dataclasses.replace(paper, augment=AugmentConfig(translation_m=0.0, yaw_deg=0.0))
    assert sample_augmentation(TrainConfig(model_config=still, out=tmp_path)) is None


SCALED = AugmentConfig(translation_m=0.0, yaw_deg=0.0, scale=1.25, scale_pivot_z=0.75)


def test_a_scaled_world_looks_the_same_from_its_scaled_cameras(sample):
    # A pinhole camera scaled with its scene sees the same picture with every depth scaled:
    # the splat's pixel kernel is scale-free, and its front weighting is kept so by scaling tau.
    moved = _augment(sample, 3, dataclasses.replace(SCALED, yaw_deg=20.0, translation_m=0.05))
    scale = float(np.linalg.norm(moved.points[0] - moved.points[-1]) / np.linalg.norm(
        sample.points[0] - sample.points[-1]))                # distances scale, nothing else
    assert abs(scale - 1.0) > 0.02
    for view in range(2):
        K = sample.views.intrinsics[view]
        np.testing.assert_allclose(validate_rigid_transform(moved.views.camera_to_base[view]),
                                   moved.views.camera_to_base[view])
        rgb, depth, cover = splat(sample.points, sample.colors, K,
                                  sample.views.camera_to_base[view])
        rgb_m, depth_m, cover_m = splat(moved.points, moved.colors, K,
                                        moved.views.camera_to_base[view], tau=0.01 * scale)
        seen = cover > 0.05
        np.testing.assert_allclose(cover_m, cover, atol=1e-4)
        np.testing.assert_allclose(rgb_m[seen], rgb[seen], atol=0.01)
        np.testing.assert_allclose(depth_m[seen], scale * depth[seen], rtol=1e-5)


def test_the_scale_keeps_the_table_and_the_keyframe_in_place_relative_to_the_cloud(sample):
    pivot = scene_centre(SCENE)
    scales = []
    for seed in range(100):
        T = random_transform(np.random.default_rng(seed), SCALED, pivot)
        s = float(np.cbrt(np.linalg.det(T[:3, :3])))
        scales.append(s)
        np.testing.assert_allclose(T[:3, :3], s * np.eye(3), atol=1e-12)   # no yaw drawn
        table = np.array([pivot[0], pivot[1], 0.75])
        np.testing.assert_allclose(T[:3, :3] @ table + T[:3, 3], table, atol=1e-12)
    scales = np.array(scales)
    assert scales.min() >= 1 / 1.25 - 1e-12 and scales.max() <= 1.25 + 1e-12
    assert scales.min() < 0.83 and scales.max() > 1.2 and (scales < 1).sum() > 30
    # The keyframe seen from the cloud: every offset scaled by s, the rotation untouched;
    # the arm does not scale, so neither do proprioception and the gripper labels.
    moved = _augment(sample, 11, dataclasses.replace(SCALED, yaw_deg=30.0))
    before = _pose(sample.keyframe_position, sample.keyframe_quaternion)
    after = _pose(moved.keyframe_position, moved.keyframe_quaternion)
    s = np.linalg.norm(moved.points[0] - moved.points[-1]) / np.linalg.norm(
        sample.points[0] - sample.points[-1])
    assert abs(s - 1) > 0.01
    local = (sample.points - before[:3, 3]) @ before[:3, :3]
    local_m = (moved.points - after[:3, 3]) @ after[:3, :3]
    np.testing.assert_allclose(local_m, s * local, atol=2e-5)
    for view in range(2):
        seen = np.linalg.inv(sample.views.camera_to_base[view]) @ before
        seen_m = np.linalg.inv(moved.views.camera_to_base[view]) @ after
        np.testing.assert_allclose(seen_m[:3, :3], seen[:3, :3], atol=1e-9)
        np.testing.assert_allclose(seen_m[:3, 3], s * seen[:3, 3], atol=1e-9)
    for name in ('gripper_open', 'finger_positions', 'keyframe_gripper_open'):
        assert getattr(moved, name) == getattr(sample, name)


def test_scale_one_draws_the_rigid_recipe_and_a_scale_alone_augments(sample, tmp_path):
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.training.pipeline import sample_augmentation
    from gnfactor_ros.training.trainer import TrainConfig
    rigid = random_transform(np.random.default_rng(4), CONFIG, scene_centre(SCENE))
    also = random_transform(np.random.default_rng(4), dataclasses.replace(CONFIG, scale=1.0),
                            scene_centre(SCENE))
    assert np.array_equal(rigid, also)
    cpu = load_config('cpu')
    only_scale = dataclasses.replace(cpu, augment=dataclasses.replace(cpu.augment, scale=1.2))
    augment = sample_augmentation(TrainConfig(model_config=only_scale, out=tmp_path))
    assert augment is not None and sample_augmentation(
        TrainConfig(model_config=cpu, out=tmp_path)) is None
    with pytest.raises(ValueError, match='rotation times a positive uniform scale'):
        transform_pose(np.diag([1.0, 2.0, 1.0, 1.0]), np.zeros(3), np.array([0, 0, 0, 1.0]))


@pytest.mark.parametrize('kwargs, match', [
    ({'scale': 0.9}, r'augment.scale=0.9: expected a number in \[1, 2\]'),
    ({'scale': float('inf')}, 'augment.scale'),
    ({'scale_pivot_z': float('nan')}, 'augment.scale_pivot_z')])
def test_scale_config_is_validated(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        AugmentConfig(**kwargs)
