"""The simulated xArm7 cell's step API: reset(task, variation, seed) -> observation,
execute(keyframe) -> observation after the motion, success().

execute() plans the straight move to the keyframe's TCP pose with the motion core's
LinearMotionPlanner (a refused plan is reported and nothing moves), the arm follows the timed
joint trajectory step by step, then the gripper goes to the keyframe's state. The timing of a
step, in camera frames (10 Hz), is what makes PerAct's keyframe discovery on the recorded frames
find exactly one keyframe per step: the arm arrives at frame a (or slows below PerAct's 0.1
rad/s at a - 1) and rests until frame a + 1, the step's last frame when the gripper does not
change. A gripper command starts right after that frame, so the arrival is a stop with a steady
gripper; the gripper flag flips at a + 2 (the change keyframe, at the same pose) and the step
ends there: the fingers keep closing on the object during the slow start of the next move. The
next step's motion starts at once, so no rest outlasts PerAct's 4-frame stop buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.core.rotation import matrix_to_quaternion
from gnfactor_ros.data.calibration import Calibration, CameraCalibration
from gnfactor_ros.motion.config import load_motion_config, MotionConfig
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.sim.cameras import CameraRig, load_camera_rig
from gnfactor_ros.sim.config import load_sim_config, SimConfig
from gnfactor_ros.sim.physics import CellPhysics
from gnfactor_ros.sim.render import CameraImages, CellRenderer
from gnfactor_ros.sim.scene import CompiledScene, SceneBuilder
from gnfactor_ros.sim.tasks import Task, task_class
from gnfactor_ros.sim.tasks.base import nearest_grasp_flips

RENDER_MODES = ('none', 'front', 'all')
_SETTLE_STEPS = 100
_GRIPPER_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class Observation:
    """What the cell reports after reset or a step (images per the cell's render mode)."""

    time: float
    step: int
    images: dict[str, CameraImages]       # camera name -> images ('front' has depth)
    joint_positions: np.ndarray           # (7,) rad
    joint_velocities: np.ndarray          # (7,) rad/s
    finger_positions: np.ndarray          # (2,) m per finger, 0 = closed
    gripper_open: bool
    tcp_position: np.ndarray              # (3,) m, base frame
    tcp_quaternion: np.ndarray            # (4,) x, y, z, w
    instruction: str
    calibration: Calibration
    descriptions: dict[int, str]          # segmentation id -> description


@dataclass(frozen=True)
class StepResult:
    """The outcome of execute(): refused plans move nothing and say why."""

    observation: Observation
    executed: bool
    refusal: str                          # '' or the motion core's Refusal value
    message: str
    collided: bool                        # arm touched something while collisions mattered
    success: bool
    penetration_m: float = 0.0            # deepest arm contact during the step (0: none)


class SimCell:
    """One simulated cell; reset() may switch task and variant (models are cached)."""

    def __init__(self, *, config: SimConfig | None = None, rig: CameraRig | None = None,
                 motion_config: MotionConfig | None = None, render: str = 'front') -> None:
        if render not in RENDER_MODES:
            raise ValueError(f'render={render!r}: expected one of {RENDER_MODES}')
        self.config = config or load_sim_config()
        self.rig = rig or load_camera_rig()
        self.render_mode = render
        self.motion_config = motion_config or load_motion_config()
        self.planner = LinearMotionPlanner(self.motion_config)
        self._episode_seed = 0
        self._built: dict[tuple[str, str], tuple[CompiledScene, Task]] = {}
        self.task: Task | None = None
        self.physics: CellPhysics | None = None
        self.renderer: CellRenderer | None = None
        self.listeners: list = []

    # -- episode -----------------------------------------------------------------------------
    def _scene(self, task: str, variant: str) -> tuple[CompiledScene, Task]:
        key = (task, variant)
        if key not in self._built:
            builder = SceneBuilder(self.config, self.rig, self.motion_config.robot.tcp_offset_xyz)
            instance = task_class(task)(builder, variant)
            self._built[key] = (builder.compile(), instance)
        return self._built[key]

    def reset(self, task: str, variation: int, seed: int, variant: str = 'train') -> Observation:
        """Start an episode: the task's objects in a random layout drawn from `seed`."""
        scene, instance = self._scene(task, variant)
        if self.physics is None or self.physics.scene is not scene:
            if self.renderer is not None:
                self.renderer.close()
            self.renderer = None          # created on the first render, for this model
            self.physics = CellPhysics(scene, self.config)
        self.task, self.scene = instance, scene
        self._episode_seed = seed
        if self.renderer is not None:
            self.renderer.reseed(seed)    # depth noise depends on the episode, not the history
        physics = self.physics
        physics.listeners = []
        physics.reset(np.array(self.motion_config.robot.home))
        rng = np.random.default_rng(seed)
        instance.reset(physics.model, physics.data, variation, rng)
        physics.step_hook = lambda: instance.step_hook(physics.model, physics.data)
        physics.settle(_SETTLE_STEPS)
        instance.reset_latches()
        self.steps = 0
        self.instruction = instance.instruction(variation)
        physics.listeners = list(self.listeners)
        for listener in physics.listeners:
            listener.on_episode_start(self)
            listener.on_state(physics)
            listener.on_camera(physics)
        physics.rest()
        return self.observe()

    def expert_keyframes(self) -> list[ContinuousAction]:
        """The task's scripted keyframes for the episode just reset."""
        return nearest_grasp_flips(self.task.expert(self.physics.model, self.physics.data),
                                   self.physics.tcp_pose()[1])

    def other_first_keyframes(self) -> list[tuple[int, ContinuousAction]]:
        """(variation, expert first keyframe) of the other instructions the scene just reset
        can follow (Task.other_first_keyframes), turned as expert_keyframes turns them."""
        start = self.physics.tcp_pose()[1]
        return [(v, nearest_grasp_flips([k], start)[0])
                for v, k in self.task.other_first_keyframes(self.physics.model,
                                                            self.physics.data)]

    def success(self) -> bool:
        return bool(self.task.success(self.physics.model, self.physics.data))

    # -- stepping ----------------------------------------------------------------------------
    def execute(self, keyframe: ContinuousAction, *, final: bool = False) -> StepResult:
        """Move to the keyframe's TCP pose in a straight line, then set the gripper.

        final=True ends the step at the arrival frame (no rest frame after it): the last step
        of a recorded demo, so that the demo's last frame is its last keyframe.
        """
        physics = self.physics
        if physics is None:
            raise RuntimeError('execute() before reset(): expected an episode to be running')
        # A keyframe at the pose the arm already holds is a one-point rest plan (the planner's
        # path.rest_tolerance), e.g. the gripper-change keyframes of the experts.
        result = self.planner.plan(physics.q, np.asarray(keyframe.position, dtype=np.float64),
                                   np.asarray(keyframe.quaternion_xyzw, dtype=np.float64),
                                   bool(keyframe.gripper_open))
        if not result.ok:
            return StepResult(self.observe(), False, result.refusal.value, result.message,
                              False, self.success())
        guarded = not bool(keyframe.ignore_collision)
        before = physics.contacts_while_guarded
        physics.deepest_arm_penetration_m = 0.0
        arrays = result.plan.arrays()
        if len(arrays.times) > 1:
            physics.follow(arrays, guarded)
            arrival = -(-physics.steps // physics.camera_every)     # first frame at/after
            rest = 0 if final else self.config.recording.arrival_rest_frames
            physics.run_to_tick(arrival + rest, guarded)
        wanted = bool(keyframe.gripper_open)
        if physics.finger_target != self._finger_target(wanted):
            # The step ends at the first frame where the gripper reports the new state (>= 0.1 s
            # after the command: the fingers have closed on the object or opened clear of it;
            # they keep squeezing, and settle during the slow start of the next move).
            physics.command_gripper(wanted)
            deadline = physics.steps + int(_GRIPPER_TIMEOUT_S / physics.model.opt.timestep)
            physics.run_to_tick(physics.camera_tick + 1, guarded)
            while physics.gripper_open != wanted and physics.steps < deadline:
                physics.run_to_tick(physics.camera_tick + 1, guarded)
        elif len(arrays.times) == 1:
            physics.run_to_tick(physics.camera_tick + 1, guarded)
        physics.rest()
        self.steps += 1
        return StepResult(self.observe(), True, '', result.message,
                          physics.contacts_while_guarded > before, self.success(),
                          physics.deepest_arm_penetration_m)

    def idle(self, seconds: float) -> Observation:
        """Let time pass with the arm holding still (a do-nothing step)."""
        physics = self.physics
        if physics is None:
            raise RuntimeError('idle() before reset(): expected an episode to be running')
        if not seconds >= 0:
            raise ValueError(f'idle seconds={seconds}: expected >= 0')
        ticks = int(np.ceil(seconds * self.config.recording.camera_hz))
        physics.run_to_tick(physics.camera_tick + ticks)
        return self.observe()

    def _finger_target(self, gripper_open: bool) -> float:
        return self.config.gripper.finger_travel_m if gripper_open else 0.0

    # -- observation -------------------------------------------------------------------------
    def calibration(self) -> Calibration:
        return Calibration({c.name: CameraCalibration(c.frame_id, c.intrinsics, c.camera_to_base)
                            for c in self.rig.cameras})

    def descriptions(self) -> dict[int, str]:
        names = dict(self.scene.descriptions)
        for key, text in self.task.descriptions().items():
            names[self.scene.object_ids[key]] = text
        return names

    def render(self, camera: str, *, segmentation: bool = False) -> CameraImages:
        spec = self.rig[camera]
        if self.renderer is None:
            self.renderer = CellRenderer(self.scene, self.rig, seed=self._episode_seed)
        return self.renderer.render(self.physics.data, spec, depth=spec.depth,
                                    segmentation=segmentation)

    def observe(self) -> Observation:
        physics = self.physics
        names = {'none': (), 'front': (self.rig.policy.name,),
                 'all': tuple(c.name for c in self.rig.cameras)}[self.render_mode]
        position, rotation = physics.tcp_pose()
        return Observation(
            time=physics.time, step=self.steps,
            images={name: self.render(name) for name in names},
            joint_positions=physics.q.copy(), joint_velocities=physics.qd.copy(),
            finger_positions=physics.fingers, gripper_open=physics.gripper_open,
            tcp_position=position, tcp_quaternion=matrix_to_quaternion(rotation),
            instruction=self.instruction, calibration=self.calibration(),
            descriptions=self.descriptions())

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
