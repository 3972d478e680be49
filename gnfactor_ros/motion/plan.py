"""What the planner hands out: a trajectory_msgs-shaped joint plan plus the gripper command.

Plain frozen dataclasses of tuples (no ROS types: gnfactor_ros/ros/ converts them to
trajectory_msgs/JointTrajectory), so a plan cannot change after it was checked. Expected
refusals (bad request, unreachable target, a path through a limit or a singularity, ...) are a
`PlanResult` with a `Refusal` reason and a message, never an exception, and never carry a plan.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class Refusal(enum.Enum):
    """Why nothing was planned."""

    INVALID_REQUEST = 'invalid_request'        # NaN/inf, wrong sizes, joints outside limits
    OUTSIDE_WORKSPACE = 'outside_workspace'    # target TCP outside the configured box
    UNREACHABLE = 'unreachable'                # no IK solution for the target (or mid-path)
    JOINT_LIMIT = 'joint_limit'                # the straight path would cross a joint limit
    SINGULARITY = 'singularity'                # the path comes too close to a singularity
    JOINT_JUMP = 'joint_jump'                  # consecutive samples need a joint flip
    LINE_DEVIATION = 'line_deviation'          # cannot keep the TCP on the line within budget
    ARM_COLLISION = 'arm_collision'            # a link or the gripper would hit table/obstacle
    TIMING = 'timing'                          # no time parameterization within the limits


@dataclass(frozen=True)
class TrajectoryPoint:
    """trajectory_msgs/JointTrajectoryPoint: rad, rad/s, rad/s^2 and seconds from the start."""

    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    accelerations: tuple[float, ...]
    time_from_start: float


@dataclass(frozen=True)
class GripperCommand:
    """The gripper state to reach once the arm is at the keyframe (drive joint position, rad)."""

    open: bool
    position: float


@dataclass(frozen=True, eq=False)
class PlanArrays:
    """A plan's points as arrays: times (P,), positions/velocities/accelerations (P, J)."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


@dataclass(frozen=True, eq=False)
class PlanSamples:
    """A plan executed at some times: positions ... jerks (T, J), as a controller runs it."""

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    jerks: np.ndarray


def sample_plan(arrays: PlanArrays, times: np.ndarray) -> PlanSamples:
    """The plan at times (T,) by quintic Hermite interpolation between its points.

    Each segment is the quintic through both points' positions, velocities and accelerations
    (ros2_control's JointTrajectoryController interpolates so when all three are given). Times
    before the first point hold the first point, after the last point the last one.
    """
    t_points = arrays.times
    p, v, a = arrays.positions, arrays.velocities, arrays.accelerations    # (P, J) each
    t = np.clip(np.asarray(times, dtype=np.float64), t_points[0], t_points[-1])  # (T,)
    if len(t_points) == 1:
        zero = np.zeros((len(t), p.shape[1]))                             # (T, J)
        return PlanSamples(np.repeat(p, len(t), axis=0), zero, zero, zero)
    i = np.clip(np.searchsorted(t_points, t, side='right') - 1, 0, len(t_points) - 2)  # (T,)
    h = (t_points[i + 1] - t_points[i])[:, None]                           # (T, 1)
    x = (t - t_points[i])[:, None]                                         # (T, 1)
    p0, v0, a0, p1, v1, a1 = p[i], v[i], a[i], p[i + 1], v[i + 1], a[i + 1]  # (T, J) each
    c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h ** 2) / (2 * h ** 3)
    c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h ** 2) / (2 * h ** 4)
    c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * h + (a1 - a0) * h ** 2) / (2 * h ** 5)
    return PlanSamples(
        positions=p0 + x * (v0 + x * (a0 / 2 + x * (c3 + x * (c4 + x * c5)))),
        velocities=v0 + x * (a0 + x * (3 * c3 + x * (4 * c4 + x * 5 * c5))),
        accelerations=a0 + x * (6 * c3 + x * (12 * c4 + x * 20 * c5)),
        jerks=6 * c3 + x * (24 * c4 + x * 60 * c5))


@dataclass(frozen=True)
class JointTrajectoryPlan:
    """trajectory_msgs/JointTrajectory (joint names + points) and the gripper command."""

    joint_names: tuple[str, ...]
    points: tuple[TrajectoryPoint, ...]
    gripper: GripperCommand

    @property
    def duration(self) -> float:
        return self.points[-1].time_from_start if self.points else 0.0

    def arrays(self) -> PlanArrays:
        """The points stacked: times (P,), positions, velocities, accelerations (P, J)."""
        return PlanArrays(
            times=np.array([p.time_from_start for p in self.points], dtype=np.float64),
            positions=np.array([p.positions for p in self.points], dtype=np.float64),
            velocities=np.array([p.velocities for p in self.points], dtype=np.float64),
            accelerations=np.array([p.accelerations for p in self.points], dtype=np.float64))

    @classmethod
    def from_arrays(cls, joint_names: tuple[str, ...], times: np.ndarray, positions: np.ndarray,
                    velocities: np.ndarray, accelerations: np.ndarray,
                    gripper: GripperCommand) -> JointTrajectoryPlan:
        """Build from times (P,) and positions/velocities/accelerations (P, J)."""
        points = tuple(TrajectoryPoint(tuple(map(float, p)), tuple(map(float, v)),
                                       tuple(map(float, a)), float(t))
                       for t, p, v, a in zip(times, positions, velocities, accelerations))
        return cls(joint_names=tuple(joint_names), points=points, gripper=gripper)


@dataclass(frozen=True)
class PlanStats:
    """How the plan came about (for logs and the benchmark)."""

    path_samples: int = 0          # IK solutions along the line (after refinement)
    line_deviation_m: float = 0.0  # worst TCP distance from the line, checked between samples
    length_m: float = 0.0
    rotation_rad: float = 0.0
    duration_s: float = 0.0
    slowdown: float = 1.0          # > 1: the numeric limit check slowed the first timing down


@dataclass(frozen=True)
class PlanResult:
    """Either a plan (refusal None) or a refusal with its reason; the message says why."""

    plan: JointTrajectoryPlan | None
    refusal: Refusal | None
    message: str
    stats: PlanStats = PlanStats()

    def __post_init__(self) -> None:
        if (self.plan is None) == (self.refusal is None):
            raise ValueError(f'PlanResult needs exactly one of plan and refusal, got plan '
                             f'{self.plan is not None} and refusal {self.refusal}')

    @property
    def ok(self) -> bool:
        return self.plan is not None

    @classmethod
    def refused(cls, reason: Refusal, message: str,
                stats: PlanStats | None = None) -> PlanResult:
        return cls(plan=None, refusal=reason, message=message, stats=stats or PlanStats())
