"""A natural cubic spline q(s) through the path's IK samples, with derivatives up to the third.

The timing needs dq/ds and d2q/ds2 (and d3q/ds3 for jerk) along the path: a C2 spline gives a
continuous joint acceleration q'' s_dot^2 + q' s_ddot once s(t) is jerk-limited, and a bounded,
piecewise-constant third derivative. Natural end conditions (q'' = 0 at s = 0 and 1) need no
guessed end slopes; the path sampler refines wherever the spline leaves the straight line.
"""

from __future__ import annotations

import numpy as np


class JointSpline:
    """Natural cubic spline through knots s (K,), strictly increasing, and joints q (K, J)."""

    def __init__(self, s: np.ndarray, q: np.ndarray) -> None:
        s = np.asarray(s, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
        if s.ndim != 1 or q.ndim != 2 or len(s) != len(q) or len(s) < 2:
            raise ValueError(f'spline knots s {s.shape}, q {q.shape}: expected (K,) and (K, J) '
                             'with K >= 2')
        h = np.diff(s)                                                     # (K-1,)
        if not np.all(h > 0):
            raise ValueError(f'spline knots {s.tolist()}: expected strictly increasing')
        self.knots = s
        self.values = q
        second = np.zeros_like(q)                                          # (K, J)
        if len(s) > 2:
            # Tridiagonal system for the interior second derivatives (natural: ends are 0).
            n = len(s) - 2
            matrix = np.zeros((n, n))
            idx = np.arange(n)
            matrix[idx, idx] = 2.0 * (h[:-1] + h[1:])
            matrix[idx[1:], idx[:-1]] = h[1:-1]
            matrix[idx[:-1], idx[1:]] = h[1:-1]
            slopes = np.diff(q, axis=0) / h[:, None]                       # (K-1, J)
            rhs = 6.0 * (slopes[1:] - slopes[:-1])                         # (K-2, J)
            second[1:-1] = np.linalg.solve(matrix, rhs)
        # Per-segment polynomial a + b t + c t^2 + d t^3 in t = s - s_i.
        hh = h[:, None]                                                    # (K-1, 1)
        self._coef = np.stack([
            q[:-1],
            (q[1:] - q[:-1]) / hh - hh * (2.0 * second[:-1] + second[1:]) / 6.0,
            second[:-1] / 2.0,
            (second[1:] - second[:-1]) / (6.0 * hh),
        ], axis=1)                                                         # (K-1, 4, J)

    @property
    def dof(self) -> int:
        return self.values.shape[1]

    def __call__(self, s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """q or its derivative d^n q / ds^n (n <= 3) at s (S,): returns (S, J)."""
        if derivative not in (0, 1, 2, 3):
            raise ValueError(f'spline derivative {derivative}: expected 0, 1, 2 or 3')
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        segment = np.clip(np.searchsorted(self.knots, s, side='right') - 1, 0,
                          len(self.knots) - 2)                             # (S,)
        t = (s - self.knots[segment])[:, None]                             # (S, 1)
        a, b, c, d = np.moveaxis(self._coef[segment], 1, 0)                # 4 x (S, J)
        if derivative == 0:
            return a + t * (b + t * (c + t * d))
        if derivative == 1:
            return b + t * (2.0 * c + 3.0 * t * d)
        if derivative == 2:
            return 2.0 * c + 6.0 * t * d
        return 6.0 * d

    def derivative_bounds(self, samples_per_segment: int = 8) -> np.ndarray:
        """Max |d^n q / ds^n| per joint for n = 1, 2, 3: returns (3, J).

        The first and second derivatives are maximized over a grid of each segment (plus the
        knots); the third is exact (constant per segment).
        """
        fractions = np.linspace(0.0, 1.0, samples_per_segment + 1)        # (F,)
        grid = (self.knots[:-1, None] + np.diff(self.knots)[:, None] * fractions).ravel()
        first = np.abs(self(grid, 1)).max(axis=0)                          # (J,)
        second = np.abs(self(grid, 2)).max(axis=0)                         # (J,)
        third = np.abs(6.0 * self._coef[:, 3]).max(axis=0)                 # (J,)
        return np.stack([first, second, third])                            # (3, J)
