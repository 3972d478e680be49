"""camera_ingest: RGB-D frames of one camera -> a coloured point cloud in the robot base frame.

Thin over gnfactor_ros.suite.camera_ingest. Subscribes /<camera>/color/image_raw,
/<camera>/aligned_depth_to_color/image_raw and its camera_info (sensor QoS) and the latched
/calibration; publishes /gnfactor/front/points (sensor_msgs/PointCloud2, frame base, stamped
with the colour image). Callbacks only validate and store; a timer processes the newest
synchronized frame, so a slow ingest drops old frames (counted) instead of queueing them.
Images and camera_info of another frame_id than the configured camera's are rejected
(wrong_frame). Inputs that do not come (no camera driver) are named in a throttled log line.
"""

from __future__ import annotations

import sys
from typing import Callable

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.clouds import POINT_CLOUD2
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.suite.camera_ingest import CameraIngest, CameraIngestConfig
from gnfactor_ros.data.protocol import POINTS
from gnfactor_ros.suite.waiting import Expected, InputWatch


class CameraIngestNode(SuiteNode):
    def __init__(self) -> None:
        super().__init__('camera_ingest', CameraIngestConfig)
        cfg = self.config
        try:
            self.ingest = CameraIngest(cfg, self.health)
        except (ValueError, FileNotFoundError) as error:
            raise StartupError(str(error)) from None
        self._points = self.raw_publisher(POINTS, POINT_CLOUD2, qos.SENSOR)
        camera = cfg.camera
        # What a cell without its camera driver (or with another camera name) waits for, said.
        expected = {'colour': Expected(f'camera {camera!r} colour on '
                                       f'{topics.color_topic(camera)}'),
                    'depth': Expected(f'its aligned depth on {topics.depth_topic(camera)}'),
                    'info': Expected(f'its camera_info on {topics.depth_info_topic(camera)}')}
        if not cfg.calibration_file:
            expected['calibration'] = Expected(
                f'the latched calibration on {topics.CALIBRATION} or a calibration_file',
                latched=True)
        self.waiting = InputWatch(expected, self.now_ns() * 1e-9)
        self._kick = self.process_on_input(self._process, where='sync',
                                           backstop_period_s=cfg.process_period_s)
        self.raw_subscription(topics.color_topic(camera), messages.IMAGE, qos.SENSOR,
                              self._arrived('colour', lambda m: self.ingest.on_color(
                                  m, self.now_ns())))
        self.raw_subscription(topics.depth_topic(camera), messages.IMAGE, qos.SENSOR,
                              self._arrived('depth', lambda m: self.ingest.on_depth(
                                  m, self.now_ns())))
        self.raw_subscription(topics.depth_info_topic(camera), messages.CAMERA_INFO, qos.SENSOR,
                              self._arrived('info', self.ingest.on_camera_info))
        self.raw_subscription(topics.CALIBRATION, messages.STRING, qos.LATCHED,
                              self._arrived('calibration', self.ingest.on_calibration))
        self.create_timer(1.0, lambda: self.say_waiting(self.waiting, self.now_ns() * 1e-9))
        source = cfg.calibration_file or topics.CALIBRATION
        self.get_logger().info(f'camera {camera!r} -> {POINTS}, calibration from {source}')

    def _arrived(self, key: str, callback: Callable[[object], None]) -> Callable[[object], None]:
        """`callback`, after noting that input `key` arrived (even if it is then rejected:
        it is not missing, it is wrong, and that is said by its rejection); then the frame
        pairing runs (process_on_input)."""
        def on_message(msg: object) -> None:
            if key in self.waiting.expected:
                self.waiting.seen(key, self.now_ns() * 1e-9)
            callback(msg)
            self._kick()
        return on_message

    def _process(self) -> None:
        cloud = self.ingest.step()
        if cloud is not None:
            self._points(cloud)


def main(args: list[str] | None = None) -> int:
    return run_node(CameraIngestNode, args)


if __name__ == '__main__':
    sys.exit(main())
