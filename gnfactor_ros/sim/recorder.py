"""Record simulated episodes as rosbag2 bags with the real cell's topics (msgs_doc/topics.md).

Bag design (a default episode of 4-15 s is 1.1-3.5 MB, well under 10 MB):
- every state tick (100 Hz): /xarm/joint_states, /xarm/gripper_states, /xarm/tcp_pose;
- every camera tick (10 Hz): front colour (rgb8) + aligned depth (16UC1 mm) + both camera_infos,
  left and right colour + camera_info: the frames a dataset is built from;
- every rest frame (the frame that ends a keyframe step, and the first frame) and every frame
  where the arm comes to rest (all joint speeds fall to PerAct's 0.1 rad/s): the 19 orbit views
  (rgb8 + camera_info) and the object segmentation of every camera (16UC1 ids). The neural field
  is supervised at the training samples' observation frames, which are the discovered
  keyframes; PerAct's rule finds an arrival at its first slow frame, 1-3 frames before the step
  ends, so both kinds of frame get the extra views;
- latched at the start: /instruction, /calibration, /sim/object_descriptions; at the end
  /sim/episode (task, variation, variant, seed, success, the expert's keyframes), also in the
  bag's metadata custom_data.
Raw images compress well (flat rendered colours): mcap chunks are zstd-compressed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.core.keyframes import KeyframeConfig
from gnfactor_ros.core.rotation import matrix_to_quaternion
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.data.trajectory_messages import robot_state_messages
from gnfactor_ros.sim.physics import CellPhysics
from gnfactor_ros.sim.render import depth_to_millimetres

# Stamps: sim time after a fixed epoch (2023-11-14), so equal seeds give byte-equal bags.
EPOCH_NS = 1_700_000_000 * 1_000_000_000
Messages = list[tuple[str, object]]       # (topic, message) in publication order
# The joint speed below which PerAct's keyframe discovery treats the arm as at rest.
SLOW_RAD_S = KeyframeConfig().velocity_threshold


def stamp_of(physics: CellPhysics, epoch_ns: int = EPOCH_NS) -> int:
    return epoch_ns + physics.steps * int(round(physics.model.opt.timestep * 1e9))


# -- message building: the bag recorder and the live cell (sim/live.py) both use these -----------
def start_messages(cell: object) -> Messages:
    """The latched topics of an episode start: instruction, calibration, object descriptions."""
    descriptions = yaml.safe_dump({int(k): v for k, v in cell.descriptions().items()})
    return [(topics.INSTRUCTION, messages.string(cell.instruction)),
            (topics.CALIBRATION, messages.string(cell.calibration().to_yaml())),
            (topics.OBJECT_DESCRIPTIONS, messages.string(descriptions))]


def state_messages(physics: CellPhysics, stamp: int) -> Messages:
    """One state tick: /xarm/joint_states, /xarm/gripper_states, /xarm/tcp_pose."""
    position, rotation = physics.tcp_pose()
    return list(robot_state_messages(physics.q, physics.qd, physics.gripper_drive,
                                     physics.fingers, position, matrix_to_quaternion(rotation),
                                     stamp).items())


def camera_messages(cell: object, name: str, stamp: int, *, segmentation: bool) -> Messages:
    """One camera's colour (+ depth) (+ segmentation) images and camera_infos."""
    images = cell.render(name, segmentation=segmentation)
    camera = images.camera
    info = messages.camera_info(camera.intrinsics, stamp, camera.frame_id)
    out = [(topics.color_topic(name), messages.image(images.rgb, 'rgb8', stamp,
                                                     camera.frame_id)),
           (topics.color_info_topic(name), info)]
    if images.depth is not None:
        out += [(topics.depth_topic(name), messages.image(
            depth_to_millimetres(images.depth), '16UC1', stamp, camera.frame_id)),
            (topics.depth_info_topic(name), info)]
    if segmentation:
        out.append((topics.segmentation_topic(name), messages.image(
            images.segmentation.astype(np.uint16), '16UC1', stamp, camera.frame_id)))
    return out


def frame_messages(cell: object, stamp: int) -> Messages:
    """One camera tick (10 Hz): the policy's and the side cameras."""
    return [m for camera in cell.rig.by_role('policy', 'side')
            for m in camera_messages(cell, camera.name, stamp, segmentation=False)]


def rest_messages(cell: object, stamp: int, *, orbit: bool, segmentation: bool) -> Messages:
    """The extras of a rest frame: segmentation of the policy/side cameras, the orbit views."""
    out = []
    if segmentation:
        for camera in cell.rig.by_role('policy', 'side'):
            images = cell.render(camera.name, segmentation=True)
            out.append((topics.segmentation_topic(camera.name), messages.image(
                images.segmentation.astype(np.uint16), '16UC1', stamp, camera.frame_id)))
    if orbit:
        for camera in cell.rig.by_role('orbit'):
            out += camera_messages(cell, camera.name, stamp, segmentation=segmentation)
    return out


def episode_message(summary: dict) -> tuple[str, object]:
    """/sim/episode: the episode's summary as YAML."""
    return topics.EPISODE, messages.string(yaml.safe_dump(summary, sort_keys=False))


def topic_specs(cell: object, *, orbit: bool, segmentation: bool) -> list[topics.TopicSpec]:
    """Every topic a cell with this rig publishes (or a bag of it holds)."""
    specs = list(topics.cell_topics())
    for camera in cell.rig.cameras:
        if camera.role == 'orbit' and not orbit:
            continue
        specs += topics.camera_topics(camera.name, depth=camera.depth, segmentation=segmentation)
    return specs


class EpisodeRecorder:
    """A tick listener of SimCell that writes one episode into one bag."""

    def __init__(self, cell: object, path: Path, *, orbit: bool = True,
                 segmentation: bool = True) -> None:
        self.cell = cell
        self.path = Path(path)
        self.orbit = orbit
        self.segmentation = segmentation
        self.writer: BagWriter | None = None
        self.frames = 0
        self._slow = True                 # an episode starts at rest (its first rest frame)
        self._extras_at = -1              # stamp of the last frame that got the extra views

    def _write(self, items: Messages, stamp: int) -> None:
        for topic, msg in items:
            self.writer.write(topic, msg, stamp)

    # -- listener ----------------------------------------------------------------------------
    def on_episode_start(self, cell: object) -> None:
        self.writer = BagWriter(self.path)
        for spec in topic_specs(cell, orbit=self.orbit, segmentation=self.segmentation):
            self.writer.add_topic(spec)
        self._write(start_messages(cell), stamp_of(cell.physics))

    def on_state(self, physics: CellPhysics) -> None:
        stamp = stamp_of(physics)
        self._write(state_messages(physics, stamp), stamp)

    def on_camera(self, physics: CellPhysics) -> None:
        stamp = stamp_of(physics)
        self._write(frame_messages(self.cell, stamp), stamp)
        self.frames += 1
        slow = bool(np.all(np.abs(physics.qd) <= SLOW_RAD_S))
        if slow and not self._slow:
            self._write_extras(stamp)     # the arm arrives: where keyframe discovery fires
        self._slow = slow

    def on_rest(self, physics: CellPhysics) -> None:
        self._write_extras(stamp_of(physics))

    def _write_extras(self, stamp: int) -> None:
        if stamp == self._extras_at:
            return
        self._extras_at = stamp
        self._write(rest_messages(self.cell, stamp, orbit=self.orbit,
                                  segmentation=self.segmentation), stamp)

    # -- end ---------------------------------------------------------------------------------
    def finish(self, summary: dict) -> None:
        """Write /sim/episode and the metadata custom_data, then close the bag."""
        topic, msg = episode_message(summary)
        self.writer.write(topic, msg, stamp_of(self.cell.physics))
        for key in ('task', 'variation', 'variant', 'seed', 'instruction', 'success'):
            self.writer.set_custom_data(key, str(summary[key]))
        self.writer.set_custom_data('episode', msg.data)
        self.writer.close()
        self.writer = None


def keyframe_dict(k: ContinuousAction) -> dict:
    return {'position': [round(float(v), 6) for v in k.position],
            'quaternion_xyzw': [round(float(v), 6) for v in k.quaternion_xyzw],
            'gripper_open': bool(k.gripper_open), 'ignore_collision': bool(k.ignore_collision)}
