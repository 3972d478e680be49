"""The xArm7 kinematic model: example-robot-data's URDF in Pinocchio, plus the gripper's TCP frame.

The URDF is the one source of truth for the arm's geometry (the simulated cell loads the same
file into MuJoCo). The model's root is the URDF root ('world', identical to 'link_base'): every
pose here is in that robot base frame. The TCP is an extra frame rigidly attached to the flange
(link_eef) at the configured offset. Limits come from config/xarm7.yaml and are checked to be
within the URDF's own (config may only tighten them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from gnfactor_ros.core.scene import ConfigError, require
from gnfactor_ros.motion.config import MotionConfig
from gnfactor_ros.robot_description import xarm7_urdf_path

TCP_FRAME = 'tcp'
# Config limits may exceed the URDF's by rounding (2 pi typed as 6.2832) but no more.
_LIMIT_SLACK = 1e-4


@dataclass(frozen=True, eq=False)          # arrays inside: compare with pose_error, not ==
class Pose:
    """A TCP pose in the robot base frame: position (3,) m and rotation matrix (3, 3)."""

    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        # Read-only copies: a frozen dataclass should not be changed through its arrays either.
        for name, shape in (('position', (3,)), ('rotation', (3, 3))):
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f'Pose.{name} shape {value.shape}: expected {shape}')
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    @classmethod
    def from_se3(cls, placement: pin.SE3) -> Pose:
        return cls(position=np.array(placement.translation), rotation=np.array(placement.rotation))

    def to_se3(self) -> pin.SE3:
        return pin.SE3(self.rotation, self.position)

    @property
    def quaternion(self) -> np.ndarray:
        """Unit quaternion (4,) in ROS order (x, y, z, w), w >= 0."""
        xyzw = pin.Quaternion(self.rotation).coeffs()  # (4,) x, y, z, w
        return np.array(xyzw) * (1.0 if xyzw[3] >= 0 else -1.0)

    @classmethod
    def from_quaternion(cls, position: np.ndarray, xyzw: np.ndarray) -> Pose:
        """Pose from a position (3,) and a quaternion (4,) (x, y, z, w); normalizes it."""
        q = np.asarray(xyzw, dtype=np.float64)
        q = q / np.linalg.norm(q)
        rotation = pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()  # (3, 3)
        return cls(position=np.asarray(position, dtype=np.float64), rotation=rotation)


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position error m, orientation error rad) between two poses."""
    return (float(np.linalg.norm(a.position - b.position)),
            float(np.linalg.norm(pin.log3(a.rotation @ b.rotation.T))))


class XArm7Model:
    """Forward kinematics, TCP Jacobian and joint limits of the xArm7 (one Pinocchio data)."""

    def __init__(self, config: MotionConfig) -> None:
        self.config = config
        urdf = xarm7_urdf_path()
        self.model = pin.buildModelFromUrdf(str(urdf))
        names = tuple(self.model.names[1:])
        require(names == config.robot.joint_names,
                f'robot.joint_names={config.robot.joint_names}: the URDF {urdf.name} has '
                f'{names} (in this order)')
        if not self.model.existFrame(config.robot.flange_frame):
            raise ConfigError(f'robot.flange_frame={config.robot.flange_frame!r} is not a frame '
                              f'of {urdf.name}')
        flange = self.model.getFrameId(config.robot.flange_frame)
        offset = pin.SE3(pin.rpy.rpyToMatrix(np.array(config.robot.tcp_offset_rpy)),
                         np.array(config.robot.tcp_offset_xyz, dtype=np.float64))
        parent = self.model.frames[flange]
        self.tcp_frame = self.model.addFrame(pin.Frame(
            TCP_FRAME, parent.parentJoint, flange, parent.placement * offset,
            pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        limits = config.limits
        self.lower = np.array(limits.position_lower, dtype=np.float64)       # (7,)
        self.upper = np.array(limits.position_upper, dtype=np.float64)       # (7,)
        self.velocity = np.array(limits.velocity, dtype=np.float64)          # (7,)
        self.acceleration = np.array(limits.acceleration, dtype=np.float64)  # (7,)
        self.jerk = np.array(limits.jerk, dtype=np.float64)                  # (7,)
        self._check_against_urdf(urdf.name)
        # Joints whose range spans more than a turn: q and q +- 2 pi are the same TCP pose.
        self.wraps = (self.upper - self.lower) > 2.0 * np.pi - 1e-9          # (7,)
        self.home = np.array(config.robot.home, dtype=np.float64)
        require(self.within_limits(self.home),
                f'robot.home={config.robot.home}: expected within the position limits')

    def _check_against_urdf(self, urdf_name: str) -> None:
        bounds = (('position_lower', self.lower < self.model.lowerPositionLimit - _LIMIT_SLACK),
                  ('position_upper', self.upper > self.model.upperPositionLimit + _LIMIT_SLACK),
                  ('velocity', self.velocity > self.model.velocityLimit + _LIMIT_SLACK))
        for name, too_wide in bounds:
            if too_wide.any():
                joint = self.config.robot.joint_names[int(np.flatnonzero(too_wide)[0])]
                urdf = {'position_lower': self.model.lowerPositionLimit,
                        'position_upper': self.model.upperPositionLimit,
                        'velocity': self.model.velocityLimit}[name]
                raise ConfigError(f'limits.{name} of {joint} is wider than {urdf_name} allows '
                                  f'({urdf.tolist()}): config may only tighten the URDF')

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.config.robot.joint_names

    @property
    def dof(self) -> int:
        return self.model.nq

    def within_limits(self, q: np.ndarray, tolerance: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def fk(self, q: np.ndarray) -> Pose:
        """TCP pose at joints q (7,)."""
        pin.forwardKinematics(self.model, self.data, q)
        return Pose.from_se3(pin.updateFramePlacement(self.model, self.data, self.tcp_frame))

    def fk_positions(self, qs: np.ndarray) -> np.ndarray:
        """TCP positions (S, 3) of joint configurations qs (S, 7)."""
        out = np.empty((len(qs), 3))
        for i, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            out[i] = pin.updateFramePlacement(self.model, self.data, self.tcp_frame).translation
        return out

    def tcp_jacobian(self, q: np.ndarray) -> tuple[pin.SE3, np.ndarray]:
        """TCP placement and its (6, 7) Jacobian [linear; angular] in the base-aligned frame."""
        jacobian = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_frame,
                                            pin.LOCAL_WORLD_ALIGNED)  # (6, 7)
        return self.data.oMf[self.tcp_frame], jacobian

    def min_singular_value(self, q: np.ndarray) -> float:
        """Smallest singular value of the TCP Jacobian: 0 at a singularity."""
        _, jacobian = self.tcp_jacobian(q)
        return float(np.linalg.svd(jacobian, compute_uv=False)[-1])

    def wrap_toward(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """q (7,) with each multi-turn joint moved by a multiple of 2 pi nearest reference."""
        turns = np.round((reference - q) / (2.0 * np.pi))                    # (7,)
        shifted = q + 2.0 * np.pi * turns
        ok = self.wraps & (shifted >= self.lower) & (shifted <= self.upper)
        return np.where(ok, shifted, q)
