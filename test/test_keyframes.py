"""PerAct keyframe discovery on synthetic trajectories with known keyframes."""

import numpy as np
import pytest

from gnfactor_ros.core.keyframes import discover_keyframes, keyframe_targets, KeyframeConfig

JOINTS = 7


def _demo(frames, rest=(), speed=1.0, slow=(), slow_speed=0.0, closed=()):
    """Velocities (T, 7) moving at `speed` except `rest` frames (0) and `slow` frames."""
    vel = np.full((frames, JOINTS), speed)
    vel[list(slow)] = slow_speed
    vel[list(rest)] = 0.0
    # Mix signs so the rule must look at |v|, not v.
    vel[:, ::2] *= -1.0
    grip = np.ones(frames, dtype=bool)
    grip[list(closed)] = False
    return vel, grip


def test_move_pause_move():
    vel, grip = _demo(30, rest=range(10, 15))
    assert discover_keyframes(vel, grip) == [10, 29]


def test_all_motion_gives_only_the_last_frame():
    vel, grip = _demo(10)
    assert discover_keyframes(vel, grip) == [9]


def test_gripper_toggles_are_keyframes():
    vel, grip = _demo(25, closed=range(8, 16))
    assert discover_keyframes(vel, grip) == [8, 16, 24]


def test_stopped_buffer_limits_keyframes_in_a_long_pause():
    # 5 resting frames: one keyframe with the default buffer of 4, five without a buffer.
    vel, grip = _demo(30, rest=range(10, 15))
    assert discover_keyframes(vel, grip, KeyframeConfig(stopped_buffer=4)) == [10, 29]
    assert discover_keyframes(vel, grip, KeyframeConfig(stopped_buffer=0)) == [
        10, 11, 12, 13, 14, 29]
    # A 12-frame pause gives one keyframe per buffer + 1 = 5 frames.
    vel, grip = _demo(40, rest=range(10, 22))
    assert discover_keyframes(vel, grip) == [10, 15, 20, 39]


def test_rest_at_the_start_is_absorbed_by_the_buffer():
    # The stop at frame 0 is not a keyframe but blocks frames 1..4 from being stops.
    vel, grip = _demo(20, rest=range(0, 4))
    assert discover_keyframes(vel, grip) == [19]
    vel, grip = _demo(20, rest=range(0, 7))
    assert discover_keyframes(vel, grip) == [5, 19]


def test_second_to_last_frame_is_never_a_stop():
    vel, grip = _demo(10, rest=[8])
    assert discover_keyframes(vel, grip) == [9]
    # The same rest one frame earlier is a stop: the rule, not the rest detection, excluded 8.
    vel, grip = _demo(10, rest=[6])
    assert discover_keyframes(vel, grip) == [6, 9]


def test_adjacent_last_keyframes_drop_the_earlier():
    vel, grip = _demo(10, closed=[8, 9])
    assert discover_keyframes(vel, grip) == [9]
    assert discover_keyframes(vel, grip, KeyframeConfig(drop_adjacent_last=False)) == [8, 9]
    # Adjacent keyframes elsewhere stay.
    vel, grip = _demo(12, closed=[4])
    assert discover_keyframes(vel, grip) == [4, 5, 11]


def test_gripper_window_blocks_stops_near_a_toggle():
    # Toggle at 9; frame 10 rests but gripper[8] != gripper[9] inside its i-2..i+1 window.
    vel, grip = _demo(20, rest=[10], closed=range(9, 20))
    assert discover_keyframes(vel, grip) == [9, 19]
    # Resting at 11 too: its window 9..12 is steady, so 11 is a stop.
    vel, grip = _demo(20, rest=[10, 11], closed=range(9, 20))
    assert discover_keyframes(vel, grip) == [9, 11, 19]
    # A rest just before a toggle: the window reaches i+1, so no stop at 7, keyframe 8 only.
    vel, grip = _demo(20, rest=[7], closed=range(8, 20))
    assert discover_keyframes(vel, grip) == [8, 19]


def test_threshold_is_configurable():
    vel, grip = _demo(30, slow=range(10, 15), slow_speed=0.15)
    assert discover_keyframes(vel, grip) == [29]
    assert discover_keyframes(vel, grip, KeyframeConfig(velocity_threshold=0.2)) == [10, 29]
    # Within the threshold inclusively, as np.allclose(v, 0, atol=threshold).
    vel, grip = _demo(30, slow=range(10, 15), slow_speed=0.1)
    assert discover_keyframes(vel, grip) == [10, 29]


def test_integer_gripper_states_are_accepted():
    vel, grip = _demo(25, closed=range(8, 16))
    assert discover_keyframes(vel, grip.astype(np.int64)) == [8, 16, 24]


@pytest.mark.parametrize('vel, grip, match', [
    (np.zeros((10, 7)), np.ones(9, dtype=bool), r'gripper_open shape \(9,\)'),
    (np.zeros((1, 7)), np.ones(1, dtype=bool), 'T=1'),
    (np.zeros(10), np.ones(10, dtype=bool), r'joint_velocities shape \(10,\)'),
    (np.zeros((10, 7)), np.full(10, 2), r'gripper_open values \[2\]'),
])
def test_bad_inputs_name_the_value(vel, grip, match):
    with pytest.raises(ValueError, match=match):
        discover_keyframes(vel, grip)


def test_nan_velocities_raise_with_the_frame():
    vel, grip = _demo(10)
    vel[3, 2] = np.nan
    vel[6, 0] = np.inf
    with pytest.raises(ValueError, match='2 frame.*first at frame 3'):
        discover_keyframes(vel, grip)


@pytest.mark.parametrize('kwargs, match', [
    ({'velocity_threshold': -0.1}, 'velocity_threshold=-0.1'),
    ({'velocity_threshold': float('nan')}, 'velocity_threshold=nan'),
    ({'stopped_buffer': -1}, 'stopped_buffer=-1'),
    ({'stopped_buffer': 2.5}, 'stopped_buffer=2.5'),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        KeyframeConfig(**kwargs)


def test_keyframe_targets():
    targets = keyframe_targets(10, [3, 7, 9])
    assert targets.dtype == np.int64
    assert targets.tolist() == [3, 3, 3, 7, 7, 7, 7, 9, 9, -1]
    assert keyframe_targets(4, []).tolist() == [-1, -1, -1, -1]
    assert keyframe_targets(3, [0]).tolist() == [-1, -1, -1]


def test_keyframe_targets_from_discovery():
    vel, grip = _demo(25, closed=range(8, 16))
    targets = keyframe_targets(25, discover_keyframes(vel, grip))
    assert targets[0] == 8 and targets[7] == 8 and targets[8] == 16 and targets[23] == 24
    assert targets[24] == -1


@pytest.mark.parametrize('frames, keys, match', [
    (10, [3, 3], 'strictly increasing'),
    (10, [5, 2], 'strictly increasing'),
    (10, [10], r'in \[0, 10\)'),
    (10, [-1], r'in \[0, 10\)'),
    (0, [], 'num_frames=0'),
    (10, [[1, 2]], '1-D'),
])
def test_keyframe_targets_validation(frames, keys, match):
    with pytest.raises(ValueError, match=match):
        keyframe_targets(frames, keys)
