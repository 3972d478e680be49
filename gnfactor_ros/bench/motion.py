"""`gnfactor bench motion`: IK solves per second and planning time, each next to a plain variant.

- IK warm start (seed 0.05 rad from the answer) vs the same targets from a cold seed (home);
- IK cold with the seeded restarts vs a single DLS run from home (what restarts cost and buy);
- planning a typical 30 cm move with a 90 deg wrist turn (path IK + refinement + Ruckig timing)
  vs a naive planner that samples the line uniformly every 1 mm / 0.5 deg instead of refining;
- the timing alone (1-DoF Ruckig on s + the executed-motion check) vs one 7-DoF Ruckig
  joint-space move between the same end points (not a straight line: the cost of staying on it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
from ruckig import InputParameter, Ruckig, Trajectory

from gnfactor_ros.bench.timing import BenchSettings, measure, Row, Timing
from gnfactor_ros.motion.config import load_motion_config, MotionConfig
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose


def _per_item(timing: Timing, count: int) -> Timing:
    return Timing(median_s=timing.median_s / count, min_s=timing.min_s / count,
                  repeats=timing.repeats)


def _targets(planner: LinearMotionPlanner, count: int) -> list[tuple[np.ndarray, Pose]]:
    model = planner.model
    rng = np.random.default_rng(0)
    lower = np.where(model.wraps, -np.pi, model.lower)
    upper = np.where(model.wraps, np.pi, model.upper)
    return [(q, model.fk(q)) for q in rng.uniform(lower, upper, size=(count, model.dof))]


def _ik_rows(planner: LinearMotionPlanner, count: int, repeats: int) -> list[Row]:
    ik, home = planner.ik, planner.model.home
    rng = np.random.default_rng(1)
    targets = _targets(planner, count)
    seeds = [np.clip(q + rng.normal(0.0, 0.05, size=7), planner.model.lower,
                     planner.model.upper) for q, _ in targets]

    def rate(results: list) -> str:
        return f'{100.0 * sum(r.ok for r in results) / len(results):.0f}%'

    warm = [ik.solve(pose, seed, restarts=False) for (_, pose), seed in zip(targets, seeds)]
    single = [ik.dls(pose, home) for _, pose in targets]
    cold = [ik.solve(pose, home) for _, pose in targets]
    t_warm = _per_item(measure(lambda: [ik.solve(pose, seed, restarts=False)
                                        for (_, pose), seed in zip(targets, seeds)],
                               repeats=repeats), count)
    t_single = _per_item(measure(lambda: [ik.dls(pose, home) for _, pose in targets],
                                 repeats=repeats), count)
    t_cold = _per_item(measure(lambda: [ik.solve(pose, home) for _, pose in targets],
                               repeats=repeats), count)
    return [
        Row('motion', f'IK warm start ({count} random poses)', t_warm,
            'cold seed (home), no restarts', t_single,
            f'{1.0 / t_warm.median_s:,.0f} solves/s, success {rate(warm)} vs {rate(single)}'),
        Row('motion', f'IK cold, restarts + nearest of 3 ({count} random poses)', t_cold,
            'one DLS run from home', t_single,
            f'{1.0 / t_cold.median_s:,.0f} solves/s, success {rate(cold)} vs {rate(single)}; '
            'ratio < 1 = cost of the restarts'),
    ]


def typical_move(planner: LinearMotionPlanner) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From home: 30 cm sideways and down with a 90 deg turn about the tool axis."""
    start = planner.model.fk(planner.model.home)
    direction = np.array([0.0, 0.3, -0.1]) / math.hypot(0.3, 0.1)
    rotation = start.rotation @ pin.exp3(np.array([0.0, 0.0, math.pi / 2]))
    target = Pose(position=start.position + 0.3 * direction, rotation=rotation)
    return planner.model.home, target.position, target.quaternion


def _joint_space_ruckig(planner: LinearMotionPlanner, q0: np.ndarray, q1: np.ndarray):
    model = planner.model
    request = InputParameter(model.dof)
    request.current_position, request.target_position = q0.tolist(), q1.tolist()
    request.current_velocity = request.current_acceleration = [0.0] * model.dof
    request.target_velocity = request.target_acceleration = [0.0] * model.dof
    request.max_velocity = model.velocity.tolist()
    request.max_acceleration = model.acceleration.tolist()
    request.max_jerk = model.jerk.tolist()
    otg, trajectory = Ruckig(model.dof), Trajectory(model.dof)

    def solve() -> Trajectory:
        otg.calculate(request, trajectory)
        return trajectory
    return solve


def _plan_rows(config: MotionConfig, repeats: int) -> list[Row]:
    planner = LinearMotionPlanner(config)
    naive = LinearMotionPlanner(dataclasses.replace(config, path=dataclasses.replace(
        config.path, max_step_m=0.001, max_step_rad=math.radians(0.5), max_samples=5000)))
    request = typical_move(planner)
    result, naive_result = planner.plan(*request, True), naive.plan(*request, True)
    if not (result.ok and naive_result.ok):
        raise RuntimeError(f'the benchmark move was refused: {result.message} / '
                           f'{naive_result.message}')
    t_plan = measure(lambda: planner.plan(*request, True), repeats=repeats)
    t_naive = measure(lambda: naive.plan(*request, True), repeats=repeats)
    path = planner.sampler.sample(request[0], Pose.from_quaternion(request[1], request[2]))
    t_timing = measure(lambda: planner.timer.time(path.spline, path.length_m,
                                                  path.rotation_rad), repeats=repeats)
    joint_space = _joint_space_ruckig(planner, path.spline.values[0], path.spline.values[-1])
    t_joint = measure(joint_space, repeats=repeats)
    stats, naive_stats = result.stats, naive_result.stats
    return [
        Row('motion', '30 cm + 90 deg wrist turn: plan (path IK + Ruckig timing)', t_plan,
            'naive uniform 1 mm / 0.5 deg path', t_naive,
            f'{stats.path_samples} vs {naive_stats.path_samples} IK samples, line deviation '
            f'{stats.line_deviation_m * 1e3:.3f} vs {naive_stats.line_deviation_m * 1e3:.3f} mm'
            f', motion {stats.duration_s:.2f} vs {naive_stats.duration_s:.2f} s'),
        Row('motion', '30 cm + 90 deg wrist turn: timing only (1-DoF Ruckig + check)', t_timing,
            '7-DoF Ruckig joint-space (not straight)', t_joint,
            f'{t_joint.median_s * 1e6:.0f} us for the joint-space move; motion '
            f'{stats.duration_s:.2f} s on the line vs {joint_space().duration:.2f} s '
            'joint-space; ratio < 1 = cost of staying on the line'),
    ]


def bench_motion(settings: BenchSettings) -> list[Row]:
    """The motion benchmark rows; settings.quick = 10 poses and whatever repeats it says."""
    config = load_motion_config()
    count = 10 if settings.quick else 200
    planner = LinearMotionPlanner(config)
    return _ik_rows(planner, count, settings.repeats) + _plan_rows(config, settings.repeats)
