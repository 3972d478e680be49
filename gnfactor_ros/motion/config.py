"""Configuration of the linear-motion executor: a frozen dataclass per part (config/xarm7.yaml).

The arm's geometry is never typed here: it comes from example-robot-data's xarm7.urdf
(gnfactor_ros.robot_description). This file holds what the executor plans under: the joint limits
(validated against the URDF's by `XArm7Model`, they may only be tighter), the TCP offset of the
gripper in use, the workspace box, what the whole arm must stay out of (table, obstacles, with
the gripper's boxes), and the solver, path, timing and gripper settings.
`load_motion_config` (core/config_loader.py) rejects unknown keys by name, so a typo never falls
back to a default, and refuses a value of the wrong type naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from gnfactor_ros.core.config_loader import build_dataclass
from gnfactor_ros.core.scene import ConfigError, require
from gnfactor_ros.paths import config_dir

JOINT_NAMES = tuple(f'joint{i}' for i in range(1, 8))
_TWO_PI = 2.0 * math.pi


def _positive(values: tuple[float, ...], name: str) -> None:
    require(all(math.isfinite(v) and v > 0 for v in values),
            f'{name}={values}: expected finite numbers > 0')


@dataclass(frozen=True)
class RobotConfig:
    """Which joints and frames of the URDF are the arm, and where the TCP sits on the flange."""

    joint_names: tuple[str, ...] = JOINT_NAMES
    flange_frame: str = 'link_eef'
    tcp_offset_xyz: tuple[float, float, float] = (0.0, 0.0, 0.172)   # xArm gripper TCP
    tcp_offset_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home: tuple[float, ...] = (0.0, 0.0, 0.0, 1.5708, 0.0, 1.5708, 0.0)

    def __post_init__(self) -> None:
        require(len(self.joint_names) == len(set(self.joint_names)) > 0,
                f'robot.joint_names={self.joint_names}: expected distinct names')
        require(len(self.tcp_offset_xyz) == 3 and len(self.tcp_offset_rpy) == 3,
                f'robot.tcp_offset_xyz={self.tcp_offset_xyz}, tcp_offset_rpy='
                f'{self.tcp_offset_rpy}: expected 3 numbers each')
        require(len(self.home) == len(self.joint_names),
                f'robot.home has {len(self.home)} values: expected {len(self.joint_names)}')


@dataclass(frozen=True)
class LimitsConfig:
    """Per-joint limits (rad, rad/s, rad/s^2, rad/s^3), in the order of robot.joint_names."""

    position_lower: tuple[float, ...] = (-_TWO_PI, -2.059, -_TWO_PI, -0.19198, -_TWO_PI,
                                         -1.69297, -_TWO_PI)
    position_upper: tuple[float, ...] = (_TWO_PI, 2.0944, _TWO_PI, 3.927, _TWO_PI, math.pi,
                                         _TWO_PI)
    velocity: tuple[float, ...] = (2.14,) * 7
    acceleration: tuple[float, ...] = (10.0,) * 7
    jerk: tuple[float, ...] = (50.0,) * 7

    def __post_init__(self) -> None:
        n = len(self.position_lower)
        for name in ('position_upper', 'velocity', 'acceleration', 'jerk'):
            require(len(getattr(self, name)) == n,
                    f'limits.{name} has {len(getattr(self, name))} values: expected {n} '
                    '(one per joint, like limits.position_lower)')
        for i, (lo, hi) in enumerate(zip(self.position_lower, self.position_upper)):
            require(math.isfinite(lo) and math.isfinite(hi) and lo < hi,
                    f'limits joint {i}: lower {lo} >= upper {hi}; expected finite lower < upper')
        _positive(self.velocity, 'limits.velocity')
        _positive(self.acceleration, 'limits.acceleration')
        _positive(self.jerk, 'limits.jerk')


@dataclass(frozen=True)
class WorkspaceConfig:
    """The box (metres, robot base frame = URDF root) every target TCP position must lie in."""

    box_min: tuple[float, float, float] = (0.15, -0.45, 0.02)
    box_max: tuple[float, float, float] = (0.70, 0.45, 0.70)

    def __post_init__(self) -> None:
        require(len(self.box_min) == 3 and len(self.box_max) == 3,
                f'workspace box {self.box_min}, {self.box_max}: expected 3 numbers each')
        for axis, (lo, hi) in enumerate(zip(self.box_min, self.box_max)):
            require(lo < hi, f'workspace axis {"xyz"[axis]}: min {lo} >= max {hi}')


@dataclass(frozen=True)
class BoxConfig:
    """An axis-aligned box: in the robot base frame (an obstacle) or the flange frame (a
    gripper part, whose geometry the URDF lacks)."""

    name: str
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo, hi = tuple(map(float, self.box_min)), tuple(map(float, self.box_max))
        require(len(lo) == 3 and len(hi) == 3 and all(map(math.isfinite, lo + hi))
                and all(a < b for a, b in zip(lo, hi)),
                f'box {self.name!r}: box_min={list(lo)}, box_max={list(hi)}: expected 3 finite '
                'numbers each, min < max')
        object.__setattr__(self, 'box_min', lo)
        object.__setattr__(self, 'box_max', hi)


@dataclass(frozen=True)
class CollisionConfig:
    """What the planner keeps the whole arm out of, at every path sample (motion/collision.py).

    The table is the plane z = table_z of the base frame; obstacles are fixed boxes of the cell
    (base frame). Links keep margin_m from both, the gripper's finger envelope finger_margin_m
    (fingers touch the table when they grasp a block lying on it). The gripper is not in the
    URDF: its parts are boxes in the flange frame, `fingers` naming the finger envelope.
    """

    table_z: float = 0.0
    margin_m: float = 0.01
    finger_margin_m: float = 0.0
    exempt_links: tuple[str, ...] = ('link_base',)
    obstacles: tuple[BoxConfig, ...] = ()
    gripper: tuple[BoxConfig, ...] = (
        BoxConfig('gripper_body', (-0.04, -0.058, 0.0), (0.04, 0.058, 0.13)),
        BoxConfig('fingers', (-0.011, -0.052, 0.13), (0.011, 0.052, 0.19)))
    fingers: str = 'fingers'

    def __post_init__(self) -> None:
        require(all(math.isfinite(v) for v in (self.table_z, self.margin_m,
                                               self.finger_margin_m)),
                f'collision table_z={self.table_z}, margin_m={self.margin_m}, '
                f'finger_margin_m={self.finger_margin_m}: expected finite numbers')
        require(self.margin_m >= 0, f'collision.margin_m={self.margin_m}: expected >= 0')
        for name in ('obstacles', 'gripper', 'exempt_links'):      # tuples, as the loader builds
            object.__setattr__(self, name, tuple(getattr(self, name)))
        names = [b.name for b in self.gripper]
        require(len(set(names)) == len(names), f'collision.gripper names {names}: expected '
                'distinct names')
        require(not self.fingers or self.fingers in names,
                f'collision.fingers={self.fingers!r}: expected one of the gripper boxes '
                f'{names} (or empty)')


@dataclass(frozen=True)
class IKConfig:
    """Damped least squares: tolerances, damping, iteration budget and the cold-start restarts."""

    position_tolerance_m: float = 1e-5
    orientation_tolerance_rad: float = 1e-4
    damping: float = 1e-3                # lambda of (J J^T + lambda^2 I)
    max_iterations: int = 60
    max_step_rad: float = 0.5            # per-iteration joint step cap (keeps cold solves stable)
    restarts: int = 24                   # seeded configurations tried when the warm start fails
    warm_accept_rad: float = 1.0         # ... or when its solution is farther (L2) than this
    solutions_to_compare: int = 3        # stop restarting after this many distinct solutions
    seed: int = 0

    def __post_init__(self) -> None:
        _positive((self.position_tolerance_m, self.orientation_tolerance_rad, self.damping,
                   self.max_step_rad, self.warm_accept_rad),
                  'ik tolerances/damping/max_step_rad/warm_accept_rad')
        require(self.max_iterations >= 1, f'ik.max_iterations={self.max_iterations}: >= 1')
        require(self.restarts >= 0, f'ik.restarts={self.restarts}: expected >= 0')
        require(self.solutions_to_compare >= 1,
                f'ik.solutions_to_compare={self.solutions_to_compare}: expected >= 1')


@dataclass(frozen=True)
class PathConfig:
    """Sampling of the straight Cartesian path and what makes it refused."""

    max_step_m: float = 0.01             # initial sample spacing along the line
    max_step_rad: float = 0.0349         # ... and in orientation (2 deg)
    line_tolerance_m: float = 0.002      # the TCP may leave the straight line by less than this
    refine_fraction: float = 0.5         # the joint spline is refined to this share of it
    max_joint_step_rad: float = 0.2      # a larger jump between samples is a flip: refuse
    min_singular_value: float = 0.005    # of the 6x7 TCP Jacobian (m, rad mixed): refuse below
    max_samples: int = 600
    # A target this close to the current TCP pose is a rest point (a one-point plan), not a
    # move: a sub-millimetre path has no usable derivative bounds to time it by.
    rest_tolerance_m: float = 5e-4
    rest_tolerance_rad: float = 2e-3

    def __post_init__(self) -> None:
        _positive((self.max_step_m, self.max_step_rad, self.line_tolerance_m,
                   self.max_joint_step_rad, self.min_singular_value, self.rest_tolerance_m,
                   self.rest_tolerance_rad), 'path settings')
        require(0.0 < self.refine_fraction < 1.0,
                f'path.refine_fraction={self.refine_fraction}: expected in (0, 1)')
        require(self.max_samples >= 2, f'path.max_samples={self.max_samples}: expected >= 2')


@dataclass(frozen=True)
class TimingConfig:
    """Time parameterization: TCP speed caps, the output sample period and the check grid."""

    max_tcp_speed_m_s: float = 0.5
    max_tcp_angular_speed_rad_s: float = 2.0
    sample_period_s: float = 0.01        # trajectory points (the xArm controller runs at 150 Hz)
    check_period_s: float = 0.001        # grid the executed motion's limits are verified on
    max_slowdowns: int = 4

    def __post_init__(self) -> None:
        _positive((self.max_tcp_speed_m_s, self.max_tcp_angular_speed_rad_s,
                   self.sample_period_s, self.check_period_s), 'timing settings')
        require(self.max_slowdowns >= 0, f'timing.max_slowdowns={self.max_slowdowns}: >= 0')


@dataclass(frozen=True)
class GripperConfig:
    """The xArm gripper's drive joint (rad): 0 = open, 0.85 = closed (REFERENCE 7)."""

    joint_name: str = 'drive_joint'
    open_position: float = 0.0
    closed_position: float = 0.85
    speed_rad_s: float = 1.7

    def __post_init__(self) -> None:
        require(self.open_position != self.closed_position,
                f'gripper open_position == closed_position == {self.open_position}')
        _positive((self.speed_rad_s,), 'gripper.speed_rad_s')


@dataclass(frozen=True)
class MotionConfig:
    """Everything the planner and the stand-in read."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    path: PathConfig = field(default_factory=PathConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)

    def __post_init__(self) -> None:
        n = len(self.robot.joint_names)
        require(len(self.limits.position_lower) == n,
                f'limits have {len(self.limits.position_lower)} joints: expected {n} '
                f'(robot.joint_names {self.robot.joint_names})')


def motion_config_from_dict(values: Mapping[str, Any]) -> MotionConfig:
    """Build a MotionConfig from a nested mapping: values coerced by annotation, unknown
    sections and keys refused by name (core/config_loader.py)."""
    return build_dataclass(MotionConfig, values)


def load_motion_config(name_or_path: str | Path = 'xarm7') -> MotionConfig:
    """Load config/<name>.yaml (default xarm7) or a YAML file path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = config_dir() / f'{name_or_path}.yaml'
    if not path.is_file():
        raise ConfigError(f'motion config {str(name_or_path)!r} not found at {path}; expected '
                          'a YAML path or a name under config/ (e.g. xarm7)')
    return build_dataclass(MotionConfig, yaml.safe_load(path.read_text()) or {},
                           source=str(path))
