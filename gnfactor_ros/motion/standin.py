"""The xArm7 stand-in: a kinematic arm that executes joint plans like a trajectory controller.

Between two points the joints follow the quintic Hermite polynomial through both points'
positions, velocities and accelerations (`sample_plan`: what ros2_control's
JointTrajectoryController does when all three are given); before a plan and after its last
point the arm holds position. Time is injected (every call passes `now`, seconds on the
caller's clock, never decreasing), so tests and the simulated cell run without sleeping and the
caller picks the state rate (>= 100 Hz).
Plans are checked before they start and rejected with a cause and a reason, as a controller
rejects a goal: joint names, sizes, finite values, increasing times, a first point at the
current joints, no plan already running, and the joint position, velocity and acceleration
limits of config.limits (config/xarm7.yaml) met by the MOTION AS EXECUTED, not only at the
points: two points 1.5 rad apart 20 ms apart, both with zero velocity, pass a check of the
points' own velocities but the interpolation between them runs at 140 rad/s. The motion is
sampled at `_SAMPLES_PER_SEGMENT` instants per segment (the segment's polynomial shape does not
depend on its duration, so a fixed count bounds the error whatever the timing; 32 keeps the
sampled peak of a quintic's velocity within about 1 % of its true peak) and compared with the
limits plus LIMIT_TOLERANCE. A plan may start later than `now` (`start`: a header stamp in the
future); the arm holds until then. After the arm's last point the gripper moves to its
commanded position at config.gripper.speed_rad_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.motion.config import MotionConfig
from gnfactor_ros.motion.plan import JointTrajectoryPlan, PlanArrays, sample_plan

# Velocity and acceleration limits are met when within this share above them: the planner's
# own plans are verified (timing.py) on a 1 ms grid, this check samples finer and may find a
# peak a fraction of a percent higher between those grid points.
LIMIT_TOLERANCE = 0.01
# Position limits: what a plan that meets them exactly overshoots between samples (~1e-6 rad).
POSITION_TOLERANCE_RAD = 1e-4
# How far (rad) a plan's first point at t = 0 may be from the current joints.
START_TOLERANCE_RAD = 1e-3
# How far (rad) a stop's hold point (the sender's latest joint state) may be from where the arm
# is before the receiver says so; either way a stop halts where the arm is (sim/live.py).
HOLD_TOLERANCE_RAD = 0.05
# Instants per segment at which the executed motion is checked (module docstring) ...
_SAMPLES_PER_SEGMENT = 32
# ... a chunk of segments at a time (memory stays flat for a long plan) ...
_CHUNK_SEGMENTS = 2048
# ... and at most this many points (100 s at 10 ms): a longer plan is refused unread.
MAX_POINTS = 10_000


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
    """Whether a plan was accepted; the reason names what did not match when not.

    cause: '' when accepted, else a snake_case name for /diagnostics: 'busy',
    'invalid_trajectory' (names, sizes, NaN, times, start point, gripper), 'position_limit',
    'velocity_limit', 'acceleration_limit'.
    """

    accepted: bool
    reason: str
    cause: str = ''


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
        if self._plan is None or now < self._plan_start:       # holding (or not started yet)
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

    @property
    def time(self) -> float:
        """The latest time this stand-in was advanced to."""
        return self._now

    @property
    def moving(self) -> bool:
        """A plan is running or waiting for its start (as of the latest time)."""
        return self._plan is not None

    def execute(self, plan: JointTrajectoryPlan, now: float, *,
                start: float | None = None) -> Acceptance:
        """Start plan at `start` (default now; its time_from_start counts from there) or say
        why not. Before `start` the arm holds where it is."""
        current = self.state(now)
        start = now if start is None else float(start)
        if not np.isfinite(start) or start < now:
            return Acceptance(False, f'start {start}: expected finite and >= now ({now})',
                              'invalid_trajectory')
        if current.executing:
            return Acceptance(False, 'busy: the previous plan (or its gripper move) is running',
                              'busy')
        arrays, cause, problem = self._arrays(plan, np.array(current.positions))
        if problem:
            return Acceptance(False, problem, cause)
        self._plan, self._plan_start = arrays, start
        self._gripper_from = current.gripper_position
        self._gripper_to = plan.gripper.position
        self._gripper_t0 = start + float(arrays.times[-1])
        return Acceptance(True, f'executing {len(plan.points)} points over {plan.duration:.2f} s'
                          + (f' from {start - now:.3f} s ahead' if start > now else ''))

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

    def cancel(self, now: float) -> bool:
        """Drop the plan as if it had never started (a stop issued before it was received):
        back where it started from, if it has moved at most START_TOLERANCE_RAD since (it
        starts from rest: a few milliseconds of it); else halt where it is. True: cancelled."""
        current = self.state(now)
        if self._plan is None or np.abs(np.array(current.positions) - self._hold).max() > \
                START_TOLERANCE_RAD:
            self.halt(now, gripper=False)
            return False
        self._plan = None                          # _hold is still where the plan began
        self._gripper_from = self._gripper_to = current.gripper_position
        self._gripper_t0 = now
        return True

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

    def _arrays(self, plan: JointTrajectoryPlan,
                current: np.ndarray) -> tuple[PlanArrays | None, str, str]:
        """(arrays as executed, '', '') when the plan fits this arm, else (None, cause, why)."""
        if (sorted(plan.joint_names) != sorted(self.joint_names)
                or len(set(plan.joint_names)) != len(plan.joint_names)):
            return None, 'invalid_trajectory', (f'joint names {list(plan.joint_names)}: '
                                                f'expected {list(self.joint_names)}')
        if not plan.points:
            return None, 'invalid_trajectory', 'the plan has no points'
        if len(plan.points) > MAX_POINTS:
            return None, 'invalid_trajectory', (f'the plan has {len(plan.points)} points '
                                                f'(> {MAX_POINTS})')
        n = len(self.joint_names)
        for k, point in enumerate(plan.points):
            if not (len(point.positions) == len(point.velocities) == len(point.accelerations)
                    == n):
                return None, 'invalid_trajectory', (
                    f'point {k} has {len(point.positions)} positions, {len(point.velocities)} '
                    f'velocities, {len(point.accelerations)} accelerations: expected {n} each')
        raw = plan.arrays()
        order = [plan.joint_names.index(name) for name in self.joint_names]
        arrays = PlanArrays(raw.times, raw.positions[:, order], raw.velocities[:, order],
                            raw.accelerations[:, order])
        values = np.stack([arrays.positions, arrays.velocities, arrays.accelerations])
        if not np.isfinite(values).all() or not np.isfinite(arrays.times).all():
            return None, 'invalid_trajectory', 'the plan contains NaN/inf'
        if arrays.times[0] < 0.0 or np.any(np.diff(arrays.times) <= 0.0):
            return None, 'invalid_trajectory', (
                f'time_from_start must start >= 0 and strictly increase, got '
                f'{arrays.times[:5].tolist()}...')
        if arrays.times[0] == 0.0:
            gap = float(np.abs(arrays.positions[0] - current).max())
            if gap > START_TOLERANCE_RAD:
                return None, 'invalid_trajectory', (
                    f'the first point is {gap:.4f} rad from the current joints (> '
                    f'{START_TOLERANCE_RAD}) at time_from_start 0')
        else:
            # Like the controller: start from the current state at rest when the plan does not
            # (this first segment is checked against the limits like every other).
            zero = np.zeros((1, n))
            arrays = PlanArrays(np.concatenate([[0.0], arrays.times]),
                                np.vstack([current[None], arrays.positions]),
                                np.vstack([zero, arrays.velocities]),
                                np.vstack([zero, arrays.accelerations]))
        g = self.config.gripper
        low, high = sorted((g.open_position, g.closed_position))
        if not low <= plan.gripper.position <= high:
            return None, 'invalid_trajectory', (f'gripper position {plan.gripper.position}: '
                                                f'expected in [{low}, {high}]')
        cause, problem = self._check_limits(arrays)
        return (None, cause, problem) if problem else (arrays, '', '')

    def _check_limits(self, arrays: PlanArrays) -> tuple[str, str]:
        """('', '') when the motion as executed keeps every limit, else (cause, why)."""
        fractions = np.arange(_SAMPLES_PER_SEGMENT) / _SAMPLES_PER_SEGMENT        # (K,)
        times = arrays.times
        segments = len(times) - 1
        for first in range(0, max(1, segments), _CHUNK_SEGMENTS):
            i = np.arange(first, min(first + _CHUNK_SEGMENTS, segments))          # (C,)
            grid = (times[i, None] + (times[i + 1] - times[i])[:, None] * fractions).ravel()
            if first + _CHUNK_SEGMENTS >= segments:
                grid = np.append(grid, times[-1])                          # (C*K + 1,) the end
            executed = sample_plan(arrays, grid)                                  # (T, J) each
            checks = (
                ('position', np.maximum(self._lower - executed.positions,
                                        executed.positions - self._upper),
                 POSITION_TOLERANCE_RAD, 'rad'),
                ('velocity', np.abs(executed.velocities) - self._velocity,
                 self._velocity * LIMIT_TOLERANCE, 'rad/s'),
                ('acceleration', np.abs(executed.accelerations) - self._acceleration,
                 self._acceleration * LIMIT_TOLERANCE, 'rad/s^2'))
            for name, excess, tolerance, unit in checks:
                bad = excess > tolerance                                          # (T, J)
                if bad.any():
                    k, j = np.unravel_index(int(np.argmax(excess - tolerance)), excess.shape)
                    value = {'position': executed.positions, 'velocity': executed.velocities,
                             'acceleration': executed.accelerations}[name][k, j]
                    limit = ((self._lower[j], self._upper[j]) if name == 'position' else
                             {'velocity': self._velocity,
                              'acceleration': self._acceleration}[name][j])
                    return f'{name}_limit', (
                        f'the executed motion exceeds the {name} limit of '
                        f'{self.joint_names[j]}: {value:.4g} {unit} at time_from_start '
                        f'{grid[k]:.4f} s (limit {np.round(limit, 4).tolist()} {unit}, '
                        f'config/xarm7.yaml limits)')
        return '', ''
