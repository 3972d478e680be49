"""The simulated cell's cameras from config/cameras.yaml: intrinsics, extrinsics, the orbit views.

A camera is an ideal pinhole (square pixels, no distortion) placed by a position and a look-at
point in the robot base frame. Intrinsics follow the OpenCV / ROS camera_info convention that
gnfactor_ros.core.camera deprojects with: integer pixel coordinates are pixel centres, so a
centred principal point is ((W - 1) / 2, (H - 1) / 2); MuJoCo renders with the same geometry
(its image plane spans the pixel edges, [-W/2, W/2] in pixel units, for the vertical fovy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gnfactor_ros.core.camera import CameraIntrinsics
from gnfactor_ros.core.config_loader import check_keys
from gnfactor_ros.core.scene import ConfigError, require
from gnfactor_ros.paths import config_dir
from gnfactor_ros.sim.config import read_yaml

ROLES = ('policy', 'side', 'orbit')


def look_at_rotation(position: np.ndarray, target: np.ndarray,
                     world_up: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) of the OpenCV optical frame (columns x right, y down, z forward)."""
    forward = np.asarray(target, np.float64) - np.asarray(position, np.float64)
    norm = np.linalg.norm(forward)
    if norm < 1e-9:
        raise ValueError(f'camera position {list(position)} equals its look-at point')
    forward /= norm
    down = -np.asarray(world_up, np.float64)
    down = down - forward * float(down @ forward)
    if np.linalg.norm(down) < 1e-6:
        raise ValueError(f'camera at {list(position)} looks along world_up {list(world_up)}: '
                         'expected a view direction not parallel to it')
    down /= np.linalg.norm(down)
    right = np.cross(down, forward)
    return np.stack([right, down, forward], axis=1)  # (3, 3)


@dataclass(frozen=True)
class CameraSpec:
    """One camera: where it is, what it looks at, its image size and what it renders."""

    name: str
    role: str
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    world_up: tuple[float, float, float]
    fovy_deg: float
    width: int
    height: int
    depth: bool = False

    def __post_init__(self) -> None:
        require(self.role in ROLES, f'camera {self.name}: role {self.role!r}, expected {ROLES}')
        require(0.0 < self.fovy_deg < 170.0,
                f'camera {self.name}: fovy_deg={self.fovy_deg}, expected in (0, 170)')
        require(self.width >= 8 and self.height >= 8,
                f'camera {self.name}: {self.width}x{self.height}, expected at least 8x8')
        look_at_rotation(np.array(self.position), np.array(self.look_at),
                         np.array(self.world_up))

    @property
    def focal_px(self) -> float:
        return 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2.0)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        f = self.focal_px
        return CameraIntrinsics(width=self.width, height=self.height, fx=f, fy=f,
                                cx=(self.width - 1) / 2.0, cy=(self.height - 1) / 2.0)

    @property
    def camera_to_base(self) -> np.ndarray:
        """(4, 4) rigid transform of the optical frame into the robot base frame."""
        transform = np.eye(4)
        transform[:3, :3] = look_at_rotation(np.array(self.position), np.array(self.look_at),
                                             np.array(self.world_up))
        transform[:3, 3] = self.position
        return transform

    @property
    def frame_id(self) -> str:
        """The optical frame's name on the wire (RealSense style)."""
        return f'{self.name}_color_optical_frame'


@dataclass(frozen=True)
class DepthModel:
    """How depth is reported: the valid range and an optional RealSense-like noise model."""

    min_m: float = 0.05
    max_m: float = 3.0
    noise: bool = False
    sigma_at_1m_m: float = 0.001
    dropout: float = 0.0

    def __post_init__(self) -> None:
        require(0.0 < self.min_m < self.max_m,
                f'depth min_m={self.min_m}, max_m={self.max_m}: expected 0 < min < max')
        require(self.sigma_at_1m_m >= 0.0 and 0.0 <= self.dropout < 1.0,
                f'depth noise sigma_at_1m_m={self.sigma_at_1m_m}, dropout={self.dropout}: '
                'expected sigma >= 0 and dropout in [0, 1)')


@dataclass(frozen=True)
class CameraRig:
    """All cameras of the cell, in a fixed order: policy camera, side cameras, orbit views."""

    cameras: tuple[CameraSpec, ...]
    depth: DepthModel = DepthModel()

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        require(len(set(names)) == len(names), f'camera names {names}: expected distinct')
        require(sum(c.role == 'policy' for c in self.cameras) == 1,
                f'cameras {names}: expected exactly one with depth (the policy camera)')

    def __getitem__(self, name: str) -> CameraSpec:
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise KeyError(f'camera {name!r}: expected one of {[c.name for c in self.cameras]}')

    @property
    def policy(self) -> CameraSpec:
        return next(c for c in self.cameras if c.role == 'policy')

    def by_role(self, *roles: str) -> tuple[CameraSpec, ...]:
        return tuple(c for c in self.cameras if c.role in roles)

    def resized(self, width: int, height: int) -> CameraRig:
        """The same rig at another resolution (same fovy, so the same view)."""
        return replace(self, cameras=tuple(replace(c, width=width, height=height)
                                           for c in self.cameras))

    def with_orbit(self, count: int) -> CameraRig:
        """Keep only the first `count` orbit views (0 drops them: faster demos without field)."""
        orbit = self.by_role('orbit')
        require(0 <= count <= len(orbit), f'orbit count {count}: expected 0..{len(orbit)}')
        keep = set(c.name for c in orbit[:count])
        return replace(self, cameras=tuple(c for c in self.cameras
                                           if c.role != 'orbit' or c.name in keep))


def _orbit(start: CameraSpec, count: int, span: float, fovy: float) -> list[CameraSpec]:
    centre = np.array(start.look_at)
    up = np.array(start.world_up)
    offset = np.array(start.position) - centre
    height = float(offset @ up)
    radial = offset - height * up
    radius = float(np.linalg.norm(radial))
    require(radius > 1e-3, f'orbit start camera {start.name} is on the look-at axis')
    e1 = radial / radius
    e2 = np.cross(up, e1)  # +azimuth turns from +x towards +y
    views = []
    for i in range(1, count + 1):
        angle = span * i / count
        position = centre + height * up + radius * (math.cos(angle) * e1 + math.sin(angle) * e2)
        views.append(replace(start, name=f'orbit_{i - 1:02d}', role='orbit', depth=False,
                             position=tuple(float(v) for v in position), fovy_deg=fovy))
    return views


def load_camera_rig(path: Path | None = None) -> CameraRig:
    """The rig of config/cameras.yaml (or `path`); unknown keys are rejected by name."""
    path = Path(path) if path is not None else config_dir() / 'cameras.yaml'
    raw = read_yaml(path)
    check_keys(raw, {'resolution', 'world_up', 'look_at', 'cameras', 'orbit', 'depth'}, str(path))
    size = raw.get('resolution', {'width': 128, 'height': 128})
    check_keys(size, {'width', 'height'}, f'{path}: resolution')
    up = tuple(float(v) for v in raw.get('world_up', (0.0, 0.0, 1.0)))
    default_target = tuple(float(v) for v in raw['look_at'])
    cameras = []
    for name, entry in raw['cameras'].items():
        check_keys(entry, {'position', 'look_at', 'fovy_deg', 'depth'}, f'{path}: cameras.{name}')
        has_depth = bool(entry.get('depth', False))
        cameras.append(CameraSpec(
            name=name, role='policy' if has_depth else 'side',
            position=tuple(float(v) for v in entry['position']),
            look_at=tuple(float(v) for v in entry.get('look_at', default_target)),
            world_up=up, fovy_deg=float(entry['fovy_deg']), width=int(size['width']),
            height=int(size['height']), depth=has_depth))
    orbit = raw.get('orbit')
    if orbit:
        check_keys(orbit, {'count', 'span_rad', 'start', 'fovy_deg'}, f'{path}: orbit')
        start = next((c for c in cameras if c.name == orbit['start']), None)
        if start is None:
            raise ConfigError(f'{path}: orbit.start={orbit["start"]!r}, expected one of '
                              f'{[c.name for c in cameras]}')
        cameras += _orbit(start, int(orbit['count']), float(orbit['span_rad']),
                          float(orbit.get('fovy_deg', start.fovy_deg)))
    depth = raw.get('depth', {})
    check_keys(depth, {'min_m', 'max_m', 'noise'}, f'{path}: depth')
    noise = depth.get('noise', {})
    check_keys(noise, {'enabled', 'sigma_at_1m_m', 'dropout'}, f'{path}: depth.noise')
    model = DepthModel(min_m=float(depth.get('min_m', 0.05)), max_m=float(depth.get('max_m', 3.0)),
                       noise=bool(noise.get('enabled', False)),
                       sigma_at_1m_m=float(noise.get('sigma_at_1m_m', 0.001)),
                       dropout=float(noise.get('dropout', 0.0)))
    return CameraRig(cameras=tuple(cameras), depth=model)
