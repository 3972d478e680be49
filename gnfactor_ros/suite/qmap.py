"""RViz markers of one prediction: the best translation voxels and the predicted pose.

A CUBE_LIST (ns 'qmap') with one voxel-sized cube per top-k translation voxel, coloured by its
softmax probability relative to the best one (blue = low, red = the argmax), and three arrows
(ns 'keyframe': the predicted gripper pose's x, y, z axes in red, green, blue). Frame base,
stamped with the observation, fixed ids so each prediction replaces the previous one.
"""

from __future__ import annotations

import numpy as np

from gnfactor_ros.core.rotation import quaternion_to_matrix
from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.data.messages import header, TYPESTORE
from gnfactor_ros.model.policy import PredictedKeyframe

MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'
_T = TYPESTORE.types
_MARKER = _T['visualization_msgs/msg/Marker']
AXIS_LENGTH_M = 0.1


def _point(p: np.ndarray) -> object:
    return _T['geometry_msgs/msg/Point'](x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _colour(r: float, g: float, b: float, a: float = 1.0) -> object:
    return _T['std_msgs/msg/ColorRGBA'](r=float(r), g=float(g), b=float(b), a=float(a))


def _marker(ns: str, marker_id: int, kind: int, stamp_ns: int, scale: tuple[float, ...],
            colour: object, points: list, colours: list) -> object:
    identity = _T['geometry_msgs/msg/Pose'](
        position=_point(np.zeros(3)),
        orientation=_T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    return _MARKER(
        header=header(stamp_ns, 'base'), ns=ns, id=marker_id, type=kind, action=_MARKER.ADD,
        pose=identity, scale=_T['geometry_msgs/msg/Vector3'](x=scale[0], y=scale[1],
                                                             z=scale[2]),
        color=colour, lifetime=_T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
        frame_locked=False, points=points, colors=colours, texture_resource='',
        texture=_T['sensor_msgs/msg/CompressedImage'](
            header=header(0), format='', data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text='', mesh_resource='',
        mesh_file=_T['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def qmap_markers(prediction: PredictedKeyframe, scene: SceneConfig, stamp_ns: int) -> object:
    """The MarkerArray of one prediction (module docstring)."""
    scores = np.asarray(prediction.top_voxel_scores, dtype=np.float64)      # (k,)
    relative = scores / max(float(scores.max()), 1e-12) if len(scores) else scores
    cubes = _marker('qmap', 0, _MARKER.CUBE_LIST, stamp_ns, tuple(map(float, scene.resolution)),
                    _colour(1.0, 1.0, 1.0, 0.8),
                    [_point(c) for c in prediction.top_voxel_centres],
                    [_colour(s, 0.2, 1.0 - s, 0.8) for s in relative])
    rotation = quaternion_to_matrix(np.asarray(prediction.quaternion_xyzw))  # (3, 3)
    start = np.asarray(prediction.position, dtype=np.float64)                # (3,)
    arrows = [_marker('keyframe', axis, _MARKER.ARROW, stamp_ns, (0.008, 0.016, 0.02),
                      _colour(*np.eye(3)[axis]),
                      [_point(start), _point(start + AXIS_LENGTH_M * rotation[:, axis])], [])
              for axis in range(3)]
    return _T[MARKER_ARRAY](markers=[cubes, *arrows])
