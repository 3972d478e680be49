"""Task objects of the simulated cell: blocks, buttons, a drawer cabinet, T-handle taps, targets.

Each builder adds bodies to a SceneBuilder at the table origin; tasks move them at reset (free
bodies through qpos, fixed ones through model.body_pos/body_quat), so one compiled model serves
every seed of a (task, variant). Geometry is in metres, z up from the table top (z = top_z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import SceneBuilder

_GEOM = mujoco.mjtGeom
GREY = (0.55, 0.56, 0.58, 1.0)
DARK = (0.2, 0.2, 0.22, 1.0)
CABINET = (0.8, 0.78, 0.72, 1.0)

# RLBench's colour names with their RGB values (a subset the 128x128 camera tells apart).
COLOURS = {
    'red': (0.9, 0.1, 0.1), 'green': (0.1, 0.7, 0.15), 'blue': (0.1, 0.25, 0.9),
    'yellow': (0.95, 0.85, 0.1), 'cyan': (0.1, 0.85, 0.9), 'magenta': (0.85, 0.1, 0.8),
    'orange': (1.0, 0.5, 0.05), 'purple': (0.45, 0.1, 0.7), 'white': (0.97, 0.97, 0.97),
    'black': (0.05, 0.05, 0.05), 'pink': (1.0, 0.6, 0.75), 'navy': (0.05, 0.05, 0.45),
}


def rgba(colour: str) -> list[float]:
    if colour not in COLOURS:
        raise ValueError(f'colour {colour!r}: expected one of {sorted(COLOURS)}')
    return [*COLOURS[colour], 1.0]


@dataclass(frozen=True)
class Handle:
    """Names of what a task needs of an object after compiling."""

    key: str
    body: str
    joint: str = ''
    size: float = 0.0           # characteristic size (block edge, handle length, ...)


def add_block(b: SceneBuilder, key: str, description: str, colour: str, size: float,
              mass: float = 0.05) -> Handle:
    """A cube with a free joint (graspable, pushable)."""
    b.add_object(key, description)
    body = b.world.add_body(name=key, pos=[0.0, 0.0, b.config.table.top_z + size / 2.0])
    body.add_freejoint(name=f'{key}_free')
    b.geom(body, key, 'box', type=_GEOM.mjGEOM_BOX, size=[size / 2.0] * 3, rgba=rgba(colour),
           mass=mass, friction=[1.0, 0.01, 0.0001], condim=4)
    return Handle(key, key, f'{key}_free', size)


def add_button(b: SceneBuilder, key: str, description: str, colour: str,
               radius: float = 0.022) -> Handle:
    """A push button: a grey base and a coloured cap on a sprung slide joint (press = -z)."""
    top = b.config.table.top_z
    b.add_object(key, description)
    body = b.world.add_body(name=key, pos=[0.0, 0.0, top])
    b.geom(body, key, 'base', type=_GEOM.mjGEOM_CYLINDER, size=[radius + 0.012, 0.01, 0],
           pos=[0, 0, 0.01], rgba=list(GREY))
    cap = body.add_body(name=f'{key}_cap', pos=[0.0, 0.0, 0.02])
    cap.add_joint(name=f'{key}_press', type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1],
                  range=[0.0, 0.014], stiffness=[300.0, 0, 0], damping=[2.0, 0, 0], armature=0.005)
    b.geom(cap, key, 'cap', type=_GEOM.mjGEOM_CYLINDER, size=[radius, 0.009, 0],
           pos=[0, 0, 0.009], rgba=rgba(colour), mass=0.02)
    b.exclude(key, f'{key}_cap')
    return Handle(key, key, f'{key}_press', radius)


DRAWER_NAMES = ('top', 'middle', 'bottom')


def add_cabinet(b: SceneBuilder, key: str, handle_length: float = 0.06) -> list[Handle]:
    """A cabinet of three drawers facing -x (towards the arm); drawers slide out along -x.

    Returns one Handle per drawer (top first); each drawer's
    handle is its own object '<drawer> drawer handle' for segmentation.
    """
    top = b.config.table.top_z
    width, depth, slot, wall = 0.17, 0.16, 0.066, 0.008
    height = 3 * slot + wall
    plinth = 0.03              # keeps the bottom handle high enough for a tilted grasp
    b.add_object(key, 'cabinet')
    body = b.world.add_body(name=key, pos=[0.0, 0.0, top])
    mid = plinth + height / 2.0
    b.geom(body, key, 'plinth', type=_GEOM.mjGEOM_BOX, size=[depth / 2, width / 2, plinth / 2],
           pos=[0, 0, plinth / 2], rgba=list(CABINET))
    for part, size, pos in (
            ('back', [wall / 2, width / 2, height / 2], [depth / 2 - wall / 2, 0, mid]),
            ('left', [depth / 2, wall / 2, height / 2], [0, width / 2 - wall / 2, mid]),
            ('right', [depth / 2, wall / 2, height / 2], [0, -width / 2 + wall / 2, mid]),
            ('roof', [depth / 2, width / 2, wall / 2], [0, 0, plinth + height - wall / 2])):
        b.geom(body, key, part, type=_GEOM.mjGEOM_BOX, size=size, pos=pos, rgba=list(CABINET))
    handles = []
    inner = width / 2 - wall - 0.002
    for index, name in enumerate(DRAWER_NAMES):
        drawer_key = f'{name}_drawer'
        handle_key = f'{name}_drawer_handle'
        b.add_object(drawer_key, f'{name} drawer')
        b.add_object(handle_key, f'{name} drawer handle')
        z = plinth + height - wall - slot * index - slot / 2.0       # the slot's centre
        drawer = body.add_body(name=drawer_key, pos=[0.0, 0.0, z])
        b.exclude(key, drawer_key)
        drawer.add_joint(name=f'{drawer_key}_slide', type=mujoco.mjtJoint.mjJNT_SLIDE,
                         axis=[-1, 0, 0], range=[0.0, 0.14], damping=[3.0, 0, 0], armature=0.05)
        h = slot / 2.0 - 0.004
        for part, size, pos in (
                ('front', [0.006, inner, h], [-depth / 2 + 0.006, 0, 0]),
                ('floor', [depth / 2 - 0.02, inner, 0.003], [0, 0, -h + 0.003]),
                ('rear', [0.004, inner, h], [depth / 2 - 0.03, 0, 0])):
            b.geom(drawer, drawer_key, part, type=_GEOM.mjGEOM_BOX, size=size, pos=pos,
                   rgba=[0.72, 0.7, 0.62, 1], mass=0.1)
        x_bar = -depth / 2 - 0.042          # room for a tilted finger between bar and front
        b.geom(drawer, handle_key, 'bar', type=_GEOM.mjGEOM_CAPSULE,
               size=[0.007, handle_length / 2 - 0.007, 0], pos=[x_bar, 0, 0],
               quat=[0.7071068, -0.7071068, 0, 0], rgba=list(DARK), mass=0.02)
        for side in (1, -1):
            b.geom(drawer, handle_key, f'post{side}', type=_GEOM.mjGEOM_BOX,
                   size=[0.018, 0.004, 0.005],
                   pos=[x_bar + 0.024, side * (handle_length / 2 - 0.004), 0],
                   rgba=list(DARK), mass=0.005)
        handles.append(Handle(handle_key, drawer_key, f'{drawer_key}_slide', handle_length))
    return handles


def add_tap(b: SceneBuilder, key: str, description: str, colour: str,
            bar_length: float = 0.10) -> Handle:
    """A T-handle tap: a fixed post and a bar on a vertical hinge at its top."""
    top = b.config.table.top_z
    post_height = 0.07
    b.add_object(key, description)
    body = b.world.add_body(name=key, pos=[0.0, 0.0, top])
    b.geom(body, key, 'foot', type=_GEOM.mjGEOM_CYLINDER, size=[0.03, 0.006, 0],
           pos=[0, 0, 0.006], rgba=list(GREY))
    b.geom(body, key, 'post', type=_GEOM.mjGEOM_CYLINDER, size=[0.006, post_height / 2, 0],
           pos=[0, 0, post_height / 2], rgba=list(GREY))
    bar = body.add_body(name=f'{key}_bar', pos=[0.0, 0.0, post_height + 0.011])
    bar.add_joint(name=f'{key}_hinge', type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                  range=[-1.8, 1.8], damping=[0.05, 0, 0], frictionloss=0.02, armature=0.002)
    b.geom(bar, key, 'bar', type=_GEOM.mjGEOM_BOX, size=[bar_length / 2, 0.012, 0.011],
           rgba=rgba(colour), mass=0.03, friction=[1.0, 0.01, 0.0001])
    b.exclude(key, f'{key}_bar')
    return Handle(key, f'{key}_bar', f'{key}_hinge', bar_length)


def add_target(b: SceneBuilder, key: str, description: str, colour: str,
               half: float = 0.035) -> Handle:
    """A flat coloured square on the table (visual only: no collision)."""
    b.add_object(key, description)
    body = b.world.add_body(name=key, pos=[0.0, 0.0, b.config.table.top_z + 0.0015])
    b.geom(body, key, 'patch', collide=False, type=_GEOM.mjGEOM_BOX,
           size=[half, half, 0.0015], rgba=rgba(colour))
    return Handle(key, key, '', half)


def add_container(b: SceneBuilder, key: str, description: str, colour: str,
                  inner: float = 0.11, wall_height: float = 0.045) -> Handle:
    """An open box on the table: a floor and four walls."""
    top = b.config.table.top_z
    b.add_object(key, description)
    body = b.world.add_body(name=key, pos=[0.0, 0.0, top])
    t = 0.006
    h = wall_height / 2
    colour_rgba = rgba(colour)
    b.geom(body, key, 'floor', type=_GEOM.mjGEOM_BOX, size=[inner / 2 + t, inner / 2 + t, 0.002],
           pos=[0, 0, 0.002], rgba=colour_rgba)
    for part, size, pos in (('wall_x+', [t / 2, inner / 2 + t, h], [inner / 2 + t / 2, 0, h]),
                            ('wall_x-', [t / 2, inner / 2 + t, h], [-inner / 2 - t / 2, 0, h]),
                            ('wall_y+', [inner / 2, t / 2, h], [0, inner / 2 + t / 2, h]),
                            ('wall_y-', [inner / 2, t / 2, h], [0, -inner / 2 - t / 2, h])):
        b.geom(body, key, part, type=_GEOM.mjGEOM_BOX, size=size, pos=pos, rgba=colour_rgba)
    return Handle(key, key, '', inner)


def yaw_quat(yaw: float) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation by yaw about +z."""
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])
