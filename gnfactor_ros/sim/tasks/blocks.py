"""Block tasks: slide a block to a target, stack blocks, put a block in the box (real grasps)."""

from __future__ import annotations

import numpy as np

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.sim import objects
from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import SceneBuilder
from gnfactor_ros.sim.tasks.base import (DOWN, keyframe, Layout, nearest_square_yaw,
                                         sample_spots, Task, top_down)

BLOCK = 0.045
BLOCK_COLOURS = ('red', 'green', 'blue', 'yellow', 'cyan', 'magenta', 'orange', 'purple')
STACK_COLOURS = ('red', 'green', 'blue', 'yellow', 'cyan', 'magenta')
PAD_SIDE = 0.011           # a finger pad's side face, from the TCP along the tool x axis


def set_block(model: mujoco.MjModel, data: mujoco.MjData, key: str, xy: np.ndarray,
              yaw: float, top_z: float, size: float, lift: float = 0.0) -> None:
    adr = model.joint(f'{key}_free').qposadr[0]
    data.qpos[adr:adr + 3] = (xy[0], xy[1], top_z + size / 2.0 + lift)
    data.qpos[adr + 3:adr + 7] = objects.yaw_quat(yaw)


def block_pose(model: mujoco.MjModel, data: mujoco.MjData,
               key: str) -> tuple[np.ndarray, float]:
    """Centre (3,) and yaw of a block."""
    body = data.body(key)
    rotation = body.xmat.reshape(3, 3)
    return body.xpos.copy(), float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def grasp_depth(size: float) -> float:
    """How far below the block's top the TCP grasps: deep, with the fingertips off the table."""
    return min(0.018, size / 2.0 - 0.004)


def pick(centre: np.ndarray, yaw: float, size: float, grip_yaw: float,
         lift: float = 0.1) -> list[ContinuousAction]:
    """Top-down grasp of a block: pre-grasp, grasp, close, lift."""
    rotation = top_down(nearest_square_yaw(yaw, grip_yaw))
    grasp = centre - (size / 2.0 - grasp_depth(size)) * DOWN
    above = grasp - lift * DOWN
    return [keyframe(above, rotation, True, False), keyframe(grasp, rotation, True, True),
            keyframe(grasp, rotation, False, True), keyframe(above, rotation, False, False)]


class SlideBlock(Task):
    """'slide the block to the {colour} target': push it with the closed fingers.

    Every episode has all four targets, so the colour alone picks the push direction.
    """

    name = 'slide_block'
    template = 'slide the block to the {} target'
    variations = ('red', 'green', 'blue', 'yellow')
    DISTANCE = 0.14
    REACHED_M = 0.03

    def build(self, builder: SceneBuilder) -> None:
        self.size = BLOCK * self.scale
        objects.add_block(builder, 'block', 'grey block', 'white', self.size)
        builder.spec.geom('block/box').rgba = [0.6, 0.6, 0.62, 1.0]
        for colour in self.variations:
            objects.add_target(builder, f'{colour}_target', f'{colour} target', colour)

    def place(self, model, data, rng) -> Layout:
        if self.variant == 'new_position':
            xy = np.array([rng.uniform(0.3, 0.33), rng.uniform(-0.06, 0.06)])
        else:
            xy = np.array([rng.uniform(0.37, 0.43), rng.uniform(-0.06, 0.06)])
        start = rng.uniform(0.0, np.pi / 2)
        order = rng.permutation(len(self.variations))
        spots = [(xy, 0.04)]
        for slot, index in enumerate(order):
            angle = start + slot * np.pi / 2
            target = xy + self.DISTANCE * np.array([np.cos(angle), np.sin(angle)])
            model.body(f'{self.variations[index]}_target').pos[:2] = target
            spots.append((target, 0.05))
        goal = model.body(f'{self.variations[self.variation]}_target').pos[:2]
        heading = np.arctan2(*(goal - xy)[::-1])
        # The block faces its push direction (within 8 deg), so a flat pad pushes a flat face.
        set_block(model, data, 'block', xy, heading + rng.uniform(-0.14, 0.14), self.top_z,
                  self.size)
        return Layout(spots)

    def _target(self, model) -> np.ndarray:
        return model.body(f'{self.variations[self.variation]}_target').pos[:2].copy()

    def success(self, model, data) -> bool:
        centre, _ = block_pose(model, data, 'block')
        return bool(np.linalg.norm(centre[:2] - self._target(model)) <= self.REACHED_M)

    def other_first_keyframes(self, model, data) -> list[tuple[int, ContinuousAction]]:
        # The four targets sit 90 degrees apart around the block and their order does not
        # depend on the instruction; the block's yaw (its goal's heading +- 8 degrees) is the
        # same cube for every target, 90 degrees on. So this scene can follow every colour:
        # each one's push starts behind the block on the far side from its target.
        own = self.variation
        try:
            out = []
            for other in range(len(self.variations)):
                if other != own:
                    self.variation = other
                    out.append((other, self.expert(model, data)[0]))
            return out
        finally:
            self.variation = own

    def expert(self, model, data) -> list[ContinuousAction]:
        centre, yaw = block_pose(model, data, 'block')
        goal = self._target(model)
        push = goal - centre[:2]
        push /= np.linalg.norm(push)
        face_yaw = nearest_square_yaw(yaw, float(np.arctan2(push[1], push[0])))
        # Push with the closed fingers' side faces (tool x): rigid, unlike the pad faces, which
        # sit on the force-limited finger slides and would spring back and kick the block.
        rotation = top_down(face_yaw)
        u = np.array([np.cos(face_yaw), np.sin(face_yaw), 0.0])
        height = self.top_z + 0.004 + 0.018             # fingertips 4 mm above the table
        back = self.size / 2.0 + PAD_SIDE
        start = np.array([*(centre[:2] - (back + 0.03) * u[:2]), height])
        end = np.array([*(goal - (back - 0.004) * u[:2]), height])
        above = start - 0.08 * DOWN
        return [keyframe(above, rotation, True, False), keyframe(above, rotation, False, False),
                keyframe(start, rotation, False, True), keyframe(end, rotation, False, True),
                keyframe(end - 0.08 * DOWN, rotation, False, False)]


class StackBlocks(Task):
    """'stack {count} {colour} blocks': put count - 1 blocks of the colour onto a third."""

    name = 'stack_blocks'
    template = 'stack {} blocks'
    variations = tuple(f'{n} {c}' for n in ('2', '3') for c in STACK_COLOURS)
    PER_COLOUR, DISTRACTORS = 3, 2

    def build(self, builder: SceneBuilder) -> None:
        self.size = BLOCK * self.scale
        self.keys = [f'block{i}' for i in range(self.PER_COLOUR + self.DISTRACTORS)]
        for key in self.keys:
            objects.add_block(builder, key, 'block', 'red', self.size)
        self.colours = [''] * len(self.keys)

    @property
    def count(self) -> int:
        return int(self.variations[self.variation].split()[0])

    def place(self, model, data, rng) -> Layout:
        colour = self.variations[self.variation].split()[1]
        other = rng.choice([c for c in BLOCK_COLOURS if c != colour])
        self.colours = [colour] * self.PER_COLOUR + [str(other)] * self.DISTRACTORS
        radius = self.size * 0.75 + 0.015
        taken = []
        if self.variant == 'new_position':
            taken = [(sample_spots(rng, 1, (0.3, 0.34), (0.22, 0.28), [radius])[0], radius)]
        spots = [p for p, _ in taken] + sample_spots(
            rng, len(self.keys) - len(taken), (0.3, 0.5), (-0.2, 0.2), [radius] * 5, taken)
        for key, colour, spot in zip(self.keys, self.colours, spots):
            model.geom(f'{key}/box').rgba[:] = objects.rgba(colour)
            set_block(model, data, key, spot, rng.uniform(-np.pi / 4, np.pi / 4), self.top_z,
                      self.size)
        return Layout([(p, radius) for p in spots])

    def descriptions(self) -> dict[str, str]:
        return {k: f'{c} block' for k, c in zip(self.keys, self.colours)}

    def success(self, model, data) -> bool:
        base, _ = block_pose(model, data, self.keys[0])
        levels = 0
        for key in self.keys[:self.PER_COLOUR]:
            centre, _ = block_pose(model, data, key)
            level = (centre[2] - self.top_z) / self.size - 0.5
            on_axis = np.linalg.norm(centre[:2] - base[:2]) <= self.size * 0.4
            if on_axis and abs(level - round(level)) < 0.25 and 0 <= round(level) < self.count:
                levels |= 1 << int(round(level))
        return levels == (1 << self.count) - 1

    def expert(self, model, data) -> list[ContinuousAction]:
        base, base_yaw = block_pose(model, data, self.keys[0])
        movers = sorted(self.keys[1:self.PER_COLOUR],
                        key=lambda k: np.linalg.norm(block_pose(model, data, k)[0] - base))
        steps: list[ContinuousAction] = []
        for level, key in enumerate(movers[:self.count - 1], start=1):
            centre, yaw = block_pose(model, data, key)
            grasp = pick(centre, yaw, self.size, 0.0)
            steps += grasp
            rotation = top_down(nearest_square_yaw(base_yaw, 0.0))
            # Release with the block 3 mm above the one below.
            place_top = self.top_z + (level + 1) * self.size + 0.003
            place = np.array([base[0], base[1], place_top - grasp_depth(self.size)])
            # Lift straight off after the release: moving sideways would drag the stack along.
            steps += [keyframe(place - 0.06 * DOWN, rotation, False, False),
                      keyframe(place, rotation, False, True),
                      keyframe(place, rotation, True, True),
                      keyframe(place - 0.06 * DOWN, rotation, True, False)]
        return steps


class PutBlockInBox(Task):
    """'put the {colour} block in the box': pick it among others and drop it in the box."""

    name = 'put_block_in_box'
    template = 'put the {} block in the box'
    variations = BLOCK_COLOURS
    BLOCKS = 3
    INNER = 0.11

    def build(self, builder: SceneBuilder) -> None:
        self.size = BLOCK * self.scale
        self.keys = [f'block{i}' for i in range(self.BLOCKS)]
        for key in self.keys:
            objects.add_block(builder, key, 'block', 'red', self.size)
        objects.add_container(builder, 'box', 'box', 'white', inner=self.INNER)
        self.colours = [''] * self.BLOCKS

    def place(self, model, data, rng) -> Layout:
        target = BLOCK_COLOURS[self.variation]
        others = rng.choice([c for c in BLOCK_COLOURS if c != target], self.BLOCKS - 1,
                            replace=False)
        self.colours = [target, *map(str, others)]
        side = float(rng.choice([-1.0, 1.0]))
        box_xy = np.array([rng.uniform(0.34, 0.44), side * rng.uniform(0.2, 0.26)])
        model.body('box').pos[:2] = box_xy
        taken = [(box_xy, 0.1)]
        radius = self.size * 0.75 + 0.015
        # new_position: the target block on the far side, across from the box.
        y_range = (-side * 0.28, -side * 0.22) if self.variant == 'new_position' else (-0.12, 0.12)
        y_range = tuple(sorted(y_range))
        first = sample_spots(rng, 1, (0.3, 0.46), y_range, [radius], taken)
        taken.append((first[0], radius))
        rest = sample_spots(rng, self.BLOCKS - 1, (0.3, 0.5), (-0.12, 0.12), [radius] * 2, taken)
        for key, colour, spot in zip(self.keys, self.colours, first + rest):
            model.geom(f'{key}/box').rgba[:] = objects.rgba(colour)
            set_block(model, data, key, spot, rng.uniform(-np.pi / 4, np.pi / 4), self.top_z,
                      self.size)
        return Layout(taken + [(p, radius) for p in rest])

    def descriptions(self) -> dict[str, str]:
        return {k: f'{c} block' for k, c in zip(self.keys, self.colours)}

    def success(self, model, data) -> bool:
        centre, _ = block_pose(model, data, self.keys[0])
        box = model.body('box').pos
        inside = np.all(np.abs(centre[:2] - box[:2]) <= self.INNER / 2.0)
        return bool(inside and centre[2] < self.top_z + 0.045)

    def other_first_keyframes(self, model, data) -> list[tuple[int, ContinuousAction]]:
        out = []
        for key, colour in zip(self.keys[1:], self.colours[1:]):
            centre, yaw = block_pose(model, data, key)
            out.append((BLOCK_COLOURS.index(colour), pick(centre, yaw, self.size, 0.0)[0]))
        return out

    def expert(self, model, data) -> list[ContinuousAction]:
        centre, yaw = block_pose(model, data, self.keys[0])
        steps = pick(centre, yaw, self.size, 0.0)
        box = model.body('box').pos
        rotation = top_down(nearest_square_yaw(yaw, 0.0))
        # The block's bottom 1.5 cm above the box's rim when released; it has landed by the
        # end of the retreat.
        drop_bottom = self.top_z + 0.045 + 0.015
        tcp = drop_bottom + self.size - grasp_depth(self.size)
        drop = np.array([box[0], box[1], tcp])
        return steps + [keyframe(drop, rotation, False, False),
                        keyframe(drop, rotation, True, False),
                        keyframe(drop - 0.08 * DOWN, rotation, True, False)]
