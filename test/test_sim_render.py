"""Rendering: depth deprojects onto the true geometry, segmentation names the right objects."""

import dataclasses

import numpy as np
import pytest

from gnfactor_ros.core.camera import deproject_depth, depth_from_millimetres
from gnfactor_ros.data import messages
from gnfactor_ros.data.calibration import Calibration
from gnfactor_ros.sim.cameras import load_camera_rig
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.gl import BACKEND
from gnfactor_ros.sim.objects import COLOURS
from gnfactor_ros.sim.render import depth_to_millimetres
from gnfactor_ros.sim.tasks.blocks import block_pose

VOXEL = 0.01


@pytest.fixture(scope='module')
def scene():
    cell = SimCell(render='front')
    observation = cell.reset('stack_blocks', 0, seed=11)
    yield cell, observation
    cell.close()


def _box_distance(points: np.ndarray, centre: np.ndarray, rotation: np.ndarray,
                  half: float) -> np.ndarray:
    """Distance (P,) of points to the surface of a cube."""
    local = np.abs((points - centre) @ rotation) - half          # (P, 3)
    outside = np.linalg.norm(np.maximum(local, 0.0), axis=1)
    inside = np.minimum(local.max(axis=1), 0.0)
    return outside + np.abs(inside)


def test_a_gl_backend_was_chosen_without_user_setup():
    assert BACKEND in ('egl', 'osmesa')


def test_intrinsics_follow_the_pixel_centre_convention():
    rig = load_camera_rig().resized(640, 480)
    k = rig.policy.intrinsics
    assert (k.cx, k.cy) == (319.5, 239.5)
    assert k.fx == k.fy == pytest.approx(240.0 / np.tan(np.radians(rig.policy.fovy_deg) / 2))
    assert len(rig.by_role('orbit')) == 19 and len(rig.by_role('side')) == 2


def test_depth_through_camera_info_and_calibration_lands_on_the_objects(scene):
    cell, observation = scene
    front = observation.images['front']
    camera = front.camera
    # Through the wire formats: 16UC1 millimetres, CameraInfo and the calibration YAML.
    info = messages.deserialize(messages.serialize(
        messages.camera_info(camera.intrinsics, 0, camera.frame_id)), messages.CAMERA_INFO)
    intrinsics = messages.intrinsics_from_camera_info(info)
    calibration = Calibration.from_yaml(observation.calibration.to_yaml())
    depth = depth_from_millimetres(depth_to_millimetres(front.depth))
    cloud = deproject_depth(depth, intrinsics, calibration.cameras['front'].camera_to_base)
    ids = cell.render('front', segmentation=True).segmentation[cloud.valid_mask]
    checked = 0
    for key in cell.task.keys:
        points = cloud.points[ids == cell.scene.object_ids[key]]
        centre, _ = block_pose(cell.physics.model, cell.physics.data, key)
        rotation = cell.physics.data.body(key).xmat.reshape(3, 3)
        if len(points):
            distance = _box_distance(points, centre, rotation, cell.task.size / 2)
            assert distance.max() < VOXEL, key
            checked += 1
    assert checked >= 4
    table = cloud.points[ids == cell.scene.object_ids['table']]
    assert len(table) > 1000 and np.abs(table[:, 2] - cell.config.table.top_z).max() < VOXEL


def test_pixels_without_a_return_read_zero_on_the_wire(scene):
    _, observation = scene
    front = observation.images['front']
    mm = depth_to_millimetres(front.depth)
    sky = front.depth == 0
    assert sky.any() and np.all(mm[sky] == 0)
    assert np.all(mm[~sky] > 0)


def _hue(rgb: np.ndarray) -> np.ndarray:
    """Chromaticity (..., 3): colour with the shading (brightness) divided out."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)


def test_segmentation_ids_match_the_object_descriptions(scene):
    cell, observation = scene
    images = cell.render('orbit_05', segmentation=True)
    descriptions = observation.descriptions
    seen = set(np.unique(images.segmentation)) - {0}
    assert {'table', 'robot arm', 'gripper'} <= {descriptions[i] for i in seen}
    blocks = [i for i in seen if descriptions[i].endswith(' block')]
    colours = {descriptions[i].split()[0] for i in blocks}
    assert len(colours) == 2                     # the target colour and the distractors'
    for object_id in blocks:
        pixels = images.rgb[images.segmentation == object_id]
        mean = _hue(pixels.mean(axis=0))
        nearest = min(colours, key=lambda c: np.linalg.norm(_hue(COLOURS[c]) - mean))
        assert descriptions[object_id] == f'{nearest} block'


def test_depth_noise_model_perturbs_only_when_enabled():
    rig = load_camera_rig()
    noisy = dataclasses.replace(rig, depth=dataclasses.replace(rig.depth, noise=True,
                                                               sigma_at_1m_m=0.005))
    depths = []
    for r in (rig, noisy):
        cell = SimCell(rig=r, render='front')
        depths.append(cell.reset('push_button', 0, 0).images['front'].depth)
        cell.close()
    valid = (depths[0] > 0) & (depths[1] > 0)
    error = depths[1][valid] - depths[0][valid]
    expected = 0.005 * depths[0][valid] ** 2
    assert np.std(error / expected) == pytest.approx(1.0, abs=0.1)
