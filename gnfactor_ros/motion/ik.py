"""Inverse kinematics of the TCP: damped least squares with joint limits, warm start, restarts.

One DLS run iterates dq = J^T (J J^T + lambda^2 I)^-1 e on the 6-vector error e = [p* - p,
log3(R* R^T)] (both in the base frame, matching the base-aligned Jacobian), caps the step norm
(cold seeds far from the answer otherwise overshoot) and clamps to the joint limits. Minimal-norm
steps from a warm start stay on the same branch of the redundant arm's self-motion, which is what
keeps a path's joints continuous. When the warm start fails (or lands farther than
ik.warm_accept_rad from the current joints, as it can from a cold seed), restarts run from a
fixed, seeded table of configurations (the same every call: planning is deterministic),
collecting up to `solutions_to_compare` distinct solutions and returning the one nearest the
current joints
(multi-turn joints are first shifted by 2 pi toward them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from gnfactor_ros.motion.robot import Pose, XArm7Model

# Two solutions closer than this (rad, max over joints) are the same solution.
_SAME_SOLUTION_RAD = 1e-3
# A DLS step smaller than this means the iterate is pinned (at a limit or a singularity).
_STALLED_STEP = 1e-10


@dataclass(frozen=True, eq=False)
class IKResult:
    """One solve: the solution (or best iterate when not ok) and what it took."""

    ok: bool
    q: np.ndarray                 # (7,)
    position_error: float         # m
    orientation_error: float      # rad
    iterations: int               # DLS iterations over all attempts
    attempts: int                 # 1 = the warm start sufficed


class IKSolver:
    """DLS IK for one XArm7Model, with the tolerances and restart table of config.ik."""

    def __init__(self, model: XArm7Model) -> None:
        self.model = model
        self.config = model.config.ik
        rng = np.random.default_rng(self.config.seed)
        # Multi-turn joints are seeded within one turn: the wrap toward the current joints
        # picks the turn afterwards.
        lower = np.where(model.wraps, -np.pi, model.lower)
        upper = np.where(model.wraps, np.pi, model.upper)
        random_seeds = rng.uniform(lower, upper, size=(self.config.restarts, model.dof))
        self.seeds = np.vstack([model.home[None], random_seeds])[:self.config.restarts]  # (R, 7)

    def dls(self, target: Pose, seed: np.ndarray,
            max_iterations: int | None = None) -> IKResult:
        """One damped-least-squares run from seed (7,), clamped to the joint limits."""
        cfg = self.config
        model = self.model
        q = np.clip(np.asarray(seed, dtype=np.float64), model.lower, model.upper)
        damping = np.eye(6) * cfg.damping ** 2
        error = np.zeros(6)
        p_err = r_err = np.inf
        iterations = 0
        for iterations in range(1, (max_iterations or cfg.max_iterations) + 1):
            placement, jacobian = model.tcp_jacobian(q)
            error[:3] = target.position - placement.translation
            error[3:] = pin.log3(target.rotation @ placement.rotation.T)
            p_err = float(np.linalg.norm(error[:3]))
            r_err = float(np.linalg.norm(error[3:]))
            if p_err < cfg.position_tolerance_m and r_err < cfg.orientation_tolerance_rad:
                return IKResult(True, q, p_err, r_err, iterations - 1, 1)
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error)  # (7,)
            norm = float(np.linalg.norm(step))
            if norm > cfg.max_step_rad:
                step *= cfg.max_step_rad / norm
            q_next = np.clip(q + step, model.lower, model.upper)
            if float(np.abs(q_next - q).max()) < _STALLED_STEP:
                break
            q = q_next
        placement = model.fk(q)
        p_err = float(np.linalg.norm(target.position - placement.position))
        r_err = float(np.linalg.norm(pin.log3(target.rotation @ placement.rotation.T)))
        ok = p_err < cfg.position_tolerance_m and r_err < cfg.orientation_tolerance_rad
        return IKResult(ok, q, p_err, r_err, iterations, 1)

    def solve(self, target: Pose, current: np.ndarray, *, restarts: bool = True,
              nearest: bool = True) -> IKResult:
        """Solve for target warm-started at current (7,); else try the seeded restarts.

        The restarts run when the warm start fails or, with `nearest`, when its solution lies
        farther than ik.warm_accept_rad (L2) from current. Returns the solution nearest current
        among those found (multi-turn joints first shifted by 2 pi toward current; without
        `nearest` the first one found), or the best failed iterate with ok=False.
        """
        current = np.asarray(current, dtype=np.float64)
        warm = self.dls(target, current)
        if warm.ok:
            warm = dataclasses.replace(warm, q=self.model.wrap_toward(warm.q, current))
            near = float(np.linalg.norm(warm.q - current)) <= self.config.warm_accept_rad
            if near or not (restarts and nearest):
                return warm
        elif not restarts:
            return warm
        # A failed warm start, or one that wandered far: compare with the seeded restarts.
        wanted = self.config.solutions_to_compare if nearest else 1
        solutions: list[np.ndarray] = [warm.q] if warm.ok else []
        best, iterations, attempts = warm, warm.iterations, 1
        for seed in self.seeds:
            if len(solutions) >= wanted:
                break
            attempts += 1
            result = self.dls(target, seed)
            iterations += result.iterations
            if not result.ok:
                if result.position_error < best.position_error:
                    best = result
                continue
            q = self.model.wrap_toward(result.q, current)
            if all(np.abs(q - other).max() > _SAME_SOLUTION_RAD for other in solutions):
                solutions.append(q)
        if not solutions:
            return IKResult(False, best.q, best.position_error, best.orientation_error,
                            iterations, attempts)
        chosen = min(solutions, key=lambda q: float(np.linalg.norm(q - current)))
        final = self.model.fk(chosen)
        p_err = float(np.linalg.norm(target.position - final.position))
        r_err = float(np.linalg.norm(pin.log3(target.rotation @ final.rotation.T)))
        return IKResult(True, chosen, p_err, r_err, iterations, attempts)
