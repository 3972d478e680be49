"""The cell calibration: per camera its optical frame, intrinsics and camera-to-base extrinsics.

tf2 is not available here, so the calibration travels as ONE YAML document: in a file under
config/ for a real cell, and as a latched std_msgs/String on /calibration in bags and on the
live graph. One message keeps all cameras consistent (no partial updates, no lookup of N
topics), is human readable in a bag, and carries the intrinsics next to the extrinsics that
were calibrated with them. Format:

    frame: base                       # the robot base frame (URDF root)
    cameras:
      front:
        frame_id: front_color_optical_frame
        width: 128
        height: 128
        K: [fx, 0, cx, 0, fy, cy, 0, 0, 1]           # row major, OpenCV pixel-centre convention
        camera_to_base: [16 numbers, row major]      # optical frame (z fwd, x right, y down)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import yaml

from gnfactor_ros.core.camera import CameraIntrinsics, validate_rigid_transform

BASE_FRAME = 'base'


@dataclass(frozen=True)
class CameraCalibration:
    frame_id: str
    intrinsics: CameraIntrinsics
    camera_to_base: np.ndarray          # (4, 4)


@dataclass(frozen=True)
class Calibration:
    cameras: dict[str, CameraCalibration]
    frame: str = BASE_FRAME

    def to_yaml(self) -> str:
        cameras = {}
        for name, cam in self.cameras.items():
            cameras[name] = {
                'frame_id': cam.frame_id, 'width': cam.intrinsics.width,
                'height': cam.intrinsics.height,
                'K': [round(float(v), 9) for v in cam.intrinsics.matrix.reshape(-1)],
                'camera_to_base': [round(float(v), 9) for v in cam.camera_to_base.reshape(-1)]}
        return yaml.safe_dump({'frame': self.frame, 'cameras': cameras}, sort_keys=False,
                              default_flow_style=None, width=100)

    @classmethod
    def from_yaml(cls, text: str) -> Calibration:
        data = yaml.safe_load(text)
        if not isinstance(data, dict) or not isinstance(data.get('cameras'), dict):
            raise ValueError('calibration YAML: expected a mapping with a "cameras" mapping')
        cameras = {}
        for name, entry in data['cameras'].items():
            missing = {'frame_id', 'width', 'height', 'K', 'camera_to_base'} - set(entry)
            if missing:
                raise ValueError(f'calibration camera {name!r}: missing {sorted(missing)}')
            k = np.asarray(entry['K'], dtype=np.float64)
            t = np.asarray(entry['camera_to_base'], dtype=np.float64)
            if k.size != 9 or t.size != 16:
                raise ValueError(f'calibration camera {name!r}: K has {k.size} numbers, '
                                 f'camera_to_base {t.size}; expected 9 and 16')
            cameras[name] = CameraCalibration(
                frame_id=str(entry['frame_id']),
                intrinsics=CameraIntrinsics.from_matrix(k.reshape(3, 3), width=entry['width'],
                                                        height=entry['height']),
                camera_to_base=validate_rigid_transform(t.reshape(4, 4), f'{name} camera_to_base'))
        return cls(cameras=cameras, frame=str(data.get('frame', BASE_FRAME)))
