"""Straight Cartesian paths: position on the line, orientation by slerp, joints by warm-started IK.

The path parameter s in [0, 1] moves both at once: p(s) = p0 + s (p1 - p0) and
R(s) = R0 exp(s log(R0^T R1)) (slerp, the shorter way round). Samples start every
path.max_step_m / max_step_rad; each is solved by DLS warm-started from the previous sample (no
restarts: a restart could land on another branch), and a joint jump over path.max_joint_step_rad
between neighbours is refused, never "fixed" by a flip. A natural cubic spline q(s) then joins the
samples; wherever the TCP of the spline leaves the line by more than refine_fraction *
line_tolerance_m (or turns away from the slerp by the angle that would move a point at the TCP
offset's radius as far) the interval is halved with a new IK sample, until none does. The rest of
the tolerance is left to the controller's interpolation between the timed trajectory points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from gnfactor_ros.motion.ik import IKResult, IKSolver
from gnfactor_ros.motion.plan import Refusal
from gnfactor_ros.motion.robot import Pose, XArm7Model
from gnfactor_ros.motion.spline import JointSpline

# Where each interval is checked between its samples (fractions of the interval).
_CHECK_FRACTIONS = np.array([0.25, 0.5, 0.75])
# A joint this close to a limit (rad) when the IK fails means the limit stopped it.
_AT_LIMIT_RAD = 1e-6


def interpolate_pose(start: Pose, target: Pose, s: float) -> Pose:
    """The pose at path parameter s: lerp of the position, slerp of the orientation."""
    turn = pin.log3(start.rotation.T @ target.rotation)                   # (3,) body frame
    return Pose(position=start.position + s * (target.position - start.position),
                rotation=start.rotation @ pin.exp3(s * turn))


def line_distance(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance (S,) of points (S, 3) from the segment start -> end (3,)."""
    axis = end - start
    length_sq = float(axis @ axis)
    if length_sq == 0.0:
        return np.linalg.norm(points - start, axis=1)
    t = np.clip((points - start) @ axis / length_sq, 0.0, 1.0)            # (S,)
    return np.linalg.norm(points - (start + t[:, None] * axis), axis=1)


@dataclass(frozen=True, eq=False)
class LinearPath:
    """A sampled straight path: the joint spline over s, or the reason there is none."""

    refusal: Refusal | None
    message: str
    spline: JointSpline | None = None
    start: Pose | None = None
    target: Pose | None = None
    length_m: float = 0.0
    rotation_rad: float = 0.0
    line_deviation_m: float = 0.0     # worst TCP distance from the line at the checked points

    @property
    def ok(self) -> bool:
        return self.refusal is None


class LinearPathSampler:
    """Samples and refines the straight path from joints q_start to a target TCP pose."""

    def __init__(self, model: XArm7Model, ik: IKSolver) -> None:
        self.model = model
        self.ik = ik
        self.config = model.config.path

    def _diagnose(self, result: IKResult, s: float) -> tuple[Refusal, str]:
        """Why the IK failed at path parameter s: limit, singularity, or out of reach."""
        names = self.model.joint_names
        lower = np.flatnonzero(result.q <= self.model.lower + _AT_LIMIT_RAD)
        upper = np.flatnonzero(result.q >= self.model.upper - _AT_LIMIT_RAD)
        where = f'at {s:.0%} of the path'
        if len(lower) or len(upper):
            joint, side = (lower[0], 'lower') if len(lower) else (upper[0], 'upper')
            limit = (self.model.lower if side == 'lower' else self.model.upper)[joint]
            return Refusal.JOINT_LIMIT, (f'the straight path crosses the {side} limit of '
                                         f'{names[joint]} ({limit:.4f} rad) {where}')
        sigma = self.model.min_singular_value(result.q)
        if sigma < self.config.min_singular_value:
            return Refusal.SINGULARITY, (f'the path runs into a singularity {where} (min '
                                         f'singular value {sigma:.2g} < '
                                         f'{self.config.min_singular_value})')
        return Refusal.UNREACHABLE, (f'the path leaves the reachable space {where} (IK error '
                                     f'{result.position_error * 1e3:.1f} mm, '
                                     f'{math.degrees(result.orientation_error):.1f} deg)')

    def _solve_sample(self, start: Pose, target: Pose, s: float, seed: np.ndarray,
                      previous: np.ndarray) -> tuple[np.ndarray | None, Refusal | None, str]:
        """IK of the pose at s from seed; refuse on failure, a joint jump or a singularity."""
        result = self.ik.dls(interpolate_pose(start, target, s), seed)
        if not result.ok:
            return (None, *self._diagnose(result, s))
        jump = np.abs(result.q - previous)
        if jump.max() > self.config.max_joint_step_rad:
            joint = self.model.joint_names[int(jump.argmax())]
            return None, Refusal.JOINT_JUMP, (
                f'{joint} jumps {jump.max():.3f} rad between path samples at {s:.0%} of the path '
                f'(> {self.config.max_joint_step_rad}): the line needs a configuration flip')
        sigma = self.model.min_singular_value(result.q)
        if sigma < self.config.min_singular_value:
            return None, Refusal.SINGULARITY, (
                f'the path passes a singularity at {s:.0%} of the path (min singular value '
                f'{sigma:.2g} < {self.config.min_singular_value})')
        return result.q, None, ''

    def sample(self, q_start: np.ndarray, target: Pose) -> LinearPath:
        """The refined joint spline of the straight path from q_start (7,) to target."""
        cfg = self.config
        start = self.model.fk(q_start)
        length = float(np.linalg.norm(target.position - start.position))
        rotation = float(np.linalg.norm(pin.log3(start.rotation.T @ target.rotation)))
        sigma = self.model.min_singular_value(q_start)
        if sigma < cfg.min_singular_value:
            return LinearPath(Refusal.SINGULARITY, f'the start joints are at a singularity (min '
                              f'singular value {sigma:.2g} < {cfg.min_singular_value})')
        count = max(1, math.ceil(length / cfg.max_step_m), math.ceil(rotation / cfg.max_step_rad))
        knots = list(np.linspace(0.0, 1.0, count + 1))
        joints = [np.asarray(q_start, dtype=np.float64)]
        for s in knots[1:]:
            q, refusal, message = self._solve_sample(start, target, s, joints[-1], joints[-1])
            if refusal is not None:
                return LinearPath(refusal, message)
            joints.append(q)
        budget = cfg.refine_fraction * cfg.line_tolerance_m
        while True:
            spline = JointSpline(np.array(knots), np.array(joints))
            deviation, bad = self._check(spline, start, target, budget)
            if not bad:
                return LinearPath(None, 'ok', spline, start, target, length, rotation, deviation)
            if len(knots) + len(bad) > cfg.max_samples:
                return LinearPath(Refusal.LINE_DEVIATION, (
                    f'{len(knots) + len(bad)} path samples would be needed to keep the TCP '
                    f'within {budget * 1e3:.1f} mm of the line (> path.max_samples '
                    f'{cfg.max_samples})'))
            for i in reversed(bad):            # from the end: indices before i stay valid
                s = 0.5 * (knots[i] + knots[i + 1])
                seed = spline(np.array([s]))[0]
                q, refusal, message = self._solve_sample(start, target, s, seed, joints[i])
                if refusal is None and np.abs(q - joints[i + 1]).max() > cfg.max_joint_step_rad:
                    refusal, message = Refusal.JOINT_JUMP, f'joint jump at {s:.0%} of the path'
                if refusal is not None:
                    return LinearPath(refusal, message)
                knots.insert(i + 1, s)
                joints.insert(i + 1, q)

    def _check(self, spline: JointSpline, start: Pose, target: Pose,
               budget: float) -> tuple[float, list[int]]:
        """Worst line distance between samples, and the intervals that exceed the budget."""
        knots = spline.knots
        s = (knots[:-1, None] + np.diff(knots)[:, None] * _CHECK_FRACTIONS).ravel()  # (I*3,)
        qs = spline(s)                                                     # (I*3, 7)
        positions = np.empty((len(s), 3))
        turn_error = np.empty(len(s))
        for k, (s_k, q) in enumerate(zip(s, qs)):
            pose = self.model.fk(q)
            positions[k] = pose.position
            wanted = interpolate_pose(start, target, float(s_k))
            turn_error[k] = np.linalg.norm(pin.log3(wanted.rotation.T @ pose.rotation))
        distance = line_distance(positions, start.position, target.position)  # (I*3,)
        # The orientation budget: the angle that moves a point at the TCP-offset radius (or
        # 0.1 m, whichever is larger) by the same distance as the position budget.
        radius = max(0.1, float(np.linalg.norm(self.model.config.robot.tcp_offset_xyz)))
        excess = np.maximum(distance / budget, turn_error * radius / budget)
        per_interval = excess.reshape(-1, len(_CHECK_FRACTIONS)).max(axis=1)  # (I,)
        return float(distance.max()), [int(i) for i in np.flatnonzero(per_interval > 1.0)]
