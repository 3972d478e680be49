"""Read rosbag2 bags (a folder with metadata.yaml, or a bare .mcap) with rosbags.

`read_messages` yields every message deserialized; `load_episode` turns a demo bag into frames:
one frame per colour image of the policy camera, each with the joint and gripper state of the
same stamp (the simulated cell stamps them identically; on a real cell the latest state at or
before the image is taken). Keyframe discovery and training samples run on these frames.
A bag that cannot be read raises data.bag_check.BadBag (one line: the bag and the problem).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_check import BadBag, load_metadata, open_bag, raw_messages
from gnfactor_ros.data.calibration import Calibration


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    msg: object


def read_messages(path: Path, only: set[str] | None = None) -> Iterator[BagMessage]:
    """Messages of a bag in log-time order, optionally only those of some topics."""
    with open_bag(Path(path)) as reader:
        connections = [c for c in reader.connections if only is None or c.topic in only]
        if not connections:
            return
        for connection, log_time, raw in raw_messages(reader, path, connections):
            try:
                msg = messages.deserialize(raw, connection.msgtype)
            except Exception as error:   # noqa: BLE001 - whatever garbage CDR makes it raise
                raise BadBag(path, f'corrupt: a {connection.topic} message at log time '
                                   f'{log_time} is not a valid {connection.msgtype} '
                                   f'({type(error).__name__})') from None
            yield BagMessage(connection.topic, connection.msgtype, log_time, msg)


def bag_topics(path: Path) -> dict[str, str]:
    """Topic name -> message type of a bag."""
    with open_bag(Path(path)) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def custom_data(path: Path) -> dict[str, str]:
    """The custom_data mapping of a rosbag2 folder's metadata.yaml (empty when none)."""
    if not Path(path).is_dir():
        return {}
    return dict(load_metadata(Path(path)).get('custom_data') or {})


@dataclass(frozen=True)
class Episode:
    """A demo as frames of the policy camera (F frames) plus its latched context."""

    stamps_ns: np.ndarray               # (F,) int64 colour image stamps
    joint_positions: np.ndarray         # (F, 7) rad
    joint_velocities: np.ndarray        # (F, 7) rad/s
    gripper_drive: np.ndarray           # (F,) rad, xArm drive joint (0 open, 0.85 closed)
    finger_positions: np.ndarray        # (F, 2) m per finger (0 closed)
    gripper_open: np.ndarray            # (F,) bool (topics.gripper_open)
    instruction: str
    calibration: Calibration | None
    custom: dict[str, str]
    rgb: np.ndarray | None = None       # (F, H, W, 3) uint8 when loaded with images
    depth_mm: np.ndarray | None = None  # (F, H, W) uint16 when loaded with images


def _state_at(stamps: np.ndarray, states: list[object], frame_stamps: np.ndarray) -> list:
    index = np.searchsorted(stamps, frame_stamps, side='right') - 1   # latest at or before
    if len(stamps) == 0 or (index < 0).any():
        raise ValueError('a colour frame precedes the first joint/gripper state: expected '
                         'states from the start of the episode')
    return [states[i] for i in index]


def load_episode(path: Path, camera: str = 'front', *, images: bool = False) -> Episode:
    """The frames of a demo bag (see module docstring)."""
    wanted = {topics.color_topic(camera), topics.JOINT_STATES, topics.GRIPPER_STATES,
              topics.INSTRUCTION, topics.CALIBRATION}
    if images:
        wanted.add(topics.depth_topic(camera))
    colour, depth, joints, gripper = [], {}, [], []
    instruction, calibration = '', None
    for item in read_messages(path, wanted):
        if item.topic == topics.color_topic(camera):
            colour.append(item.msg)
        elif item.topic == topics.JOINT_STATES:
            joints.append(item.msg)
        elif item.topic == topics.GRIPPER_STATES:
            gripper.append(item.msg)
        elif item.topic == topics.INSTRUCTION:
            instruction = item.msg.data
        elif item.topic == topics.CALIBRATION:
            calibration = Calibration.from_yaml(item.msg.data)
        else:
            depth[messages.stamp_ns(item.msg)] = item.msg
    if not colour:
        raise ValueError(f'bag {path} has no {topics.color_topic(camera)} messages')
    frames = np.array([messages.stamp_ns(m) for m in colour], dtype=np.int64)
    joint_stamps = np.array([messages.stamp_ns(m) for m in joints], dtype=np.int64)
    grip_stamps = np.array([messages.stamp_ns(m) for m in gripper], dtype=np.int64)
    at_joints = _state_at(joint_stamps, joints, frames)
    at_grip = _state_at(grip_stamps, gripper, frames)
    order = [list(m.name).index(n) for n in topics.ARM_JOINTS for m in at_joints[:1]]
    drive = np.array([m.position[list(m.name).index('drive_joint')] for m in at_grip])
    fingers = np.array([[m.position[list(m.name).index(n)] for n in topics.GRIPPER_JOINTS[1:]]
                        for m in at_grip])
    return Episode(
        stamps_ns=frames,
        joint_positions=np.array([np.asarray(m.position)[order] for m in at_joints]),
        joint_velocities=np.array([np.asarray(m.velocity)[order] for m in at_joints]),
        gripper_drive=drive, finger_positions=fingers, gripper_open=topics.gripper_open(drive),
        instruction=instruction, calibration=calibration, custom=custom_data(path),
        rgb=np.stack([messages.image_array(m) for m in colour]) if images else None,
        depth_mm=(np.stack([messages.image_array(depth[s]) for s in frames])
                  if images else None))
