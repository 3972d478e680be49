"""The executor's state machine on an injected clock, closed over the real planner and stand-in,
and the step sequencing of the episode runners."""

import dataclasses

import numpy as np
import pytest

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.standin import XArm7StandIn
from gnfactor_ros.suite.episodes import episode_plan, EpisodeRunner, StepSequencer
from gnfactor_ros.suite.executor import ExecutorConfig, MotionExecutor
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.data.protocol import (EPISODE, EpisodeEvent, KeyframeCommand, MotionStatus,
                                        STEP_REQUEST, StepJudgement, StepRequest)

TARGET = np.array([0.4, 0.1, 0.25])
UNREACHABLE = np.array([0.70, 0.32, 0.03])     # inside both boxes, 0.77 m out at table height


def keyframe(planner, position=TARGET, *, gripper_open=True, episode=0, step=0):
    down = planner.model.fk(planner.model.home).quaternion
    return KeyframeCommand(episode, step, np.asarray(position, dtype=float), down,
                           gripper_open, False, 123).to_msg()


class Loop:
    """The executor and the stand-in on one clock: states in, commands out, 50 Hz ticks."""

    def __init__(self, planner, *, stall_drive=None, **overrides):
        config = load_node_config(ExecutorConfig, 'linear_motion_executor', overrides)
        self.executor = MotionExecutor(config, planner)
        self.arm = XArm7StandIn(planner.config, now=0.0)
        self.t = 100.0
        self.offset = self.t
        self.stall_drive = stall_drive              # the gripper stalls here (a grasped block)
        self.trajectories, self.stops, self.grippers, self.statuses = [], [], [], []
        self.follow = True
        self.feed()

    def feed(self):
        s = self.arm.state(self.t - self.offset)
        self.executor.on_joint_state(messages.joint_state(
            topics.ARM_JOINTS, np.array(s.positions), np.array(s.velocities), 0), self.t)
        drive = s.gripper_position
        if self.stall_drive is not None:
            drive = min(drive, self.stall_drive)
        self.executor.on_gripper_state(messages.joint_state(
            topics.GRIPPER_JOINTS, np.array([drive, 0.02, 0.02]), None, 0), self.t)

    def apply(self, out):
        now = self.t - self.offset
        if out.stop:
            self.stops.append(self.t)
            self.arm.halt(now, gripper=False)
        if out.trajectory is not None:
            msg = tm.trajectory_msg(out.trajectory)       # through the wire format
            plan = tm.plan_from_msg(msg, topics.ARM_JOINTS, out.trajectory.gripper)
            self.trajectories.append(plan)
            if self.follow:
                state = self.arm.state(now)
                plan = dataclasses.replace(plan, gripper=dataclasses.replace(
                    plan.gripper, position=state.gripper_position))
                assert self.arm.execute(plan, now, start=out.start - self.offset).accepted
        if out.gripper is not None:
            self.grippers.append(out.gripper)
            assert self.arm.command_gripper(out.gripper, now).accepted
        if out.status is not None:
            self.statuses.append(out.status)
        return out

    def keyframe(self, msg):
        return self.apply(self.executor.on_keyframe(msg, self.t))

    def run(self, seconds, *, feed=True, until_finished=True):
        end, before = self.t + seconds, len(self.statuses)
        while self.t < end:
            self.t += 0.02
            if feed:
                self.feed()
            self.apply(self.executor.tick(self.t))
            if until_finished and len(self.statuses) > before and self.statuses[-1].finished:
                break
        return self.statuses[-1]


def test_a_reachable_keyframe_is_executed_and_done_at_the_target(planner):
    loop = Loop(planner)
    out = loop.keyframe(keyframe(planner))
    assert out.status.state == 'executing' and len(loop.trajectories) == 1
    status = loop.run(5.0)
    assert status.state == 'done' and (status.episode, status.step) == (0, 0)
    assert loop.grippers == [] and loop.stops == []             # already open: no command
    tcp = planner.model.fk(np.array(loop.arm.state(loop.t - loop.offset).positions))
    assert np.linalg.norm(tcp.position - TARGET) < 1e-3
    assert loop.t - 100.0 >= loop.trajectories[0].duration       # not before the plan's end


def test_closing_the_gripper_waits_until_it_reads_closed_and_settles(planner):
    loop = Loop(planner)
    loop.keyframe(keyframe(planner, gripper_open=False))
    status = loop.run(6.0)
    assert status.state == 'done' and loop.grippers == [0.85]
    state = loop.arm.state(loop.t - loop.offset)
    assert state.gripper_position == pytest.approx(0.85)         # fully closed, not just 10 %


def test_a_gripper_stalled_on_an_object_counts_as_done(planner):
    loop = Loop(planner, stall_drive=0.4)                          # reads half closed = closed
    loop.keyframe(keyframe(planner, gripper_open=False))
    assert loop.run(6.0).state == 'done'
    stalled = Loop(planner, stall_drive=0.03)                      # still reads open
    stalled.keyframe(keyframe(planner, gripper_open=False))
    assert stalled.run(6.0).state == 'done'                        # moved, then still


def test_a_gripper_that_never_moves_times_out(planner):
    loop = Loop(planner, stall_drive=0.0, gripper_timeout_s=0.5)
    loop.keyframe(keyframe(planner, gripper_open=False))
    status = loop.run(6.0)
    assert (status.state, status.reason) == ('stopped', 'gripper_timeout')


def test_an_unreachable_keyframe_is_refused_with_the_planners_reason(planner):
    loop = Loop(planner)
    out = loop.keyframe(keyframe(planner, UNREACHABLE))
    assert (out.status.state, out.status.reason) == ('refused', 'unreachable')
    assert 'IK' in out.status.message and out.trajectory is None and out.rejection is None
    assert loop.executor.phase == 'idle'


@pytest.mark.parametrize('case', ['malformed', 'outside', 'no_states', 'stale', 'estop'])
def test_bad_keyframes_and_conditions_are_rejected_and_nothing_is_sent(planner, case):
    loop = Loop(planner)
    msg = keyframe(planner, episode=2, step=3)
    cause = {'malformed': 'malformed_keyframe', 'outside': 'outside_workspace',
             'no_states': 'no_joint_states', 'stale': 'joint_states_stale',
             'estop': 'emergency_stop'}[case]
    if case == 'malformed':
        msg.position[1] = np.nan
    elif case == 'outside':
        msg = keyframe(planner, [0.4, 0.0, 0.9], episode=2, step=3)
    elif case == 'no_states':
        loop.executor = MotionExecutor(loop.executor.config, planner)
    elif case == 'stale':
        loop.t += 0.3
    else:
        loop.executor.on_emergency_stop(True, loop.t)
    out = loop.keyframe(msg)
    assert (out.status.state, out.status.reason) == ('rejected', cause)
    assert (out.status.episode, out.status.step) == (2, 3)        # read even when malformed
    assert out.rejection.cause == cause and out.trajectory is None and out.gripper is None
    assert loop.executor.phase == 'idle'


def test_busy_and_duplicate_keyframes_are_rejected(planner):
    loop = Loop(planner)
    loop.keyframe(keyframe(planner))
    loop.run(0.2)
    busy = loop.keyframe(keyframe(planner, [0.45, -0.1, 0.2], step=1))
    assert (busy.status.reason, busy.status.step) == ('busy', 1) and busy.trajectory is None
    again = loop.keyframe(keyframe(planner))
    assert again.status.reason == 'duplicate_step' and again.trajectory is None
    assert loop.run(5.0).state == 'done'
    assert loop.keyframe(keyframe(planner)).status.reason == 'duplicate_step'
    assert loop.keyframe(keyframe(planner, [0.45, -0.1, 0.2], step=1)).trajectory is not None


def test_stale_joint_states_mid_motion_stop_the_arm(planner):
    loop = Loop(planner)
    loop.keyframe(keyframe(planner))
    loop.run(0.5)
    start = loop.t
    status = loop.run(1.0, feed=False)
    assert (status.state, status.reason) == ('stopped', 'joint_states_stale')
    assert len(loop.stops) == 1 and 0.25 <= loop.stops[0] - start <= 0.25 + 0.03


def test_a_stall_of_the_executor_itself_is_not_blamed_on_the_arm(planner):
    loop = Loop(planner)
    loop.keyframe(keyframe(planner))
    loop.run(0.5)
    later = loop.t + 0.6                     # the executor's process slept 0.6 s
    assert loop.executor.tick(later).stop is False          # queued states not read yet
    assert loop.executor.tick(later + 0.02).status.reason == 'joint_states_stale'


def test_the_stop_is_the_jtcs_hold_at_the_latest_joint_state(planner):
    executor = MotionExecutor(load_node_config(ExecutorConfig, 'linear_motion_executor', {}),
                              planner)
    assert executor.stop_msg().points == []          # no joint state yet: the empty stop
    for q in (planner.model.home, planner.model.home + 0.01):
        # Reordered names, velocities: the hold is at the positions, in the arm's order, at rest.
        executor.on_joint_state(messages.joint_state(
            tuple(reversed(topics.ARM_JOINTS)), q[::-1].copy(), np.ones(7), 0), 1.0)
        stop = executor.stop_msg()
        # The hold's own shape (at rest, time_from_start 0) is test_trajectory_messages'.
        assert tm.is_stop(stop) and messages.stamp_ns(stop) == 0 and len(stop.points) == 1
        assert stop.joint_names == list(topics.ARM_JOINTS)
        np.testing.assert_array_equal(tm.hold_positions(stop, topics.ARM_JOINTS), q)


def test_an_emergency_stop_mid_motion_stops_at_once(planner):
    loop = Loop(planner)
    loop.keyframe(keyframe(planner))
    loop.run(0.5)
    out = loop.apply(loop.executor.on_emergency_stop(True, loop.t))
    assert out.stop and (out.status.state, out.status.reason) == ('stopped', 'emergency_stop')
    held = loop.arm.state(loop.t - loop.offset).positions
    np.testing.assert_array_equal(loop.executor.stop_msg().points[0].positions,
                                  loop.executor.q)            # the hold: the last state read
    loop.run(1.0, until_finished=False)
    assert loop.arm.state(loop.t - loop.offset).positions == held
    loop.executor.on_emergency_stop(False, loop.t)
    assert loop.keyframe(keyframe(planner, step=1)).status.state == 'executing'


def test_an_arm_that_does_not_follow_times_out(planner):
    loop = Loop(planner, arrival_timeout_s=0.5)
    loop.follow = False
    loop.keyframe(keyframe(planner))
    status = loop.run(5.0)
    assert (status.state, status.reason) == ('stopped', 'goal_timeout') and loop.stops
    assert loop.t - 100.0 >= loop.trajectories[0].duration + 0.5


def test_the_keyframe_box_is_the_model_configs_and_a_missing_one_stops_start_up(planner):
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.motion.config import load_motion_config
    from gnfactor_ros.suite.executor import outside_arm_workspace
    scene = load_config('cpu').scene
    executor = Loop(planner).executor
    # The scene bounds cut by the keyframe box: where the cpu policy can put a keyframe.
    assert executor.box_min.tolist() == [0.15, -0.32, 0.02]
    assert executor.box_max.tolist() == [0.70, 0.32, 0.56]
    for axis in range(3):
        assert executor.box_min[axis] == max(scene.bounds_min[axis], scene.keyframe_min[axis])
        assert executor.box_max[axis] == min(scene.bounds_max[axis], scene.keyframe_max[axis])
    # ... and that lies inside the arm's own workspace (config/xarm7.yaml), so the planner's
    # box never refuses a keyframe the policy may choose; the paper config's RLBench box does not.
    assert outside_arm_workspace(executor, load_motion_config('xarm7')) == ''
    paper = MotionExecutor(load_node_config(ExecutorConfig, 'linear_motion_executor',
                                            {'model_config': 'paper'}), planner)
    assert 'z max 1.6 > 0.7' in outside_arm_workspace(paper, load_motion_config('xarm7'))
    with pytest.raises(ValueError, match="model config 'moon' not found"):
        MotionExecutor(load_node_config(ExecutorConfig, 'linear_motion_executor',
                                        {'model_config': 'moon'}), planner)


def test_a_keyframe_just_outside_the_keyframe_box_is_rejected_before_planning(planner):
    loop = Loop(planner)
    inside = keyframe(planner, [0.4, 0.0, 0.56], episode=0, step=0)
    above = keyframe(planner, [0.4, 0.0, 0.5601], episode=0, step=1)
    assert loop.keyframe(above).status.reason == 'outside_workspace'
    out = loop.keyframe(inside)
    assert out.status.reason != 'outside_workspace'


# -- episodes -------------------------------------------------------------------------------------
S = 1_000_000_000


def status(episode, step, state, reason=''):
    return MotionStatus(episode, step, state, reason)


def test_sequencer_requests_steps_until_success_or_max_steps():
    seq = StepSequencer(max_steps=3, step_timeout_s=5.0)
    first = seq.begin(0, 0, 99)
    assert (first.episode, first.step, first.observe_after_ns) == (0, 0, 99)
    assert not seq.ends_step(status(0, 0, 'executing'), 1)
    assert not seq.ends_step(status(0, 1, 'done'), 1)                 # not the outstanding step
    assert not seq.ends_step(status(0, 0, 'rejected', 'duplicate_step'), 1)
    assert seq.ends_step(status(0, 0, 'done'), 2)
    second = seq.next(False, 2, 150)
    assert (second.step, second.observe_after_ns) == (1, 150)
    assert seq.ends_step(status(0, 1, 'refused', 'unreachable'), 3)
    assert seq.next(True, 3, 160) is None                             # success ends it
    assert seq.tally.steps == 2 and seq.tally.refusals == 1
    seq.begin(1, 10, 0)
    for step in range(3):
        assert seq.ends_step(status(1, step, 'done'), 11)
        request = seq.next(False, 11, 0)
    assert request is None and seq.tally.steps == 3                   # max_steps


def test_an_unanswered_request_times_out_and_the_runner_moves_on():
    seq = StepSequencer(max_steps=5, step_timeout_s=2.0)
    seq.begin(0, 0, 0)
    assert not seq.timed_out(int(1.9 * S))
    assert seq.timed_out(2 * S) and seq.tally.timeouts == 1
    assert seq.next(False, 2 * S, 0).step == 1
    assert not seq.ends_step(status(0, 1, 'executing'), int(3.5 * S))  # restarts the timeout
    assert not seq.timed_out(int(5.0 * S)) and seq.timed_out(int(5.5 * S))


def _sent(out):
    """(topic, parsed message) of a runner's output."""
    parse = {EPISODE: EpisodeEvent.from_msg, STEP_REQUEST: StepRequest.from_msg}
    return [(topic, parse[topic](msg)) for topic, msg in out]


def test_the_runner_starts_with_an_instruction_joint_states_and_a_listening_policy():
    runner = EpisodeRunner(max_steps=2, step_timeout_s=5.0)
    assert runner.on_instruction(1) == []                             # no joint states yet
    assert runner.on_joint_states(2) == []                            # nobody asks the policy
    (_, started), (_, request) = _sent(runner.on_policy_listening(3))
    assert (started.event, started.episode) == ('started', 0)
    assert (request.episode, request.step, request.observe_after_ns) == (0, 0, 3)
    (_, ended), (_, request) = _sent(runner.on_status(status(0, 0, 'done'), 4))
    assert (ended.event, ended.step, request.step) == ('step_ended', 0, 1)
    events = [e for _, e in _sent(runner.on_status(status(0, 1, 'stopped', 'goal_timeout'), 5))]
    assert [e.event for e in events] == ['step_ended', 'ended']
    assert (events[1].success, events[1].reason, events[1].tally['stops']) == \
        (False, 'max_steps', 1)
    topics_out = [t for t, _ in runner.on_instruction(6)]
    assert topics_out == [EPISODE, STEP_REQUEST] and runner.sequencer.episode == 1


def test_a_new_instruction_ends_the_running_episode():
    runner = EpisodeRunner(max_steps=5, step_timeout_s=5.0)
    runner.on_joint_states(0), runner.on_policy_listening(0), runner.on_instruction(1)
    events = [m for t, m in _sent(runner.on_instruction(2)) if t == EPISODE]
    assert [(e.event, e.episode) for e in events] == [('ended', 0), ('started', 1)]
    assert events[0].reason == 'new_instruction'


def test_with_a_judge_the_runner_waits_and_a_success_ends_the_episode():
    runner = EpisodeRunner(max_steps=5, step_timeout_s=5.0, judge_timeout_s=2.0)
    runner.on_joint_states(0), runner.on_policy_listening(0), runner.on_instruction(0)
    (_, ended), = _sent(runner.on_status(status(0, 0, 'done'), 1 * S))   # no request yet
    assert ended.event == 'step_ended'
    assert runner.on_status(status(0, 0, 'done'), 1 * S) == []        # judged, not re-ended
    assert runner.on_judgement(StepJudgement(0, 1, True), 1 * S) == []   # not that step
    assert runner.tick(int(2.9 * S)) == []                             # still waiting
    (_, request), = _sent(runner.on_judgement(StepJudgement(0, 0, False), 2 * S))
    assert (request.step, request.observe_after_ns) == (1, 2 * S)      # observe after now
    runner.on_status(status(0, 1, 'refused', 'unreachable'), 3 * S)
    (_, end), = _sent(runner.on_judgement(StepJudgement(0, 1, True), 3 * S))
    assert (end.event, end.success, end.reason, end.step) == ('ended', True, 'success', 1)
    assert end.tally['steps'] == 2 and end.tally['refusals'] == 1


def test_a_silent_judge_counts_and_the_episode_goes_on():
    runner = EpisodeRunner(max_steps=5, step_timeout_s=5.0, judge_timeout_s=2.0)
    runner.on_joint_states(0), runner.on_policy_listening(0), runner.on_instruction(0)
    runner.tick(5 * S)                                                 # step 0 timed out
    (_, request), = _sent(runner.tick(7 * S))                          # no verdict in 2 s
    assert request.step == 1 and runner.sequencer.tally.judge_timeouts == 1
    assert runner.sequencer.tally.outcomes == ['timeout']


def test_abort_ends_the_running_episode_as_a_failure_and_nothing_after():
    runner = EpisodeRunner(max_steps=5, step_timeout_s=5.0, judge_timeout_s=2.0)
    assert runner.abort('forced_contact', 0) == []                     # none running
    runner.on_joint_states(0), runner.on_policy_listening(0), runner.on_instruction(0)
    runner.on_status(status(0, 0, 'done'), 1 * S)                      # being judged
    (_, end), = _sent(runner.abort('forced_contact', 1 * S))
    assert (end.event, end.success, end.reason, end.step) == ('ended', False, 'forced_contact', 0)
    assert end.tally['steps'] == 1 and not runner.running
    assert runner.on_judgement(StepJudgement(0, 0, True), 1 * S) == []  # too late: ignored
    assert runner.tick(9 * S) == [] and runner.abort('again', 9 * S) == []
    runner.on_instruction(10 * S)
    with pytest.raises(ValueError, match="abort reason=''"):
        runner.abort('', 10 * S)


def test_episode_plan_cycles_or_fixes_variations():
    counts = {'push_button': 4, 'open_drawer': 3}
    cycle = episode_plan(('push_button', 'open_drawer'), (), 3, 5, 'train', counts)
    assert [(e.task, e.variation, e.seed) for e in cycle] == [
        ('push_button', 1, 5), ('push_button', 2, 6), ('push_button', 3, 7),
        ('open_drawer', 2, 5), ('open_drawer', 0, 6), ('open_drawer', 1, 7)]
    assert {e.variation for e in episode_plan(('push_button',), (2,), 2, 0, 'train', counts)} \
        == {2}
    with pytest.raises(ValueError, match='variation 3 of open_drawer'):
        episode_plan(('push_button', 'open_drawer'), (0, 3), 1, 0, 'train', counts)
