"""How far the gripper stays above the table at a target TCP pose: box geometry, no IK.

The planner refuses a keyframe whose gripper would enter the table (motion/collision.py checks
the whole arm at every path sample). The gripper's share of that check depends on the target TCP
pose alone: the gripper boxes (flange frame, CollisionConfig.gripper) placed by the pose and the
TCP offset (RobotConfig). A policy that knows it can send its most likely keyframe that clears
the table instead of an argmax the planner refuses, again at every remaining step, since a
refused keyframe leaves the scene, and so the argmax, unchanged (model/policy.py).

This is a necessary condition, not the planner's check: the links, the obstacles and the path
to the target are the planner's to judge, and it still judges every keyframe.
"""

from __future__ import annotations

import itertools

import numpy as np

from gnfactor_ros.core import rotation
from gnfactor_ros.motion.config import CollisionConfig, MotionConfig


class GripperClearance:
    """clearance(positions, quaternions): the gripper's margin above the table per TCP pose."""

    def __init__(self, collision: CollisionConfig, tcp_offset_xyz: tuple[float, float, float],
                 tcp_offset_rpy: tuple[float, float, float]) -> None:
        flange_to_tcp = rotation.euler_xyz_to_matrix(np.asarray(tcp_offset_rpy, dtype=np.float64),
                                                     degrees=False)       # (3, 3)
        corners, margins = [], []
        for box in collision.gripper:
            lo, hi = np.asarray(box.box_min), np.asarray(box.box_max)
            for pick in itertools.product((0, 1), repeat=3):
                corners.append(np.where(np.asarray(pick, dtype=bool), hi, lo))
            margin = collision.finger_margin_m if box.name == collision.fingers \
                else collision.margin_m
            margins.extend([margin] * 8)
        # Corners in the TCP frame: p_tcp = R_offset^T (p_flange - t_offset).
        flange = np.asarray(corners) - np.asarray(tcp_offset_xyz, dtype=np.float64)  # (C, 3)
        self._corners_tcp = flange @ flange_to_tcp                                    # (C, 3)
        self._margins = np.asarray(margins, dtype=np.float64)                         # (C,)
        self.table_z = float(collision.table_z)

    @classmethod
    def from_motion_config(cls, config: MotionConfig) -> 'GripperClearance':
        return cls(config.collision, config.robot.tcp_offset_xyz, config.robot.tcp_offset_rpy)

    def clearance(self, positions: np.ndarray, quaternions_xyzw: np.ndarray) -> np.ndarray:
        """positions (K, 3) m and quaternions_xyzw (K, 4) of the TCP in the base frame ->
        (K,) metres: the least (corner height above the table - that part's margin) over the
        gripper's boxes; < 0 means the planner will refuse the pose (arm_collision)."""
        p = np.asarray(positions, dtype=np.float64)
        q = np.asarray(quaternions_xyzw, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or q.shape != (p.shape[0], 4):
            raise ValueError(f'positions shape {p.shape} and quaternions shape {q.shape}: '
                             'expected (K, 3) and (K, 4)')
        rot_z = rotation.quaternion_to_matrix(rotation.normalize_quaternion(q))[:, 2, :]  # (K, 3)
        corner_z = p[:, 2:3] + rot_z @ self._corners_tcp.T                    # (K, C)
        return (corner_z - self.table_z - self._margins[None, :]).min(axis=1)  # (K,)
