"""Standard ROS 2 messages built and read without rclpy, through rosbags' Jazzy typestore.

Only gnfactor_ros/ros/ and gnfactor_ros/nodes/ may import rclpy or *_msgs packages, so bags are
written from rosbags' own message classes: they serialize to the same CDR bytes rclpy publishes
(sensor_msgs/msg/Image etc., up to alignment padding, which CDR leaves unspecified). The
decoders below only read field names and array contents, so they accept rclpy messages too.
"""

from __future__ import annotations

import struct

import numpy as np
from rosbags.typesys import get_typestore, Stores

from gnfactor_ros.core.camera import CameraIntrinsics

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types
IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
JOINT_STATE = 'sensor_msgs/msg/JointState'
STRING = 'std_msgs/msg/String'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
_CHANNELS = {'rgb8': (3, np.uint8), 'bgr8': (3, np.uint8), 'mono8': (1, np.uint8),
             '16UC1': (1, np.uint16), 'mono16': (1, np.uint16), '32FC1': (1, np.float32)}


def header(stamp_ns: int, frame_id: str = '') -> object:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = _T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)
    return _T['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)


def stamp_ns(msg: object) -> int:
    """A message's header stamp in nanoseconds."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def image(array: np.ndarray, encoding: str, stamp: int, frame_id: str) -> object:
    """sensor_msgs/Image from (H, W, 3) uint8 rgb8 or (H, W) uint16 16UC1 (little endian)."""
    if encoding not in _CHANNELS:
        raise ValueError(f'image encoding {encoding!r}: expected one of {sorted(_CHANNELS)}')
    channels, dtype = _CHANNELS[encoding]
    a = np.ascontiguousarray(array)
    expected = a.shape[:2] + ((channels,) if channels > 1 else ())
    if a.dtype != dtype or a.ndim != (3 if channels > 1 else 2) or a.shape != expected:
        raise ValueError(f'{encoding} image {a.dtype} {a.shape}: expected {np.dtype(dtype)} '
                         f'(H, W{", %d" % channels if channels > 1 else ""})')
    h, w = a.shape[:2]
    data = a.astype(a.dtype.newbyteorder('<'), copy=False).view(np.uint8).reshape(-1)
    return _T[IMAGE](header=header(stamp, frame_id), height=h, width=w, encoding=encoding,
                     is_bigendian=0, step=w * channels * a.dtype.itemsize, data=data)


def image_array(msg: object) -> np.ndarray:
    """The pixels of a sensor_msgs/Image: (H, W, C) or (H, W), checked against step and size."""
    if msg.encoding not in _CHANNELS:
        raise ValueError(f'image encoding {msg.encoding!r}: expected one of {sorted(_CHANNELS)}')
    channels, dtype = _CHANNELS[msg.encoding]
    row = msg.width * channels * np.dtype(dtype).itemsize
    raw = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                        dtype=np.uint8)
    if msg.step < row or raw.size != msg.step * msg.height:
        raise ValueError(f'image {msg.width}x{msg.height} {msg.encoding}: step {msg.step}, '
                         f'{raw.size} bytes; expected step >= {row} and step * height bytes')
    rows = raw.reshape(msg.height, msg.step)[:, :row]  # (H, row bytes)
    order = '>' if msg.is_bigendian else '<'
    pixels = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order))
    shape = (msg.height, msg.width, channels) if channels > 1 else (msg.height, msg.width)
    return pixels.reshape(shape).astype(dtype)


def compressed_image(png_or_jpeg: bytes, fmt: str, stamp: int, frame_id: str) -> object:
    return _T[COMPRESSED_IMAGE](header=header(stamp, frame_id), format=fmt,
                                data=np.frombuffer(png_or_jpeg, dtype=np.uint8))


def camera_info(intrinsics: CameraIntrinsics, stamp: int, frame_id: str) -> object:
    """sensor_msgs/CameraInfo of an undistorted pinhole (plumb_bob with zero coefficients)."""
    k = intrinsics.matrix
    p = np.zeros((3, 4))
    p[:, :3] = k
    roi = _T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                 do_rectify=False)
    return _T[CAMERA_INFO](header=header(stamp, frame_id), height=intrinsics.height,
                           width=intrinsics.width, distortion_model='plumb_bob',
                           d=np.zeros(5), k=k.reshape(-1), r=np.eye(3).reshape(-1),
                           p=p.reshape(-1), binning_x=0, binning_y=0, roi=roi)


def intrinsics_from_camera_info(msg: object) -> CameraIntrinsics:
    """CameraIntrinsics from a CameraInfo's K (ValueError for a missing or zero K)."""
    k = np.asarray(msg.k, dtype=np.float64)
    if k.shape != (9,) or not np.any(k):
        raise ValueError(f'camera_info K {k.tolist()}: expected 9 numbers, not all zero')
    return CameraIntrinsics.from_matrix(k.reshape(3, 3), width=int(msg.width),
                                        height=int(msg.height))


def joint_state(names: tuple[str, ...], positions: np.ndarray, velocities: np.ndarray | None,
                stamp: int) -> object:
    pos = np.asarray(positions, dtype=np.float64).reshape(-1)
    if len(pos) != len(names):
        raise ValueError(f'{len(pos)} joint positions for {len(names)} names {list(names)}')
    vel = (np.zeros(0) if velocities is None
           else np.asarray(velocities, dtype=np.float64).reshape(-1))
    return _T[JOINT_STATE](header=header(stamp), name=list(names), position=pos, velocity=vel,
                           effort=np.zeros(0))


def pose_stamped(position: np.ndarray, quaternion_xyzw: np.ndarray, stamp: int,
                 frame_id: str) -> object:
    p = [float(v) for v in position]
    q = [float(v) for v in quaternion_xyzw]
    pose = _T['geometry_msgs/msg/Pose'](
        position=_T['geometry_msgs/msg/Point'](x=p[0], y=p[1], z=p[2]),
        orientation=_T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]))
    return _T[POSE_STAMPED](header=header(stamp, frame_id), pose=pose)


def pose_arrays(msg: object) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and quaternion (4,) x, y, z, w of a PoseStamped."""
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])


def string(text: str) -> object:
    return _T[STRING](data=text)


def serialize(msg: object) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


# Bytes that may follow a CDR message. rosbags allows 3 (padding to 4); rclpy's own
# serialize_message, and so what an rclpy- or C++-typed publisher puts on the wire, can end with
# up to 8 more (alignment of the last sequence of doubles, then junk), e.g. every JointState
# whose effort list is empty: rejecting those would refuse a real xarm_ros2 driver's states.
_TRAILING_BYTES = 3 + 8


def deserialize(raw: bytes, msgtype: str) -> object:
    """A rosbags message from CDR bytes (rclpy's, a bag's, or ours); ValueError if malformed."""
    view = memoryview(raw)
    if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
        raise ValueError(f'{msgtype}: {len(view)} bytes without a CDR encapsulation header')
    msgdef = TYPESTORE.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if view[1] else msgdef.deserialize_cdr_be
    try:
        message, end = func(view[4:], 0, msgdef.cls, TYPESTORE)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError) as error:
        raise ValueError(f'{msgtype}: cannot deserialize {len(view)} bytes: {error}') from None
    if end + 4 + _TRAILING_BYTES < len(view):
        raise ValueError(f'{msgtype}: {len(view) - end - 4} bytes after the message: expected '
                         f'at most {_TRAILING_BYTES} (another message type?)')
    return message
