"""Record simulated episodes as rosbag2 bags with the real cell's topics (msgs_doc/topics.md).

Bag design (a default episode of 4-15 s is 1.1-3.5 MB, well under 10 MB):
- every state tick (100 Hz): /xarm/joint_states, /xarm/gripper_states, /xarm/tcp_pose;
- every camera tick (10 Hz): front colour (rgb8) + aligned depth (16UC1 mm) + both camera_infos,
  left and right colour + camera_info: the frames a dataset is built from;
- every rest frame (the frame that ends a keyframe step, and the first frame): the 19 orbit
  views (rgb8 + camera_info) and the object segmentation of every camera (16UC1 ids): the extra
  views are only needed where the scene is at rest at a keyframe, which is where the neural field
  is supervised;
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
from gnfactor_ros.core.rotation import matrix_to_quaternion
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.sim.physics import CellPhysics
from gnfactor_ros.sim.render import depth_to_millimetres

# Stamps: sim time after a fixed epoch (2023-11-14), so equal seeds give byte-equal bags.
EPOCH_NS = 1_700_000_000 * 1_000_000_000


def stamp_of(physics: CellPhysics) -> int:
    return EPOCH_NS + physics.steps * int(round(physics.model.opt.timestep * 1e9))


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

    # -- listener ----------------------------------------------------------------------------
    def on_episode_start(self, cell: object) -> None:
        self.writer = BagWriter(self.path)
        rig = cell.rig
        for spec in topics.cell_topics():
            self.writer.add_topic(spec)
        for camera in rig.cameras:
            if camera.role == 'orbit' and not self.orbit:
                continue
            for spec in topics.camera_topics(camera.name, depth=camera.depth,
                                             segmentation=self.segmentation):
                self.writer.add_topic(spec)
        start = stamp_of(cell.physics)
        self.writer.write(topics.INSTRUCTION, messages.string(cell.instruction), start)
        self.writer.write(topics.CALIBRATION, messages.string(cell.calibration().to_yaml()),
                          start)
        descriptions = yaml.safe_dump({int(k): v for k, v in cell.descriptions().items()})
        self.writer.write(topics.OBJECT_DESCRIPTIONS, messages.string(descriptions), start)

    def on_state(self, physics: CellPhysics) -> None:
        stamp = stamp_of(physics)
        w = self.writer
        w.write(topics.JOINT_STATES, messages.joint_state(topics.ARM_JOINTS, physics.q,
                                                          physics.qd, stamp), stamp)
        fingers = physics.fingers
        w.write(topics.GRIPPER_STATES, messages.joint_state(
            topics.GRIPPER_JOINTS, np.array([physics.gripper_drive, *fingers]), None, stamp),
            stamp)
        position, rotation = physics.tcp_pose()
        w.write(topics.TCP_POSE, messages.pose_stamped(position, matrix_to_quaternion(rotation),
                                                       stamp, 'base'), stamp)

    def _write_camera(self, name: str, stamp: int, *, segmentation: bool) -> None:
        images = self.cell.render(name, segmentation=segmentation)
        camera = images.camera
        w = self.writer
        info = messages.camera_info(camera.intrinsics, stamp, camera.frame_id)
        w.write(topics.color_topic(name), messages.image(images.rgb, 'rgb8', stamp,
                                                         camera.frame_id), stamp)
        w.write(topics.color_info_topic(name), info, stamp)
        if images.depth is not None:
            w.write(topics.depth_topic(name), messages.image(
                depth_to_millimetres(images.depth), '16UC1', stamp, camera.frame_id), stamp)
            w.write(topics.depth_info_topic(name), info, stamp)
        if segmentation:
            w.write(topics.segmentation_topic(name), messages.image(
                images.segmentation.astype(np.uint16), '16UC1', stamp, camera.frame_id), stamp)

    def on_camera(self, physics: CellPhysics) -> None:
        stamp = stamp_of(physics)
        for camera in self.cell.rig.by_role('policy', 'side'):
            self._write_camera(camera.name, stamp, segmentation=False)
        self.frames += 1

    def on_rest(self, physics: CellPhysics) -> None:
        stamp = stamp_of(physics)
        if self.segmentation:
            for camera in self.cell.rig.by_role('policy', 'side'):
                images = self.cell.render(camera.name, segmentation=True)
                self.writer.write(topics.segmentation_topic(camera.name), messages.image(
                    images.segmentation.astype(np.uint16), '16UC1', stamp,
                    camera.frame_id), stamp)
        if self.orbit:
            for camera in self.cell.rig.by_role('orbit'):
                self._write_camera(camera.name, stamp, segmentation=self.segmentation)

    # -- end ---------------------------------------------------------------------------------
    def finish(self, summary: dict) -> None:
        """Write /sim/episode and the metadata custom_data, then close the bag."""
        text = yaml.safe_dump(summary, sort_keys=False)
        stamp = stamp_of(self.cell.physics)
        self.writer.write(topics.EPISODE, messages.string(text), stamp)
        for key in ('task', 'variation', 'variant', 'seed', 'instruction', 'success'):
            self.writer.set_custom_data(key, str(summary[key]))
        self.writer.set_custom_data('episode', text)
        self.writer.close()
        self.writer = None


def keyframe_dict(k: ContinuousAction) -> dict:
    return {'position': [round(float(v), 6) for v in k.position],
            'quaternion_xyzw': [round(float(v), 6) for v in k.quaternion_xyzw],
            'gripper_open': bool(k.gripper_open), 'ignore_collision': bool(k.ignore_collision)}
