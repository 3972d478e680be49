"""A generated tabletop RGB-D frame: the main job's and the benchmarks' input until bags exist.

A table plane with coloured boxes, ray-cast exactly (no rasterization error) from a pinhole camera
in the OpenCV optical convention. Pixels that see nothing get depth 0, as a RealSense reports no
return, so the frame also exercises the invalid-depth path of deprojection. Like a simulator, it
also gives a per-pixel object id map with a description per id (the sim_semantic teacher's input):
0 = background / no return (no description), 1 = the table, 2 + i = boxes[i].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from gnfactor_ros.core.scene import SceneConfig

# The table is laid out inside the scene box it is rendered for (fractions of the box's size),
# so the frame always lands in the voxel grid of the config it is voxelized with.
TABLE_TOP_FRACTION = 0.15        # table top height above the box's floor, in box heights
TABLE_HALF_FRACTION = (0.45, 0.55)
TABLE_COLOUR = (150, 110, 80)
BACKGROUND_ID = 0
TABLE_ID = 1
FIRST_BOX_ID = 2


@dataclass(frozen=True)
class Box:
    """An axis-aligned box resting somewhere in the base frame."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    colour: tuple[int, int, int]
    description: str = 'block'   # what a simulator would name it ('red block')


@dataclass(frozen=True)
class SyntheticFrame:
    """One RGB-D frame with its calibration."""

    rgb: np.ndarray              # (H, W, 3) uint8
    depth: np.ndarray            # (H, W) float32 metres along the optical axis, 0 = no return
    intrinsics: np.ndarray       # (3, 3)
    camera_to_base: np.ndarray   # (4, 4)
    boxes: tuple[Box, ...]
    segmentation: np.ndarray | None = None          # (H, W) int32 object ids, see module doc
    descriptions: Mapping[int, str] | None = None   # object id -> description (no id 0)


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-base transform of an OpenCV camera at eye looking at target, z up."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    transform = np.eye(4)
    transform[:3, :3] = np.stack([right, down, forward], axis=1)
    transform[:3, 3] = eye
    return transform


def pinhole_intrinsics(width: int, height: int, horizontal_fov_deg: float) -> np.ndarray:
    """(3, 3) intrinsics, square pixels, principal point at the image centre (OpenCV / ROS:
    integer pixel coordinates are pixel centres, so the centre is (W - 1) / 2)."""
    focal = 0.5 * width / np.tan(np.radians(horizontal_fov_deg) / 2)
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2],
                     [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class TableLayout:
    """Where the table sits inside a scene box, and where the front camera looks from."""

    centre_xy: tuple[float, float]
    half_extent: tuple[float, float]
    top_z: float
    eye: tuple[float, float, float]
    target: tuple[float, float, float]

    @classmethod
    def for_scene(cls, scene: SceneConfig) -> TableLayout:
        lo, hi = np.asarray(scene.bounds_min), np.asarray(scene.bounds_max)
        size, centre = hi - lo, (lo + hi) / 2
        top_z = float(lo[2] + TABLE_TOP_FRACTION * size[2])
        target = (float(centre[0]), float(centre[1]), top_z)
        # In front of the box (+x), above the table: the paper-like front camera.
        eye = (float(centre[0] + 0.85 * size[0]), float(centre[1]), top_z + 0.55 * size[2])
        half = (TABLE_HALF_FRACTION[0] * size[0], TABLE_HALF_FRACTION[1] * size[1])
        return cls(centre_xy=(float(centre[0]), float(centre[1])), half_extent=half,
                   top_z=top_z, eye=eye, target=target)


def default_boxes(layout: TableLayout, seed: int = 0) -> tuple[Box, ...]:
    """Three coloured blocks at random spots on the table."""
    rng = np.random.default_rng(seed)
    colours = ((220, 40, 40), (40, 180, 60), (40, 80, 220))
    names = ('red block', 'green block', 'blue block')
    (cx, cy), (hx, hy) = layout.centre_xy, layout.half_extent
    boxes = []
    for colour, name in zip(colours, names):
        half = tuple(rng.uniform(0.02, 0.06, size=3))
        centre = (cx + rng.uniform(-0.65, 0.45) * hx, cy + rng.uniform(-0.55, 0.55) * hy,
                  layout.top_z + half[2])
        boxes.append(Box(centre=centre, half_size=half, colour=colour, description=name))
    return tuple(boxes)


def _ray_box_distance(origin: np.ndarray, dirs: np.ndarray, box: Box) -> np.ndarray:
    """Slab test: distance along each unit ray to the box, inf where missed.  # (P,)"""
    lo = np.asarray(box.centre) - np.asarray(box.half_size)
    hi = np.asarray(box.centre) + np.asarray(box.half_size)
    with np.errstate(divide='ignore', invalid='ignore'):
        t0 = (lo - origin) / dirs                                   # (P, 3)
        t1 = (hi - origin) / dirs
    t_near = np.nanmax(np.minimum(t0, t1), axis=1)
    t_far = np.nanmin(np.maximum(t0, t1), axis=1)
    hit = (t_far >= t_near) & (t_far > 0)
    return np.where(hit, np.maximum(t_near, 0.0), np.inf)


def render_tabletop(width: int = 128, height: int = 128, *, seed: int = 0,
                    scene: SceneConfig | None = None,
                    horizontal_fov_deg: float = 60.0) -> SyntheticFrame:
    """Ray-cast the table and its boxes, laid out in `scene`'s box, from a front camera.

    scene defaults to SceneConfig() (the paper's RLBench bounds).
    """
    if width <= 0 or height <= 0:
        raise ValueError(f'image size {width}x{height}: expected positive width and height')
    layout = TableLayout.for_scene(scene or SceneConfig())
    intrinsics = pinhole_intrinsics(width, height, horizontal_fov_deg)
    camera_to_base = look_at(np.asarray(layout.eye, float), np.asarray(layout.target, float))
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    pixels = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)      # (P, 3)
    dirs_camera = pixels @ np.linalg.inv(intrinsics).T                      # z = 1
    dirs_base = dirs_camera @ camera_to_base[:3, :3].T
    z_per_metre = 1.0 / np.linalg.norm(dirs_base, axis=1)                   # optical z per metre
    dirs_base *= z_per_metre[:, None]
    origin = camera_to_base[:3, 3]

    distance = np.full(len(pixels), np.inf)
    colour = np.zeros((len(pixels), 3), np.uint8)
    segmentation = np.full(len(pixels), BACKGROUND_ID, np.int32)
    with np.errstate(divide='ignore', invalid='ignore'):
        t_table = (layout.top_z - origin[2]) / dirs_base[:, 2]
    hit_point = origin + t_table[:, None] * dirs_base
    offset = np.abs(hit_point[:, :2] - np.asarray(layout.centre_xy))       # (P, 2)
    on_table = ((t_table > 0) & (offset[:, 0] <= layout.half_extent[0])
                & (offset[:, 1] <= layout.half_extent[1]))
    distance[on_table] = t_table[on_table]
    colour[on_table] = TABLE_COLOUR
    segmentation[on_table] = TABLE_ID
    boxes = default_boxes(layout, seed)
    descriptions = {TABLE_ID: 'table'}
    for index, box in enumerate(boxes):
        t_box = _ray_box_distance(origin, dirs_base, box)
        closer = t_box < distance
        distance[closer] = t_box[closer]
        colour[closer] = box.colour
        segmentation[closer] = FIRST_BOX_ID + index
        descriptions[FIRST_BOX_ID + index] = box.description
    depth = np.where(np.isfinite(distance), distance * z_per_metre, 0.0).astype(np.float32)
    return SyntheticFrame(rgb=colour.reshape(height, width, 3), depth=depth.reshape(height, width),
                          intrinsics=intrinsics, camera_to_base=camera_to_base, boxes=boxes,
                          segmentation=segmentation.reshape(height, width),
                          descriptions=descriptions)
