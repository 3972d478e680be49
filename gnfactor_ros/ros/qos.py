"""QoS profiles of the topic contract (msgs_doc/topics.md), chosen on purpose.

sensor: camera streams, best effort keep-last 5 (rclpy's qos_profile_sensor_data): an old frame
is worth nothing, so a slow subscriber loses frames instead of stalling the publisher.
state: joint/gripper states, keyframes, trajectories, reliable keep-last 10.
latched: instruction, calibration, step requests, motion status, e-stop: reliable transient
local keep-last 1, so a node that starts (or restarts) late gets the current value.
"""

from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rosbags.interfaces import Qos, QosDurability, QosReliability

SENSOR = qos_profile_sensor_data
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def from_bag(qos: Qos | None) -> QoSProfile:
    """The rclpy profile of a topic's recorded offered QoS (rosbags Qos); STATE when unknown."""
    if qos is None:
        return STATE
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, int(qos.depth or 10)),
        reliability=(ReliabilityPolicy.BEST_EFFORT
                     if qos.reliability == QosReliability.BEST_EFFORT
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL
                    if qos.durability == QosDurability.TRANSIENT_LOCAL
                    else DurabilityPolicy.VOLATILE))
