"""Arm messages without rclpy: joint plans <-> trajectory_msgs/JointTrajectory, the gripper
command (std_msgs/Float64) and the arm, gripper and TCP state topics of msgs_doc/topics.md.

A JointTrajectory carries no gripper: the executor sends the gripper's drive target separately
on GRIPPER_COMMAND once the arm has arrived (xArm's gripper is its own device), so a plan read
back from a message gets the gripper command its caller passes (the arm's current one: a
trajectory never moves the gripper). The header stamp is the start time: the executor stamps
every trajectory (its send time plus a small lead), so that a receiver can tell a stale one
(motion/trajectory_gate.py); 0 means "start on receipt" (trajectory_msgs' rule).
A stop ("hold now") is the stock JointTrajectoryController's own hold: ONE point at the arm's
measured joints, zero velocities and accelerations, time_from_start 0, stamp 0
(hold_trajectory; the JTC rejects an empty trajectory, and refuses a non-zero stamp whose
trajectory "ends in the past", which a hold stamped at its decision always does on arrival).
A receiver reads when a stamp-0 stop was issued from its DDS source timestamp (the gate's
start_of). An EMPTY trajectory (no points) is still read as a stop too, and is what the
executor sends before it has any joint state.
The state builders are the single place the cell topics are built: the bag recorder, the live
simulated cell and the kinematic stand-in all publish through them, so their topics match.
"""

from __future__ import annotations

import math

import numpy as np

from gnfactor_ros.data import messages, topics
from gnfactor_ros.motion.plan import GripperCommand, JointTrajectoryPlan, TrajectoryPoint
from gnfactor_ros.core.rejection import Rejected

JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
_T = messages.TYPESTORE.types


def _duration(seconds: float) -> object:
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:          # rounding up to the next whole second
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return _T['builtin_interfaces/msg/Duration'](sec=int(sec), nanosec=nanosec)


def _seconds(duration: object) -> float:
    return int(duration.sec) + int(duration.nanosec) * 1e-9


def trajectory_msg(plan: JointTrajectoryPlan, stamp_ns: int = 0) -> object:
    """trajectory_msgs/JointTrajectory of a plan (stamp 0: the controller starts it on receipt)."""
    points = [_T['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=np.array(p.positions, dtype=np.float64),
        velocities=np.array(p.velocities, dtype=np.float64),
        accelerations=np.array(p.accelerations, dtype=np.float64),
        effort=np.zeros(0), time_from_start=_duration(p.time_from_start))
        for p in plan.points]
    return _T[JOINT_TRAJECTORY](header=messages.header(stamp_ns),
                                joint_names=list(plan.joint_names), points=points)


def empty_trajectory(joint_names: tuple[str, ...] = topics.ARM_JOINTS,
                     stamp_ns: int = 0) -> object:
    """A stop without points (the arm holds where it is), stamped when it was decided (a stop
    wins over every trajectory that starts before its stamp). A stock JTC rejects it: see
    hold_trajectory."""
    return _T[JOINT_TRAJECTORY](header=messages.header(stamp_ns),
                                joint_names=list(joint_names), points=[])


def hold_trajectory(joint_names: tuple[str, ...], positions: np.ndarray,
                    stamp_ns: int = 0) -> object:
    """The stop command a stock JointTrajectoryController accepts: one point at `positions`
    (the arm's latest measured joints), zero velocities and accelerations, time_from_start 0.
    Send it stamped 0 (see the module docstring: the JTC drops a stamped one as ended in the
    past); the receiver's stop-wins rule then reads its DDS source timestamp."""
    q = np.asarray(positions, dtype=np.float64)
    if q.shape != (len(joint_names),):
        raise ValueError(f'hold positions {q.tolist()}: expected one per joint of '
                         f'{list(joint_names)}')
    point = _T['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=q.copy(), velocities=np.zeros(len(q)), accelerations=np.zeros(len(q)),
        effort=np.zeros(0), time_from_start=_duration(0.0))
    return _T[JOINT_TRAJECTORY](header=messages.header(stamp_ns),
                                joint_names=list(joint_names), points=[point])


def stop_trajectory(joint_names: tuple[str, ...], positions: np.ndarray | None) -> object:
    """The executor's stop, stamped 0 (start now): the hold at the latest joint state, or, with
    none received yet, the empty trajectory (nothing it commanded can be moving, and there is
    no point to hold at)."""
    if positions is None:
        return empty_trajectory(joint_names, 0)
    return hold_trajectory(joint_names, positions, 0)


def is_stop(msg: object) -> bool:
    """An empty trajectory, or a hold: a single point with time_from_start 0."""
    points = msg.points
    return len(points) == 0 or (len(points) == 1 and _seconds(points[0].time_from_start) == 0.0)


def hold_positions(msg: object, joint_names: tuple[str, ...]) -> np.ndarray | None:
    """A hold's point in joint_names' order; None for an empty stop or one that cannot be read
    (a stop is a stop whatever its point says: the receiver halts where the arm is)."""
    if len(msg.points) != 1:
        return None
    names, q = list(msg.joint_names), np.asarray(msg.points[0].positions, dtype=np.float64)
    if len(q) != len(names) or sorted(names) != sorted(joint_names) or len(set(names)) != len(
            names) or not np.isfinite(q).all():
        return None
    return q[[names.index(n) for n in joint_names]]


def plan_from_msg(msg: object, joint_names: tuple[str, ...],
                  gripper: GripperCommand) -> JointTrajectoryPlan:
    """The plan of a JointTrajectory for an arm with `joint_names` (any order in the message).

    Raises Rejected('unknown_joint_names' / 'missing_joint_names' / 'duplicate_joint_names')
    naming the joints; sizes, NaN, limits and the start point are the executing arm's checks.
    """
    names = tuple(msg.joint_names)
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        raise Rejected('unknown_joint_names', f'trajectory joint names {unknown} are not '
                       f'joints of this arm (expected {list(joint_names)})')
    if len(set(names)) != len(names):
        raise Rejected('duplicate_joint_names', f'trajectory joint names {list(names)} '
                       'name a joint twice')
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise Rejected('missing_joint_names', f'trajectory lacks joints {missing} (a '
                       f'trajectory must command all of {list(joint_names)})')
    points = tuple(TrajectoryPoint(tuple(map(float, p.positions)), tuple(map(float, p.velocities)),
                                   tuple(map(float, p.accelerations)), _seconds(p.time_from_start))
                   for p in msg.points)
    return JointTrajectoryPlan(joint_names=names, points=points, gripper=gripper)


def gripper_command_msg(drive_rad: float) -> object:
    """std_msgs/Float64: the xArm gripper's drive_joint target (0.0 open .. 0.85 closed)."""
    return _T[FLOAT64](data=float(drive_rad))


def gripper_command_from_msg(msg: object) -> float:
    """The drive target of a gripper command (Rejected 'bad_gripper_command' outside 0..0.85)."""
    value = float(msg.data)
    if not math.isfinite(value) or not 0.0 <= value <= topics.DRIVE_CLOSED_RAD:
        raise Rejected('bad_gripper_command', f'gripper command {value}: expected a drive '
                       f'target in [0, {topics.DRIVE_CLOSED_RAD}] rad')
    return value


def joint_positions(msg: object, joint_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Positions (J,) and velocities (J,) of a JointState in joint_names' order.

    Missing velocities read as zeros (JointState allows an empty velocity array). Raises
    Rejected('bad_joint_state') when a joint is missing or a value is not finite.
    """
    names = list(msg.name)
    missing = [n for n in joint_names if n not in names]
    position = np.asarray(msg.position, dtype=np.float64)
    velocity = np.asarray(msg.velocity, dtype=np.float64)
    if missing or len(position) != len(names) or len(velocity) not in (0, len(names)):
        raise Rejected('bad_joint_state', f'joint state names {names} with {len(position)} '
                       f'positions, {len(velocity)} velocities: expected {list(joint_names)} '
                       'with one position (and velocity) each')
    order = [names.index(n) for n in joint_names]
    q = position[order]
    qd = velocity[order] if len(velocity) else np.zeros(len(joint_names))
    if not (np.isfinite(q).all() and np.isfinite(qd).all()):
        raise Rejected('bad_joint_state', f'joint state {q.tolist()} / {qd.tolist()} contains '
                       'NaN/inf')
    return q, qd


def gripper_drive(msg: object) -> float:
    """The drive_joint position of a /xarm/gripper_states message (Rejected when absent)."""
    (q, _) = joint_positions(msg, topics.GRIPPER_JOINTS[:1])
    return float(q[0])


def finger_positions(drive_rad: float, travel_m: float) -> np.ndarray:
    """Both fingers' openings (2,) m (0 closed .. travel open) of a drive joint position."""
    opening = travel_m * (1.0 - np.clip(drive_rad / topics.DRIVE_CLOSED_RAD, 0.0, 1.0))
    return np.array([opening, opening])


def robot_state_messages(positions: np.ndarray, velocities: np.ndarray, drive_rad: float,
                         fingers: np.ndarray, tcp_position: np.ndarray,
                         tcp_quaternion_xyzw: np.ndarray, stamp: int) -> dict[str, object]:
    """{topic: message} of one state tick: joint states (7,), gripper states, TCP pose."""
    return {
        topics.JOINT_STATES: messages.joint_state(topics.ARM_JOINTS, positions, velocities,
                                                  stamp),
        topics.GRIPPER_STATES: messages.joint_state(
            topics.GRIPPER_JOINTS, np.array([drive_rad, *fingers]), None, stamp),
        topics.TCP_POSE: messages.pose_stamped(tcp_position, tcp_quaternion_xyzw, stamp, 'base'),
    }
