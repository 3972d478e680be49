"""The arm behind the xarm7_sim node: the kinematic stand-in, or the whole cell run in real time.

Both take trajectories, gripper commands and the emergency stop as messages and turn time into
the cell topics of msgs_doc/topics.md (built by sim/recorder.py's builders, so a live cell and
a bag carry identical messages):
- StandInArm: motion.standin.XArm7StandIn alone, no scene. Each advance(now) is one state tick
  (the node's 100 Hz timer): joint states, gripper states, TCP pose (Pinocchio FK), stamped now.
- LiveCell: a SimCell episode (MuJoCo objects, physical fingers, cameras). advance(now) steps
  physics until its clock has caught up with `now` (stamps = the episode's start + sim time, so
  latency = now - stamp means something); the arm follows the accepted plan sample by sample
  through an XArm7StandIn on sim time (motion.plan.sample_plan at every physics step, exactly
  what physics.follow writes), the fingers servo to the commanded drive. A lag beyond
  max_lag_s (a stalled process) is skipped, not replayed: the clock jumps, stamps stay monotonic.
  The arm comes before the cameras: rendering is about 70 % of the cell's CPU, so while physics
  is more than max_camera_lag_s behind the clock a camera frame is not rendered (counted in
  `frames_skipped`), and the node's advance() steps at most max_advance_s (MAX_ADVANCE_S) of
  physics, publishes what it made and is called again at once. Without both, a CPU-starved
  node fell further behind on every tick (each tick catching up, and rendering, all of the
  previous tick's time): on a loaded 2-core machine its ticks grew to 0.34 s, no joint state
  left it for 0.32 s, and the executor stopped on stale joint states while the stand-in
  dropped its trajectory for the same stall.
Both check a trajectory as the arm's controller would (joint names, sizes, NaN, the position,
velocity and acceleration limits of the motion as executed, the first point at the current
joints, not busy: the stand-in's checks) and reject it with a cause; a stop (the JTC's hold:
one point, time_from_start 0; or an empty trajectory) halts and holds where the arm is, never
jumping to the hold's point (one further than HOLD_TOLERANCE_RAD from the arm is said in the
returned text), and is never refused as stale; the emergency stop halts at once (the next
state holds) and rejects motion until it is released. When a trajectory may run is
motion.trajectory_gate's: it starts at its header stamp (a future one waits, up to
max_start_ahead_s), one whose start is older than trajectory_stale_s on receipt is refused
(never a stop), a stop wins over every trajectory that started before
it (one issued before the running trajectory arrived cancels it as if handled first), and a
stall of this process longer than trajectory_stale_s halts the running trajectory where the
arm was before the stall (`notices` says so, for the node to log and count).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gnfactor_ros.core.rotation import matrix_to_quaternion
from gnfactor_ros.data import messages
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.config import MotionConfig
from gnfactor_ros.motion.plan import GripperCommand
from gnfactor_ros.motion.robot import XArm7Model
from gnfactor_ros.motion.standin import HOLD_TOLERANCE_RAD, XArm7StandIn
from gnfactor_ros.motion.trajectory_gate import TrajectoryGate
from gnfactor_ros.sim import recorder
from gnfactor_ros.sim.physics import CellPhysics
from gnfactor_ros.core.params import param
from gnfactor_ros.core.rejection import Rejected

Messages = recorder.Messages
SCENES = ('', 'cell')
# The gate's defaults (config/xarm7_sim.yaml sets the node's): the executor's stale_after_s,
# and a second of queueing ahead (the executor stamps its trajectories 0.05 s ahead).
TRAJECTORY_STALE_S = 0.25
MAX_START_AHEAD_S = 1.0
MAX_ADVANCE_S = 0.05           # the node's LiveCell: one advance steps at most 5 state ticks
MAX_CAMERA_LAG_S = 0.1         # one camera period at 10 Hz


@dataclass(frozen=True)
class XArm7SimConfig:
    """Parameters of xarm7_sim (defaults: config/xarm7_sim.yaml)."""

    scene: str = param("'' = the kinematic stand-in only; 'cell' = the simulated cell live, "
                       "the episodes' world and judge (the executor's request_steps runs them)")
    motion_config: str = param('motion config (limits, gripper) under config/ or a YAML path')
    state_hz: float = param('stand-in: joint/gripper/TCP state rate (the cell: config/sim.yaml)')
    tasks: tuple[str, ...] = param('cell: the tasks to run, in order')
    variations: tuple[int, ...] = param("cell: [] cycles each task's variations, [v] uses v "
                                        'for all, else one per task')
    episodes_per_task: int = param('cell: episodes of each task')
    seed: int = param('cell: episode i of a task uses seed + i')
    variant: str = param('cell: scene variant (train or a test variant)')
    cameras: bool = param('cell: publish front RGB-D and left/right RGB at the camera rate')
    orbit: bool = param('cell: publish the orbit views at rest frames')
    segmentation: bool = param('cell: publish segmentation images at rest frames')
    max_lag_s: float = param('cell: physics further behind the clock than this skips ahead')
    max_camera_lag_s: float = param('cell: camera frames are not rendered while physics is '
                                    'further behind the clock than this (the arm\'s states '
                                    'come first; counted camera_frames_skipped)')
    trajectory_stale_s: float = param('a trajectory whose start (header stamp; 0: when it was '
                                      'sent) is older than this on receipt is refused, and a '
                                      'stall of this node longer than this halts the running '
                                      'one')
    max_start_ahead_s: float = param('a trajectory starting further in the future than this '
                                     'is refused')
    results_path: str = param("cell: YAML results file written at the end ('' = none)")
    start_delay_s: float = param('cell: wait this long before the first episode (after the '
                                 'subscribers of wait_for_subscribers are there)')
    wait_for_subscribers: tuple[str, ...] = param(
        'cell: topics this node publishes that must each have a subscriber before the first '
        'episode (the executor runs the episodes once a policy listens)')
    ready_timeout_s: float = param('cell: start anyway after waiting this long for those '
                                   'subscribers, naming the missing ones (0 = wait for ever)')

    def __post_init__(self) -> None:
        if self.scene not in SCENES:
            raise ValueError(f'scene={self.scene!r}: expected one of {list(SCENES)}')
        for name in ('state_hz', 'max_lag_s', 'max_camera_lag_s',
                     'trajectory_stale_s', 'max_start_ahead_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name}={value}: expected a finite number > 0')
        if not (math.isfinite(self.ready_timeout_s) and self.ready_timeout_s >= 0):
            raise ValueError(f'ready_timeout_s={self.ready_timeout_s}: expected a finite '
                             'number >= 0')
        if self.episodes_per_task < 1 or self.start_delay_s < 0:
            raise ValueError(f'episodes_per_task={self.episodes_per_task}, start_delay_s='
                             f'{self.start_delay_s}: expected >= 1, >= 0')
        if self.scene and not self.tasks:
            raise ValueError("tasks=[]: scene 'cell' needs at least one task")


class _ArmFrontEnd:
    """Trajectory / gripper / e-stop handling shared by both arms (times in sim seconds)."""

    def __init__(self, *, trajectory_stale_s: float = TRAJECTORY_STALE_S,
                 max_start_ahead_s: float = MAX_START_AHEAD_S) -> None:
        self.arm: XArm7StandIn | None = None
        self.halted = False
        self.gate = TrajectoryGate(stale_after_s=trajectory_stale_s,
                                   max_start_ahead_s=max_start_ahead_s)
        self.notices: list[str] = []          # stall halts, for the node to log and count
        self._received_ns = -1                 # when the running trajectory was received

    def _time(self, now_ns: int) -> float:
        raise NotImplementedError

    def _set_gripper(self, drive_rad: float, t: float) -> None:
        raise NotImplementedError

    def _freeze_gripper(self, t: float) -> None:
        raise NotImplementedError

    def _wake(self, now_ns: int) -> None:
        """Before anything else at now_ns: after a stall, hold where the stall began."""
        gap = self.gate.clock(now_ns)
        if gap and self.arm is not None and self.arm.moving:
            # The arm got no setpoints while this process stood still: it is where the last
            # state was, and the plan is not resumed (whatever the executor did meanwhile).
            self.arm.halt(self.arm.time, gripper=False)
            self.notices.append(f'stalled for {gap:.3f} s (> trajectory_stale_s '
                                f'{self.gate.stale_after_ns * 1e-9:g} s): the trajectory it '
                                'was running is dropped, the arm holds where it was')

    def take_notices(self) -> list[str]:
        notices, self.notices = self.notices, []
        return notices

    def on_trajectory(self, msg: object, now_ns: int, sent_ns: int = 0) -> str:
        """Start (or, a stop: tm.is_stop, stop) a trajectory; Rejected with a cause when it may
        not run (a stop always runs).

        sent_ns: when the publisher sent it (the DDS source timestamp; 0 = unknown), the start
        of a trajectory stamped 0.
        """
        self._ready()
        self._wake(now_ns)
        t = self._time(now_ns)
        stamp = messages.stamp_ns(msg)
        if tm.is_stop(msg):
            kind = 'hold' if msg.points else 'empty trajectory'
            off = self._hold_offset(msg, t)
            self.gate.stop(stamp, sent_ns, now_ns)
            if self.arm.moving and self._received_ns > self.gate.last_stop_ns:
                # Issued before the running trajectory even arrived (both queued by a stall,
                # handled in turn): it wins as if handled first.
                if self.arm.cancel(t):
                    return f'stop ({kind}) issued before the running one arrived: cancelled{off}'
            self.arm.halt(t, gripper=False)
            return f'stop ({kind}): stopped, holding{off}'
        if self.halted:
            raise Rejected('emergency_stop', 'trajectory while the emergency stop is active')
        state = self.arm.state(t)
        plan = tm.plan_from_msg(msg, self.arm.joint_names, GripperCommand(
            state.gripper_open, state.gripper_position))
        verdict = self.gate.admit(stamp, sent_ns, now_ns)
        if not verdict.ok:
            raise Rejected(verdict.cause, verdict.message)
        accepted = self.arm.execute(plan, t, start=t + (verdict.start_ns - int(now_ns)) * 1e-9)
        if not accepted.accepted:
            raise Rejected(accepted.cause, f'trajectory rejected: {accepted.reason}')
        self._received_ns = int(now_ns)
        return accepted.reason

    def _hold_offset(self, msg: object, t: float) -> str:
        """'' unless a hold's point is more than HOLD_TOLERANCE_RAD from the arm at t: then the
        text that says so (the arm halts where it is all the same; no jump to the point)."""
        point = tm.hold_positions(msg, self.arm.joint_names)
        if point is None:
            return ''
        off = float(np.abs(point - np.array(self.arm.state(t).positions)).max())
        if off <= HOLD_TOLERANCE_RAD:
            return ''
        return (f' (the hold point is {off:.4f} rad from where the arm is, > '
                f'{HOLD_TOLERANCE_RAD:g} rad: halted where the arm is, not moved to it)')

    def _ready(self) -> None:
        if self.arm is None:
            raise Rejected('not_ready', 'no episode is running yet')

    def on_gripper_command(self, msg: object, now_ns: int) -> float:
        self._ready()
        self._wake(now_ns)
        drive = tm.gripper_command_from_msg(msg)
        if self.halted:
            raise Rejected('emergency_stop', 'gripper command while the emergency stop is active')
        self._set_gripper(drive, self._time(now_ns))
        return drive

    def on_emergency_stop(self, active: bool, now_ns: int) -> None:
        """True: halt arm and gripper where they are now and stay halted until False."""
        self._wake(now_ns)
        if active and not self.halted and self.arm is not None:
            t = self._time(now_ns)
            self.arm.halt(t)
            self._freeze_gripper(t)
        self.halted = bool(active)


class StandInArm(_ArmFrontEnd):
    """The kinematic xArm7 stand-in on the node's clock (no scene)."""

    def __init__(self, config: MotionConfig, *, finger_travel_m: float, start_ns: int,
                 trajectory_stale_s: float = TRAJECTORY_STALE_S,
                 max_start_ahead_s: float = MAX_START_AHEAD_S) -> None:
        super().__init__(trajectory_stale_s=trajectory_stale_s,
                         max_start_ahead_s=max_start_ahead_s)
        self.arm = XArm7StandIn(config, now=0.0)
        self.model = XArm7Model(config)
        self.finger_travel_m = finger_travel_m
        self.start_ns = int(start_ns)
        self._t = 0.0

    def _time(self, now_ns: int) -> float:
        # The stand-in's clock never runs backwards, even if the node's clock does.
        self._t = max(self._t, (int(now_ns) - self.start_ns) * 1e-9)
        return self._t

    def _set_gripper(self, drive_rad: float, t: float) -> None:
        self.arm.command_gripper(drive_rad, t)

    def _freeze_gripper(self, t: float) -> None:
        pass                                  # halt() stopped the stand-in's gripper already

    def advance(self, now_ns: int) -> Messages:
        """One state tick stamped now_ns."""
        self._wake(now_ns)
        state = self.arm.state(self._time(now_ns))
        q = np.array(state.positions)                                  # (7,)
        pose = self.model.fk(q)
        fingers = tm.finger_positions(state.gripper_position, self.finger_travel_m)
        return list(tm.robot_state_messages(q, np.array(state.velocities),
                                            state.gripper_position, fingers, pose.position,
                                            matrix_to_quaternion(pose.rotation),
                                            int(now_ns)).items())


class LiveCell(_ArmFrontEnd):
    """A SimCell stepped in real time (see the module docstring); also its tick listener."""

    def __init__(self, cell: object, *, cameras: bool = True, orbit: bool = False,
                 segmentation: bool = False, max_lag_s: float = 0.5,
                 max_camera_lag_s: float = MAX_CAMERA_LAG_S,
                 max_advance_s: float | None = None,
                 trajectory_stale_s: float = TRAJECTORY_STALE_S,
                 max_start_ahead_s: float = MAX_START_AHEAD_S) -> None:
        super().__init__(trajectory_stale_s=trajectory_stale_s,
                         max_start_ahead_s=max_start_ahead_s)
        self.cell = cell
        self.cameras, self.orbit, self.segmentation = cameras, orbit, segmentation
        self.max_lag_s = max_lag_s
        self.max_camera_lag_s = max_camera_lag_s
        self.max_advance_s = max_advance_s
        self.epoch_ns = 0
        self.frames = 0
        self.frames_skipped = 0                # camera frames not rendered: physics was behind
        self.last_frame_ns: int | None = None
        self.skipped_s = 0.0
        self._outbox: Messages = []
        self._clock_ns = 0                     # the `now` of the advance() running

    @property
    def physics(self) -> CellPhysics:
        return self.cell.physics

    @property
    def stamp_ns(self) -> int:
        return recorder.stamp_of(self.physics, self.epoch_ns)

    # -- episode -----------------------------------------------------------------------------
    def reset(self, task: str, variation: int, seed: int, variant: str,
              now_ns: int) -> Messages:
        """Start an episode whose sim time 0 is now_ns: its latched topics and first frame."""
        self.epoch_ns = self._clock_ns = int(now_ns)
        self.frames, self.last_frame_ns, self._outbox = 0, None, []
        self.cell.listeners = [self]
        self.cell.reset(task, variation, seed, variant)
        physics = self.physics
        self.arm = XArm7StandIn(self.cell.motion_config, positions=physics.q.copy(),
                                now=physics.time)
        return self._take()

    def rest(self) -> Messages:
        """The rest-frame extras (orbit views, segmentation) of the current frame, if enabled."""
        if self.orbit or self.segmentation:
            self.physics.rest()
        return self._take()

    def finish(self, summary: dict) -> Messages:
        self.cell.listeners = []
        return [recorder.episode_message(summary)]

    # -- real time ---------------------------------------------------------------------------
    def _time(self, now_ns: int) -> float:
        self._outbox += self.advance(now_ns)
        return self.physics.time

    @property
    def lag_s(self) -> float:
        """How far physics is behind the clock of the advance() running (s)."""
        return (self._clock_ns - self.epoch_ns) * 1e-9 - self.physics.time

    def advance(self, now_ns: int) -> Messages:
        """Step physics up to now_ns (at most max_advance_s of it, when set); the messages of
        the state ticks and frames passed."""
        self._wake(now_ns)
        physics = self.physics
        self._clock_ns = max(self._clock_ns, int(now_ns))
        dt_ns = int(round(physics.model.opt.timestep * 1e9))
        target = (int(now_ns) - self.epoch_ns) // dt_ns
        lag_s = (target - physics.steps) * dt_ns * 1e-9
        if lag_s > self.max_lag_s:
            self.epoch_ns += (target - physics.steps) * dt_ns
            self.skipped_s += lag_s
            target = physics.steps
        dt = physics.model.opt.timestep
        if self.max_advance_s is not None:
            target = min(target, physics.steps + max(1, int(round(self.max_advance_s / dt))))
        while physics.steps < target:
            state = self.arm.state((physics.steps + 1) * dt)
            physics.step_arm(np.array(state.positions), np.array(state.velocities))
        return self._take()

    def _take(self) -> Messages:
        out, self._outbox = self._outbox, []
        return out

    def _set_gripper(self, drive_rad: float, t: float) -> None:
        travel = self.cell.config.gripper.finger_travel_m
        self.physics.finger_target = float(tm.finger_positions(drive_rad, travel)[0])

    def _freeze_gripper(self, t: float) -> None:
        self.physics.finger_target = self.physics.finger_servo()

    # -- tick listener (SimCell / CellPhysics call these) -------------------------------------
    def on_episode_start(self, cell: object) -> None:
        self._outbox += recorder.start_messages(cell)

    def on_state(self, physics: CellPhysics) -> None:
        self._outbox += recorder.state_messages(physics, self.stamp_ns)

    def on_camera(self, physics: CellPhysics) -> None:
        if self.cameras:
            if self.lag_s > self.max_camera_lag_s and self.last_frame_ns is not None:
                self.frames_skipped += 1       # the arm first; the next frame in time is drawn
                return
            stamp = self.stamp_ns
            self._outbox += recorder.frame_messages(self.cell, stamp)
            self.frames += 1
            self.last_frame_ns = stamp

    def on_rest(self, physics: CellPhysics) -> None:
        if self.orbit or self.segmentation:
            self._outbox += recorder.rest_messages(self.cell, self.stamp_ns, orbit=self.orbit,
                                                   segmentation=self.segmentation)
