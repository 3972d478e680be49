"""The keyframe steps of a demo bag: what the policy sees at each step and what it should do.

Step k observes the front frame after the previous keyframe (frame 0 for step 0) and predicts
keyframe k, found by PerAct's discovery on the joint velocities and gripper state
(core.keyframes). Training (dataset extraction), offline metrics and the replay monitor all
read demos through demo_episode, so they agree on every step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gnfactor_ros.core.keyframes import discover_keyframes
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import load_episode, read_messages


@dataclass(frozen=True)
class DemoStep:
    """Step k of a demo: which frame the policy sees, and the keyframe it should predict."""

    observe_after_ns: int               # bag time: the step's first frame is the next one
    position: np.ndarray                # (3,) m, TCP at the keyframe
    quaternion_xyzw: np.ndarray         # (4,)
    gripper_open: bool
    keyframe_ns: int                    # bag time of the front frame where the keyframe fires


@dataclass(frozen=True)
class DemoEpisode:
    bag: str
    task: str
    instruction: str
    steps: tuple[DemoStep, ...]


def demo_episode(path: Path) -> DemoEpisode:
    """The keyframe steps of a demo bag (front camera frames, PerAct's discovery)."""
    episode = load_episode(path)
    keys = discover_keyframes(episode.joint_velocities, episode.gripper_open)
    poses = [(messages.stamp_ns(m.msg), *messages.pose_arrays(m.msg))
             for m in read_messages(path, {topics.TCP_POSE})]
    if not poses:
        raise ValueError(f'bag {path}: no {topics.TCP_POSE} messages (needed for the targets)')
    pose_stamps = np.array([p[0] for p in poses])
    starts = [0, *keys[:-1]]
    steps = []
    for start, key in zip(starts, keys):
        stamp = int(episode.stamps_ns[key])
        at = max(0, int(np.searchsorted(pose_stamps, stamp, side='right')) - 1)
        steps.append(DemoStep(int(episode.stamps_ns[start]) - 1, poses[at][1], poses[at][2],
                              bool(episode.gripper_open[key]), stamp))
    return DemoEpisode(str(path), episode.custom.get('task', Path(path).name),
                       episode.instruction, tuple(steps))
