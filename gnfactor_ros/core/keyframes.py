"""Keyframe discovery in demonstrations, PerAct's heuristic (REFERENCE section 3).

PerAct (`keypoint_discovery` with `_is_stopped`, from ARM's demo_loading_utils) walks the frames
once, keeping a counter `stopped_buffer` that starts at 0. At every frame i, i = 0 included:

    stopped(i) = stopped_buffer <= 0
                 and all |joint_velocities[i]| <= velocity_threshold   (np.allclose(v, 0, atol))
                 and i != T - 2    (PerAct's `next_is_not_final`)
                 and i < T - 2 and gripper[i+1] == gripper[i] == gripper[i-1]
                               and gripper[i-2] == gripper[i-1]
    stopped_buffer = config.stopped_buffer (4) if stopped(i) else stopped_buffer - 1
    i is a keyframe if i > 0 and (gripper[i] != gripper[i-1] or i == T - 1 or stopped(i))

and finally, if the last two keyframes are adjacent (k[-1] - 1 == k[-2]), the earlier one is
dropped. So after a stop at i, frames i+1 .. i+stopped_buffer cannot be stops: a pause of up to
stopped_buffer + 1 frames gives one keyframe, at its first frame, and a longer pause one keyframe
every stopped_buffer + 1 frames. A stop at frame 0 is not a keyframe but still starts the
buffer (a demo that begins at rest does not get a keyframe at frame 1); gripper-change keyframes
do not touch the buffer.

One deliberate difference: for i < 2, PerAct's gripper[i-1] / gripper[i-2] are Python negative
indices (they read the END of the demo). Here out-of-range neighbours are clipped into the
trajectory (index max(0, i-1), max(0, i-2)), as later PerAct-derived code does, so the start of a
demo never depends on its end.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class KeyframeConfig:
    """Thresholds of the PerAct keyframe heuristic (PerAct's values are the defaults)."""

    # A frame is at rest when every joint speed is <= this (rad/s, or the demo's unit).
    velocity_threshold: float = 0.1
    # After a detected stop, this many following frames cannot be stops.
    stopped_buffer: int = 4
    # Drop the second-to-last keyframe when it is adjacent to the last one (PerAct does).
    drop_adjacent_last: bool = True

    def __post_init__(self) -> None:
        v = self.velocity_threshold
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f'KeyframeConfig.velocity_threshold={v!r}: expected a finite '
                             'number >= 0')
        b = self.stopped_buffer
        if isinstance(b, bool) or not isinstance(b, int) or b < 0:
            raise ValueError(f'KeyframeConfig.stopped_buffer={b!r}: expected an int >= 0')
        if not isinstance(self.drop_adjacent_last, bool):
            raise ValueError(f'KeyframeConfig.drop_adjacent_last={self.drop_adjacent_last!r}: '
                             'expected a bool')


def _validate(joint_velocities: np.ndarray,
              gripper_open: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vel = np.asarray(joint_velocities)
    if vel.ndim != 2 or vel.shape[1] < 1:
        raise ValueError(f'joint_velocities shape {vel.shape}: expected (T, J) with J >= 1')
    if not np.issubdtype(vel.dtype, np.number) or np.iscomplexobj(vel):
        raise ValueError(f'joint_velocities dtype {vel.dtype}: expected real numbers')
    frames = vel.shape[0]
    if frames < 2:
        raise ValueError(f'trajectory has T={frames} frame(s): expected T >= 2')
    bad = ~np.isfinite(vel).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(f'joint_velocities has {int(bad.sum())} frame(s) with NaN/inf (first '
                         f'at frame {first}: {vel[first].tolist()}): expected finite values')
    grip = np.asarray(gripper_open)
    if grip.shape != (frames,):
        raise ValueError(f'gripper_open shape {grip.shape} does not match joint_velocities '
                         f'shape {vel.shape}: expected ({frames},)')
    if grip.dtype != np.bool_:
        if not np.issubdtype(grip.dtype, np.integer) or not np.isin(grip, (0, 1)).all():
            raise ValueError(f'gripper_open values {np.unique(grip).tolist()}: expected bools '
                             'or 0/1')
        grip = grip.astype(bool)
    return vel.astype(np.float64), grip


def discover_keyframes(joint_velocities: np.ndarray, gripper_open: np.ndarray,
                       config: KeyframeConfig | None = None) -> list[int]:
    """Keyframe frame indices (increasing) of a demo: velocities (T, J), gripper_open (T,).

    See the module docstring for the exact rule.
    """
    cfg = config if config is not None else KeyframeConfig()
    vel, grip = _validate(joint_velocities, gripper_open)
    frames = vel.shape[0]
    # Vectorized parts of the rule; only the buffer counter needs the sequential walk.
    at_rest = (np.abs(vel) <= cfg.velocity_threshold).all(axis=1)  # (T,)
    keyframes: list[int] = []
    buffer = 0
    for i in range(frames):
        prev1, prev2 = grip[max(0, i - 1)], grip[max(0, i - 2)]
        gripper_steady = (i < frames - 2 and grip[i] == grip[i + 1] and grip[i] == prev1
                          and prev2 == prev1)
        stopped = bool(buffer <= 0 and at_rest[i] and i != frames - 2 and gripper_steady)
        buffer = cfg.stopped_buffer if stopped else buffer - 1
        changed = grip[i] != grip[max(0, i - 1)]
        if i > 0 and (changed or i == frames - 1 or stopped):
            keyframes.append(i)
    if cfg.drop_adjacent_last and len(keyframes) > 1 and keyframes[-1] - 1 == keyframes[-2]:
        keyframes.pop(-2)
    return keyframes


def keyframe_targets(num_frames: int, keyframes: list[int] | np.ndarray) -> np.ndarray:
    """For every frame t, the first keyframe strictly after t, or -1 (T,) int64.

    Training pairs (observation at t, action at keyframe target[t]) come from this; frames at or
    after the last keyframe have no target.
    """
    if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) \
            or num_frames < 1:
        raise ValueError(f'num_frames={num_frames!r}: expected an int >= 1')
    keys = np.asarray(keyframes)
    if keys.ndim != 1 or (keys.size and not np.issubdtype(keys.dtype, np.integer)):
        raise ValueError(f'keyframes {keys.tolist()}: expected a 1-D list of ints')
    keys = keys.astype(np.int64)
    if keys.size and (keys.min() < 0 or keys.max() >= num_frames):
        raise ValueError(f'keyframes {keys.tolist()}: expected each in [0, {num_frames})')
    if keys.size > 1 and not (np.diff(keys) > 0).all():
        raise ValueError(f'keyframes {keys.tolist()}: expected strictly increasing')
    frames = np.arange(num_frames)
    slot = np.searchsorted(keys, frames, side='right')  # (T,) first keyframe > t
    padded = np.append(keys, -1)  # slot == len(keys) -> no later keyframe
    return padded[slot]
