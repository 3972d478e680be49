"""The linear motion planner: keyframe (TCP pose + gripper) -> a timed straight-line joint plan.

Order of the checks, cheapest first, each refusing with its reason and nothing planned:
request sanity (sizes, NaN/inf, a usable quaternion, current joints within limits) ->
the target inside the workspace box -> an IK solution for the target (warm start, then seeded
restarts: UNREACHABLE otherwise) -> the sampled straight path (joint limit, singularity, joint
jump, line deviation) -> the whole arm at every path sample and midpoint against the table and
the fixed obstacles (ARM_COLLISION naming the part and the sample; motion/collision.py; the
start itself is exempt: it is where the arm already is, and a move away must stay possible)
-> the timing (joint velocity, acceleration and jerk limits). The timing keeps the geometric
path, so the samples checked are the motion executed.

The workspace box (config workspace.box_min/max) is in the robot base frame (the URDF root) and
bounds the TARGET: the box is convex, so a path from a start inside it stays inside; a start
outside it (e.g. the home pose) may move in. It is the motion config's own setting, unrelated to
the policy's voxel scene bounds (config/model_*.yaml: per cell; the paper config keeps RLBench's).
The box bounds the TCP only: a TCP inside it with the gripper pointing up puts the flange under
the table, which is what the collision check is for.
"""

from __future__ import annotations

import logging

import numpy as np

from gnfactor_ros.motion.collision import ArmCollisionModel, path_configurations
from gnfactor_ros.motion.config import MotionConfig
from gnfactor_ros.motion.ik import IKSolver
from gnfactor_ros.motion.linear_path import LinearPathSampler
from gnfactor_ros.motion.plan import (GripperCommand, JointTrajectoryPlan, PlanResult,
                                      PlanStats, Refusal)
from gnfactor_ros.motion.robot import Pose, pose_error, XArm7Model
from gnfactor_ros.motion.timing import PathTimer
from gnfactor_ros.robot_description import xarm7_urdf_path

LOG = logging.getLogger(__name__)
# Current joints may sit this far outside a limit (encoder noise) and are clamped onto it.
_JOINT_STATE_SLACK = 1e-4


def _vector(value: object, size: int, name: str) -> tuple[np.ndarray | None, str]:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None, f'{name} {value!r}: expected {size} numbers'
    if array.shape != (size,):
        return None, f'{name} has shape {array.shape}: expected ({size},)'
    if not np.isfinite(array).all():
        return None, f'{name} {array.tolist()} contains NaN/inf: expected finite numbers'
    return array, ''


class LinearMotionPlanner:
    """Plans straight TCP moves of the xArm7 from its current joints (see module docstring).

    One Pinocchio data buffer is shared by its parts: use one planner per thread.
    """

    def __init__(self, config: MotionConfig) -> None:
        self.config = config
        self.model = XArm7Model(config)
        self.ik = IKSolver(self.model)
        self.sampler = LinearPathSampler(self.model, self.ik)
        self.timer = PathTimer(self.model)
        self.collision = ArmCollisionModel(self.model.model, xarm7_urdf_path(),
                                           config.robot.flange_frame, config.collision)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    def gripper_command(self, gripper_open: bool) -> GripperCommand:
        g = self.config.gripper
        return GripperCommand(open=bool(gripper_open),
                              position=g.open_position if gripper_open else g.closed_position)

    def _validate(self, current_joints: object, position: object,
                  quaternion: object) -> tuple[tuple[np.ndarray, Pose] | None, PlanResult | None]:
        q, problem = _vector(current_joints, self.model.dof, 'current joints')
        p, problem = (_vector(position, 3, 'target position') if q is not None
                      else (None, problem))
        xyzw, problem = (_vector(quaternion, 4, 'target quaternion (x, y, z, w)')
                         if p is not None else (None, problem))
        if xyzw is not None and np.linalg.norm(xyzw) < 1e-6:
            xyzw, problem = None, f'target quaternion {xyzw.tolist()} has ~zero norm'
        if xyzw is None:
            return None, PlanResult.refused(Refusal.INVALID_REQUEST, problem)
        m = self.model
        outside = (q < m.lower - _JOINT_STATE_SLACK) | (q > m.upper + _JOINT_STATE_SLACK)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            return None, PlanResult.refused(Refusal.INVALID_REQUEST, (
                f'current {m.joint_names[i]} = {q[i]:.4f} rad is outside its limits '
                f'[{m.lower[i]:.4f}, {m.upper[i]:.4f}]'))
        box_min = np.array(self.config.workspace.box_min)
        box_max = np.array(self.config.workspace.box_max)
        if np.any(p < box_min) or np.any(p > box_max):
            return None, PlanResult.refused(Refusal.OUTSIDE_WORKSPACE, (
                f'target position {np.round(p, 4).tolist()} m is outside the workspace box '
                f'{box_min.tolist()} .. {box_max.tolist()} (base frame)'))
        return (np.clip(q, m.lower, m.upper), Pose.from_quaternion(p, xyzw)), None

    def plan(self, current_joints: np.ndarray, target_position: np.ndarray,
             target_quaternion: np.ndarray, gripper_open: bool) -> PlanResult:
        """Plan the straight move from current_joints (7,) to the TCP pose.

        target_position (3,) in metres and target_quaternion (4,) (x, y, z, w) are in the robot
        base frame. Returns a PlanResult: a plan, or a refusal reason and message.
        """
        checked, refusal = self._validate(current_joints, target_position, target_quaternion)
        if refusal is not None:
            LOG.info('refused (%s): %s', refusal.refusal.value, refusal.message)
            return refusal
        q_start, target = checked
        gripper = self.gripper_command(gripper_open)
        # Reachability only: the path's own end comes from continuity, not from this solution.
        solution = self.ik.solve(target, q_start, nearest=False)
        if not solution.ok:
            return self._refuse(Refusal.UNREACHABLE, (
                f'no IK solution for the target after {solution.attempts} starts (best: '
                f'{solution.position_error * 1e3:.1f} mm, '
                f'{np.degrees(solution.orientation_error):.1f} deg off)'))
        start = self.model.fk(q_start)
        moved, turned = pose_error(target, start)
        rest = self.config.path
        if moved < rest.rest_tolerance_m and turned < rest.rest_tolerance_rad:
            zero = np.zeros((1, self.model.dof))
            plan = JointTrajectoryPlan.from_arrays(self.joint_names, np.zeros(1), q_start[None],
                                                   zero, zero, gripper)
            return PlanResult(plan, None, (
                f'already at the target ({moved * 1e3:.2f} mm, {np.degrees(turned):.2f} deg '
                'away, within path.rest_tolerance): one rest point'))
        path = self.sampler.sample(q_start, target)
        if not path.ok:
            return self._refuse(path.refusal, path.message)
        s, qs = path_configurations(path.spline.knots, path.spline)
        found = self.collision.first_collision(qs[1:])        # the start is exempt
        if found is not None:
            return self._refuse(Refusal.ARM_COLLISION, self.collision.describe(
                found, len(s), float(s[found.sample + 1]), offset=1))
        timed = self.timer.time(path.spline, path.length_m, path.rotation_rad)
        stats = PlanStats(path_samples=len(path.spline.knots),
                          line_deviation_m=path.line_deviation_m, length_m=path.length_m,
                          rotation_rad=path.rotation_rad, duration_s=timed.duration,
                          slowdown=timed.slowdown)
        if not timed.ok:
            return self._refuse(timed.refusal, timed.message, stats)
        arrays = timed.arrays
        plan = JointTrajectoryPlan.from_arrays(self.joint_names, arrays.times, arrays.positions,
                                               arrays.velocities, arrays.accelerations, gripper)
        return PlanResult(plan, None, (
            f'{path.length_m * 100:.1f} cm, {np.degrees(path.rotation_rad):.0f} deg in '
            f'{timed.duration:.2f} s ({len(path.spline.knots)} path samples, '
            f'{len(plan.points)} points)'), stats)

    @staticmethod
    def _refuse(reason: Refusal, message: str, stats: PlanStats | None = None) -> PlanResult:
        LOG.info('refused (%s): %s', reason.value, message)
        return PlanResult.refused(reason, message, stats)
