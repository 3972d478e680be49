"""camera_ingest's logic: colour + aligned depth + camera_info -> one base-frame cloud.

message_filters is not available as a wheel, so the approximate-time sync is here: colour and
depth frames are buffered (a few each); `step()` pairs the NEWEST colour frame that has a depth
frame within `sync_tolerance_s` and deprojects it with the latest camera_info's K and the
calibration's camera_to_base (suite.keyframe_pipeline.FrameToCloud: the stage evaluation runs
too, with min_depth_m / max_depth_m as its DepthClip). Older colour frames still waiting are
superseded and counted as 'frames_dropped': a slow ingest loses old frames, it never queues
them. A colour frame whose depth partner can no longer arrive (the depth stream has moved past
it) is rejected 'stamps_apart'.

Every message is validated as it arrives and refused with a Rejected cause (counted by the
node on /diagnostics): wrong_frame, bad_encoding, size_mismatch, empty_depth, nan_depth,
zero_camera_info, bad_camera_info, future_stamp, stale_frame; a pair is refused for
missing_camera_info, size_mismatch (colour vs depth vs camera_info) and no_calibration.

Frames: colour, aligned depth and camera_info must all carry the configured camera's
`frame_id` (aligned depth is in the colour optical frame): an image of another camera, or of
the unaligned depth stream, would be deprojected with the wrong intrinsics and extrinsics.
Such a message is refused 'wrong_frame' naming the bad and the expected frame_id, and so is a
calibration whose entry for the camera is for another frame.

Frames lost before they reach the node (a best-effort DDS link under load, a driver hiccup)
cannot be seen as messages, so they are inferred from the colour stamps: a gap of more than
1.5 typical frame periods counts the frames that should have been in it as
'frames_missed_upstream'. With 'frames_in', 'frames_dropped' and 'clouds' this accounts for
every frame the camera took.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gnfactor_ros.core.camera import CameraIntrinsics, DepthClip, depth_from_millimetres
from gnfactor_ros.data import messages
from gnfactor_ros.data.calibration import Calibration, CameraCalibration
from gnfactor_ros.data.clouds import points_to_cloud
from gnfactor_ros.suite.health import Health
from gnfactor_ros.suite.keyframe_pipeline import FrameToCloud
from gnfactor_ros.core.params import param
from gnfactor_ros.core.rejection import Rejected

LOG = logging.getLogger(__name__)
BUFFER = 6                       # frames kept per stream while waiting for a partner
COLOUR_ENCODINGS = ('rgb8', 'bgr8')
DEPTH_ENCODINGS = ('16UC1', 'mono16', '32FC1')
_BYTES = {'rgb8': 3, 'bgr8': 3, '16UC1': 2, 'mono16': 2, '32FC1': 4}


@dataclass(frozen=True)
class CameraIngestConfig:
    camera: str = param('camera name: topics /<camera>/color/... and the calibration entry')
    frame_id: str = param("the camera's optical frame: colour, aligned depth, camera_info and "
                          "the calibration entry must carry it (others: wrong_frame)")
    sync_tolerance_s: float = param('colour and depth stamps closer than this form a frame')
    max_future_s: float = param('reject frames stamped more than this ahead of now')
    max_age_s: float = param('reject frames older than this (0 = never: replayed bags)')
    min_depth_m: float = param('closer depth readings are dropped (no return / noise)')
    max_depth_m: float = param('farther depth readings are dropped')
    calibration_file: str = param("calibration YAML of a real cell ('' = the /calibration topic)")
    process_period_s: float = param('backstop: frames are paired on each input and at least '
                                    'this often')

    def __post_init__(self) -> None:
        if not self.camera or '/' in self.camera:
            raise ValueError(f'camera={self.camera!r}: expected a camera name such as "front"')
        if not self.frame_id or self.frame_id != self.frame_id.strip():
            raise ValueError(f'frame_id={self.frame_id!r}: expected the camera\'s optical '
                             'frame, such as "front_color_optical_frame"')
        for name in ('sync_tolerance_s', 'max_future_s', 'max_age_s'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'{name}={getattr(self, name)}: expected >= 0')
        DepthClip(self.min_depth_m, self.max_depth_m)          # its checks: 0 < min < max
        if not self.process_period_s > 0:
            raise ValueError(f'process_period_s={self.process_period_s}: expected > 0')


@dataclass(frozen=True)
class _Frame:
    stamp_ns: int
    pixels: np.ndarray            # colour (H, W, 3) uint8 RGB, or depth (H, W) float32 metres
    frame_id: str


def _check_size(msg: object, what: str, encodings: tuple[str, ...]) -> None:
    if msg.encoding not in encodings:
        raise Rejected('bad_encoding', f'{what} encoding {msg.encoding!r}: expected one of '
                       f'{list(encodings)}')
    row = int(msg.width) * _BYTES[msg.encoding]
    size = len(msg.data)
    if msg.width <= 0 or msg.height <= 0 or msg.step < row or size != msg.step * msg.height:
        raise Rejected('size_mismatch', f'{what} {msg.width}x{msg.height} {msg.encoding}: step '
                       f'{msg.step}, {size} data bytes; expected step >= {row} and '
                       f'step * height = {msg.step * msg.height} bytes')


def colour_pixels(msg: object) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an rgb8 / bgr8 image (Rejected when malformed)."""
    _check_size(msg, 'colour image', COLOUR_ENCODINGS)
    rgb = messages.image_array(msg)
    return rgb[..., ::-1].copy() if msg.encoding == 'bgr8' else rgb


def depth_metres(msg: object) -> np.ndarray:
    """(H, W) float32 metres of a 16UC1 (mm, 0 = no return) or 32FC1 (m) depth image."""
    _check_size(msg, 'depth image', DEPTH_ENCODINGS)
    pixels = messages.image_array(msg)
    if msg.encoding == '32FC1':
        depth = pixels.astype(np.float32)
        if np.isnan(depth).all():
            raise Rejected('nan_depth', f'32FC1 depth {msg.width}x{msg.height} is all NaN: '
                           'expected some returns')
    else:
        depth = depth_from_millimetres(pixels)
    if not np.any(np.nan_to_num(depth)):
        raise Rejected('empty_depth', f'depth {msg.width}x{msg.height} {msg.encoding} is all '
                       'zero (no return anywhere): expected some returns')
    return depth


def info_intrinsics(msg: object) -> CameraIntrinsics:
    """The intrinsics of a camera_info (Rejected zero_camera_info / bad_camera_info)."""
    k = np.asarray(msg.k, dtype=np.float64)
    if k.shape == (9,) and not np.any(k):
        raise Rejected('zero_camera_info', f'camera_info K {k.tolist()} is all zero: expected '
                       'a calibrated camera ([fx, 0, cx, 0, fy, cy, 0, 0, 1])')
    try:
        return messages.intrinsics_from_camera_info(msg)
    except ValueError as error:
        raise Rejected('bad_camera_info', f'camera_info {msg.width}x{msg.height}: {error}') \
            from None


def check_frame(msg: object, what: str, expected: str) -> None:
    """Rejected 'wrong_frame' unless the message's header.frame_id is `expected`."""
    frame_id = msg.header.frame_id
    if frame_id != expected:
        raise Rejected('wrong_frame', f'{what} frame_id {frame_id!r}: expected {expected!r} '
                       '(the configured camera\'s frame_id)')


def load_calibration(path: str | Path, camera: str,
                     frame_id: str | None = None) -> CameraCalibration:
    """The camera's entry of a calibration YAML file (FileNotFoundError / ValueError); with
    `frame_id`, an entry for another frame is refused (Rejected 'wrong_frame')."""
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f'calibration_file {str(file)!r} does not exist')
    return _camera_entry(Calibration.from_yaml(file.read_text()), camera, str(file), frame_id)


def _camera_entry(calibration: Calibration, camera: str, where: str,
                  frame_id: str | None = None) -> CameraCalibration:
    if camera not in calibration.cameras:
        raise Rejected('no_calibration', f'{where} has cameras {sorted(calibration.cameras)}, '
                       f'not the configured camera {camera!r}')
    entry = calibration.cameras[camera]
    if frame_id is not None and entry.frame_id != frame_id:
        raise Rejected('wrong_frame', f'{where}: camera {camera!r} is calibrated in frame_id '
                       f'{entry.frame_id!r}: expected {frame_id!r} (the configured camera\'s '
                       'frame_id)')
    return entry


class CameraIngest:
    """Buffers the latest frames, syncs, validates, deprojects; see the module docstring."""

    def __init__(self, config: CameraIngestConfig, health: Health | None = None) -> None:
        self.config = config
        self.health = health or Health('camera_ingest')
        self.calibration: CameraCalibration | None = None
        self.calibration_source = ''
        # The keyframe pipeline's frame -> cloud stage, with this node's clip parameters.
        self.frame_to_cloud = FrameToCloud(DepthClip(config.min_depth_m, config.max_depth_m))
        if config.calibration_file:
            self.calibration = load_calibration(config.calibration_file, config.camera,
                                                config.frame_id)
            self.calibration_source = config.calibration_file
        self._colour: list[_Frame] = []
        self._depth: list[_Frame] = []
        self._info: tuple[int, CameraIntrinsics] | None = None
        self._last_colour_ns: int | None = None
        self._period_ns: float | None = None       # running typical colour frame period

    # -- inputs: validate and store, nothing heavy ------------------------------------------
    def on_calibration(self, msg: object) -> None:
        if self.config.calibration_file:
            LOG.debug('calibration_file %s is set: /calibration ignored',
                      self.config.calibration_file)
            return
        try:
            calibration = Calibration.from_yaml(msg.data)
        except ValueError as error:
            raise Rejected('bad_calibration', f'/calibration: {error}') from None
        self.calibration = _camera_entry(calibration, self.config.camera, '/calibration',
                                         self.config.frame_id)
        self.calibration_source = '/calibration'

    def on_color(self, msg: object, now_ns: int) -> None:
        self.health.count('frames_in')
        check_frame(msg, 'colour image', self.config.frame_id)
        self._count_missed(messages.stamp_ns(msg))
        self._check_stamp(msg, now_ns, 'colour image')
        self._store(self._colour, _Frame(messages.stamp_ns(msg), colour_pixels(msg),
                                         msg.header.frame_id), count_drop=True)

    def _count_missed(self, stamp_ns: int) -> None:
        """Infer frames lost upstream from a gap in the colour stamps (module docstring)."""
        last, self._last_colour_ns = self._last_colour_ns, stamp_ns
        if last is None or stamp_ns <= last:
            return                               # first frame, or a replay jumping back
        gap = stamp_ns - last
        period = self._period_ns
        if period is not None and gap > 1.5 * period:
            self.health.count('frames_missed_upstream', int(round(gap / period)) - 1)
            return                               # a gap does not teach the period
        self._period_ns = gap if period is None else min(gap, 0.9 * period + 0.1 * gap)

    def on_depth(self, msg: object, now_ns: int) -> None:
        check_frame(msg, 'depth image', self.config.frame_id)
        self._check_stamp(msg, now_ns, 'depth image')
        self._store(self._depth, _Frame(messages.stamp_ns(msg), depth_metres(msg),
                                        msg.header.frame_id), count_drop=False)

    def on_camera_info(self, msg: object) -> None:
        check_frame(msg, 'camera_info', self.config.frame_id)
        self._info = (messages.stamp_ns(msg), info_intrinsics(msg))

    def _check_stamp(self, msg: object, now_ns: int, what: str) -> None:
        stamp = messages.stamp_ns(msg)
        ahead = (stamp - now_ns) / 1e9
        if ahead > self.config.max_future_s:
            raise Rejected('future_stamp', f'{what} stamped {ahead:.3f} s in the future '
                           f'(stamp {stamp} ns): expected at most max_future_s='
                           f'{self.config.max_future_s} (clocks out of sync?)')
        if self.config.max_age_s > 0 and -ahead > self.config.max_age_s:
            raise Rejected('stale_frame', f'{what} is {-ahead:.3f} s old (stamp {stamp} ns): '
                           f'expected at most max_age_s={self.config.max_age_s} (replaying a '
                           'bag? set max_age_s 0)')

    def _store(self, buffer: list[_Frame], frame: _Frame, *, count_drop: bool) -> None:
        # Arrival order, not stamp order: a replayed bag may jump back in time (every shipped
        # bag starts at the same epoch), and the newest frame to arrive is the one to use.
        buffer.append(frame)
        while len(buffer) > BUFFER:
            buffer.pop(0)
            if count_drop:
                self.health.count('frames_dropped')

    # -- the sync step ---------------------------------------------------------------------
    def step(self) -> object | None:
        """The cloud (PointCloud2, base frame) of the newest synchronized frame, or None."""
        pair = self._pair()
        if pair is None:
            return None
        start = time.perf_counter()
        colour, depth = pair
        cloud = self._deproject(colour, depth)
        self.health.latency('deproject', time.perf_counter() - start)
        self.health.count('clouds')
        return cloud

    def _pair(self) -> tuple[_Frame, _Frame] | None:
        tolerance = int(self.config.sync_tolerance_s * 1e9)
        for index in range(len(self._colour) - 1, -1, -1):
            colour = self._colour[index]
            if not self._depth:
                break
            depth = min(self._depth, key=lambda d: abs(d.stamp_ns - colour.stamp_ns))
            if abs(depth.stamp_ns - colour.stamp_ns) <= tolerance:
                self.health.count('frames_dropped', index)          # superseded, never used
                del self._colour[:index + 1]
                self._depth = [d for d in self._depth if d.stamp_ns > depth.stamp_ns]
                return colour, depth
        # No pair: refuse the oldest colour frame the depth stream has already passed.
        if self._colour and self._depth and \
                self._depth[-1].stamp_ns > self._colour[0].stamp_ns + tolerance:
            colour = self._colour.pop(0)
            nearest = min(self._depth, key=lambda d: abs(d.stamp_ns - colour.stamp_ns))
            raise Rejected('stamps_apart', f'colour image {colour.stamp_ns} ns has no depth '
                           f'within sync_tolerance_s={self.config.sync_tolerance_s}: nearest '
                           f'depth is {(nearest.stamp_ns - colour.stamp_ns) / 1e9:+.3f} s away')
        return None

    def _deproject(self, colour: _Frame, depth: _Frame) -> object:
        if colour.pixels.shape[:2] != depth.pixels.shape:
            raise Rejected('size_mismatch', f'colour {colour.pixels.shape[1]}x'
                           f'{colour.pixels.shape[0]} vs depth {depth.pixels.shape[1]}x'
                           f'{depth.pixels.shape[0]}: expected depth aligned to colour')
        if self._info is None:
            raise Rejected('missing_camera_info', 'no camera_info received yet on '
                           f'/{self.config.camera}/aligned_depth_to_color/camera_info')
        intrinsics = self._info[1]
        height, width = depth.pixels.shape
        if (intrinsics.width, intrinsics.height) != (width, height):
            raise Rejected('size_mismatch', f'camera_info {intrinsics.width}x'
                           f'{intrinsics.height} vs image {width}x{height}: expected the '
                           'camera_info of the image stream')
        if self.calibration is None:
            raise Rejected('no_calibration', f'no calibration of camera {self.config.camera!r} '
                           'yet: expected a latched /calibration or a calibration_file')
        result = self.frame_to_cloud.deproject(colour.pixels, depth.pixels, intrinsics,
                                               self.calibration.camera_to_base,
                                               where=f'frame {colour.stamp_ns} ns')
        return points_to_cloud(result.points, result.colors, colour.stamp_ns, 'base')
