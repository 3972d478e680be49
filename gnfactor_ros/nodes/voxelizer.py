"""voxelizer: the base-frame cloud -> the policy's (10, N, N, N) voxel grid, as a PointCloud2.

Thin over gnfactor_ros.suite.voxelizer_node. Subscribes /gnfactor/front/points, publishes
/gnfactor/voxel_grid (occupied voxels, same stamp, frame base; gnfactor_ros.data.clouds) over
the scene of `model_config`, and that scene once on the latched /gnfactor/voxel_scene (JSON: N,
bounds, channel order) for the policy to check. Latest cloud only: superseded clouds count as
frames_dropped.
"""

from __future__ import annotations

import sys

from gnfactor_ros.data.clouds import POINT_CLOUD2
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.data import messages
from gnfactor_ros.data.protocol import POINTS, VOXEL_GRID, VOXEL_SCENE
from gnfactor_ros.suite.voxelizer_node import VoxelizerConfig, VoxelizerStage


class VoxelizerNode(SuiteNode):
    def __init__(self) -> None:
        super().__init__('voxelizer', VoxelizerConfig)
        try:
            self.stage = VoxelizerStage(self.config, self.health)
        except (ValueError, FileNotFoundError) as error:
            raise StartupError(str(error)) from None
        self._grid = self.raw_publisher(VOXEL_GRID, POINT_CLOUD2, qos.SENSOR)
        # Latched before the first grid: a policy that starts later still gets it.
        self._scene = self.raw_publisher(VOXEL_SCENE, messages.STRING, qos.LATCHED)
        self._scene(self.stage.scene_msg())
        kick = self.process_on_input(self._process, where=POINTS,
                                     backstop_period_s=self.config.process_period_s)

        def on_cloud(msg: object) -> None:
            self.stage.on_cloud(msg)
            kick()
        self.raw_subscription(POINTS, POINT_CLOUD2, qos.SENSOR, on_cloud)
        scene = self.stage.scene
        self.get_logger().info(f'{POINTS} -> {VOXEL_GRID}: {scene.voxel_size}^3 voxels over '
                               f'{scene.bounds_min}..{scene.bounds_max} ({scene.channel_order})')

    def _process(self) -> None:
        grid = self.stage.step()
        if grid is not None:
            self._grid(grid)


def main(args: list[str] | None = None) -> int:
    return run_node(VoxelizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
