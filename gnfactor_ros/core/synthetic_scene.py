"""A generated tabletop RGB-D frame: the main job's and the benchmarks' input until bags exist.

A table plane with coloured boxes, ray-cast exactly (no rasterization error) from a pinhole camera
in the OpenCV optical convention. Pixels that see nothing get depth 0, as a RealSense reports no
return, so the frame also exercises the invalid-depth path of deprojection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TABLE_HEIGHT = 0.75          # metres, table top in the base frame (RLBench-like cell)
TABLE_HALF_EXTENT = (0.45, 0.55)
TABLE_COLOUR = (150, 110, 80)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box resting somewhere in the base frame."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    colour: tuple[int, int, int]


@dataclass(frozen=True)
class SyntheticFrame:
    """One RGB-D frame with its calibration."""

    rgb: np.ndarray              # (H, W, 3) uint8
    depth: np.ndarray            # (H, W) float32 metres along the optical axis, 0 = no return
    intrinsics: np.ndarray       # (3, 3)
    camera_to_base: np.ndarray   # (4, 4)
    boxes: tuple[Box, ...]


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


def default_boxes(seed: int = 0) -> tuple[Box, ...]:
    """Three coloured blocks at random spots on the table."""
    rng = np.random.default_rng(seed)
    colours = ((220, 40, 40), (40, 180, 60), (40, 80, 220))
    boxes = []
    for colour in colours:
        half = tuple(rng.uniform(0.02, 0.06, size=3))
        centre = (rng.uniform(-0.1, 0.4), rng.uniform(-0.3, 0.3), TABLE_HEIGHT + half[2])
        boxes.append(Box(centre=centre, half_size=half, colour=colour))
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
                    eye: tuple[float, float, float] = (1.05, 0.0, 1.3),
                    target: tuple[float, float, float] = (0.2, 0.0, 0.75),
                    horizontal_fov_deg: float = 60.0) -> SyntheticFrame:
    """Ray-cast the table and its boxes from a front camera."""
    if width <= 0 or height <= 0:
        raise ValueError(f'image size {width}x{height}: expected positive width and height')
    intrinsics = pinhole_intrinsics(width, height, horizontal_fov_deg)
    camera_to_base = look_at(np.asarray(eye, float), np.asarray(target, float))
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    pixels = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)      # (P, 3)
    dirs_camera = pixels @ np.linalg.inv(intrinsics).T                      # z = 1
    dirs_base = dirs_camera @ camera_to_base[:3, :3].T
    z_per_metre = 1.0 / np.linalg.norm(dirs_base, axis=1)                   # optical z per metre
    dirs_base *= z_per_metre[:, None]
    origin = camera_to_base[:3, 3]

    distance = np.full(len(pixels), np.inf)
    colour = np.zeros((len(pixels), 3), np.uint8)
    with np.errstate(divide='ignore', invalid='ignore'):
        t_table = (TABLE_HEIGHT - origin[2]) / dirs_base[:, 2]
    hit_point = origin + t_table[:, None] * dirs_base
    on_table = ((t_table > 0) & (np.abs(hit_point[:, 0] - 0.2) <= TABLE_HALF_EXTENT[0])
                & (np.abs(hit_point[:, 1]) <= TABLE_HALF_EXTENT[1]))
    distance[on_table] = t_table[on_table]
    colour[on_table] = TABLE_COLOUR
    boxes = default_boxes(seed)
    for box in boxes:
        t_box = _ray_box_distance(origin, dirs_base, box)
        closer = t_box < distance
        distance[closer] = t_box[closer]
        colour[closer] = box.colour
    depth = np.where(np.isfinite(distance), distance * z_per_metre, 0.0).astype(np.float32)
    return SyntheticFrame(rgb=colour.reshape(height, width, 3), depth=depth.reshape(height, width),
                          intrinsics=intrinsics, camera_to_base=camera_to_base, boxes=boxes)
