"""linear_motion_executor + xarm7_sim over real DDS: keyframes executed, refused, rejected,
stopped by stale joint states and by the emergency stop; and one scored episode on the live
simulated cell."""

import os
import re
import signal
import time

import numpy as np
import pytest
import yaml
from rclpy.qos import (DurabilityPolicy, qos_check_compatible, QoSCompatibility, QoSProfile,
                       ReliabilityPolicy)

from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.motion.robot import XArm7Model
from gnfactor_ros.ros import qos
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.data.protocol import (EpisodeEvent, KeyframeCommand, MotionStatus, StepJudgement,
                                        StepRequest)
from ros_probe import private_domain_id, Probe, start_node, use_domain, wait_for

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS

# Every status, also two published back to back (the latched profile keeps only the last).
STATUS_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
DOWN = XArm7Model(load_motion_config()).fk(np.array(load_motion_config().robot.home)).quaternion
STATUS = protocol.MOTION_STATUS
# What an e-stop publisher may offer: `ros2 topic pub`'s default (reliable, volatile, keep
# last 1), a best-effort relay, a latched operator panel.
ESTOP_PUBLISHERS = {
    'reliable_volatile': QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.VOLATILE),
    'best_effort': QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE),
    'latched': qos.LATCHED,
}


class Rig:
    """Both nodes and a probe that records their topics and publishes keyframes."""

    def __init__(self, probe, executor, sim):
        self.probe, self.nodes = probe, (executor, sim)
        self.sim = sim
        for topic, msgtype, profile in (
                (topics.JOINT_STATES, messages.JOINT_STATE, qos.STATE),
                (topics.TCP_POSE, messages.POSE_STAMPED, qos.STATE),
                (protocol.TRAJECTORY, tm.JOINT_TRAJECTORY, qos.STATE),
                (STATUS, messages.STRING, STATUS_QOS),
                (protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)):
            probe.subscribe(topic, msgtype, profile)
        self._keyframe = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        self.trajectory = probe.publisher(protocol.TRAJECTORY, tm.JOINT_TRAJECTORY, qos.STATE)
        self.estop = probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, qos.LATCHED)
        node = probe.node
        self.wait(lambda: node.count_subscribers(protocol.KEYFRAME) >= 1
                  and node.count_subscribers(protocol.TRAJECTORY) >= 2, 30, 'both nodes up')
        self.wait(lambda: self.diagnostics('linear_motion_executor') is not None, 20,
                  'executor diagnostics')
        self.step = 0

    def wait(self, condition, timeout, what):
        return wait_for(condition, timeout, what, self.nodes)

    def statuses(self, step):
        return [s for s in map(MotionStatus.from_msg, self.probe.messages(STATUS))
                if s.step == step]

    def finished(self, step, timeout=15):
        return self.wait(lambda: next((s for s in self.statuses(step) if s.finished), None),
                         timeout, f'step {step} to finish')

    def send(self, position, *, gripper_open=True, edit=None):
        self.step += 1
        msg = KeyframeCommand(0, self.step, np.asarray(position, dtype=float), DOWN,
                              gripper_open, False, self.probe.now_ns()).to_msg()
        if edit:
            edit(msg)
        self._keyframe(msg)
        return self.step

    def joints(self):
        return [(messages.stamp_ns(m), np.array(m.position))
                for m in self.probe.messages(topics.JOINT_STATES)]

    def still_for(self, seconds):
        """The arm's joint states stamped within the next `seconds` are all the same (and
        there are some). By stamp, not by count: a loaded machine publishes fewer than 100 a
        second, and a count-sized window then reached back to states before a stall (DDS run
        4 of 5 beside two CPU burners)."""
        time.sleep(0.05)                  # what is in flight now is not "the next seconds"
        start = self.probe.now_ns()
        time.sleep(seconds)
        window = [q for t, q in self.joints() if t >= start]
        return len(window) >= 5 and all(np.array_equal(q, window[0]) for q in window)

    def diagnostics(self, node):
        """The latest key/values `node` reported on /diagnostics, None before its first."""
        found = [diagnostic_values(m).get(f'gnfactor_ros: {node}')
                 for m in self.probe.messages(protocol.DIAGNOSTICS)]
        return next((v for v in reversed(found) if v is not None), None)

    def release(self, publish=None):
        """Release the e-stop (through `publish`, else the rig's latched publisher) and wait
        until the executor says so on /diagnostics: the stand-in and the executor get the
        release on their own subscriptions, so one node's release says nothing of the other's."""
        since = len(self.probe.messages(protocol.DIAGNOSTICS))
        (publish or self.estop)(protocol.emergency_stop(False))

        def executor_released():
            for m in self.probe.messages(protocol.DIAGNOSTICS)[since:]:
                for status in m.status:
                    if status.name == 'gnfactor_ros: linear_motion_executor' \
                            and 'emergency stop' not in status.message:
                        return True
            return False
        self.wait(executor_released, 15, 'the executor to report the e-stop released')


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp('motion_nodes')
    domain = private_domain_id()
    use_domain(domain, log_dir)
    sim = start_node('xarm7_sim', domain, log_dir)
    executor = start_node('linear_motion_executor', domain, log_dir)
    probe = Probe('motion_probe')
    try:
        yield Rig(probe, executor, sim)
    finally:
        probe.close()
        codes = executor.stop(), sim.stop()
    assert codes == (0, 0), executor.output()[-2000:] + sim.output()[-2000:]


def test_a_reachable_keyframe_ends_at_the_target(rig):
    target = np.array([0.4, 0.1, 0.25])
    # The module's first motion, right after bring-up: on a loaded machine the stand-in can
    # miss its 0.25 s joint-state deadline, and the executor then stops, as it must (the
    # full suite on 2 busy cores: 'no joint state for 0.263 s'). That stop, and only it, is
    # answered the way an operator would: the same keyframe again, at most twice more.
    for _ in range(3):
        step = rig.send(target)
        status = rig.finished(step)
        if status.reason != 'joint_states_stale':
            break
    assert status.state == 'done', status
    assert [s.state for s in rig.statuses(step)] == ['executing', 'done']
    time.sleep(0.05)
    position, quaternion = messages.pose_arrays(rig.probe.messages(topics.TCP_POSE)[-1])
    assert np.linalg.norm(position - target) < 1e-3
    assert quaternion_angular_distance(quaternion, DOWN) < np.radians(1)


def test_an_unreachable_keyframe_is_refused_and_nothing_moves(rig):
    sent = len(rig.probe.messages(protocol.TRAJECTORY))
    step = rig.send([0.70, 0.32, 0.03])           # in the workspace, 0.77 m out at table height
    status = rig.finished(step)
    assert (status.state, status.reason) == ('refused', 'unreachable') and 'IK' in status.message
    assert rig.still_for(0.3) and len(rig.probe.messages(protocol.TRAJECTORY)) == sent


def test_nan_and_outside_workspace_keyframes_are_rejected_and_counted(rig):
    sent = len(rig.probe.messages(protocol.TRAJECTORY))
    nan = rig.send([0.4, 0.0, 0.3], edit=lambda m: m.position.__setitem__(2, np.nan))
    outside = rig.send([0.4, 0.0, 0.95])
    assert (rig.finished(nan).reason, rig.finished(outside).reason) == (
        'malformed_keyframe', 'outside_workspace')
    values = rig.wait(lambda: (v := rig.diagnostics('linear_motion_executor') or {}).get(
        'rejected.outside_workspace') == '1' and v, 5, 'rejections on /diagnostics')
    assert values['rejected.malformed_keyframe'] == '1'
    assert len(rig.probe.messages(protocol.TRAJECTORY)) == sent
    assert rig.nodes[0].poll() is None


def test_a_trajectory_with_unknown_joints_is_rejected_by_the_sim(rig):
    q = rig.joints()[-1][1]
    msg = tm.empty_trajectory()
    msg.joint_names = [*msg.joint_names[:6], 'wrist_roll']
    msg.points = [messages.TYPESTORE.types['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=q + 0.1, velocities=np.zeros(7), accelerations=np.zeros(7),
        effort=np.zeros(0), time_from_start=tm._duration(1.0))]
    rig.trajectory(msg)
    rig.wait(lambda: (rig.diagnostics('xarm7_sim') or {}).get('rejected.unknown_joint_names')
             == '1', 5, 'the sim to count the rejection')
    assert rig.still_for(0.3) and np.array_equal(rig.joints()[-1][1], q)
    assert 'wrist_roll' in rig.sim.output()


def test_an_emergency_stop_halts_the_arm_within_one_control_period(rig):
    step = rig.send([0.45, -0.12, 0.22])
    rig.wait(lambda: rig.statuses(step), 5, 'executing')
    time.sleep(0.5)
    pressed = rig.probe.now_ns()
    rig.estop(protocol.emergency_stop(True))
    try:
        status = rig.finished(step, 5)
        assert (status.state, status.reason) == ('stopped', 'emergency_stop')
        time.sleep(0.3)
        states = rig.joints()
        received = int(re.findall(r'emergency stop ACTIVE: halted at (\d+) ns',
                                  rig.sim.output())[-1])
        moving = [t for (t, q), (_, p) in zip(states[1:], states) if not np.array_equal(q, p)]
        assert any(received - 50_000_000 < t < received for t in moving)   # it was moving
        # The first state after the e-stop arrived holds, and so does every later one ...
        after = [(t, q) for t, q in states if t > received]
        assert all(np.array_equal(q, after[0][1]) for _, q in after)
        # ... and it came within one control period (+ one of timer jitter) of the e-stop's
        # arrival; DDS delivered it in (received - pressed), on a loaded machine tens of ms.
        assert after[0][0] - received <= 20_000_000, (after[0][0] - received) * 1e-6
        assert 0 < received - pressed < 200_000_000
        assert rig.send([0.4, 0.1, 0.25]) and rig.finished(rig.step).reason == 'emergency_stop'
    finally:                                # never leave the shared rig halted
        rig.release()


def _estop_publisher(probe, offered, nodes, wait):
    """A publisher of QoS `offered`, once every e-stop subscription of the `nodes` (count)
    that can match it has (a volatile sample published before that is lost by design)."""
    profile = ESTOP_PUBLISHERS[offered]
    publish = probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, profile)
    per_node = sum(qos_check_compatible(profile, sub)[0] != QoSCompatibility.ERROR
                   for sub in qos.EMERGENCY_STOP_SUBSCRIPTIONS)
    assert per_node >= 1, offered
    wait(lambda: publish.publisher.get_subscription_count() >= per_node * nodes, 30,
         f'{per_node * nodes} e-stop subscriptions matched for a {offered} publisher')
    return publish


@pytest.mark.parametrize('offered', list(ESTOP_PUBLISHERS))
def test_an_emergency_stop_of_any_qos_halts_the_executor_and_the_stand_in(rig, offered):
    estop = _estop_publisher(rig.probe, offered, 2, rig.wait)
    position, _ = messages.pose_arrays(rig.probe.messages(topics.TCP_POSE)[-1])
    # A long move (a second or more), the far one of two targets from where the arm is.
    target = max(([0.55, -0.2, 0.35], [0.35, 0.2, 0.3]),
                 key=lambda t: np.linalg.norm(np.array(t) - position))
    halted = rig.sim.output().count('emergency stop ACTIVE')
    released = rig.sim.output().count('emergency stop released')
    step = rig.send(target)
    rig.wait(lambda: rig.statuses(step), 15, 'executing')
    try:
        estop(protocol.emergency_stop(True))
        status = rig.finished(step, 15)
        assert (status.state, status.reason) == ('stopped', 'emergency_stop'), status
        rig.wait(lambda: rig.sim.output().count('emergency stop ACTIVE') > halted, 15,
                 'the stand-in to get the e-stop itself')
        assert rig.still_for(0.3)
        # The stand-in refuses motion on its own (not only because the executor stopped):
        refused = int((rig.diagnostics('xarm7_sim') or {}).get('rejected.emergency_stop', 0))
        q = rig.joints()[-1][1]
        direct = tm.empty_trajectory()
        direct.points = [messages.TYPESTORE.types['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=q + 0.05, velocities=np.zeros(7), accelerations=np.zeros(7),
            effort=np.zeros(0), time_from_start=tm._duration(1.0))]
        rig.trajectory(direct)
        rig.wait(lambda: int((rig.diagnostics('xarm7_sim') or {}).get(
            'rejected.emergency_stop', 0)) > refused, 15, 'the stand-in to refuse motion')
        assert rig.still_for(0.3)
        # One sample, one halt and one stop, though it matched up to three subscriptions.
        assert rig.sim.output().count('emergency stop ACTIVE') == halted + 1
        assert [s.state for s in rig.statuses(step)] == ['executing', 'stopped']
        rig.release(estop)                             # released through the same QoS
        rig.wait(lambda: rig.sim.output().count('emergency stop released') > released, 15,
                 'the release')
        # Back where it started: the tests after this one find the arm as they would without.
        back = rig.finished(rig.send(position), 30)
        assert back.state == 'done', back
    finally:                                # never leave the shared rig halted
        rig.release()


def test_a_latched_stop_published_before_the_nodes_start_holds_them(tmp_path, dds_domain):
    domain = dds_domain
    probe = Probe('operator_panel')
    estop = probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, qos.LATCHED)
    estop(protocol.emergency_stop(True))              # pressed while nothing runs
    sim = start_node('xarm7_sim', domain, tmp_path)
    executor = start_node('linear_motion_executor', domain, tmp_path)
    nodes = (sim, executor)
    try:
        probe.subscribe(STATUS, messages.STRING, STATUS_QOS)
        probe.subscribe(topics.JOINT_STATES, messages.JOINT_STATE, qos.STATE)
        keyframes = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        wait_for(lambda: 'emergency stop ACTIVE' in sim.output(), 60, 'the stand-in halted',
                 nodes)
        wait_for(lambda: keyframes.publisher.get_subscription_count() >= 1
                 and probe.messages(topics.JOINT_STATES), 60, 'executor and arm up', nodes)
        time.sleep(0.5)                                  # the executor has joint states too
        keyframes(KeyframeCommand(0, 1, np.array([0.4, 0.1, 0.25]), DOWN, True, False,
                                  probe.now_ns()).to_msg())
        status = wait_for(lambda: next((s for s in map(MotionStatus.from_msg,
                                                       probe.messages(STATUS))
                                        if s.step == 1), None), 30, 'the answer', nodes)
        assert (status.state, status.reason) == ('rejected', 'emergency_stop'), status
    finally:
        probe.close()
        codes = executor.stop(), sim.stop()
    assert codes == (0, 0), executor.output()[-2000:] + sim.output()[-2000:]


def _is_hold(msg):
    """The executor's stop: the JTC's hold, one point at rest, time_from_start 0, stamp 0."""
    return (tm.is_stop(msg) and len(msg.points) == 1 and messages.stamp_ns(msg) == 0
            and not np.any(msg.points[0].velocities) and not np.any(msg.points[0].accelerations)
            and len(msg.points[0].positions) == 7)


def test_stale_joint_states_stop_the_motion(rig):
    target = np.array([0.55, -0.2, 0.35])           # a long move (> 2 s): paused mid-way
    sent = len(rig.probe.messages(protocol.TRAJECTORY))
    step = rig.send(target)
    rig.wait(lambda: rig.statuses(step), 5, 'executing')
    time.sleep(0.3)
    os.kill(rig.sim.pid, signal.SIGSTOP)
    try:
        status = rig.finished(step, 5)
        trajectories = rig.probe.messages(protocol.TRAJECTORY)
    finally:
        os.kill(rig.sim.pid, signal.SIGCONT)
    assert (status.state, status.reason) == ('stopped', 'joint_states_stale')
    assert 'the last was sent' in status.message, status      # the publisher paused
    assert len(trajectories) == sent + 2 and _is_hold(trajectories[-1])
    assert rig.still_for(0.3)                      # the sim got the stop once it woke up
    position, _ = messages.pose_arrays(rig.probe.messages(topics.TCP_POSE)[-1])
    assert np.linalg.norm(position - target) > 0.01


def _far_target(rig):
    """The farther of two targets from where the arm is: a move of a second or more."""
    position, _ = messages.pose_arrays(rig.probe.messages(topics.TCP_POSE)[-1])
    return np.array(max(([0.55, -0.2, 0.35], [0.35, 0.2, 0.3]),
                        key=lambda t: np.linalg.norm(np.array(t) - position)))


def test_a_stand_in_stalled_mid_motion_does_not_run_the_old_trajectory_when_it_wakes(rig):
    # The fault, shortened for CI: SIGSTOP the arm mid-motion for 2 s (8 x the
    # executor's stale_after_s and the stand-in's trajectory_stale_s, both 0.25 s), longer
    # than what is left of the move; the executor stops; SIGCONT.
    target = _far_target(rig)
    halts = int((rig.diagnostics('xarm7_sim') or {}).get('stall_halts', 0))
    holds = rig.sim.output().count('trajectory accepted: stop (hold)')
    step = rig.send(target)
    rig.wait(lambda: rig.statuses(step), 15, 'executing')
    rig.wait(lambda: np.abs(rig.joints()[-1][1] - rig.joints()[-30][1]).max() > 1e-3, 15,
             'the arm moving')
    stopped_at = rig.probe.now_ns()
    os.kill(rig.sim.pid, signal.SIGSTOP)
    try:
        status = rig.finished(step, 15)
        time.sleep(max(0.0, 2.0 - (rig.probe.now_ns() - stopped_at) * 1e-9))
        trajectories = rig.probe.messages(protocol.TRAJECTORY)
    finally:
        woken_at = rig.probe.now_ns()
        os.kill(rig.sim.pid, signal.SIGCONT)
    assert (status.state, status.reason) == ('stopped', 'joint_states_stale'), status
    assert _is_hold(trajectories[-1])       # dated by its source timestamp (stamp 0)
    rig.wait(lambda: [t for t, _ in rig.joints() if t > woken_at], 15, 'states after waking')
    assert rig.still_for(0.5)
    before = [q for t, q in rig.joints() if t < stopped_at][-1]
    after = [q for t, q in rig.joints() if t > woken_at]
    # Where the stall found it (at most one 10 ms tick of motion later), and nowhere else.
    assert np.abs(after[0] - before).max() < 0.03, np.abs(after[0] - before).max()
    assert all(np.array_equal(q, after[0]) for q in after)
    position, _ = messages.pose_arrays(rig.probe.messages(topics.TCP_POSE)[-1])
    assert np.linalg.norm(position - target) > 0.05
    rig.wait(lambda: int((rig.diagnostics('xarm7_sim') or {}).get('stall_halts', 0)) > halts,
             15, 'the stand-in to report its stall halt')
    assert 'the trajectory it was running is dropped' in rig.sim.output()
    rig.wait(lambda: rig.sim.output().count('trajectory accepted: stop (hold)') > holds, 15,
             'the stand-in to take the hold as a stop')


def test_a_trajectory_queued_while_the_stand_in_was_stalled_is_refused_stale(rig):
    q = rig.joints()[-1][1]
    refused = int((rig.diagnostics('xarm7_sim') or {}).get('rejected.stale_trajectory', 0))
    point = messages.TYPESTORE.types['trajectory_msgs/msg/JointTrajectoryPoint']
    os.kill(rig.sim.pid, signal.SIGSTOP)
    try:
        for stamp in (rig.probe.now_ns(), 0):     # stamped, and stamp 0 (judged by its send)
            msg = tm.empty_trajectory(stamp_ns=stamp)
            msg.points = [point(positions=q + 0.05, velocities=np.zeros(7),
                                accelerations=np.zeros(7), effort=np.zeros(0),
                                time_from_start=tm._duration(1.0))]
            rig.trajectory(msg)
        time.sleep(1.5)
    finally:
        os.kill(rig.sim.pid, signal.SIGCONT)
    rig.wait(lambda: int((rig.diagnostics('xarm7_sim') or {}).get(
        'rejected.stale_trajectory', 0)) >= refused + 2, 15, 'both refused as stale')
    assert rig.still_for(0.3) and np.array_equal(rig.joints()[-1][1], q)
    assert 'stale_trajectory' in rig.diagnostics('xarm7_sim')['last_refused_trajectory']


def test_a_trajectory_beyond_the_joint_limits_is_refused_and_reported(rig):
    # 1.5 rad in 20 ms (the case): the stand-in used to run it at 118 rad/s.
    q = rig.joints()[-1][1]
    refused = int((rig.diagnostics('xarm7_sim') or {}).get('rejected.velocity_limit', 0))
    point = messages.TYPESTORE.types['trajectory_msgs/msg/JointTrajectoryPoint']
    msg = tm.empty_trajectory(stamp_ns=rig.probe.now_ns())
    msg.points = [point(positions=p, velocities=np.zeros(7), accelerations=np.zeros(7),
                        effort=np.zeros(0), time_from_start=tm._duration(t))
                  for p, t in ((q, 0.0), (q + np.eye(7)[0] * 1.5, 0.02))]
    rig.trajectory(msg)
    values = rig.wait(lambda: (v := rig.diagnostics('xarm7_sim') or {}).get(
        'rejected.velocity_limit', '0') != str(refused) and v, 15, 'the refusal counted')
    assert 'velocity limit of joint1' in values['last_refused_trajectory']
    assert rig.still_for(0.3) and np.array_equal(rig.joints()[-1][1], q)
    assert 'rejected [velocity_limit]' in rig.sim.output()


def test_a_scene_episode_is_run_and_scored(tmp_path, dds_domain):
    from gnfactor_ros.sim.cell import SimCell
    task, variation, seed = 'push_button', 1, 3
    cell = SimCell(render='none')
    cell.reset(task, variation, seed)
    expert = cell.expert_keyframes()
    cell.close()
    domain = dds_domain
    results = tmp_path / 'results.yaml'
    # The sim profile's roles: the cell is the world and the judge, the executor runs the
    # episode with the runner a real cell uses, the probe is the policy. The cell starts once
    # the executor listens to its joint states; the runner asks for step 0 once it has them,
    # the instruction, and the probe subscribed to the step requests.
    sim = start_node('xarm7_sim', domain, tmp_path, scene='cell', tasks=[task],
                     variations=[variation], seed=seed, results_path=str(results),
                     wait_for_subscribers=[topics.JOINT_STATES])
    # arrival_timeout_s: the cell's arm follows its physics clock, which a CPU-starved 2-core
    # machine keeps behind the wall clock for seconds (CI once saw a step stopped as
    # goal_timeout at the real arm's 2 s); this test scores the episode, not the arm's timing.
    executor = start_node('linear_motion_executor', domain, tmp_path, request_steps=True,
                          max_steps=len(expert), step_timeout_s=20.0, judge_timeout_s=20.0,
                          arrival_timeout_s=10.0)
    probe = Probe('policy_probe')
    nodes = (sim, executor)
    try:
        probe.subscribe(protocol.STEP_REQUEST, messages.STRING, qos.LATCHED)
        probe.subscribe(protocol.EPISODE, messages.STRING, qos.STATUS)
        probe.subscribe(protocol.STEP_JUDGEMENT, messages.STRING, qos.STATUS)
        probe.subscribe(topics.EPISODE, messages.STRING, qos.LATCHED)
        probe.subscribe(topics.color_topic('front'), messages.IMAGE, qos.SENSOR)
        keyframes = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        wait_for(lambda: probe.node.count_subscribers(protocol.KEYFRAME), 30, 'executor', nodes)
        answered = set()
        deadline = time.monotonic() + 50
        while not probe.messages(topics.EPISODE) and time.monotonic() < deadline:
            for request in map(StepRequest.from_msg, probe.messages(protocol.STEP_REQUEST)):
                if (request.episode, request.step) not in answered:
                    answered.add((request.episode, request.step))
                    k = expert[request.step]
                    keyframes(KeyframeCommand(request.episode, request.step, k.position,
                                              k.quaternion_xyzw, k.gripper_open,
                                              k.ignore_collision,
                                              request.observe_after_ns + 1).to_msg())
            time.sleep(0.02)
        summary = yaml.safe_load(wait_for(lambda: probe.messages(topics.EPISODE), 1,
                                          '/sim/episode', (executor,))[-1].data)
        # Success ends the episode as soon as the task's check passes (pressed: before retreat).
        assert summary['success'] is True and 1 <= summary['steps'] <= len(expert)
        # Each step is done, or stopped by the executor's stale-state guard when this 2-core
        # machine starves the simulator for more than 0.25 s (seen once in CI); the gripper
        # and arm still reach the press, so the episode succeeds either way.
        assert len(summary['outcomes']) == summary['steps'] and 'done' in summary['outcomes']
        assert set(summary['outcomes']) <= {'done', 'stopped:joint_states_stale'}, \
            (summary, executor.output()[-3000:])
        # The runner's events and the cell's verdicts: one verdict per ended step, the last
        # one the success that ended the episode.
        events = [EpisodeEvent.from_msg(m) for m in probe.messages(protocol.EPISODE)]
        assert [e.event for e in events] == \
            ['started'] + ['step_ended'] * summary['steps'] + ['ended'], events
        assert (events[-1].success, events[-1].reason) == (True, 'success')
        verdicts = [StepJudgement.from_msg(m) for m in probe.messages(protocol.STEP_JUDGEMENT)]
        assert [v.success for v in verdicts] == [False] * (summary['steps'] - 1) + [True]
        assert summary['end'] == 'success' and summary['judge_timeouts'] == 0
        frames = probe.messages(topics.color_topic('front'))
        assert frames and abs(messages.stamp_ns(frames[-1]) - probe.now_ns()) < 1e9  # live
        assert wait_for(lambda: sim.poll() is not None, 10, 'xarm7_sim to exit') and \
            sim.poll() == 0
        written = yaml.safe_load(results.read_text())
        assert written['success_rate'] == {task: 1.0}
        assert written['episodes'][0]['seed'] == seed
    finally:
        probe.close()
        executor.stop()
        sim.stop()


def test_request_steps_runs_the_episodes_of_a_real_cell(tmp_path, dds_domain):
    domain = dds_domain
    executor = start_node('linear_motion_executor', domain, tmp_path, request_steps=True,
                          max_steps=2, step_timeout_s=1.0)
    probe = Probe('cell_probe')
    try:
        probe.subscribe(protocol.STEP_REQUEST, messages.STRING, STATUS_QOS)
        probe.subscribe(protocol.EPISODE, messages.STRING, qos.STATUS)
        joints = probe.publisher(topics.JOINT_STATES, messages.JOINT_STATE, qos.STATE)
        instruction = probe.publisher(topics.INSTRUCTION, messages.STRING, qos.LATCHED)
        wait_for(lambda: probe.node.count_subscribers(topics.INSTRUCTION), 30, 'executor',
                 (executor,))
        instruction(messages.string('push the red button'))
        time.sleep(0.5)
        assert probe.messages(protocol.STEP_REQUEST) == []        # no joint states yet
        home = np.array(load_motion_config().robot.home)
        joints(messages.joint_state(topics.ARM_JOINTS, home, np.zeros(7), probe.now_ns()))
        requests = wait_for(lambda: len(probe.messages(protocol.STEP_REQUEST)) >= 2 and
                            probe.messages(protocol.STEP_REQUEST), 5, 'two step requests',
                            (executor,))
        # Nobody answers: each step times out after 1 s; max_steps 2 ends the episode.
        assert [(r.episode, r.step) for r in map(StepRequest.from_msg, requests)] == [
            (0, 0), (0, 1)]
        ended = wait_for(lambda: [e for e in map(EpisodeEvent.from_msg,
                                                 probe.messages(protocol.EPISODE))
                                  if e.event == 'ended'], 5, 'the episode to end', (executor,))
        assert (ended[0].reason, ended[0].tally['timeouts']) == ('max_steps', 2)
        assert len(probe.messages(protocol.STEP_REQUEST)) == 2
        instruction(messages.string('push the blue button'))        # a new episode
        last = wait_for(lambda: len(probe.messages(protocol.STEP_REQUEST)) == 3 and
                        probe.messages(protocol.STEP_REQUEST)[-1], 5, 'episode 1', (executor,))
        assert (StepRequest.from_msg(last).episode, StepRequest.from_msg(last).step) == (1, 0)
    finally:
        probe.close()
        code = executor.stop()
    assert code == 0, executor.output()
