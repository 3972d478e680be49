"""camera_ingest's logic: sync -> validate -> deproject equals the core, every bad input is
refused with its cause and the value, and only the newest frame is processed."""

import copy
from pathlib import Path

import numpy as np
import pytest

from gnfactor_ros.core.camera import deproject_depth, depth_from_millimetres
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.data.calibration import Calibration
from gnfactor_ros.data.clouds import cloud_to_points
from gnfactor_ros.suite.camera_ingest import CameraIngest, CameraIngestConfig, load_calibration
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.core.rejection import Rejected

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'push_button_v00_s0000'
COLOUR, DEPTH = topics.color_topic('front'), topics.depth_topic('front')
INFO = topics.depth_info_topic('front')


@pytest.fixture(scope='module')
def frame():
    """The first front colour, depth, camera_info and the calibration of a shipped bag."""
    wanted = {COLOUR, DEPTH, INFO, topics.CALIBRATION}
    found = {}
    for item in read_messages(BAG, wanted):
        found.setdefault(item.topic, item.msg)
        if len(found) == len(wanted):
            break
    return found


def _ingest(**overrides):
    return CameraIngest(load_node_config(CameraIngestConfig, 'camera_ingest', overrides))


def _at(msg, stamp_ns):
    out = copy.deepcopy(msg)
    out.header = messages.header(stamp_ns, msg.header.frame_id)
    return out


def _feed(ingest, frame, *, colour=None, depth=None, info=None, calibrate=True, now=None):
    stamp = messages.stamp_ns(frame[COLOUR])
    now = stamp if now is None else now
    if calibrate:
        ingest.on_calibration(frame[topics.CALIBRATION])
    ingest.on_camera_info(info or frame[INFO])
    ingest.on_color(colour or frame[COLOUR], now)
    ingest.on_depth(depth or frame[DEPTH], now)
    return ingest.step()


def test_pipeline_equals_core_deprojection(frame):
    ingest = _ingest(max_age_s=0.0)
    cloud = _feed(ingest, frame)
    camera = Calibration.from_yaml(frame[topics.CALIBRATION].data).cameras['front']
    expected = deproject_depth(
        depth_from_millimetres(messages.image_array(frame[DEPTH])),
        messages.intrinsics_from_camera_info(frame[INFO]), camera.camera_to_base,
        min_depth=ingest.config.min_depth_m, max_depth=ingest.config.max_depth_m,
        colors=messages.image_array(frame[COLOUR]))
    points, colors = cloud_to_points(cloud)
    assert len(points) > 1000
    assert np.array_equal(points, expected.points) and np.array_equal(colors, expected.colors)
    assert messages.stamp_ns(cloud) == messages.stamp_ns(frame[COLOUR])
    assert cloud.header.frame_id == 'base'
    assert ingest.step() is None                        # the frame was used once


def test_32fc1_metres_and_bgr8_give_the_same_cloud(frame):
    reference = cloud_to_points(_feed(_ingest(), frame))
    stamp = messages.stamp_ns(frame[COLOUR])
    metres = depth_from_millimetres(messages.image_array(frame[DEPTH]))
    depth = messages.image(metres.view(np.uint8).reshape(metres.shape[0], -1), 'mono8', stamp,
                           frame[DEPTH].header.frame_id)
    depth.encoding, depth.step, depth.width = '32FC1', metres.shape[1] * 4, metres.shape[1]
    bgr = messages.image(messages.image_array(frame[COLOUR])[..., ::-1].copy(), 'bgr8', stamp,
                         frame[COLOUR].header.frame_id)
    points, colors = cloud_to_points(_feed(_ingest(), frame, colour=bgr, depth=depth))
    assert np.array_equal(points, reference[0]) and np.array_equal(colors, reference[1])


def _image(frame, topic, pixels, encoding):
    msg = frame[topic]
    return messages.image(pixels, encoding, messages.stamp_ns(msg), msg.header.frame_id)


def _bad_inputs(frame):
    """cause -> (feed keyword overrides, ingest overrides, a value the message must name)."""
    colour, depth, info = frame[COLOUR], frame[DEPTH], frame[INFO]
    stamp = messages.stamp_ns(colour)
    mono = _image(frame, COLOUR, messages.image_array(colour)[..., 0].copy(), 'mono8')
    short = copy.deepcopy(colour)
    short.data = short.data[:-7]
    small = _image(frame, DEPTH, messages.image_array(depth)[:64, :64].copy(), '16UC1')
    wide_info = copy.deepcopy(info)
    wide_info.width = 640
    zeros = _image(frame, DEPTH, np.zeros_like(messages.image_array(depth)), '16UC1')
    nan = np.full(messages.image_array(depth).shape, np.nan, np.float32)
    nan_depth = _image(frame, DEPTH, nan.view(np.uint8).reshape(nan.shape[0], -1), 'mono8')
    nan_depth.encoding, nan_depth.width, nan_depth.step = '32FC1', nan.shape[1], nan.shape[1] * 4
    zero_info = copy.deepcopy(info)
    zero_info.k = np.zeros(9)
    left = _at(colour, stamp)
    left.header.frame_id = 'left_color_optical_frame'          # another camera's image
    unaligned = _at(depth, stamp)
    unaligned.header.frame_id = 'front_depth_optical_frame'    # depth not aligned to colour
    info_elsewhere = _at(info, stamp)
    info_elsewhere.header.frame_id = ''
    return {
        'wrong_frame colour': (dict(colour=left), {}, "'left_color_optical_frame': expected "
                                                      "'front_color_optical_frame'"),
        'wrong_frame depth': (dict(depth=unaligned), {}, "'front_depth_optical_frame'"),
        'wrong_frame camera_info': (dict(info=info_elsewhere), {}, "frame_id '': expected"),
        'bad_encoding': (dict(colour=mono), {}, "'mono8'"),
        'size_mismatch': (dict(colour=short), {}, f'{len(colour.data) - 7} data bytes'),
        'size_mismatch colour vs depth': (dict(depth=small), {}, 'depth 64x64'),
        'size_mismatch camera_info': (dict(info=wide_info), {}, 'camera_info 640x128'),
        'empty_depth': (dict(depth=zeros), {}, 'all zero'),
        'nan_depth': (dict(depth=nan_depth), {}, 'all NaN'),
        'zero_camera_info': (dict(info=zero_info), {}, '[0.0, 0.0'),
        'stamps_apart': (dict(depth=_at(depth, stamp + 500_000_000)), {}, '+0.500 s'),
        'future_stamp': (dict(now=stamp - 2_000_000_000), {}, '2.000 s in the future'),
        'stale_frame': (dict(now=stamp + 5_000_000_000), dict(max_age_s=1.0), '5.000 s old'),
        'no_calibration': (dict(calibrate=False), {}, "'front'"),
    }


@pytest.mark.parametrize('case', ['wrong_frame colour', 'wrong_frame depth',
                                  'wrong_frame camera_info',
                                  'bad_encoding', 'size_mismatch', 'size_mismatch colour vs depth',
                                  'size_mismatch camera_info', 'empty_depth', 'nan_depth',
                                  'zero_camera_info', 'stamps_apart', 'future_stamp',
                                  'stale_frame', 'no_calibration'])
def test_bad_inputs_are_rejected_with_cause_and_value(frame, case):
    feed, overrides, named = _bad_inputs(frame)[case]
    ingest = _ingest(**overrides)
    with pytest.raises(Rejected) as error:
        _feed(ingest, frame, **feed)
    assert error.value.cause == case.split()[0]
    assert named in str(error.value)


def test_missing_camera_info_and_a_calibration_without_the_camera(frame):
    ingest = _ingest()
    stamp = messages.stamp_ns(frame[COLOUR])
    ingest.on_calibration(frame[topics.CALIBRATION])
    ingest.on_color(frame[COLOUR], stamp)
    ingest.on_depth(frame[DEPTH], stamp)
    with pytest.raises(Rejected, match='camera_info') as error:
        ingest.step()
    assert error.value.cause == 'missing_camera_info'
    other = _ingest(camera='wrist')
    with pytest.raises(Rejected, match="not the configured camera 'wrist'") as error:
        other.on_calibration(frame[topics.CALIBRATION])
    assert error.value.cause == 'no_calibration'


def test_a_frame_id_other_than_the_configured_cameras_is_rejected(frame, tmp_path):
    # The configured frame_id is the one the shipped frames carry; another configured one
    # refuses them, and a calibration of the camera in another frame is refused too.
    assert _ingest().config.frame_id == frame[COLOUR].header.frame_id
    other = _ingest(frame_id='wrist_color_optical_frame')
    with pytest.raises(Rejected, match="'front_color_optical_frame': expected "
                                       "'wrist_color_optical_frame'") as error:
        other.on_color(frame[COLOUR], messages.stamp_ns(frame[COLOUR]))
    assert error.value.cause == 'wrong_frame'
    assert 'frames_in' in other.health.counts               # it arrived, then was refused
    with pytest.raises(Rejected, match="calibrated in frame_id 'front_color_optical_frame'"
                                       ": expected 'wrist") as error:
        other.on_calibration(frame[topics.CALIBRATION])
    assert error.value.cause == 'wrong_frame' and other.calibration is None
    path = tmp_path / 'cell.yaml'
    path.write_text(frame[topics.CALIBRATION].data)
    with pytest.raises(ValueError, match="expected 'wrist_color_optical_frame'"):
        _ingest(frame_id='wrist_color_optical_frame', calibration_file=str(path))
    with pytest.raises(ValueError, match="frame_id=''"):
        _ingest(frame_id='')


def test_replay_profile_accepts_old_stamps(frame):
    far_later = messages.stamp_ns(frame[COLOUR]) + 3600 * 10 ** 9
    assert _feed(_ingest(max_age_s=0.0), frame, now=far_later) is not None


def test_only_the_latest_frame_is_processed_and_drops_are_counted(frame):
    ingest = _ingest()
    ingest.on_calibration(frame[topics.CALIBRATION])
    ingest.on_camera_info(frame[INFO])
    stamp = messages.stamp_ns(frame[COLOUR])
    for i in range(4):
        t = stamp + i * 100_000_000
        ingest.on_color(_at(frame[COLOUR], t), t)
        ingest.on_depth(_at(frame[DEPTH], t + 1_000_000), t)
    cloud = ingest.step()
    assert messages.stamp_ns(cloud) == stamp + 300_000_000
    assert ingest.health.counts['frames_dropped'] == 3
    assert ingest.step() is None
    for i in range(12):                                  # a stalled depth stream: no pairs
        t = stamp + (10 + i) * 100_000_000
        ingest.on_color(_at(frame[COLOUR], t), t)
    assert ingest.step() is None
    assert ingest.health.counts['frames_dropped'] == 3 + 12 - 6   # the buffer keeps 6


def test_calibration_file_replaces_the_topic(frame, tmp_path):
    path = tmp_path / 'cell.yaml'
    path.write_text(frame[topics.CALIBRATION].data)
    ingest = _ingest(calibration_file=str(path))
    stamp = messages.stamp_ns(frame[COLOUR])
    ingest.on_camera_info(frame[INFO])
    ingest.on_color(frame[COLOUR], stamp)
    ingest.on_depth(frame[DEPTH], stamp)
    assert ingest.step() is not None and ingest.calibration_source == str(path)
    with pytest.raises(FileNotFoundError, match='nowhere.yaml'):
        load_calibration(tmp_path / 'nowhere.yaml', 'front')


def test_a_replay_that_jumps_back_in_time_still_syncs(frame):
    ingest = _ingest(max_age_s=0.0)
    stamp = messages.stamp_ns(frame[COLOUR])
    assert _feed(ingest, frame) is not None
    earlier = stamp - 60 * 10 ** 9                       # the next bag starts at the same epoch
    ingest.on_color(_at(frame[COLOUR], earlier), stamp)
    ingest.on_depth(_at(frame[DEPTH], earlier), stamp)
    assert messages.stamp_ns(ingest.step()) == earlier


def test_frames_lost_upstream_are_inferred_from_stamp_gaps():
    ingest = CameraIngest(load_node_config(CameraIngestConfig, 'camera_ingest',
                                           {'max_age_s': 0.0, 'max_future_s': 1e9}))
    period = 33_333_333
    kept = [0, 1, 2, 3, 7, 8, 9, 12]                  # frames 4-6, 10 and 11 never arrived
    for index in kept:
        msg = messages.image(np.zeros((4, 4, 3), np.uint8), 'rgb8', 10**9 + index * period,
                             'front_color_optical_frame')
        ingest.on_color(msg, 0)
    assert ingest.health.counts['frames_in'] == len(kept)
    assert ingest.health.counts['frames_missed_upstream'] == 5
