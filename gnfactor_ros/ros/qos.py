"""QoS profiles of the topic contract (msgs_doc/topics.md), chosen on purpose.

sensor: camera streams, best effort keep-last 5 (rclpy's qos_profile_sensor_data): an old frame
is worth nothing, so a slow subscriber loses frames instead of stalling the publisher.
state: joint/gripper states, keyframes, trajectories, reliable keep-last 10.
latched: instruction, calibration, step requests, motion status, e-stop: reliable transient
local keep-last 1, so a node that starts (or restarts) late gets the current value.
status: motion status, reliable transient local keep-last 10: latched like the above, but two
statuses published back to back (executing, done) both reach a subscriber that is busy.
EMERGENCY_STOP_SUBSCRIPTIONS: what the arm's nodes subscribe the e-stop with. A subscription
only matches publishers that offer at least what it requests (reliable > best effort,
transient local > volatile), and a latched-only subscription silently drops the e-stop of
`ros2 topic pub` (reliable volatile) or of a best-effort relay. So three subscriptions, each
sample passed once by suite.estop.EstopFilter:
  latched (reliable, transient local): the last e-stop published before the node started;
  reliable volatile: every reliable publisher (either durability), delivered reliably;
  best effort volatile: best-effort publishers (it matches every publisher).
"""

from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

SENSOR = qos_profile_sensor_data
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)

EMERGENCY_STOP_SUBSCRIPTIONS = (
    LATCHED,
    QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
               reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE),
    QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
               reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE),
)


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


def to_bag(profile: QoSProfile) -> Qos:
    """The rosbags Qos of an rclpy profile (a publisher's offered QoS, for a bag's metadata)."""
    def time_of(duration: object) -> QosTime:
        sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)
    return Qos(
        QosHistory.KEEP_ALL if profile.history == HistoryPolicy.KEEP_ALL
        else QosHistory.KEEP_LAST, int(profile.depth),
        QosReliability.BEST_EFFORT if profile.reliability == ReliabilityPolicy.BEST_EFFORT
        else QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else QosDurability.VOLATILE,
        time_of(profile.deadline), time_of(profile.lifespan), QosLiveliness.AUTOMATIC,
        time_of(profile.liveliness_lease_duration), bool(profile.avoid_ros_namespace_conventions))
