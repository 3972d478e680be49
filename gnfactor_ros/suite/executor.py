"""The linear motion executor's state machine, without rclpy (the node feeds it messages).

Phases: idle -> moving -> (gripping) -> idle. Every input carries `now` (seconds on the node's
clock), so tests drive it without sleeping.
- on_keyframe in idle: reject (status 'rejected', reason = the cause, nothing sent) a malformed
  keyframe, a duplicate (episode, step) (one already planned), one that arrives while another
  step runs ('busy'), during an emergency stop, without joint states or with stale ones (none
  received for stale_after_s), or outside the box where the policy of `model_config` can put a
  keyframe ('outside_workspace': its scene bounds cut by its keyframe box, SceneConfig.
  keyframe_box; the scene has one home, the model config). The planner then applies the
  arm's own, stated-once limits (config/xarm7.yaml workspace, collision margins). Else plan
  from the latest joints:
  a refusal -> 'refused' (reason = the planner's Refusal value); a plan -> the trajectory is
  sent stamped to start trajectory_lead_s from now (the arm waits for its start, so delivery
  latency never starts it part-way; a stalled arm can tell it is stale), 'executing', phase
  moving.
- tick (monitor_hz) while moving: e-stop -> stop (stop_msg: the JTC's hold) + 'stopped'
  'emergency_stop'; joint states stale -> stop + 'stopped' 'joint_states_stale'; at the goal
  (every joint within goal_tolerance_rad, at rest, the plan's duration elapsed) -> if the
  keyframe's gripper state differs from the reported one (data.topics.gripper_open of the drive
  joint) send the gripper command and go gripping, else 'done'; past duration +
  arrival_timeout_s -> stop + 'stopped' 'goal_timeout'.
- tick while gripping: e-stop / stale as above; 'done' once the drive has been still (range <
  gripper_still_rad over gripper_settle_s, at least gripper_settle_s after the command) and it
  reads the new open flag or has moved (a grasped object stalls it half-closed); past
  gripper_timeout_s -> 'stopped' 'gripper_timeout'.
- on_emergency_stop(True) while moving or gripping stops at once (no wait for the tick).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from gnfactor_ros.data import topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.model.config import load_config
from gnfactor_ros.motion.plan import JointTrajectoryPlan
from gnfactor_ros.core.params import param
from gnfactor_ros.data.protocol import KEYFRAME_FIELDS, KeyframeCommand, MotionStatus
from gnfactor_ros.core.rejection import Rejected

PHASES = ('idle', 'moving', 'gripping')


@dataclass(frozen=True)
class ExecutorConfig:
    """Parameters of linear_motion_executor (defaults: config/linear_motion_executor.yaml)."""

    motion_config: str = param('motion config name under config/ or a YAML path (planner)')
    model_config: str = param("the policy's model config ('cpu', 'paper' or a path): "
                              'keyframes outside its keyframe box are rejected')
    stale_after_s: float = param('joint states older than this are stale: keyframes are '
                                 'rejected and a running motion is stopped')
    trajectory_lead_s: float = param('a trajectory is stamped to start this long after it is '
                                     'sent (the arm holds until its stamp)')
    monitor_hz: float = param('rate of the execution monitor')
    arrival_timeout_s: float = param('a motion not at its goal this long after its planned '
                                     'duration is stopped (goal_timeout)')
    goal_tolerance_rad: float = param('at the goal: every joint within this of the last point')
    rest_velocity_rad_s: float = param('at rest: every joint slower than this')
    gripper_settle_s: float = param('the gripper is settled once its drive was still this long')
    gripper_still_rad: float = param('still: the drive moved less than this within the settle '
                                     'window')
    gripper_timeout_s: float = param('a gripper move not settled this long after the command '
                                     'is stopped (gripper_timeout)')
    request_steps: bool = param('also run the episodes (sim and real cell alike): publish step '
                                'requests and episode events (suite/episodes.py EpisodeRunner)')
    max_steps: int = param('request_steps: steps per episode')
    step_timeout_s: float = param('request_steps: a step request unanswered this long fails')
    judge_timeout_s: float = param('request_steps: after each step wait this long for a '
                                   'verdict on /gnfactor/step_judgement (success ends the '
                                   'episode); 0 = no judge')

    def __post_init__(self) -> None:
        for name in ('stale_after_s', 'monitor_hz', 'arrival_timeout_s', 'goal_tolerance_rad',
                     'rest_velocity_rad_s', 'gripper_settle_s', 'gripper_still_rad',
                     'gripper_timeout_s', 'step_timeout_s'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name}={getattr(self, name)}: expected > 0')
        if self.max_steps < 1:
            raise ValueError(f'max_steps={self.max_steps}: expected >= 1')
        if not (math.isfinite(self.judge_timeout_s) and self.judge_timeout_s >= 0):
            raise ValueError(f'judge_timeout_s={self.judge_timeout_s}: expected a finite '
                             'number >= 0')
        lead = self.trajectory_lead_s
        if not (math.isfinite(lead) and 0 <= lead < self.stale_after_s):
            # A start further ahead than the stale window could outlive a stop decision.
            raise ValueError(f'trajectory_lead_s={lead}: expected >= 0 and < stale_after_s '
                             f'({self.stale_after_s})')


@dataclass(frozen=True)
class Outputs:
    """What one input makes the node send, in this order: stop, trajectory, gripper, status."""

    stop: bool = False                          # MotionExecutor.stop_msg (hold now)
    trajectory: JointTrajectoryPlan | None = None
    start: float = 0.0                          # the trajectory's start (its header stamp), s
    gripper: float | None = None                # drive_joint target, rad
    status: MotionStatus | None = None
    rejection: Rejected | None = None           # counted on /diagnostics by the node


def outside_arm_workspace(executor: 'MotionExecutor', motion: object) -> str:
    """Where the executor's keyframe box leaves the planner's workspace box (motion.workspace of
    a MotionConfig), e.g. 'z max 1.6 > 0.7'; '' when it lies inside."""
    lo, hi = motion.workspace.box_min, motion.workspace.box_max
    words = [f'{"xyz"[a]} min {executor.box_min[a]:g} < {lo[a]:g}' for a in range(3)
             if executor.box_min[a] < lo[a] - 1e-9]
    words += [f'{"xyz"[a]} max {executor.box_max[a]:g} > {hi[a]:g}' for a in range(3)
              if executor.box_max[a] > hi[a] + 1e-9]
    return ', '.join(words)


def _episode_step(msg: object) -> tuple[int, int]:
    """(episode, step) of a keyframe message as far as readable, else (-1, -1)."""
    try:
        values = dict(zip(msg.name, msg.position))
        e, s = float(values['episode']), float(values['step'])
        if math.isfinite(e) and math.isfinite(s):
            return int(e), int(s)
    except (KeyError, TypeError, ValueError):
        pass
    return -1, -1


class MotionExecutor:
    """See the module docstring. `planner`: a motion.planner.LinearMotionPlanner."""

    def __init__(self, config: ExecutorConfig, planner: object) -> None:
        self.config = config
        self.planner = planner
        # ConfigError (a ValueError) names a missing or bad model config: a start-up error.
        self.box_min, self.box_max = load_config(config.model_config).scene.keyframe_box()
        self.joint_names = tuple(planner.joint_names)
        self.phase = 'idle'
        self.estop = False
        self.q: np.ndarray | None = None            # (7,) latest joint positions
        self.qd: np.ndarray | None = None           # (7,)
        self.joints_at = -math.inf
        self.joints_sent_at: float | None = None    # when the latest was published, if known
        self._last_tick: float | None = None
        self.drives: collections.deque = collections.deque(maxlen=500)   # (time, drive rad)
        self._handled: set[tuple[int, int]] = set()
        self.current: KeyframeCommand | None = None
        self.plan: JointTrajectoryPlan | None = None
        self._sent_at = self._gripper_at = 0.0
        self._drive_at_command = 0.0

    # -- inputs ------------------------------------------------------------------------------
    def on_joint_state(self, msg: object, now: float, sent: float | None = None) -> None:
        """A joint state received at `now`; `sent`: when its publisher sent it (the DDS source
        timestamp, same clock), which only goes into the stale verdict's message."""
        self.q, self.qd = tm.joint_positions(msg, self.joint_names)
        self.joints_at = now
        self.joints_sent_at = sent

    def stop_msg(self) -> object:
        """The stop to send (Outputs.stop): the stock JointTrajectoryController's hold, one point
        at the latest joint state, time_from_start 0, stamp 0 (the JTC rejects an empty
        trajectory, and a stamped hold as ending in the past; a receiver dates the stop by its
        DDS source timestamp, i.e. when it was sent, right after the decision). With no joint
        state yet it is the empty trajectory: nothing this executor commanded can be moving,
        and there is nothing to hold at (it refuses keyframes until joint states come)."""
        return tm.stop_trajectory(self.joint_names, self.q)

    def on_gripper_state(self, msg: object, now: float) -> None:
        self.drives.append((now, tm.gripper_drive(msg)))

    def on_emergency_stop(self, active: bool, now: float) -> Outputs:
        self.estop = bool(active)
        if self.estop and self.phase != 'idle':
            return self._stop('emergency_stop', 'emergency stop')
        return Outputs()

    def on_keyframe(self, msg: object, now: float) -> Outputs:
        try:
            keyframe = KeyframeCommand.from_msg(msg)
        except ValueError as error:
            episode, step = _episode_step(msg) if tuple(msg.name) == KEYFRAME_FIELDS else (-1, -1)
            return self._reject(episode, step, 'malformed_keyframe', str(error))
        e, s = keyframe.episode, keyframe.step
        c = self.config
        if (e, s) in self._handled:
            return self._reject(e, s, 'duplicate_step', f'episode {e} step {s} was handled '
                                'already')
        if self.phase != 'idle':
            return self._reject(e, s, 'busy', f'executing episode {self.current.episode} step '
                                f'{self.current.step} ({self.phase})')
        if self.estop:
            return self._reject(e, s, 'emergency_stop', 'the emergency stop is active')
        if self.q is None:
            return self._reject(e, s, 'no_joint_states', 'no joint states received yet')
        if now - self.joints_at > c.stale_after_s:
            return self._reject(e, s, 'joint_states_stale', f'the last joint state is '
                                f'{now - self.joints_at:.3f} s old (> {c.stale_after_s} s)')
        p = keyframe.position
        if np.any(p < self.box_min) or np.any(p > self.box_max):
            return self._reject(e, s, 'outside_workspace', f'position {np.round(p, 4).tolist()}'
                                f' m is outside {self.box_min.tolist()} .. '
                                f'{self.box_max.tolist()} (where the {c.model_config!r} '
                                'policy puts keyframes)')
        self._handled.add((e, s))
        result = self.planner.plan(self.q, p, keyframe.quaternion_xyzw, keyframe.gripper_open)
        if not result.ok:
            return Outputs(status=MotionStatus(e, s, 'refused', result.refusal.value,
                                               result.message))
        start = now + c.trajectory_lead_s
        self.phase, self.current, self.plan, self._sent_at = 'moving', keyframe, result.plan, start
        return Outputs(trajectory=result.plan, start=start,
                       status=MotionStatus(e, s, 'executing', '', result.message))

    def fault(self, now: float) -> str:
        """A standing problem for /diagnostics ('' when none)."""
        if self.estop:
            return 'emergency stop active'
        if self.q is not None and now - self.joints_at > self.config.stale_after_s:
            return f'joint states stale ({now - self.joints_at:.2f} s old)'
        return ''

    # -- monitor -----------------------------------------------------------------------------
    def tick(self, now: float) -> Outputs:
        c = self.config
        # After the executor's own process stalled (a loaded machine), this tick runs before the
        # joint states queued meanwhile are read: judging them stale now would blame the arm.
        stalled = self._last_tick is not None and now - self._last_tick > c.stale_after_s / 2
        self._last_tick = now
        if self.phase == 'idle':
            return Outputs()
        if self.estop:
            return self._stop('emergency_stop', 'emergency stop')
        if now - self.joints_at > c.stale_after_s and not stalled:
            # Whose gap: the send time says whether the publisher paused or the delivery did
            # (launch sim under load: the stand-in had sent nothing for as long).
            sent = '' if self.joints_sent_at is None else (
                f'; the last was sent {now - self.joints_sent_at:.3f} s ago')
            return self._stop('joint_states_stale', f'no joint state for '
                              f'{now - self.joints_at:.3f} s (> {c.stale_after_s} s{sent})')
        if self.phase == 'moving':
            return self._monitor_motion(now)
        return self._monitor_gripper(now)

    def _monitor_motion(self, now: float) -> Outputs:
        c = self.config
        error = float(np.abs(self.q - np.array(self.plan.points[-1].positions)).max())
        speed = float(np.abs(self.qd).max())
        elapsed = now - self._sent_at
        if (elapsed >= self.plan.duration and self.joints_at >= self._sent_at
                and error <= c.goal_tolerance_rad and speed <= c.rest_velocity_rad_s):
            wanted = self.plan.gripper
            drive = self.drives[-1][1] if self.drives else None
            if drive is not None and bool(topics.gripper_open(drive)) == wanted.open:
                return self._finish('done', '', 'at the goal')
            self.phase, self._gripper_at = 'gripping', now
            self._drive_at_command = drive if drive is not None else math.nan
            return Outputs(gripper=wanted.position)
        if elapsed > self.plan.duration + c.arrival_timeout_s:
            return self._stop('goal_timeout', f'{error:.4f} rad from the goal, moving at '
                              f'{speed:.3f} rad/s, {elapsed:.2f} s after the start (plan '
                              f'{self.plan.duration:.2f} s)')
        return Outputs()

    def _monitor_gripper(self, now: float) -> Outputs:
        c = self.config
        since = now - self._gripper_at
        window = [d for t, d in self.drives if t >= now - c.gripper_settle_s]
        if since >= c.gripper_settle_s and window and self.drives[-1][0] >= self._gripper_at:
            drive = window[-1]
            still = max(window) - min(window) < c.gripper_still_rad
            reached = bool(topics.gripper_open(drive)) == self.plan.gripper.open
            moved = not abs(drive - self._drive_at_command) < c.gripper_still_rad
            if still and (reached or moved):
                return self._finish('done', '', f'at the goal, gripper drive {drive:.3f} rad'
                                    f' ({"open" if topics.gripper_open(drive) else "closed"})')
        if since > c.gripper_timeout_s:
            return self._finish('stopped', 'gripper_timeout', f'the gripper did not settle '
                                f'within {c.gripper_timeout_s} s')
        return Outputs()

    # -- endings -----------------------------------------------------------------------------
    def _finish(self, state: str, reason: str, message: str, stop: bool = False) -> Outputs:
        k = self.current
        self.phase, self.current, self.plan = 'idle', None, None
        return Outputs(stop=stop, status=MotionStatus(k.episode, k.step, state, reason, message))

    def _stop(self, reason: str, message: str) -> Outputs:
        return self._finish('stopped', reason, message, stop=True)

    @staticmethod
    def _reject(episode: int, step: int, cause: str, message: str) -> Outputs:
        return Outputs(status=MotionStatus(episode, step, 'rejected', cause, message),
                       rejection=Rejected(cause, f'keyframe episode {episode} step {step}: '
                                          f'{message}'))
