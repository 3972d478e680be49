"""Settings of the simulated cell (config/sim.yaml): physics, mounting, table, gripper, recording.

The arm's geometry comes from the URDF and its TCP offset, home, limits, workspace box and
planner settings from config/xarm7.yaml (the motion core's file): the cell reads them there, so
the simulated gripper's TCP and the planner's can never disagree. Only what the motion core does
not know lives here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from gnfactor_ros.core.config_loader import build_dataclass
from gnfactor_ros.core.scene import ConfigError, require
from gnfactor_ros.paths import config_dir


def read_yaml(path: Path) -> dict:
    """The mapping in a YAML file, or ConfigError naming the file."""
    if not Path(path).is_file():
        raise ConfigError(f'config file {path} not found')
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level, got '
                          f'{type(data).__name__}')
    return data


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo options (the world frame is the robot base frame, z up)."""

    timestep_s: float = 0.002
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    impratio: float = 10.0               # stiffer friction cones: grasped blocks do not creep

    def __post_init__(self) -> None:
        require(0.0 < self.timestep_s <= 0.01,
                f'physics.timestep_s={self.timestep_s}: expected in (0, 0.01]')


@dataclass(frozen=True)
class TableConfig:
    """The table the arm stands on: its top plane and extent."""

    top_z: float = 0.0
    centre_xy: tuple[float, float] = (0.3, 0.0)
    half_size_xy: tuple[float, float] = (0.7, 0.65)
    thickness: float = 0.04


@dataclass(frozen=True)
class GripperSimConfig:
    """The simulated parallel gripper: two sliding fingers, force-limited position servos."""

    finger_travel_m: float = 0.04        # per finger, 0 = closed; 8 cm between open pads
    finger_force_n: float = 15.0
    finger_speed_m_s: float = 0.4        # the servo target ramps at this speed (fully in 0.1 s)
    pad_friction: float = 1.5

    def __post_init__(self) -> None:
        require(self.finger_travel_m > 0 and self.finger_force_n > 0
                and self.finger_speed_m_s > 0, f'gripper settings {self}: expected > 0')


@dataclass(frozen=True)
class RecordingConfig:
    """Rates on the wire and the rest frames the scripted demos hold at each keyframe."""

    camera_hz: float = 10.0
    joint_state_hz: float = 100.0
    # After the frame of its arrival the arm rests this many more camera frames before the
    # step ends (and a gripper command may follow): with 1, the arrival frame is a PerAct stop
    # whose gripper state is steady, and every keyframe step leaves one keyframe (see cell.py).
    arrival_rest_frames: int = 1

    def __post_init__(self) -> None:
        require(self.camera_hz > 0 and self.joint_state_hz >= self.camera_hz,
                f'recording camera_hz={self.camera_hz}, joint_state_hz={self.joint_state_hz}: '
                'expected 0 < camera_hz <= joint_state_hz')
        ratio = self.joint_state_hz / self.camera_hz
        require(abs(ratio - round(ratio)) < 1e-9,
                f'recording joint_state_hz / camera_hz = {ratio}: expected an integer, so '
                'every camera frame has a joint state with the same stamp')
        require(self.arrival_rest_frames >= 1,
                f'recording.arrival_rest_frames={self.arrival_rest_frames}: expected >= 1')


@dataclass(frozen=True)
class SimConfig:
    """Everything config/sim.yaml holds (each section a dataclass, unknown keys rejected)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    table: TableConfig = field(default_factory=TableConfig)
    gripper: GripperSimConfig = field(default_factory=GripperSimConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)


def load_sim_config(path: Path | None = None) -> SimConfig:
    """config/sim.yaml (or `path`) as a SimConfig (core/config_loader.py: values coerced by
    annotation, unknown keys refused by name)."""
    path = Path(path) if path is not None else config_dir() / 'sim.yaml'
    return build_dataclass(SimConfig, read_yaml(path), source=str(path))
