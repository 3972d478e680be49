"""The simulated cell live: trajectories tracked in real time, bag-identical messages, and the
scene episode runner over a real LiveCell."""

import numpy as np
import pytest
import yaml

from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.sim.live import LiveCell, MAX_ADVANCE_S
from gnfactor_ros.sim.recorder import EPOCH_NS, EpisodeRecorder
from gnfactor_ros.sim.tasks.base import keyframe, top_down
from gnfactor_ros.suite.episodes import EpisodeSpec, SimEpisodes
from gnfactor_ros.data.protocol import EpisodeEvent, STEP_JUDGEMENT, StepJudgement
from gnfactor_ros.core.rejection import Rejected

MS = 1_000_000
TARGET = keyframe(np.array([0.35, 0.1, 0.15]), top_down(0.3), True, False)


def plan_to(cell, target):
    result = cell.planner.plan(cell.physics.q, target.position, target.quaternion_xyzw,
                               target.gripper_open)
    assert result.ok, result.message
    return result.plan


def run(live, start_ns, seconds, step_ns=10 * MS):
    out = []
    for now in range(start_ns + step_ns, start_ns + int(seconds * 1e9) + 1, step_ns):
        out += live.advance(now)
    return out


def latest(items, topic):
    return [m for t, m in items if t == topic][-1]


def test_a_planned_keyframe_is_tracked_and_the_gripper_closes(cell):
    live = LiveCell(cell, cameras=False)
    t0 = 5 * 10**18
    first = live.reset('push_button', 0, 0, 'train', t0)
    wanted = {topics.INSTRUCTION, topics.CALIBRATION, topics.JOINT_STATES, topics.TCP_POSE}
    assert {t for t, _ in first} >= wanted
    plan = plan_to(cell, TARGET)
    assert 'executing' in live.on_trajectory(tm.trajectory_msg(plan), t0)
    with pytest.raises(Rejected) as busy:
        live.on_trajectory(tm.trajectory_msg(plan), t0 + 5 * MS)
    assert busy.value.cause == 'busy'
    out = run(live, t0, plan.duration + 0.1)
    states = [m for t, m in out if t == topics.JOINT_STATES]
    assert len(states) == pytest.approx((plan.duration + 0.1) * 100, abs=1)   # 100 Hz
    assert messages.stamp_ns(states[-1]) <= t0 + int((plan.duration + 0.1) * 1e9)
    position, quaternion = messages.pose_arrays(latest(out, topics.TCP_POSE))
    assert np.linalg.norm(position - TARGET.position) < 1e-3
    assert quaternion_angular_distance(quaternion, TARGET.quaternion_xyzw) < np.radians(1)
    now = t0 + int((plan.duration + 0.1) * 1e9)
    live.on_gripper_command(tm.gripper_command_msg(0.85), now)
    out = run(live, now, 0.3)
    drive = tm.gripper_drive(latest(out, topics.GRIPPER_STATES))
    assert not topics.gripper_open(drive) and drive > 0.8           # nothing between the fingers


def test_live_messages_equal_what_the_recorder_writes(cell, tmp_path):
    # The recorder's run: SimCell's own physics.follow of the plan as it arrives from the wire
    # (time_from_start in whole nanoseconds), then two more frames at rest.
    recorder = EpisodeRecorder(cell, tmp_path / 'bag', orbit=False, segmentation=False)
    cell.listeners = [recorder]
    try:
        cell.reset('slide_block', 1, 3)
        msg = tm.trajectory_msg(plan_to(cell, TARGET))
        wire = tm.plan_from_msg(msg, topics.ARM_JOINTS, plan_to(cell, TARGET).gripper)
        cell.physics.follow(wire.arrays(), False)
        cell.physics.run_to_tick(cell.physics.camera_tick + 2)
        recorder.finish({'task': 'slide_block', 'variation': 1, 'variant': 'train', 'seed': 3,
                         'instruction': cell.instruction, 'success': False})
    finally:
        cell.listeners = []
    bag = [(m.topic, m.log_time_ns, m.msg) for m in read_messages(tmp_path / 'bag')
           if m.topic != topics.EPISODE]
    end = max(stamp for _, stamp, _ in bag)
    assert len(bag) > 700                         # 2.4 s of states at 100 Hz and frames at 10 Hz

    live = LiveCell(cell)
    out = live.reset('slide_block', 1, 3, 'train', EPOCH_NS)
    live.on_trajectory(msg, EPOCH_NS)
    out += run(live, EPOCH_NS, (end - EPOCH_NS) * 1e-9)
    ours = [(t, m) for t, m in out]
    assert [t for t, _ in ours] == [t for t, _, _ in bag]              # same topics, same order
    for (topic, msg), (_, stamp, theirs) in zip(ours, bag):
        if topic in (topics.INSTRUCTION, topics.CALIBRATION, topics.OBJECT_DESCRIPTIONS):
            assert msg.data == theirs.data
            continue
        assert messages.stamp_ns(msg) == stamp, topic
        if stamp < EPOCH_NS + wire.duration * 1e9:       # while moving: bit for bit
            assert messages.serialize(msg) == messages.serialize(theirs), (topic, stamp)
        else:   # at rest: the stand-in holds the last point, follow() its interpolation of it
            assert close(msg, theirs), (topic, stamp)


def close(ours, theirs):
    if ours.__msgtype__ == messages.JOINT_STATE:
        return (ours.name == theirs.name and np.allclose(ours.position, theirs.position,
                                                         rtol=0, atol=1e-12)
                and np.allclose(ours.velocity, theirs.velocity, rtol=0, atol=1e-12))
    if ours.__msgtype__ == messages.POSE_STAMPED:
        return all(np.allclose(a, b, rtol=0, atol=1e-12)
                   for a, b in zip(messages.pose_arrays(ours), messages.pose_arrays(theirs)))
    return messages.serialize(ours) == messages.serialize(theirs)


def test_the_emergency_stop_holds_the_arm_and_rejects_motion(cell):
    live = LiveCell(cell, cameras=False)
    t0 = 10**18
    live.reset('push_button', 0, 0, 'train', t0)
    plan = plan_to(cell, TARGET)
    live.on_trajectory(tm.trajectory_msg(plan), t0)
    run(live, t0, 0.5)
    live.on_emergency_stop(True, t0 + 500 * MS)
    held = cell.physics.q.copy()
    out = run(live, t0 + 500 * MS, 0.3)
    assert all(np.array_equal(m.position, held) for t, m in out if t == topics.JOINT_STATES)
    with pytest.raises(Rejected) as error:
        live.on_gripper_command(tm.gripper_command_msg(0.85), t0 + 900 * MS)
    assert error.value.cause == 'emergency_stop'
    live.on_emergency_stop(False, t0 + 900 * MS)
    live.on_trajectory(tm.empty_trajectory(), t0 + 900 * MS)          # stop: still holding
    assert np.array_equal(cell.physics.q, held)


def test_a_stall_is_skipped_not_replayed(cell):
    live = LiveCell(cell, cameras=False, max_lag_s=0.5)
    live.reset('push_button', 0, 0, 'train', 0)
    live.advance(100 * MS)
    out = live.advance(3_000 * MS)                                     # the process stalled
    assert out == [] and live.skipped_s == pytest.approx(2.9, abs=0.01)
    stamps = [messages.stamp_ns(m) for t, m in live.advance(3_100 * MS)
              if t == topics.JOINT_STATES]
    assert len(stamps) == 10 and stamps[-1] == 3_100 * MS              # back on the clock


def test_sim_episodes_reset_judge_and_move_on(cell):
    live = LiveCell(cell, cameras=True)
    world = SimEpisodes(live, [EpisodeSpec('push_button', 0, 1), EpisodeSpec('turn_tap', 1, 2)])
    t0 = 7 * 10**18
    out = world.start(t0)
    assert latest(out, topics.INSTRUCTION).data == cell.instruction   # starts the runner's
    assert world.on_event(EpisodeEvent('step_ended', 0, 0), t0) == []    # not bound yet
    assert world.on_event(EpisodeEvent('started', 4, 0), t0) == [] and world.bound == 4
    out = world.tick(t0 + 300 * MS)
    out += world.on_event(EpisodeEvent('step_ended', 4, 0), t0 + 300 * MS)
    verdict = StepJudgement.from_msg(latest(out, STEP_JUDGEMENT))
    assert (verdict.episode, verdict.step, verdict.success) == (4, 0, False)
    assert world.on_event(EpisodeEvent('step_ended', 3, 1), t0) == []   # another runner's
    tally = {'steps': 2, 'timeouts': 1, 'outcomes': ['done', 'timeout']}
    out = world.on_event(EpisodeEvent('ended', 4, 1, False, 'max_steps', tally),
                         t0 + 1400 * MS)
    summary = yaml.safe_load(latest(out, topics.EPISODE).data)
    assert summary['task'] == 'push_button' and summary['success'] is False
    assert (summary['steps'], summary['outcomes'], summary['end']) == \
        (2, ['done', 'timeout'], 'max_steps')
    assert latest(out, topics.INSTRUCTION).data == cell.instruction   # the next episode
    assert world.index == 1 and world.bound is None
    world.on_event(EpisodeEvent('started', 5, 0), t0 + 1500 * MS)
    out = world.on_event(EpisodeEvent('ended', 5, 0, True, 'success', {'steps': 1}),
                         t0 + 1600 * MS)
    assert world.done and yaml.safe_load(latest(out, topics.EPISODE).data)['success'] is True
    results = world.results()
    assert results['success_rate'] == {'push_button': 0.0, 'turn_tap': 1.0}
    assert [e['seed'] for e in results['episodes']] == [1, 2]


class StarvedNode:
    """xarm7_sim's timer loop around a LiveCell on a modelled clock, for a CPU-starved process.

    The node's timer calls advance() every 10 ms, at once when it is late; the messages of a
    call leave the node when the call returns. CPU costs are charged to the clock: on an idle
    core here 2 s of the cell took 0.09 s of CPU for physics and states (0.09 ms a 2 ms physics
    step) and 0.21 s for 20 frames of the 3 cameras (3.5 ms a camera); the model charges about
    7 and 14 times that, a process left a sliver of a loaded 2-core machine (`launch sim` with
    trainings beside it, where the executor made 7 stale-joint-state stops).
    """

    def __init__(self, cell, monkeypatch, start_ns, *, physics_step_ms=0.6, render_ms=50.0):
        self.clock = start_ns
        physics, render, images = cell.physics, cell.render, {}

        def step_arm(*args, **kwargs):
            self.clock += int(physics_step_ms * MS)
            return type(physics).step_arm(physics, *args, **kwargs)

        def slow_render(name, **kwargs):
            self.clock += int(render_ms * MS)
            if name not in images:                       # the test itself stays cheap
                images[name] = render(name, **kwargs)
            return images[name]
        monkeypatch.setattr(physics, 'step_arm', step_arm)
        monkeypatch.setattr(cell, 'render', slow_render)

    def run(self, live, seconds, *, stall_at_s=None, stall_s=0.0, period_ns=10 * MS):
        """(sent at, topic, msg) of every message over `seconds` from now; a stall (SIGSTOP)
        of `stall_s` at `stall_at_s`."""
        start, sent, due = self.clock, [], self.clock
        stall_at = None if stall_at_s is None else start + int(stall_at_s * 1e9)
        while self.clock < start + int(seconds * 1e9):
            self.clock = max(self.clock, due)
            if stall_at is not None and self.clock >= stall_at:
                self.clock += int(stall_s * 1e9)
                stall_at = None
            fired = self.clock
            sent += [(self.clock, topic, msg) for topic, msg in live.advance(self.clock)]
            due = fired + period_ns
        return sent


def _executor_verdict(executor, sent, start_ns, end_ns):
    """The executor on its own (idle) core: 50 Hz ticks, each state received when it was sent;
    the status that ends the step, or None."""
    index = 0
    for now in range(start_ns, end_ns, 20 * MS):
        while index < len(sent) and sent[index][0] <= now:
            at, topic, msg = sent[index]
            if topic == topics.JOINT_STATES:
                executor.on_joint_state(msg, at * 1e-9)
            elif topic == topics.GRIPPER_STATES:
                executor.on_gripper_state(msg, at * 1e-9)
            index += 1
        out = executor.tick(now * 1e-9)
        if out.status is not None:
            return out.status
    return None


def _starved_move(cell, monkeypatch, *, stall_s=0.0, **live_options):
    from gnfactor_ros.suite.executor import ExecutorConfig, MotionExecutor
    from gnfactor_ros.core.params import load_node_config
    from gnfactor_ros.data.protocol import KeyframeCommand
    t0 = 3 * 10**18
    live = LiveCell(cell, **{'max_advance_s': MAX_ADVANCE_S, **live_options})   # the node's
    first = live.reset('push_button', 0, 0, 'train', t0)
    node = StarvedNode(cell, monkeypatch, t0)
    executor = MotionExecutor(load_node_config(ExecutorConfig, 'linear_motion_executor', {}),
                              cell.planner)
    executor.on_joint_state(latest(first, topics.JOINT_STATES), t0 * 1e-9)
    executor.on_gripper_state(latest(first, topics.GRIPPER_STATES), t0 * 1e-9)
    out = executor.on_keyframe(KeyframeCommand(
        0, 0, TARGET.position, TARGET.quaternion_xyzw, True, False, t0).to_msg(), t0 * 1e-9)
    assert out.trajectory is not None, out.status
    live.on_trajectory(tm.trajectory_msg(out.trajectory, round(out.start * 1e9)), node.clock)
    start = node.clock
    sent = node.run(live, out.trajectory.duration + 1.5, stall_at_s=0.5, stall_s=stall_s)
    states = [at for at, topic, _ in sent if topic == topics.JOINT_STATES]
    gaps = np.diff([start] + states) * 1e-9
    status = _executor_verdict(executor, sent, start, node.clock)
    return live, status, float(gaps.max()), executor.config.stale_after_s


def test_a_cpu_starved_cell_keeps_its_joint_states_coming_and_drops_camera_frames(
        cell, monkeypatch):
    live, status, worst_gap, stale_after_s = _starved_move(cell, monkeypatch)
    assert worst_gap < stale_after_s, worst_gap
    assert (status.state, status.reason) == ('done', ''), status
    assert live.frames > 3 and live.frames_skipped > 0          # the cameras gave way
    assert live.take_notices() == []                              # no stall of its own


def test_before_the_fix_the_starved_cell_made_the_executor_stop_on_stale_states(
        cell, monkeypatch):
    # Cameras rendered at any lag, every tick catching up all of it: the spiral of launch sim.
    live, status, worst_gap, stale_after_s = _starved_move(
        cell, monkeypatch, max_camera_lag_s=float('inf'), max_advance_s=None)
    assert worst_gap > stale_after_s
    assert (status.state, status.reason) == ('stopped', 'joint_states_stale'), status


def test_a_real_stall_of_the_starved_cell_still_stops_the_executor(cell, monkeypatch):
    live, status, worst_gap, stale_after_s = _starved_move(cell, monkeypatch, stall_s=0.4)
    assert worst_gap > 0.4
    assert (status.state, status.reason) == ('stopped', 'joint_states_stale'), status
