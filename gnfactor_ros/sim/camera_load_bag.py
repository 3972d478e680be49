"""A synthetic camera load bag: the real cell's camera traffic (3 x 640x480 at 30 Hz) on demand.

For load tests of the ingest path (bag_play -> camera_ingest): the front camera's colour,
aligned depth and both camera_infos, the other cameras' colour and camera_info, and latched
/instruction and /calibration, with the topics, types, QoS and frames of msgs_doc/topics.md.
The cameras are config/cameras.yaml's at the requested size, looking at a synthetic scene
(a checker-textured table top at z = 0 over a floor, and a red 10 cm block circling on it), so
the depth is geometrically consistent with the calibration and deprojects to a plausible cloud.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.data.calibration import Calibration, CameraCalibration
from gnfactor_ros.sim.cameras import CameraSpec, load_camera_rig

EPOCH_NS = 1_700_000_000 * 1_000_000_000
BLOCK_SIZE_M = 0.10
TABLE_XY = np.array([[-0.3, -0.7], [1.2, 0.7]])  # table top extent (base xy), floor beyond
FLOOR_Z = -0.75
BLOCK_CENTRE = np.array([0.45, 0.0])           # the block circles this table point (base xy)
BLOCK_RADIUS_M = 0.15
INSTRUCTION = 'put the red block in the box'


class _View:
    """Per-pixel rays of one camera hitting the table (z = 0) and the block top plane."""

    def __init__(self, camera: CameraSpec) -> None:
        self.camera = camera
        k = camera.intrinsics.matrix
        v, u = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)   # (H, W)
        rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1],
                         np.ones_like(u)], axis=-1)                           # (H, W, 3), z = 1
        transform = camera.camera_to_base
        self.origin = transform[:3, 3]
        self.world = rays @ transform[:3, :3].T                               # (H, W, 3)
        table_z, table_xy = self._plane(0.0)
        floor_z, _ = self._plane(FLOOR_Z)
        self.top_z, self.top_xy = self._plane(BLOCK_SIZE_M)
        on_table = np.isfinite(table_z) & np.all((table_xy > TABLE_XY[0])
                                                 & (table_xy < TABLE_XY[1]), axis=-1)
        self.table_z = np.where(on_table, table_z, floor_z)                   # (H, W) m
        checker = np.floor(table_xy[..., 0] / 0.05) + np.floor(table_xy[..., 1] / 0.05)
        wood = np.array([176.0, 134.0, 94.0]) * np.where(checker % 2 == 0, 1.0, 0.85)[..., None]
        floor = np.where(np.isfinite(floor_z)[..., None], [90.0, 90.0, 96.0], [200, 205, 210])
        self.table_rgb = np.where(on_table[..., None], wood, floor).astype(np.uint8)

    def _plane(self, height: float) -> tuple[np.ndarray, np.ndarray]:
        """Optical-axis depth (H, W) in m (inf: no hit) and the hit points' base xy (H, W, 2)."""
        dz = self.world[..., 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            t = (height - self.origin[2]) / dz                                # ray parameter
        t = np.where((t > 0) & np.isfinite(t), t, np.inf)
        xy = self.origin[:2] + self.world[..., :2] * np.where(np.isfinite(t), t, 0.0)[..., None]
        return t, xy                       # rays have unit z in the optical frame: t = depth

    def render(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """rgb8 (H, W, 3) and depth (H, W) uint16 mm (0 = no return) at time_s."""
        angle = 2.0 * np.pi * time_s / 4.0                                    # one turn in 4 s
        centre = BLOCK_CENTRE + BLOCK_RADIUS_M * np.array([np.cos(angle), np.sin(angle)])
        on_top = np.all(np.abs(self.top_xy - centre) < BLOCK_SIZE_M / 2, axis=-1)
        on_top &= np.isfinite(self.top_z)
        rgb = self.table_rgb.copy()
        rgb[on_top] = (200, 30, 30)
        depth = np.where(on_top, self.top_z, self.table_z)
        depth_mm = np.where(np.isfinite(depth) & (depth < 3.0), np.round(depth * 1e3), 0.0)
        return rgb, depth_mm.astype(np.uint16)


def write_camera_load_bag(path: Path, *, seconds: float, hz: float = 30.0, width: int = 640,
                          height: int = 480,
                          cameras: tuple[str, ...] = ('front', 'left', 'right')) -> Path:
    """Write the bag (a new rosbag2 folder) and return its path; `seconds * hz` frames."""
    if not seconds > 0 or not hz > 0:
        raise ValueError(f'load bag seconds={seconds}, hz={hz}: expected both > 0')
    rig = load_camera_rig().resized(width, height)
    views = [_View(rig[name]) for name in cameras]
    calibration = Calibration({v.camera.name: CameraCalibration(
        v.camera.frame_id, v.camera.intrinsics, v.camera.camera_to_base) for v in views})
    with BagWriter(Path(path)) as writer:
        for spec in topics.cell_topics():
            if spec.name in (topics.INSTRUCTION, topics.CALIBRATION):
                writer.add_topic(spec)
        for view in views:
            for spec in topics.camera_topics(view.camera.name, depth=view.camera.depth,
                                             segmentation=False):
                writer.add_topic(spec)
        writer.write(topics.INSTRUCTION, messages.string(INSTRUCTION), EPOCH_NS)
        writer.write(topics.CALIBRATION, messages.string(calibration.to_yaml()), EPOCH_NS)
        for frame in range(int(round(seconds * hz))):
            stamp = EPOCH_NS + int(round(frame * 1e9 / hz))
            for view in views:
                camera = view.camera
                rgb, depth_mm = view.render(frame / hz)
                info = messages.camera_info(camera.intrinsics, stamp, camera.frame_id)
                writer.write(topics.color_topic(camera.name),
                             messages.image(rgb, 'rgb8', stamp, camera.frame_id), stamp)
                writer.write(topics.color_info_topic(camera.name), info, stamp)
                if camera.depth:
                    writer.write(topics.depth_topic(camera.name),
                                 messages.image(depth_mm, '16UC1', stamp, camera.frame_id),
                                 stamp)
                    writer.write(topics.depth_info_topic(camera.name), info, stamp)
    return Path(path)
