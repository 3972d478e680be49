"""What a task of the simulated cell is: objects, variations, instruction, success, expert.

A task is built once per generalization variant (its objects are compiled into the model), then
reset per episode: a variation (what the instruction asks: which drawer, which colour, ...) and a
seeded random layout. Its scripted expert returns the keyframes (TCP pose, gripper open,
ignore-collision) that the cell executes through the motion core; its success check reads only
the simulator state. One language template per task, filled with the variation's words.

Generalization variants (never used for training demos), selected by name:
- 'distractor': a novel object (a grey can) is added to the table;
- 'larger' / 'smaller': the task's main object is scaled by 1.25 / 0.8;
- 'new_position': the main object is placed in a region outside the training layout ranges.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.core.rotation import matrix_to_quaternion, quaternion_to_matrix
from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import SceneBuilder

VARIANTS = ('train', 'distractor', 'larger', 'smaller', 'new_position')
SCALE = {'larger': 1.25, 'smaller': 0.8}
DOWN = np.array([0.0, 0.0, -1.0])     # towards the table
CAN_RADIUS = 0.025


def top_down(yaw: float) -> np.ndarray:
    """Tool rotation (3, 3) pointing the gripper down at the table, tool x along
    (cos yaw, sin yaw, 0) and the fingers closing along (sin yaw, -cos yaw, 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def approach(direction: np.ndarray, tilt: float = 0.0) -> np.ndarray:
    """Tool rotation (3, 3) pointing along a horizontal direction tilted down by `tilt` (rad)
    towards the table; the fingers close in the vertical plane through that direction."""
    d = np.array([direction[0], direction[1], 0.0])
    d /= np.linalg.norm(d)
    z = np.cos(tilt) * d + np.sin(tilt) * DOWN
    y = -np.sin(tilt) * d + np.cos(tilt) * DOWN
    return np.stack([np.cross(y, z), y, z], axis=1)  # (3, 3) columns x, y, z


def keyframe(position: np.ndarray, rotation: np.ndarray, gripper_open: bool,
             ignore_collision: bool) -> ContinuousAction:
    return ContinuousAction(position=np.asarray(position, dtype=np.float64),
                            quaternion_xyzw=matrix_to_quaternion(rotation),
                            gripper_open=bool(gripper_open),
                            ignore_collision=bool(ignore_collision))


def nearest_grasp_flips(keyframes: list[ContinuousAction],
                        start_rotation: np.ndarray) -> list[ContinuousAction]:
    """The same keyframes, each turned by 180 deg about the tool axis when that is closer to the
    previous one: the parallel gripper is symmetric, and the shorter wrist turn is faster."""
    flip = np.diag([-1.0, -1.0, 1.0])
    previous = np.asarray(start_rotation, dtype=np.float64)
    out = []
    for k in keyframes:
        rotation = quaternion_to_matrix(k.quaternion_xyzw)
        flipped = rotation @ flip
        angle = [np.arccos(np.clip((np.trace(previous.T @ r) - 1) / 2, -1, 1))
                 for r in (rotation, flipped)]
        chosen = flipped if angle[1] < angle[0] - 1e-9 else rotation
        out.append(keyframe(k.position, chosen, k.gripper_open, k.ignore_collision))
        previous = chosen
    return out


def nearest_square_yaw(yaw: float, reference: float = 0.0) -> float:
    """The yaw equivalent to `yaw` for a square (mod pi/2) closest to `reference`."""
    return reference + (yaw - reference + np.pi / 4) % (np.pi / 2) - np.pi / 4


class NoRoom(RuntimeError):
    """The objects of a layout do not fit the area they are sampled in."""


PLACE_ATTEMPTS = 20


def sample_spots(rng: np.random.Generator, count: int, x: tuple[float, float],
                 y: tuple[float, float], radii: list[float],
                 taken: list[tuple[np.ndarray, float]] | None = None,
                 gap: float = 0.02) -> list[np.ndarray]:
    """`count` xy positions in the box x, y whose circles (radii) do not overlap (+gap).

    Sequential rejection sampling, restarted from scratch when an early choice leaves no room.
    """
    for _ in range(100):
        placed = list(taken or [])
        out = []
        for i in range(count):
            for _ in range(200):
                p = np.array([rng.uniform(*x), rng.uniform(*y)])
                if all(np.linalg.norm(p - q) >= radii[i] + r + gap for q, r in placed):
                    placed.append((p, radii[i]))
                    out.append(p)
                    break
            else:
                break
        if len(out) == count:
            return out
    raise NoRoom(f'no room for {count} objects (radii {radii}) in x {x}, y {y}')


@dataclass
class Layout:
    """Footprints (xy centre, radius) of what a reset placed, for the distractor's placement."""

    footprints: list[tuple[np.ndarray, float]] = field(default_factory=list)


class Task(ABC):
    """A language-conditioned task; subclasses fill the class variables and the methods."""

    name: ClassVar[str]
    template: ClassVar[str]                 # e.g. 'open the {} drawer'
    variations: ClassVar[tuple[str, ...]]   # the words filled into the template

    def __init__(self, builder: SceneBuilder, variant: str = 'train') -> None:
        if variant not in VARIANTS:
            raise ValueError(f'variant {variant!r}: expected one of {VARIANTS}')
        self.variant = variant
        self.scale = SCALE.get(variant, 1.0)
        self.top_z = builder.config.table.top_z
        self.variation = 0
        self.build(builder)
        if variant == 'distractor':
            builder.add_object('distractor', 'grey can')
            body = builder.world.add_body(name='distractor', pos=[0.0, 0.0, self.top_z + 0.04])
            builder.geom(body, 'distractor', 'can', type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                         size=[CAN_RADIUS, 0.04, 0], rgba=[0.5, 0.5, 0.52, 1.0])

    def instruction(self, variation: int) -> str:
        return self.template.format(self.variations[self._check(variation)])

    def other_first_keyframes(self, model: mujoco.MjModel,
                              data: mujoco.MjData) -> list[tuple[int, ContinuousAction]]:
        """(variation, first keyframe) of the OTHER instructions this very scene can follow:
        another button's or block's colour present in it (push_button, put_block_in_box),
        another target of the same layout (slide_block).
        Default none. Used to record instruction-contrastive first steps (sim/demos.py)."""
        del model, data
        return []

    def _check(self, variation: int) -> int:
        if not 0 <= variation < len(self.variations):
            raise ValueError(f'{self.name}: variation {variation}, expected 0..'
                             f'{len(self.variations) - 1} ({list(self.variations)})')
        return variation

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, variation: int,
              rng: np.random.Generator) -> None:
        """Colours and a random layout for this episode (the caller runs mj_forward)."""
        self.variation = self._check(variation)
        # An early object can leave no room for the later ones (larger blocks, a distractor):
        # the whole layout is drawn again from the same generator, so it stays seeded.
        for attempt in range(PLACE_ATTEMPTS):
            try:
                layout = self.place(model, data, rng)
                if self.variant == 'distractor':
                    spot = sample_spots(rng, 1, (0.25, 0.55), (-0.3, 0.3), [CAN_RADIUS],
                                        layout.footprints, gap=0.04)[0]
                    model.body('distractor').pos[:2] = spot
                break
            except NoRoom:
                if attempt == PLACE_ATTEMPTS - 1:
                    raise

    def descriptions(self) -> dict[str, str]:
        """Object key -> description where the episode's colours changed it."""
        return {}

    def step_hook(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Called after every physics step (latched success conditions)."""

    def reset_latches(self) -> None:
        """Forget latched conditions (called once the reset layout has settled)."""

    @abstractmethod
    def build(self, builder: SceneBuilder) -> None:
        """Add the task's objects (scaled by self.scale)."""

    @abstractmethod
    def place(self, model: mujoco.MjModel, data: mujoco.MjData,
              rng: np.random.Generator) -> Layout:
        """Set colours and poses for self.variation; return the footprints used."""

    @abstractmethod
    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Whether the instruction is fulfilled in the current simulator state."""

    @abstractmethod
    def expert(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[ContinuousAction]:
        """The scripted expert's keyframes from the state right after reset."""
