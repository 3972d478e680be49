"""The xArm7 stand-in: a kinematic arm that executes joint plans like a trajectory controller.

Between two points the joints follow the quintic Hermite polynomial through both points'
positions, velocities and accelerations (`sample_plan`: what ros2_control's
JointTrajectoryController does when all three are given); before a plan and after its last
point the arm holds position. Time is injected (every call passes `now`, seconds on the
caller's clock, never decreasing), so tests and the simulated cell run without sleeping and the
caller picks the state rate (>= 100 Hz).
Plans are checked before they start and rejected with a reason, as a controller rejects a goal:
joint names, sizes, finite values, increasing times, position/velocity/acceleration limits, a
first point at the current joints, and no plan already running. After the arm's last point the
gripper moves to its commanded position at config.gripper.speed_rad_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.motion.config import MotionConfig
from gnfactor_ros.motion.plan import JointTrajectoryPlan, PlanArrays, sample_plan

# Limits are checked with this relative slack (float rounding of a plan that meets them exactly).
_LIMIT_SLACK = 1e-6
# How far (rad) a plan's first point at t = 0 may be from the current joints.
START_TOLERANCE_RAD = 1e-3


@dataclass(frozen=True)
class ArmState:
    """The stand-in's state at one instant (what /joint_states and the gripper report)."""

    time: float
    joint_names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    gripper_joint_name: str         # config.gripper.joint_name (xArm gripper: drive_joint)
    gripper_position: float         # drive joint, rad
    gripper_open: bool              # nearer the open than the closed position
    executing: bool                 # a plan is running (or its gripper move is)


@dataclass(frozen=True)
class Acceptance:
    """Whether a plan was accepted; the reason names what did not match when not."""

    accepted: bool
    reason: str


class XArm7StandIn:
    """Kinematic xArm7 + gripper executing JointTrajectoryPlans on an injected clock."""

    def __init__(self, config: MotionConfig, *, positions: np.ndarray | None = None,
                 gripper_position: float | None = None, now: float = 0.0) -> None:
        self.config = config
        self.joint_names = config.robot.joint_names
        limits = config.limits
        self._lower = np.array(limits.position_lower)
        self._upper = np.array(limits.position_upper)
        self._velocity = np.array(limits.velocity)
        self._acceleration = np.array(limits.acceleration)
        start = np.array(config.robot.home if positions is None else positions, dtype=float)
        if start.shape != (len(self.joint_names),) or not np.isfinite(start).all():
            raise ValueError(f'stand-in positions {start.tolist()}: expected '
                             f'{len(self.joint_names)} finite joint angles')
        self._hold = start
        g = config.gripper
        self._gripper_from = self._gripper_to = float(
            g.open_position if gripper_position is None else gripper_position)
        self._gripper_t0 = now
        self._plan: PlanArrays | None = None
        self._plan_start = now
        self._now = now

    def _advance(self, now: float) -> None:
        if not np.isfinite(now) or now < self._now:
            raise ValueError(f'stand-in time {now}: expected finite and >= the last time '
                             f'{self._now} (the injected clock never runs backwards)')
        self._now = now
        if self._plan is not None and now >= self._plan_start + self._plan.times[-1]:
            self._hold = self._plan.positions[-1].copy()
            self._plan = None

    def _gripper_position(self, now: float) -> float:
        travel = self.config.gripper.speed_rad_s * max(0.0, now - self._gripper_t0)
        gap = self._gripper_to - self._gripper_from
        if abs(gap) <= travel:
            return self._gripper_to
        return self._gripper_from + float(np.sign(gap)) * travel

    def state(self, now: float) -> ArmState:
        """Joint positions, velocities and the gripper at time now (seconds, never decreasing)."""
        self._advance(now)
        if self._plan is None:
            positions, velocities = self._hold, np.zeros_like(self._hold)
        else:
            sample = sample_plan(self._plan, np.array([now - self._plan_start]))
            positions, velocities = sample.positions[0], sample.velocities[0]
        g = self.config.gripper
        gripper = self._gripper_position(now)
        is_open = abs(gripper - g.open_position) <= abs(gripper - g.closed_position)
        busy = self._plan is not None or gripper != self._gripper_to
        return ArmState(now, self.joint_names, tuple(map(float, positions)),
                        tuple(map(float, velocities)), g.joint_name, float(gripper),
                        bool(is_open), busy)

    def execute(self, plan: JointTrajectoryPlan, now: float) -> Acceptance:
        """Start plan at time now (its time_from_start counts from now), or say why not."""
        current = self.state(now)
        if current.executing:
            return Acceptance(False, 'busy: the previous plan (or its gripper move) is running')
        problem = self._check(plan, np.array(current.positions))
        if problem:
            return Acceptance(False, problem)
        arrays = plan.arrays()
        order = [plan.joint_names.index(name) for name in self.joint_names]
        arrays = PlanArrays(arrays.times, arrays.positions[:, order],
                            arrays.velocities[:, order], arrays.accelerations[:, order])
        if arrays.times[0] > 0.0:
            # Like the controller: start from the current state at rest when the plan does not.
            zero = np.zeros((1, len(order)))
            arrays = PlanArrays(np.concatenate([[0.0], arrays.times]),
                                np.vstack([self._hold[None], arrays.positions]),
                                np.vstack([zero, arrays.velocities]),
                                np.vstack([zero, arrays.accelerations]))
        self._plan, self._plan_start = arrays, now
        self._gripper_from = current.gripper_position
        self._gripper_to = plan.gripper.position
        self._gripper_t0 = now + float(arrays.times[-1])
        return Acceptance(True, f'executing {len(plan.points)} points over {plan.duration:.2f} s')

    def halt(self, now: float, *, gripper: bool = True) -> ArmState:
        """Stop at once and hold where the arm is at `now` (a controller's stop / e-stop).

        The running plan is dropped; with gripper=True the gripper also stops where it is.
        """
        current = self.state(now)
        self._hold = np.array(current.positions)
        self._plan = None
        if gripper:
            self._gripper_from = self._gripper_to = current.gripper_position
            self._gripper_t0 = now
        return self.state(now)

    def command_gripper(self, position: float, now: float) -> Acceptance:
        """Move the gripper to `position` (drive joint, rad): now, or after the running plan."""
        g = self.config.gripper
        low, high = sorted((g.open_position, g.closed_position))
        if not np.isfinite(position) or not low <= position <= high:
            return Acceptance(False, f'gripper position {position}: expected in [{low}, {high}]')
        current = self.state(now)
        start = now if self._plan is None else self._plan_start + float(self._plan.times[-1])
        self._gripper_from, self._gripper_to = current.gripper_position, float(position)
        self._gripper_t0 = start
        return Acceptance(True, f'gripper to {position:.3f} rad')

    def _check(self, plan: JointTrajectoryPlan, current: np.ndarray) -> str:
        """'' when the plan fits this arm, else what does not."""
        if (sorted(plan.joint_names) != sorted(self.joint_names)
                or len(set(plan.joint_names)) != len(plan.joint_names)):
            return f'joint names {list(plan.joint_names)}: expected {list(self.joint_names)}'
        if not plan.points:
            return 'the plan has no points'
        n = len(self.joint_names)
        for k, point in enumerate(plan.points):
            if not (len(point.positions) == len(point.velocities) == len(point.accelerations)
                    == n):
                return (f'point {k} has {len(point.positions)} positions, '
                        f'{len(point.velocities)} velocities, {len(point.accelerations)} '
                        f'accelerations: expected {n} each')
        arrays = plan.arrays()
        order = [plan.joint_names.index(name) for name in self.joint_names]
        values = np.stack([arrays.positions, arrays.velocities, arrays.accelerations])[..., order]
        if not np.isfinite(values).all() or not np.isfinite(arrays.times).all():
            return 'the plan contains NaN/inf'
        if arrays.times[0] < 0.0 or np.any(np.diff(arrays.times) <= 0.0):
            return (f'time_from_start must start >= 0 and strictly increase, got '
                    f'{arrays.times[:5].tolist()}...')
        positions, velocities, accelerations = values                     # (P, J) each
        checks = (('position', (positions < self._lower - _LIMIT_SLACK)
                   | (positions > self._upper + _LIMIT_SLACK)),
                  ('velocity', np.abs(velocities) > self._velocity * (1 + _LIMIT_SLACK)),
                  ('acceleration',
                   np.abs(accelerations) > self._acceleration * (1 + _LIMIT_SLACK)))
        for name, bad in checks:
            if bad.any():
                k, j = (int(x[0]) for x in np.nonzero(bad))
                return f'point {k} exceeds the {name} limit of {self.joint_names[j]}'
        if arrays.times[0] == 0.0 and np.abs(positions[0] - current).max() > START_TOLERANCE_RAD:
            return (f'the first point is {np.abs(positions[0] - current).max():.4f} rad from '
                    f'the current joints (> {START_TOLERANCE_RAD}) at time_from_start 0')
        g = self.config.gripper
        low, high = sorted((g.open_position, g.closed_position))
        if not low <= plan.gripper.position <= high:
            return f'gripper position {plan.gripper.position}: expected in [{low}, {high}]'
        return ''
