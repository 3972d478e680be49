"""The cell's physics clock: the arm follows timed joint plans, the fingers are servoed.

Time advances in whole physics steps (integer counters, no float drift). Every
`state_every` steps is a state tick (joint and gripper states, 100 Hz) and every `camera_every`
steps a camera tick (10 Hz); listeners get both, so a recorder stamps everything on one clock,
plus on_rest at the camera frame that ends a keyframe step (the extra views are taken there).
The arm is kinematic: each step writes the joint positions and velocities of the plan, sampled
with the motion core's own interpolation (motion.plan.sample_plan, the stand-in's and the
controller's quintic Hermite), so the simulated arm moves exactly as the executed trajectory.
The fingers are physical: their servo target ramps at the configured speed, force-limited.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from gnfactor_ros.data.topics import drive_from_opening, gripper_open
from gnfactor_ros.motion.plan import PlanArrays, sample_plan
from gnfactor_ros.sim.config import SimConfig
from gnfactor_ros.sim.gl import mujoco
from gnfactor_ros.sim.scene import ARM_CONTYPE, CompiledScene


class TickListener(Protocol):
    """What a recorder implements (SimCell calls on_episode_start after each reset)."""

    def on_episode_start(self, cell: object) -> None: ...

    def on_state(self, physics: CellPhysics) -> None: ...

    def on_camera(self, physics: CellPhysics) -> None: ...

    def on_rest(self, physics: CellPhysics) -> None: ...


class CellPhysics:
    """MjData of one compiled scene plus the arm's plan, the finger servo and the clocks."""

    def __init__(self, scene: CompiledScene, config: SimConfig) -> None:
        self.scene = scene
        self.config = config
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        dt = self.model.opt.timestep
        rec = config.recording
        self.state_every = int(round(1.0 / (rec.joint_state_hz * dt)))
        self.camera_every = int(round(1.0 / (rec.camera_hz * dt)))
        if abs(self.state_every * dt * rec.joint_state_hz - 1.0) > 1e-9 \
                or self.camera_every % self.state_every:
            raise ValueError(f'physics timestep {dt} s does not divide the state and camera '
                             f'periods (1/{rec.joint_state_hz}, 1/{rec.camera_hz} s)')
        self.listeners: list[TickListener] = []
        self.step_hook: Callable[[], None] = lambda: None
        self._arm_geoms = np.flatnonzero(self.model.geom_contype == ARM_CONTYPE)
        self.reset(np.zeros(7))

    # -- state -------------------------------------------------------------------------------
    def reset(self, home: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.steps = 0
        self.q = np.asarray(home, dtype=np.float64).copy()
        self.qd = np.zeros(7)
        travel = self.config.gripper.finger_travel_m
        self.data.qpos[self.scene.finger_qpos] = travel
        self.finger_target = travel
        self.data.ctrl[self.scene.finger_actuators] = travel
        self._write_arm()
        mujoco.mj_forward(self.model, self.data)
        self.contacts_while_guarded = 0
        self.deepest_arm_penetration_m = 0.0

    @property
    def time(self) -> float:
        return self.steps * self.model.opt.timestep

    @property
    def camera_tick(self) -> int:
        """Index of the last camera tick at or before now."""
        return self.steps // self.camera_every

    @property
    def fingers(self) -> np.ndarray:
        return self.data.qpos[self.scene.finger_qpos].copy()  # (2,)

    @property
    def gripper_drive(self) -> float:
        return drive_from_opening(float(self.fingers.mean()), self.config.gripper.finger_travel_m)

    @property
    def gripper_open(self) -> bool:
        return bool(gripper_open(self.gripper_drive))

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) in the base frame."""
        site = self.scene.tcp_site
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    # -- stepping ----------------------------------------------------------------------------
    def _write_arm(self) -> None:
        self.data.qpos[self.scene.arm_qpos] = self.q
        self.data.qvel[self.scene.arm_dof] = self.qd

    def _step(self, guarded: bool) -> None:
        g = self.config.gripper
        ctrl = self.data.ctrl[self.scene.finger_actuators[0]]
        step = g.finger_speed_m_s * self.model.opt.timestep
        self.data.ctrl[self.scene.finger_actuators] = ctrl + np.clip(
            self.finger_target - ctrl, -step, step)
        self._write_arm()
        mujoco.mj_step(self.model, self.data)
        self.steps += 1
        self.step_hook()
        if self.data.ncon:
            count = self.data.ncon
            geoms = self.data.contact.geom[:count]                          # (ncon, 2)
            arm = np.isin(geoms, self._arm_geoms).any(axis=1)               # (ncon,)
            if arm.any():
                self.contacts_while_guarded += int(guarded)
                # The arm is kinematic and infinitely strong: a deep contact is the arm pushed
                # through something a real arm would have stopped at (or been stopped by).
                deepest = float(-self.data.contact.dist[:count][arm].min())
                self.deepest_arm_penetration_m = max(self.deepest_arm_penetration_m, deepest)
        if self.steps % self.state_every == 0:
            self._write_arm()          # report the commanded state, not the integrator's
            for listener in self.listeners:
                listener.on_state(self)
        if self.steps % self.camera_every == 0:
            for listener in self.listeners:
                listener.on_camera(self)

    def settle(self, steps: int) -> None:
        """Run physics with the arm held and no listeners (object contacts settle)."""
        listeners, self.listeners = self.listeners, []
        for _ in range(steps):
            self._step(False)
        self.listeners = listeners
        self.steps = 0

    def follow(self, plan: PlanArrays, guarded: bool) -> None:
        """Execute a joint plan from now to its last point (then the arm holds it)."""
        dt = self.model.opt.timestep
        count = int(np.ceil(plan.times[-1] / dt))
        samples = sample_plan(plan, np.arange(1, count + 1) * dt)   # (count, 7) each
        for k in range(count):
            self.q = samples.positions[k]
            self.qd = samples.velocities[k]
            self._step(guarded)
        self.q, self.qd = plan.positions[-1].copy(), np.zeros(7)

    def step_arm(self, q: np.ndarray, qd: np.ndarray, guarded: bool = False) -> None:
        """One physics step with the arm at q, qd (7,): a live driver samples its plan itself."""
        self.q, self.qd = np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64)
        self._step(guarded)

    def finger_servo(self) -> float:
        """The fingers' current servo target (m), which ramps towards finger_target."""
        return float(self.data.ctrl[self.scene.finger_actuators[0]])

    def run_to_tick(self, tick: int, guarded: bool = False) -> None:
        """Hold the arm (fingers still servoed) until camera tick `tick`."""
        self.qd = np.zeros(7)
        while self.steps < tick * self.camera_every:
            self._step(guarded)

    def rest(self) -> None:
        """Tell listeners that the current camera frame ends a step (the arm is at rest)."""
        for listener in self.listeners:
            listener.on_rest(self)

    def command_gripper(self, open_: bool) -> None:
        self.finger_target = self.config.gripper.finger_travel_m if open_ else 0.0
