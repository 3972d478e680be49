"""The topic contract of msgs_doc/topics.md in code: names, types, QoS and the gripper rule.

The simulated cell writes exactly these topics into its bags, the node suite publishes and
subscribes to them, and test_sim_bags checks that this module and the document agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

from gnfactor_ros.data import messages

JOINT_STATES = '/xarm/joint_states'
GRIPPER_STATES = '/xarm/gripper_states'
TCP_POSE = '/xarm/tcp_pose'
INSTRUCTION = '/instruction'
CALIBRATION = '/calibration'
OBJECT_DESCRIPTIONS = '/sim/object_descriptions'
EPISODE = '/sim/episode'
ARM_JOINTS = tuple(f'joint{i}' for i in range(1, 8))
GRIPPER_JOINTS = ('drive_joint', 'left_finger_joint', 'right_finger_joint')
# The xArm gripper's drive joint: 0 rad = open, 0.85 rad = closed (REFERENCE 7). The simulated
# parallel gripper reports the same joint, mapped linearly from its finger opening.
DRIVE_CLOSED_RAD = 0.85
# RLBench's rule: the gripper counts as open when it is open by more than 90 %.
OPEN_FRACTION = 0.9


def color_topic(camera: str) -> str:
    return f'/{camera}/color/image_raw'


def color_info_topic(camera: str) -> str:
    return f'/{camera}/color/camera_info'


def depth_topic(camera: str) -> str:
    return f'/{camera}/aligned_depth_to_color/image_raw'


def depth_info_topic(camera: str) -> str:
    return f'/{camera}/aligned_depth_to_color/camera_info'


def segmentation_topic(camera: str) -> str:
    return f'/{camera}/segmentation/image_raw'


def _qos(reliability: QosReliability, durability: QosDurability, depth: int) -> Qos:
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, depth, reliability, durability, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


# rclpy's qos_profile_sensor_data; reliable depth 10 (the default); latched (transient local).
SENSOR_QOS = _qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5)
STATE_QOS = _qos(QosReliability.RELIABLE, QosDurability.VOLATILE, 10)
LATCHED_QOS = _qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)


@dataclass(frozen=True)
class TopicSpec:
    name: str
    msgtype: str
    qos: Qos


def camera_topics(camera: str, *, depth: bool, segmentation: bool) -> list[TopicSpec]:
    """The topics of one camera in the order they are documented."""
    topics = [TopicSpec(color_topic(camera), messages.IMAGE, SENSOR_QOS),
              TopicSpec(color_info_topic(camera), messages.CAMERA_INFO, SENSOR_QOS)]
    if depth:
        topics += [TopicSpec(depth_topic(camera), messages.IMAGE, SENSOR_QOS),
                   TopicSpec(depth_info_topic(camera), messages.CAMERA_INFO, SENSOR_QOS)]
    if segmentation:
        topics.append(TopicSpec(segmentation_topic(camera), messages.IMAGE, SENSOR_QOS))
    return topics


def cell_topics() -> list[TopicSpec]:
    """Robot, language and calibration topics (the cameras come from camera_topics)."""
    return [TopicSpec(JOINT_STATES, messages.JOINT_STATE, STATE_QOS),
            TopicSpec(GRIPPER_STATES, messages.JOINT_STATE, STATE_QOS),
            TopicSpec(TCP_POSE, messages.POSE_STAMPED, STATE_QOS),
            TopicSpec(INSTRUCTION, messages.STRING, LATCHED_QOS),
            TopicSpec(CALIBRATION, messages.STRING, LATCHED_QOS),
            TopicSpec(OBJECT_DESCRIPTIONS, messages.STRING, LATCHED_QOS),
            TopicSpec(EPISODE, messages.STRING, LATCHED_QOS)]


def drive_from_opening(opening: float, travel: float) -> float:
    """xArm drive joint (rad) from a finger opening (m per finger, 0 = closed)."""
    return float(DRIVE_CLOSED_RAD * (1.0 - np.clip(opening / travel, 0.0, 1.0)))


def gripper_open(drive_rad: np.ndarray | float) -> np.ndarray:
    """Open flags from drive joint positions: open when opened by more than OPEN_FRACTION."""
    drive = np.asarray(drive_rad, dtype=np.float64)
    return (1.0 - drive / DRIVE_CLOSED_RAD) > OPEN_FRACTION
