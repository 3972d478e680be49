"""Tasks on articulated objects: open a drawer, push a button, turn a tap."""

from __future__ import annotations

import numpy as np

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.sim import objects
from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import SceneBuilder
from gnfactor_ros.sim.tasks.base import (approach, DOWN, keyframe, Layout, sample_spots, Task,
                                         top_down)

BUTTON_COLOURS = ('red', 'green', 'blue', 'yellow', 'cyan', 'magenta', 'orange', 'purple',
                  'white', 'black', 'pink', 'navy')


def _joint_value(model: mujoco.MjModel, data: mujoco.MjData, joint: str) -> float:
    return float(data.qpos[model.joint(joint).qposadr[0]])


class OpenDrawer(Task):
    """'open the {top, middle, bottom} drawer': grasp the handle, pull along the slide."""

    name = 'open_drawer'
    template = 'open the {} drawer'
    variations = objects.DRAWER_NAMES
    OPENED_M = 0.08           # success: the drawer slid out at least this far (of 0.14)
    PULL_M = 0.12
    TILT = np.radians(25.0)

    def build(self, builder: SceneBuilder) -> None:
        self.handles = objects.add_cabinet(builder, 'cabinet', handle_length=0.06 * self.scale)

    def place(self, model, data, rng) -> Layout:
        # The front faces about -y (towards the arm's centre line and, obliquely, the camera).
        if self.variant == 'new_position':
            x, y, yaw = rng.uniform(0.34, 0.38), rng.uniform(0.24, 0.28), np.pi / 2
        else:
            x, y, yaw = rng.uniform(0.38, 0.46), rng.uniform(0.17, 0.22), np.pi / 2
        yaw += rng.uniform(-0.25, 0.25)
        body = model.body('cabinet')
        body.pos[:2] = (x, y)
        body.quat[:] = objects.yaw_quat(yaw)
        # The cabinet, and the space in front of it where the drawer and the gripper move.
        front = np.array([x, y]) - 0.2 * np.array([np.cos(yaw), np.sin(yaw)])
        return Layout([(np.array([x, y]), 0.13), (front, 0.12)])

    def _slide(self, model, data) -> float:
        return _joint_value(model, data, self.handles[self.variation].joint)

    def success(self, model, data) -> bool:
        return self._slide(model, data) >= self.OPENED_M

    def expert(self, model, data) -> list[ContinuousAction]:
        handle = self.handles[self.variation]
        bar = data.geom(f'{handle.key}/bar')
        cabinet = data.body('cabinet').xmat.reshape(3, 3)
        into = cabinet[:, 0]                          # local +x: into the cabinet
        # Tilted towards the table: a horizontal tool cannot reach the low drawers (the flange
        # would sit as deep as the handle); the round bar is pinched in any direction.
        rotation = approach(into, self.TILT)
        grasp = bar.xpos.copy()
        return [keyframe(grasp - 0.10 * rotation[:, 2], rotation, True, False),
                keyframe(grasp, rotation, True, True),
                keyframe(grasp, rotation, False, True),
                keyframe(grasp - self.PULL_M * into, rotation, False, True)]


class PushButton(Task):
    """'push the {colour} button': press the cap of that colour among three buttons."""

    name = 'push_button'
    template = 'push the {} button'
    variations = BUTTON_COLOURS
    PRESSED_M = 0.007
    COUNT = 3

    def build(self, builder: SceneBuilder) -> None:
        self.buttons = [objects.add_button(builder, f'button{i}', 'button', 'red',
                                           radius=0.022 * (self.scale if i == 0 else 1.0))
                        for i in range(self.COUNT)]
        self.colours = [''] * self.COUNT
        self.pressed = 0.0

    def place(self, model, data, rng) -> Layout:
        others = [c for c in BUTTON_COLOURS if c != BUTTON_COLOURS[self.variation]]
        self.colours = [BUTTON_COLOURS[self.variation],
                        *rng.choice(others, self.COUNT - 1, replace=False)]
        for button, colour in zip(self.buttons, self.colours):
            model.geom(f'{button.key}/cap').rgba[:] = objects.rgba(colour)
        taken = []
        if self.variant == 'new_position':
            taken = [(sample_spots(rng, 1, (0.3, 0.5), (0.24, 0.3), [0.05])[0], 0.05)]
        spots = sample_spots(rng, self.COUNT - len(taken), (0.3, 0.5), (-0.2, 0.2),
                             [0.05] * self.COUNT, taken)
        spots = [p for p, _ in taken] + spots
        for button, spot in zip(self.buttons, spots):
            model.body(button.key).pos[:2] = spot
        self.pressed = 0.0
        return Layout([(p, 0.05) for p in spots])

    def descriptions(self) -> dict[str, str]:
        return {b.key: f'{c} button' for b, c in zip(self.buttons, self.colours)}

    def reset_latches(self) -> None:
        self.pressed = 0.0

    def step_hook(self, model, data) -> None:
        # A button springs back: success is that it was pressed at some time in the episode.
        self.pressed = max(self.pressed, _joint_value(model, data, self.buttons[0].joint))

    def success(self, model, data) -> bool:
        return self.pressed >= self.PRESSED_M

    def expert(self, model, data) -> list[ContinuousAction]:
        return self._press(data, 0)

    def other_first_keyframes(self, model, data) -> list[tuple[int, ContinuousAction]]:
        return [(BUTTON_COLOURS.index(colour), self._press(data, i)[0])
                for i, colour in enumerate(self.colours) if i > 0]

    def _press(self, data, index: int) -> list[ContinuousAction]:
        """Above button `index`, close, press its cap, back above (button 0 is the target)."""
        cap = data.geom(f'{self.buttons[index].key}/cap')
        top = cap.xpos - 0.009 * DOWN                   # the cap's top face centre
        rotation = top_down(0.0)
        # Closed fingertips are 1.8 cm beyond the TCP: press the cap 1 cm down (travel 1.4 cm).
        press = top + (0.010 - 0.018) * DOWN
        above = top - 0.07 * DOWN
        return [keyframe(above, rotation, True, False),
                keyframe(above, rotation, False, False),
                keyframe(press, rotation, False, True),
                keyframe(above, rotation, False, False)]


class TurnTap(Task):
    """'turn the {left, right} tap': grasp the T-handle on its axis and turn it by 90 deg."""

    name = 'turn_tap'
    template = 'turn the {} tap'
    variations = ('left', 'right')          # as the front camera sees them: left = +y
    TURNED_RAD = np.radians(60.0)

    def build(self, builder: SceneBuilder) -> None:
        self.taps = [objects.add_tap(builder, f'{side}_tap', f'{side} tap', 'blue',
                                     bar_length=0.10 * self.scale)
                     for side in self.variations]

    def place(self, model, data, rng) -> Layout:
        x = rng.uniform(0.36, 0.44) if self.variant != 'new_position' else rng.uniform(0.3, 0.33)
        y = rng.uniform(-0.03, 0.03)
        spread = rng.uniform(0.12, 0.15)
        yaw = rng.uniform(-0.5, 0.5)
        self.bar_yaw = yaw
        spots = []
        for tap, side in zip(self.taps, (1.0, -1.0)):
            spot = np.array([x + rng.uniform(-0.02, 0.02), y + side * spread])
            model.body(tap.key).pos[:2] = spot
            model.body(tap.key).quat[:] = objects.yaw_quat(yaw)
            spots.append((spot, 0.07))
        return Layout(spots)

    def _angle(self, model, data) -> float:
        return _joint_value(model, data, self.taps[self.variation].joint)

    def success(self, model, data) -> bool:
        return abs(self._angle(model, data)) >= self.TURNED_RAD

    def expert(self, model, data) -> list[ContinuousAction]:
        bar = data.geom(f'{self.taps[self.variation].key}/bar')
        centre = bar.xpos.copy()
        axis = bar.xmat.reshape(3, 3)[:, 0]             # the bar's long axis
        yaw = float(np.arctan2(axis[1], axis[0]))
        grip, turned = top_down(yaw), top_down(yaw + np.pi / 2)
        above = centre - 0.08 * DOWN
        return [keyframe(above, grip, True, False),
                keyframe(centre, grip, True, True),
                keyframe(centre, grip, False, True),
                keyframe(centre, turned, False, True),
                keyframe(centre, turned, True, True),
                keyframe(above, turned, True, False)]
