"""Time parameterization of a straight path q(s) with Ruckig: a 1-DoF problem on s, then a check.

Design choice. Ruckig's community build is offline-safe only for a single segment (intermediate
waypoints call its cloud API), and a 7-DoF Ruckig segment moves every joint on its own profile,
so its interior leaves the Cartesian line; chaining 7-DoF segments between path samples would need
the velocity at every sample chosen by hand (the hard part of the problem) and still leaves the
line inside each segment. Instead the geometric path stays exactly the sampled straight path and
only the speed along it is chosen: Ruckig times the path parameter s from rest (s = 0) to rest
(s = 1) under limits (v_s, a_s, j_s) derived from the joints' limits and the spline's dq/ds,
d2q/ds2, d3q/ds3. With q_dot = q' s_dot, q_ddot = q'' s_dot^2 + q' s_ddot and
q_dddot = q''' s_dot^3 + 3 q'' s_dot s_ddot + q' s_dddot, bounding each term by the path's maxima
gives limits that respect every joint (half of the acceleration and jerk budget is kept for the
curvature terms), plus the TCP speed caps (the TCP moves length * s_dot). One Ruckig call,
microseconds, jerk-limited, at rest at both ends (keyframes are rest points).

The bounds are conservative but the result is not trusted blindly: the trajectory points are
interpolated as the controller will execute them (quintic Hermite, `sample_plan`) and every
joint's position, velocity, acceleration and jerk is verified on a fine time grid; if any exceeds
its limit the whole profile is slowed by the time-scaling factor k (limits v/k, a/k^2, j/k^3 give
exactly s(t/k)) and checked again. (The quintic between 10 ms points overshoots Ruckig's
bang-bang jerk by up to about a quarter on wrist-only moves; this check is what catches it.)
The price of one global bound: a path with one fast stretch (e.g. near a singularity) is slow
all along.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from gnfactor_ros.motion.plan import PlanArrays, Refusal, sample_plan
from gnfactor_ros.motion.robot import XArm7Model
from gnfactor_ros.motion.spline import JointSpline

# Share of the acceleration / jerk limit left to the curvature terms of the chain rule.
_CURVATURE_SHARE = 0.5
# Extra slow-down on top of the measured excess, so a re-check does not land on the edge.
_SLOWDOWN_MARGIN = 1.02
_TINY = 1e-12


@dataclass(frozen=True, eq=False)
class TimedPath:
    """The timed trajectory points (PlanArrays), or the reason there are none."""

    refusal: Refusal | None
    message: str
    arrays: PlanArrays | None = None
    slowdown: float = 1.0
    peak_usage: tuple[float, float, float] = (0.0, 0.0, 0.0)  # max |v|/v_max, |a|/.., |j|/..

    @property
    def ok(self) -> bool:
        return self.refusal is None

    @property
    def duration(self) -> float:
        return float(self.arrays.times[-1]) if self.arrays is not None else 0.0


def _safe_ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """numerator / denominator with inf where the denominator is ~0 (joint does not move)."""
    return np.where(denominator > _TINY, numerator / np.maximum(denominator, _TINY), np.inf)


class PathTimer:
    """Times joint splines over s in [0, 1] under an XArm7Model's limits and config.timing."""

    def __init__(self, model: XArm7Model) -> None:
        self.model = model
        self.config = model.config.timing
        self._ruckig = Ruckig(1)

    def path_limits(self, spline: JointSpline, length_m: float,
                    rotation_rad: float) -> tuple[float, float, float]:
        """(v_s, a_s, j_s): limits on s that keep every joint within its limits."""
        d1, d2, d3 = spline.derivative_bounds()                            # 3 x (7,)
        m = self.model
        v_s = float(np.min(_safe_ratio(m.velocity, d1)))
        if length_m > _TINY:
            v_s = min(v_s, self.config.max_tcp_speed_m_s / length_m)
        if rotation_rad > _TINY:
            v_s = min(v_s, self.config.max_tcp_angular_speed_rad_s / rotation_rad)
        centripetal = _safe_ratio(_CURVATURE_SHARE * m.acceleration, d2)  # (7,)
        v_s = min(v_s, float(np.sqrt(np.min(centripetal))))
        a_s = float(np.min(_safe_ratio(m.acceleration - d2 * v_s ** 2, d1)))
        curvature_jerk = d3 * v_s ** 3 + 3.0 * d2 * v_s * a_s             # (7,)
        # Scaling time by 1/k scales the curvature jerk by k^3: keep it within its share.
        k = min(1.0, float(np.min(np.cbrt(_safe_ratio(_CURVATURE_SHARE * m.jerk,
                                                      curvature_jerk)))))
        v_s, a_s = v_s * k, a_s * k ** 2
        curvature_jerk = d3 * v_s ** 3 + 3.0 * d2 * v_s * a_s
        j_s = float(np.min(_safe_ratio(m.jerk - curvature_jerk, d1)))
        return v_s, a_s, j_s

    def _profile(self, v_s: float, a_s: float, j_s: float) -> Trajectory | None:
        """Ruckig's rest-to-rest profile of s from 0 to 1, or None if it fails."""
        request = InputParameter(1)
        request.current_position = [0.0]
        request.current_velocity = [0.0]
        request.current_acceleration = [0.0]
        request.target_position = [1.0]
        request.target_velocity = [0.0]
        request.target_acceleration = [0.0]
        request.max_velocity = [v_s]
        request.max_acceleration = [a_s]
        request.max_jerk = [j_s]
        trajectory = Trajectory(1)
        result = self._ruckig.calculate(request, trajectory)
        return trajectory if result in (Result.Working, Result.Finished) else None

    @staticmethod
    def _joints(trajectory: Trajectory, spline: JointSpline,
                times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions, velocities, accelerations (T, 7) at times (T,)."""
        s, s_dot, s_ddot = (np.array(v).ravel() for v in
                            zip(*(trajectory.at_time(float(t)) for t in times)))  # 3 x (T,)
        s = np.clip(s, 0.0, 1.0)
        first = spline(s, 1)                                               # (T, 7)
        velocity = first * s_dot[:, None]
        acceleration = spline(s, 2) * s_dot[:, None] ** 2 + first * s_ddot[:, None]
        return spline(s), velocity, acceleration

    def _points(self, trajectory: Trajectory, spline: JointSpline) -> PlanArrays:
        """Trajectory points every config.timing.sample_period_s (at most), rest at both ends."""
        count = max(1, math.ceil(trajectory.duration / self.config.sample_period_s))
        times = np.linspace(0.0, trajectory.duration, count + 1)           # (P,)
        q, qd, qdd = self._joints(trajectory, spline, times)
        # Rest points exactly: the start is the current joints, the end the last IK sample.
        q[0], q[-1] = spline.values[0], spline.values[-1]
        qd[[0, -1]] = 0.0
        qdd[[0, -1]] = 0.0
        return PlanArrays(times, q, qd, qdd)

    def _usage(self, arrays: PlanArrays) -> tuple[np.ndarray, np.ndarray]:
        """What the controller executes, on the check grid: positions (T, 7), peak usage (3,)."""
        duration = float(arrays.times[-1])
        count = max(2, math.ceil(duration / self.config.check_period_s))
        executed = sample_plan(arrays, np.linspace(0.0, duration, count + 1))
        m = self.model
        usage = np.array([np.max(np.abs(executed.velocities) / m.velocity),
                          np.max(np.abs(executed.accelerations) / m.acceleration),
                          np.max(np.abs(executed.jerks) / m.jerk)])
        return executed.positions, usage

    def time(self, spline: JointSpline, length_m: float, rotation_rad: float) -> TimedPath:
        """Time the path from rest to rest; points every config.timing.sample_period_s."""
        v_s, a_s, j_s = self.path_limits(spline, length_m, rotation_rad)
        if not all(math.isfinite(x) and x > 0.0 for x in (v_s, a_s, j_s)):
            return TimedPath(Refusal.TIMING, f'no positive path limits (v_s {v_s:.3g}, a_s '
                                             f'{a_s:.3g}, j_s {j_s:.3g}) fit the joint limits')
        slowdown = 1.0
        for _ in range(self.config.max_slowdowns + 1):
            trajectory = self._profile(v_s / slowdown, a_s / slowdown ** 2, j_s / slowdown ** 3)
            if trajectory is None:
                return TimedPath(Refusal.TIMING, f'Ruckig failed for path limits v_s {v_s:.3g}, '
                                                 f'a_s {a_s:.3g}, j_s {j_s:.3g}')
            arrays = self._points(trajectory, spline)
            q, usage = self._usage(arrays)
            outside = (q < self.model.lower - 1e-9) | (q > self.model.upper + 1e-9)
            if outside.any():
                joint = self.model.joint_names[int(np.flatnonzero(outside.any(axis=0))[0])]
                return TimedPath(Refusal.JOINT_LIMIT, f'the joint path of {joint} overshoots its '
                                                      'position limit between samples')
            excess = max(usage[0], math.sqrt(usage[1]), math.cbrt(usage[2]))
            if excess <= 1.0:
                return TimedPath(None, 'ok', arrays, slowdown, tuple(float(u) for u in usage))
            slowdown *= excess * _SLOWDOWN_MARGIN
        return TimedPath(Refusal.TIMING, f'joint limits still exceeded after '
                                         f'{self.config.max_slowdowns} slow-downs (usage of v, a, '
                                         f'j limits {usage.round(3).tolist()})')
