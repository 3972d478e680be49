"""The keyframe step protocol between the policy, the executor and whoever runs episodes.

Topics (msgs_doc/protocol.md is the user's version of this):
- STEP_REQUEST (std_msgs/String YAML, latched): "predict step k of episode e from an observation
  stamped after t". Published by the episode runner (the executor with `request_steps`, on the
  sim cell as on a real one) or, in replay, suite_monitor at each demo step's frame. Latched,
  so a policy started (or restarted) late still answers the outstanding request.
- KEYFRAME (sensor_msgs/JointState, reliable): the policy's answer. The JointState's names are
  KEYFRAME_FIELDS and its positions their values, so one standard message carries the whole
  action atomically and `ros2 topic echo` shows it labelled. header.stamp is the camera stamp
  of the observation it was predicted from (end-to-end latency = now - stamp).
- MOTION_STATUS (std_msgs/String YAML, latched): the executor's word on a keyframe: executing,
  done, refused (the planner's reason), stopped (stale joint states, emergency stop, timeout),
  rejected (a bad or duplicate keyframe; nothing moved).
- EPISODE (std_msgs/String YAML, reliable): the episode runner's events: `started` (episode e,
  step 0 asked), `step_ended` (step k ended: its motion finished, was refused, or timed out) and
  `ended` (success, max_steps, or a new instruction), the last with the step tally.
- STEP_JUDGEMENT (std_msgs/String YAML, reliable): a judge's verdict on a `step_ended`: did the
  task succeed? xarm7_sim with a scene is the sim cell's judge (the task's success check); on a
  real cell an operator's tool can be one. A runner with `judge_timeout_s` > 0 waits for it
  before the next step, and a success ends the episode.
- EMERGENCY_STOP (std_msgs/Bool, latched): true halts the executor and the stand-in at once and
  keeps them halted until false.

Why YAML strings for the request and the status: they are small, rare, human-read, and no
custom interface can be built here; every field is parsed and checked by the classes below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from gnfactor_ros.data import messages

KEYFRAME = '/gnfactor/keyframe'
KEYFRAME_POSE = '/gnfactor/keyframe_pose'          # geometry_msgs/PoseStamped, for RViz
QMAP_MARKERS = '/gnfactor/qmap_markers'            # visualization_msgs/MarkerArray
STEP_REQUEST = '/gnfactor/step_request'
EPISODE = '/gnfactor/episode'
STEP_JUDGEMENT = '/gnfactor/step_judgement'
MOTION_STATUS = '/gnfactor/motion_status'
EMERGENCY_STOP = '/gnfactor/emergency_stop'
POINTS = '/gnfactor/front/points'                  # sensor_msgs/PointCloud2, base frame
VOXEL_GRID = '/gnfactor/voxel_grid'                # sensor_msgs/PointCloud2, occupied voxels
VOXEL_SCENE = '/gnfactor/voxel_scene'              # std_msgs/String JSON, latched: N, bounds
TRAJECTORY = '/xarm7_traj_controller/joint_trajectory'   # xarm_ros2's trajectory controller
GRIPPER_COMMAND = '/xarm/gripper_command'          # std_msgs/Float64 drive_joint target, rad
DIAGNOSTICS = '/diagnostics'
BAG_PLAY_STATUS = '/bag_play/status'               # std_msgs/String YAML, latched

KEYFRAME_FIELDS = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'gripper_open', 'ignore_collision',
                   'episode', 'step')
MOTION_STATES = ('executing', 'done', 'refused', 'stopped', 'rejected')
FINISHED_STATES = ('done', 'refused', 'stopped', 'rejected')
EPISODE_EVENTS = ('started', 'step_ended', 'ended')


def _yaml_mapping(text: str, what: str, keys: tuple[str, ...]) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f'{what} {text[:80]!r}: not YAML ({error})') from None
    if not isinstance(data, dict) or set(keys) - set(data):
        raise ValueError(f'{what} {text[:80]!r}: expected a mapping with keys {list(keys)}')
    return data


def _int(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f'{what}={value!r}: expected an integer')
    return int(value)


@dataclass(frozen=True)
class StepRequest:
    episode: int
    step: int
    observe_after_ns: int             # use a camera frame stamped strictly after this

    def to_msg(self) -> object:
        return messages.string(yaml.safe_dump(
            {'episode': self.episode, 'step': self.step,
             'observe_after_ns': self.observe_after_ns}, default_flow_style=True).strip())

    @classmethod
    def from_msg(cls, msg: object) -> StepRequest:
        data = _yaml_mapping(msg.data, 'step request', ('episode', 'step', 'observe_after_ns'))
        request = cls(*(_int(data[k], f'step request {k}')
                        for k in ('episode', 'step', 'observe_after_ns')))
        if request.step < 0:
            raise ValueError(f'step request step={request.step}: expected >= 0')
        return request


@dataclass(frozen=True)
class MotionStatus:
    episode: int
    step: int
    state: str                        # one of MOTION_STATES
    reason: str = ''                  # refusal / stop / rejection cause, '' when fine
    message: str = ''                 # the human-readable detail

    def __post_init__(self) -> None:
        if self.state not in MOTION_STATES:
            raise ValueError(f'motion status state={self.state!r}: expected one of '
                             f'{MOTION_STATES}')

    @property
    def finished(self) -> bool:
        return self.state in FINISHED_STATES

    def to_msg(self) -> object:
        return messages.string(yaml.safe_dump(
            {'episode': self.episode, 'step': self.step, 'state': self.state,
             'reason': self.reason, 'message': self.message},
            default_flow_style=True, width=1000).strip())

    @classmethod
    def from_msg(cls, msg: object) -> MotionStatus:
        data = _yaml_mapping(msg.data, 'motion status', ('episode', 'step', 'state'))
        return cls(_int(data['episode'], 'motion status episode'),
                   _int(data['step'], 'motion status step'), str(data['state']),
                   str(data.get('reason', '')), str(data.get('message', '')))


def _flow(data: dict) -> object:
    return messages.string(yaml.safe_dump(data, default_flow_style=True, width=1000).strip())


@dataclass(frozen=True)
class EpisodeEvent:
    """What the episode runner did: started e, ended step k of e, ended e (with its tally)."""

    event: str                        # one of EPISODE_EVENTS
    episode: int
    step: int                         # started: 0; step_ended: k; ended: the last step
    success: bool = False             # ended: the judge said so
    reason: str = ''                  # ended: success, max_steps or new_instruction
    tally: dict | None = None         # ended: suite.episodes.EpisodeTally as a dict

    def __post_init__(self) -> None:
        if self.event not in EPISODE_EVENTS:
            raise ValueError(f'episode event={self.event!r}: expected one of {EPISODE_EVENTS}')

    def to_msg(self) -> object:
        data = {'event': self.event, 'episode': self.episode, 'step': self.step}
        if self.event == 'ended':
            data.update(success=self.success, reason=self.reason, tally=self.tally or {})
        return _flow(data)

    @classmethod
    def from_msg(cls, msg: object) -> EpisodeEvent:
        data = _yaml_mapping(msg.data, 'episode event', ('event', 'episode', 'step'))
        tally = data.get('tally')
        if tally is not None and not isinstance(tally, dict):
            raise ValueError(f'episode event tally={tally!r}: expected a mapping')
        return cls(str(data['event']), _int(data['episode'], 'episode event episode'),
                   _int(data['step'], 'episode event step'), bool(data.get('success', False)),
                   str(data.get('reason', '')), tally)


@dataclass(frozen=True)
class StepJudgement:
    """A judge's verdict after step `step` of `episode`: has the task succeeded?"""

    episode: int
    step: int
    success: bool

    def to_msg(self) -> object:
        return _flow({'episode': self.episode, 'step': self.step, 'success': self.success})

    @classmethod
    def from_msg(cls, msg: object) -> StepJudgement:
        data = _yaml_mapping(msg.data, 'step judgement', ('episode', 'step', 'success'))
        if not isinstance(data['success'], bool):
            raise ValueError(f"step judgement success={data['success']!r}: expected true/false")
        return cls(_int(data['episode'], 'step judgement episode'),
                   _int(data['step'], 'step judgement step'), data['success'])


@dataclass(frozen=True)
class KeyframeCommand:
    """One predicted keyframe in the base frame, and the step it answers."""

    episode: int
    step: int
    position: np.ndarray              # (3,) metres, base frame
    quaternion_xyzw: np.ndarray       # (4,) unit
    gripper_open: bool
    ignore_collision: bool
    source_stamp_ns: int              # stamp of the camera frame it was predicted from

    def to_msg(self) -> object:
        values = [*map(float, self.position), *map(float, self.quaternion_xyzw),
                  float(self.gripper_open), float(self.ignore_collision), float(self.episode),
                  float(self.step)]
        msg = messages.joint_state(KEYFRAME_FIELDS, np.array(values), None,
                                   self.source_stamp_ns)
        msg.header.frame_id = 'base'
        return msg

    @classmethod
    def from_msg(cls, msg: object) -> KeyframeCommand:
        """Parse and check a keyframe message (ValueError naming what is wrong)."""
        names = tuple(msg.name)
        if names != KEYFRAME_FIELDS:
            raise ValueError(f'keyframe names {list(names)}: expected {list(KEYFRAME_FIELDS)}')
        values = np.asarray(msg.position, dtype=np.float64)
        if values.shape != (len(KEYFRAME_FIELDS),):
            raise ValueError(f'keyframe has {values.size} positions: expected '
                             f'{len(KEYFRAME_FIELDS)}')
        if not np.isfinite(values).all():
            bad = [n for n, v in zip(KEYFRAME_FIELDS, values) if not math.isfinite(v)]
            raise ValueError(f'keyframe fields {bad} are NaN/inf: expected finite numbers')
        quaternion = values[3:7]
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f'keyframe quaternion {quaternion.tolist()} has norm {norm:.4f}: '
                             f'expected a unit quaternion')
        flags = values[7:11]
        if np.any(flags != np.round(flags)) or np.any(flags[:2] < 0) or np.any(flags[:2] > 1):
            raise ValueError(f'keyframe gripper_open, ignore_collision, episode, step '
                             f'{flags.tolist()}: expected 0/1, 0/1 and two integers')
        if msg.header.frame_id not in ('', 'base'):
            raise ValueError(f'keyframe frame_id {msg.header.frame_id!r}: expected "base"')
        return cls(episode=int(flags[2]), step=int(flags[3]), position=values[:3].copy(),
                   quaternion_xyzw=quaternion / norm, gripper_open=bool(flags[0]),
                   ignore_collision=bool(flags[1]), source_stamp_ns=messages.stamp_ns(msg))


def emergency_stop(active: bool) -> object:
    return messages.TYPESTORE.types['std_msgs/msg/Bool'](data=bool(active))
