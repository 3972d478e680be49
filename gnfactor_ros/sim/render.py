"""Offscreen rendering of the cell's cameras: RGB, depth in metres, per-pixel object ids.

MuJoCo's depth pass returns the optical-axis distance z (what a RealSense's aligned depth is),
so deprojecting it with the camera's intrinsics and camera_to_base (gnfactor_ros.core.camera)
gives the rendered surfaces' positions in the base frame. Depth outside the configured range,
and the sky, read 0 = no return, as on the real sensor; the optional noise model adds axial
Gaussian noise growing with z^2 (stereo matching) and random dropouts. Segmentation maps each
pixel to the object that owns the visible geom (CompiledScene.object_of_geom), 0 = nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.sim.cameras import CameraRig, CameraSpec
from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import CompiledScene

MAX_DEPTH_MM = 65535


@dataclass(frozen=True)
class CameraImages:
    """What one camera saw at one instant."""

    camera: CameraSpec
    rgb: np.ndarray                     # (H, W, 3) uint8
    depth: np.ndarray | None = None     # (H, W) float32 metres, 0 = no return
    segmentation: np.ndarray | None = None  # (H, W) int32 object ids, 0 = nothing


def depth_to_millimetres(depth: np.ndarray) -> np.ndarray:
    """RealSense 16UC1: (H, W) float metres -> uint16 millimetres, 0 stays 0 (no return)."""
    d = np.asarray(depth)
    if d.ndim != 2 or not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f'depth {d.dtype} {d.shape}: expected a (H, W) float image in metres')
    mm = np.rint(np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0)
    mm[(mm < 0) | (mm > MAX_DEPTH_MM)] = 0
    return mm.astype(np.uint16)  # (H, W)


class CellRenderer:
    """Renders any camera of the rig from an MjData; one GL context per image size."""

    def __init__(self, scene: CompiledScene, rig: CameraRig, *, seed: int = 0) -> None:
        self.scene = scene
        self.rig = rig
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._rng = np.random.default_rng(seed)
        self._camera_ids = {c.name: scene.model.camera(c.name).id for c in rig.cameras}

    def reseed(self, seed: int) -> None:
        """Restart the depth-noise generator (the cell does it per episode seed)."""
        self._rng = np.random.default_rng(seed)

    def _renderer(self, camera: CameraSpec) -> mujoco.Renderer:
        key = (camera.width, camera.height)
        if key not in self._renderers:
            self._renderers[key] = mujoco.Renderer(self.scene.model, height=camera.height,
                                                   width=camera.width)
        return self._renderers[key]

    def render(self, data: mujoco.MjData, camera: str | CameraSpec, *, depth: bool = False,
               segmentation: bool = False) -> CameraImages:
        """RGB (+ depth, + segmentation) of one camera at the state in `data`."""
        spec = self.rig[camera] if isinstance(camera, str) else camera
        if spec.name not in self._camera_ids:
            raise KeyError(f'camera {spec.name!r} is not in the compiled scene: expected one of '
                           f'{sorted(self._camera_ids)}')
        renderer = self._renderer(spec)
        renderer.update_scene(data, camera=self._camera_ids[spec.name])
        rgb = renderer.render().copy()
        metres = None
        if depth:
            renderer.enable_depth_rendering()
            metres = self._depth_model(renderer.render().copy())
            renderer.disable_depth_rendering()
        ids = None
        if segmentation:
            renderer.enable_segmentation_rendering()
            raw = renderer.render()
            renderer.disable_segmentation_rendering()
            ids = self._object_ids(raw)
        return CameraImages(camera=spec, rgb=rgb, depth=metres, segmentation=ids)

    def _depth_model(self, z: np.ndarray) -> np.ndarray:
        model = self.rig.depth
        z = z.astype(np.float32)
        if model.noise:
            sigma = model.sigma_at_1m_m * z.astype(np.float64) ** 2
            z = (z + self._rng.normal(size=z.shape) * sigma).astype(np.float32)
            if model.dropout > 0:
                z[self._rng.random(z.shape) < model.dropout] = 0.0
        z[(z < model.min_m) | (z > model.max_m)] = 0.0
        return z  # (H, W)

    def _object_ids(self, raw: np.ndarray) -> np.ndarray:
        objid, objtype = raw[..., 0], raw[..., 1]
        is_geom = (objtype == int(mujoco.mjtObj.mjOBJ_GEOM)) & (objid >= 0)
        ids = np.zeros(objid.shape, dtype=np.int32)
        ids[is_geom] = self.scene.object_of_geom[objid[is_geom]]
        return ids  # (H, W)

    def close(self) -> None:
        """Free the GL contexts (also done at garbage collection, but not at interpreter exit)."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown: GL may already be gone)
            pass
