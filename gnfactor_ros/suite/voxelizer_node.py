"""The voxelizer node's logic: a base-frame cloud -> the policy's voxel grid, as a cloud.

The scene bounds, voxel count and channel order come from the model config (`model_config`:
'cpu', 'paper' or a YAML path), the one the policy runs, so the grid always fits the model. The
node keeps only the latest cloud; a cloud superseded before it was voxelized counts as
'frames_dropped'. The scene itself (N, bounds, channel order) is stated once, on the latched
scene topic (`scene_msg`), so the policy can refuse grids of another scene by name. The
voxelization is the keyframe pipeline's CloudToGrid stage
(suite.keyframe_pipeline), the one evaluation runs; this class only converts the messages.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from gnfactor_ros.core.device import resolve_device
from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.data import messages
from gnfactor_ros.data.clouds import cloud_to_points, scene_text, sparse_to_cloud
from gnfactor_ros.model.config import load_config
from gnfactor_ros.suite.health import Health
from gnfactor_ros.suite.keyframe_pipeline import CloudToGrid
from gnfactor_ros.core.params import param
from gnfactor_ros.core.rejection import Rejected


@dataclass(frozen=True)
class VoxelizerConfig:
    model_config: str = param("model config with the scene bounds: 'cpu', 'paper' or a path")
    device: str = param("torch device of the voxelizer: 'cpu' or 'cuda'")
    process_period_s: float = param('backstop: the latest cloud is voxelized on arrival and '
                                    'at least this often')

    def __post_init__(self) -> None:
        if self.device.split(':')[0] not in ('cpu', 'cuda'):
            raise ValueError(f"device={self.device!r}: expected 'cpu' or 'cuda[:n]'")
        if not self.process_period_s > 0:
            raise ValueError(f'process_period_s={self.process_period_s}: expected > 0')


class VoxelizerStage:
    """Latest cloud in, grid cloud out (see the module docstring)."""

    def __init__(self, config: VoxelizerConfig, health: Health | None = None) -> None:
        self.config = config
        self.health = health or Health('voxelizer')
        self.scene: SceneConfig = load_config(config.model_config).scene
        self.cloud_to_grid = CloudToGrid(self.scene, device=resolve_device(config.device))
        self._latest: object | None = None

    def scene_msg(self) -> object:
        """std_msgs/String of the grid contract (data.clouds.scene_text), for the latched topic."""
        return messages.string(scene_text(self.scene))

    def on_cloud(self, msg: object) -> None:
        if self._latest is not None:
            self.health.count('frames_dropped')
        self._latest = msg

    def step(self) -> object | None:
        """The grid cloud of the latest unprocessed cloud (same stamp, frame base), or None."""
        msg, self._latest = self._latest, None
        if msg is None:
            return None
        return self.voxelize(msg)

    def voxelize(self, msg: object) -> object:
        if msg.header.frame_id not in ('', 'base'):
            raise Rejected('bad_frame', f'cloud frame_id {msg.header.frame_id!r}: expected '
                           '"base" (camera_ingest deprojects into the robot base frame)')
        start = time.perf_counter()
        points, colors = cloud_to_points(msg)                    # (M, 3) float32, (M, 3) uint8
        # The occupied voxels only: the message holds one point per voxel, so the dense grid
        # (40 MB at 100^3) is never built here.
        voxels = self.cloud_to_grid.voxelize_sparse(points, colors)   # Rejected 'bad_cloud'
        grid = sparse_to_cloud(voxels, self.scene, messages.stamp_ns(msg), 'base')
        self.health.latency('voxelize', time.perf_counter() - start)
        self.health.count('grids')
        self.health.count('points_out_of_bounds', voxels.num_out_of_bounds)
        return grid
