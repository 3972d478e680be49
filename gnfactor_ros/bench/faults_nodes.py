"""Fault cases about nodes over DDS: the executor and the stand-in, camera_ingest, a live cell.

Two rigs are shared by the cases that only need them running (started once, on first use):
the motion rig (xarm7_sim as the kinematic stand-in + linear_motion_executor) and the camera
rig (camera_ingest fed one front frame of a shipped bag, restamped now). A case that changes
what the nodes start with (a latched e-stop before they start, a scene) starts its own.
Every case leaves the motion rig released and at rest, so the next finds it as it would alone.
"""

from __future__ import annotations

import copy
import os
import signal
import time
from typing import Callable

import numpy as np
import yaml

from gnfactor_ros.bench.fault_case import fault, FaultCase, FaultEnv
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.launch.process import NodeProcess
from gnfactor_ros.ros import qos
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.data.protocol import KeyframeCommand, MotionStatus

# Every status, also two published back to back (the node's latched profile keeps 10).
STATUS_QOS = qos.from_bag(topics.LATCHED_QOS._replace(depth=50))
# What an e-stop publisher may offer, and how many of a node's three e-stop subscriptions
# (ros.qos.EMERGENCY_STOP_SUBSCRIPTIONS) it matches: a subscription matches a publisher that
# offers at least what it requests, so latched matches all three, a reliable volatile one (what
# `ros2 topic pub` offers) the two volatile ones, a best-effort relay the best-effort one.
ESTOP_PUBLISHERS = {'latched': (qos.LATCHED, 3),
                    'reliable volatile': (qos.EMERGENCY_STOP_SUBSCRIPTIONS[1], 2),
                    'best effort': (qos.EMERGENCY_STOP_SUBSCRIPTIONS[2], 1)}
CAMERA_BAG = 'push_button_v00_s0000'


def _latest_values(probe: object, node: str) -> dict[str, str] | None:
    """The key/values `node` last reported on /diagnostics, None before its first."""
    for msg in reversed(probe.messages(protocol.DIAGNOSTICS)):
        values = diagnostic_values(msg).get(f'gnfactor_ros: {node}')
        if values is not None:
            return values
    return None


def _count(probe: object, node: str, key: str) -> int:
    return int((_latest_values(probe, node) or {}).get(key, 0))


# -- the motion rig ------------------------------------------------------------------------------
class MotionRig:
    """xarm7_sim (kinematic stand-in) + linear_motion_executor + a probe on one domain."""

    def __init__(self, env: FaultEnv, *, name: str = 'motion_probe',
                 before: Callable[[object], None] | None = None) -> None:
        from gnfactor_ros.motion.config import load_motion_config
        from gnfactor_ros.motion.planner import LinearMotionPlanner
        self.env = env
        self.planner = LinearMotionPlanner(load_motion_config())
        self.home = self.planner.model.fk(self.planner.model.home)
        domain = env.domain_id()
        self.probe = env.probe(domain, name)
        if before is not None:
            before(self.probe)                   # e.g. an e-stop latched before the nodes start
        for topic, msgtype, profile in (
                (topics.JOINT_STATES, messages.JOINT_STATE, qos.STATE),
                (topics.TCP_POSE, messages.POSE_STAMPED, qos.STATE),
                (protocol.TRAJECTORY, tm.JOINT_TRAJECTORY, qos.STATE),
                (protocol.MOTION_STATUS, messages.STRING, STATUS_QOS),
                (protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)):
            self.probe.subscribe(topic, msgtype, profile)
        self._keyframe = self.probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        self.trajectory = self.probe.publisher(protocol.TRAJECTORY, tm.JOINT_TRAJECTORY,
                                               qos.STATE)
        self.estop = self.probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, qos.LATCHED)
        self.sim = env.node('xarm7_sim', domain)
        self.executor = env.node('linear_motion_executor', domain)
        self.nodes = (self.executor, self.sim)
        node = self.probe.node
        # The probe's own trajectory subscription is one of the two.
        self.wait(lambda: node.count_subscribers(protocol.KEYFRAME) >= 1
                  and node.count_subscribers(protocol.TRAJECTORY) >= 2, 60, 'both nodes up')
        self.wait(lambda: self.values('linear_motion_executor') is not None and self.joints(),
                  30, 'executor diagnostics and joint states')
        time.sleep(0.5)                         # the executor has joint states too
        self.step = 0

    def wait(self, condition: Callable[[], object], timeout_s: float, what: str) -> object:
        return self.env.wait(condition, timeout_s, what, self.nodes)

    def values(self, node: str) -> dict[str, str] | None:
        return _latest_values(self.probe, node)

    def count(self, node: str, key: str) -> int:
        return _count(self.probe, node, key)

    def statuses(self, step: int) -> list[MotionStatus]:
        return [s for s in map(MotionStatus.from_msg, self.probe.messages(protocol.MOTION_STATUS))
                if s.step == step]

    def finished(self, step: int, timeout_s: float = 20.0) -> MotionStatus:
        return self.wait(lambda: next((s for s in self.statuses(step) if s.finished), None),
                         timeout_s, f'step {step} to finish')

    def send(self, position: object, quaternion: object = None, *,
             edit: Callable[[object], None] | None = None) -> int:
        self.step += 1
        quaternion = self.home.quaternion if quaternion is None else quaternion
        msg = KeyframeCommand(0, self.step, np.asarray(position, dtype=float),
                              np.asarray(quaternion, dtype=float), True, False,
                              self.probe.now_ns()).to_msg()
        if edit is not None:
            edit(msg)
        self._keyframe(msg)
        return self.step

    def joints(self, last: int = 1) -> list[np.ndarray]:
        """The `last` joint positions received (100 Hz: only the tail is converted)."""
        return [np.array(m.position) for m in self.probe.messages(topics.JOINT_STATES)[-last:]]

    def q(self) -> np.ndarray:
        return self.joints()[-1]

    def tcp(self) -> np.ndarray:
        return messages.pose_arrays(self.probe.messages(topics.TCP_POSE)[-1])[0]

    def sent_trajectories(self) -> int:
        return len(self.probe.messages(protocol.TRAJECTORY))

    def still_for(self, seconds: float) -> bool:
        """The joint states do not change over the next `seconds`."""
        time.sleep(0.05)
        before = self.q()
        time.sleep(seconds)
        return all(np.array_equal(q, before) for q in self.joints(int(seconds * 90)))

    def far_target(self) -> np.ndarray:
        """The farther of two targets from where the arm is: a move of a second or more."""
        return np.array(max(([0.55, -0.2, 0.35], [0.35, 0.2, 0.3]),
                            key=lambda t: np.linalg.norm(np.array(t) - self.tcp())))

    def to_home_joints(self) -> bool:
        """Drive the stand-in to the home joints (a case planning from home needs them: a
        keyframe back to the home pose may end in another IK branch), as a controller client:
        one joint-space segment, slow enough for the stand-in's limits; True once there."""
        home = self.planner.model.home
        q = self.q()
        if np.abs(q - home).max() > 1e-9:
            limits = self.planner.config.limits
            jump = np.abs(home - q)
            # A rest-to-rest quintic peaks at 1.875 d / T in velocity and 5.77 d / T^2 in
            # acceleration: at half of each limit.
            seconds = max(1.0, float(np.max(3.75 * jump / np.array(limits.velocity))),
                          float(np.sqrt(np.max(11.6 * jump / np.array(limits.acceleration)))))
            self.trajectory(self.move_points((q, 0.0), (home, seconds)))
            self.wait(lambda: np.abs(self.q() - home).max() < 1e-9,
                      seconds + 10, 'the arm at the home joints')
        return self.still_for(0.2)

    def move_points(self, *points: tuple[np.ndarray, float]) -> object:
        """A trajectory message through (positions, time_from_start) points, stamped now."""
        from gnfactor_ros.motion.plan import JointTrajectoryPlan
        zero = np.zeros((len(points), 7))
        plan = JointTrajectoryPlan.from_arrays(
            self.planner.joint_names, np.array([t for _, t in points]),
            np.stack([q for q, _ in points]), zero, zero, self.planner.gripper_command(True))
        return tm.trajectory_msg(plan, self.probe.now_ns())


def motion_rig(env: FaultEnv) -> MotionRig:
    return env.rig('motion', MotionRig)


def _estop_case(offered: str) -> FaultCase:
    @fault(f'2: e-stop from a {offered} publisher, mid-motion',
           'executor: stopped [emergency_stop]; the stand-in halts by itself, once; the arm '
           'holds; released through the same QoS, the next keyframe runs', timeout_s=120)
    def check(env: FaultEnv) -> tuple[str, bool]:
        rig = motion_rig(env)
        profile, per_node = ESTOP_PUBLISHERS[offered]
        publish = rig.probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, profile)
        # A volatile sample published before the subscriptions match is lost by design.
        rig.wait(lambda: publish.publisher.get_subscription_count() >= 2 * per_node, 30,
                 f'{2 * per_node} e-stop subscriptions to match')
        position = rig.tcp()
        halts = rig.sim.output().count('emergency stop ACTIVE')
        releases = rig.sim.output().count('emergency stop released')
        q = rig.q()
        step = rig.send(rig.far_target())
        rig.wait(lambda: rig.statuses(step), 15, 'executing')
        rig.wait(lambda: np.abs(rig.q() - q).max() > 1e-3, 15, 'the arm moving')
        try:
            publish(protocol.emergency_stop(True))
            status = rig.finished(step, 15)
            rig.wait(lambda: rig.sim.output().count('emergency stop ACTIVE') > halts, 15,
                     'the stand-in to get the e-stop itself')
            holds = rig.still_for(0.3)
            once = rig.sim.output().count('emergency stop ACTIVE') == halts + 1
            publish(protocol.emergency_stop(False))
            rig.wait(lambda: rig.sim.output().count('emergency stop released') > releases, 15,
                     'the release')
            after = rig.finished(rig.send(position), 30).state     # back where it started
        finally:                                   # never leave the shared rig halted
            rig.estop(protocol.emergency_stop(False))
            time.sleep(0.2)
        stopped = (status.state, status.reason) == ('stopped', 'emergency_stop')
        return (f'executor {status.state} [{status.reason}]; stand-in halted once: {once}; '
                f'arm held: {holds}; after release: {after}',
                stopped and once and holds and after == 'done')
    return check


ESTOP_CASES = tuple(_estop_case(offered) for offered in ESTOP_PUBLISHERS)


@fault('probe: an e-stop latched before the nodes start',
       'the stand-in starts halted; a keyframe is rejected [emergency_stop]; nothing moves',
       timeout_s=120)
def latched_estop(env: FaultEnv) -> tuple[str, bool]:
    def press(probe: object) -> None:                  # pressed while nothing runs
        probe.publisher(protocol.EMERGENCY_STOP, tm.BOOL, qos.LATCHED)(
            protocol.emergency_stop(True))
    # Its own nodes (closed after the case), started after the stop was latched.
    rig = MotionRig(env, name='operator_panel', before=press)
    rig.wait(lambda: 'emergency stop ACTIVE' in rig.sim.output(), 30, 'the stand-in halted')
    status = rig.finished(rig.send([0.4, 0.1, 0.25]), 30)
    sent = rig.sent_trajectories()
    still = rig.still_for(0.3)
    return (f'stand-in halted at start; keyframe {status.state} [{status.reason}]; '
            f'trajectories sent: {sent}; arm still: {still}',
            (status.state, status.reason) == ('rejected', 'emergency_stop') and sent == 0
            and still)


@fault('3: two trajectories queued while the stand-in is SIGSTOPped 1.5 s, then SIGCONT',
       'both refused [stale_trajectory] (one stamped, one stamp 0 judged by its send time); '
       'the arm never moves')
def stale_trajectory(env: FaultEnv) -> tuple[str, bool]:
    rig = motion_rig(env)
    q = rig.q()
    refused = rig.count('xarm7_sim', 'rejected.stale_trajectory')
    os.kill(rig.sim.pid, signal.SIGSTOP)
    try:
        for stamped in (True, False):
            msg = rig.move_points((q + 0.05, 1.0))
            if not stamped:
                msg.header = messages.header(0)
            rig.trajectory(msg)
        time.sleep(1.5)
    finally:
        os.kill(rig.sim.pid, signal.SIGCONT)
    rig.wait(lambda: rig.count('xarm7_sim', 'rejected.stale_trajectory') >= refused + 2, 15,
             'both refused as stale')
    still = rig.still_for(0.3) and np.array_equal(rig.q(), q)
    last = (rig.values('xarm7_sim') or {}).get('last_refused_trajectory', '')
    count = rig.count('xarm7_sim', 'rejected.stale_trajectory') - refused
    return (f'{count} refused [stale_trajectory]: "{last.split("] ", 1)[-1][:90]}"; arm still: '
            f'{still}', count == 2 and still)


@fault('4: keyframe that would put the arm into the table (z 0.03 m, gripper up)',
       'refused [arm_collision] naming the link and the table; no trajectory sent')
def table_keyframe(env: FaultEnv) -> tuple[str, bool]:
    rig = motion_rig(env)
    home = rig.to_home_joints()              # the keyframe, planned from home
    sent = rig.sent_trajectories()
    up = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])   # (x, y, z, w): yaw 90
    status = rig.finished(rig.send([0.4, 0.0, 0.03], up))
    named = 'would come' in status.message and 'the table' in status.message
    still = rig.still_for(0.3) and rig.sent_trajectories() == sent
    return (f'from the home joints ({home}): {status.state} [{status.reason}] '
            f'"{status.message[:90]}"; nothing sent, arm still: {still}',
            (status.state, status.reason) == ('refused', 'arm_collision') and named and still)


@fault('5: trajectory over the velocity limit (joint1 1.5 rad in 20 ms) to the stand-in',
       'refused [velocity_limit] naming joint1 (reported on /diagnostics); the arm never moves')
def velocity_limit(env: FaultEnv) -> tuple[str, bool]:
    rig = motion_rig(env)
    q = rig.q()
    refused = rig.count('xarm7_sim', 'rejected.velocity_limit')
    rig.trajectory(rig.move_points((q, 0.0), (q + np.eye(7)[0] * 1.5, 0.02)))
    values = rig.wait(lambda: rig.count('xarm7_sim', 'rejected.velocity_limit') > refused
                      and rig.values('xarm7_sim'), 15, 'the refusal on /diagnostics')
    last = values.get('last_refused_trajectory', '')
    still = rig.still_for(0.3) and np.array_equal(rig.q(), q)
    return (f'refused: "{last.split("exceeds ")[-1][:60]}"; arm still: {still}',
            'velocity limit of joint1' in last and still)


@fault('probe: malformed keyframes (NaN z, quaternion of norm 2, z 0.95 m)',
       'rejected [malformed_keyframe], [malformed_keyframe], [outside_workspace] with the bad '
       'value; no trajectory sent')
def malformed_keyframes(env: FaultEnv) -> tuple[str, bool]:
    rig = motion_rig(env)
    sent = rig.sent_trajectories()
    steps = {rig.send([0.4, 0.0, 0.3], edit=lambda m: m.position.__setitem__(2, np.nan)):
             ('malformed_keyframe', 'NaN/inf'),
             rig.send([0.4, 0.0, 0.3], edit=lambda m: m.position.__setitem__(3, 2.0)):
             ('malformed_keyframe', 'norm 2.0000'),
             rig.send([0.4, 0.0, 0.95]): ('outside_workspace', '0.95')}
    seen, ok = [], True
    for step, (reason, words) in steps.items():
        status = rig.finished(step)
        seen.append(f'{status.state} [{status.reason}]')
        ok = ok and (status.state, status.reason) == ('rejected', reason) and \
            words in status.message
    nothing = rig.sent_trajectories() == sent
    return f'{", ".join(seen)}; no trajectory sent: {nothing}', ok and nothing


# -- camera_ingest -------------------------------------------------------------------------------
class CameraRig:
    """camera_ingest and a probe that publishes one front frame of a bag, restamped now."""

    def __init__(self, env: FaultEnv) -> None:
        from gnfactor_ros.data.clouds import POINT_CLOUD2
        from gnfactor_ros.paths import share_dir
        from gnfactor_ros.bench.suite_dds import load_inputs
        self.env = env
        inputs = load_inputs(share_dir('bags') / CAMERA_BAG, 1)
        self.frame = inputs.frames[0]
        domain = env.domain_id()
        self.probe = env.probe(domain, 'camera_probe')
        self.clouds = self.probe.subscribe(protocol.POINTS, POINT_CLOUD2, qos.SENSOR)
        self.probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        self._colour = self.probe.publisher(topics.color_topic('front'), messages.IMAGE,
                                            qos.SENSOR)
        self._depth = self.probe.publisher(topics.depth_topic('front'), messages.IMAGE,
                                           qos.SENSOR)
        self._info = self.probe.publisher(topics.depth_info_topic('front'),
                                          messages.CAMERA_INFO, qos.SENSOR)
        self.probe.publisher(topics.CALIBRATION, messages.STRING, qos.LATCHED)(
            inputs.calibration)
        self.ingest = env.node('camera_ingest', domain)
        self.a_cloud('a first cloud')

    def send(self, *, colour: object = None, depth: object = None,
             colour_frame: str = '', depth_frame: str = '') -> None:
        """One frame stamped now (camera_info, depth, colour), parts replaced as given."""
        stamp = self.probe.now_ns()

        def stamped(msg: object, frame_id: str) -> object:
            out = copy.deepcopy(msg)
            out.header = messages.header(stamp, frame_id or msg.header.frame_id)
            return out
        self._info(stamped(self.frame.info, ''))
        self._depth(stamped(depth or self.frame.depth, depth_frame))
        self._colour(stamped(colour or self.frame.color, colour_frame))

    def rejected(self, cause: str) -> int:
        return _count(self.probe, 'camera_ingest', f'rejected.{cause}')

    def a_cloud(self, what: str) -> int:
        """Send good frames until a new cloud arrives; the cloud count."""
        before = len(self.clouds)

        def arrived() -> int:
            if len(self.clouds) > before:
                return len(self.clouds)
            self.send()
            time.sleep(0.05)
            return 0
        return self.env.wait(arrived, 30, what, (self.ingest,))

    def until_counted(self, causes: dict[str, int], send: Callable[[], None],
                      timeout_s: float = 30.0) -> None:
        """Resend (best effort) until each cause's rejection count reached its target."""
        def counted() -> bool:
            if all(self.rejected(c) >= n for c, n in causes.items()):
                return True
            send()
            time.sleep(0.05)
            return False
        self.env.wait(counted, timeout_s, f'rejections {causes} on /diagnostics', (self.ingest,))


def camera_rig(env: FaultEnv) -> CameraRig:
    return env.rig('camera', CameraRig)


@fault("11: camera images of another frame_id (another camera's colour, unaligned depth)",
       'rejected [wrong_frame], counted and logged with both frame ids; no cloud from them; '
       'clouds again after')
def wrong_frame(env: FaultEnv) -> tuple[str, bool]:
    rig = camera_rig(env)
    before, start = len(rig.clouds), rig.rejected('wrong_frame')

    def both() -> None:
        # 50 ms apart (> the 20 ms sync tolerance): the good colour of the second frame must
        # not pair with the good depth of the first.
        rig.send(colour_frame='left_color_optical_frame')
        time.sleep(0.05)
        rig.send(depth_frame='front_depth_optical_frame')
    rig.until_counted({'wrong_frame': start + 10}, both)
    time.sleep(0.2)
    made = len(rig.clouds) - before
    rig.a_cloud('a cloud after the wrong frames')
    logged = any("rejected [wrong_frame]" in line and "frame_id 'left_color_optical_frame': "
                 "expected 'front_color_optical_frame'" in line for line in rig.ingest.lines)
    return (f'{rig.rejected("wrong_frame") - start} rejected [wrong_frame] (resent until 10 '
            f'counted); logged with both ids: {logged}; clouds from them: {made}; clouds again '
            'after: True',
            logged and made <= 2)


@fault('probe: malformed camera messages (bgra8 colour, 7 bytes short, step too small)',
       'rejected [bad_encoding], [size_mismatch] x2, counted; the node keeps making clouds')
def malformed_images(env: FaultEnv) -> tuple[str, bool]:
    rig = camera_rig(env)
    colour = rig.frame.color
    wrong = copy.deepcopy(colour)
    wrong.encoding = 'bgra8'
    short = copy.deepcopy(colour)
    short.data = short.data[:-7]
    narrow = copy.deepcopy(colour)
    narrow.step = colour.step - 3              # a row shorter than width x 3 bytes
    start = {c: rig.rejected(c) for c in ('bad_encoding', 'size_mismatch')}
    rig.until_counted({'bad_encoding': start['bad_encoding'] + 1}, lambda: rig.send(colour=wrong))
    rig.until_counted({'size_mismatch': start['size_mismatch'] + 1},
                      lambda: rig.send(colour=short))
    rig.until_counted({'size_mismatch': start['size_mismatch'] + 2},
                      lambda: rig.send(colour=narrow))
    rig.a_cloud('a cloud after the malformed images')
    return (f'{rig.rejected("bad_encoding") - start["bad_encoding"]} [bad_encoding], '
            f'{rig.rejected("size_mismatch") - start["size_mismatch"]} [size_mismatch] (each '
            'resent until counted); clouds after: yes; node alive', rig.ingest.poll() is None)


@fault('probe: a flood of 300 RGB-D frames as fast as they can be sent',
       'node alive; frames in, dropped and clouds counted on /diagnostics; a cloud after')
def frame_flood(env: FaultEnv) -> tuple[str, bool]:
    rig = camera_rig(env)
    keys = ('frames_in', 'frames_dropped', 'clouds')

    def counts() -> dict[str, int]:
        return {k: _count(rig.probe, 'camera_ingest', k) for k in keys}
    start = counts()
    for _ in range(300):                        # as a camera driver would: sensor QoS
        rig.send()
    time.sleep(2.5)                             # two diagnostics periods after the last frame
    delta = {k: v - start[k] for k, v in counts().items()}
    alive = rig.ingest.poll() is None
    rig.a_cloud('a cloud after the flood')
    return (f'alive: {alive}; of 300: {delta["frames_in"]} in, {delta["frames_dropped"]} '
            f'dropped, {delta["clouds"]} clouds (best effort, keep last 5: the rest never '
            'reached it); a cloud after: yes',
            alive and delta['frames_in'] > 0 and delta['clouds'] > 0)


# -- a live cell on this machine -----------------------------------------------------------------
@fault('12: one scene episode live on this loaded machine (cell with cameras + executor)',
       "every step done or refused, none stopped on stale joint states; 'all episodes done' "
       'said once; the stand-in exits 0', timeout_s=240)
def scene_episode(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.sim.cell import SimCell
    from gnfactor_ros.data.protocol import StepRequest
    task, variation, seed = 'push_button', 1, 3
    cell = SimCell(render='none')
    try:
        cell.reset(task, variation, seed)
        expert = cell.expert_keyframes()       # the probe answers as a perfect policy would
    finally:
        cell.close()
    domain = env.domain_id()
    sim = env.node('xarm7_sim', domain, scene='cell', tasks=[task], variations=[variation],
                   seed=seed)
    # The sim profile's runner: the executor runs the episode, the cell judges each step.
    executor = env.node('linear_motion_executor', domain, request_steps=True,
                        max_steps=len(expert), step_timeout_s=20.0, judge_timeout_s=20.0)
    probe = env.probe(domain, 'policy_probe')
    probe.subscribe(protocol.STEP_REQUEST, messages.STRING, qos.LATCHED)
    probe.subscribe(topics.EPISODE, messages.STRING, qos.LATCHED)
    keyframes = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
    nodes: tuple[NodeProcess, ...] = (sim, executor)
    env.wait(lambda: probe.node.count_subscribers(protocol.KEYFRAME), 60, 'the executor', nodes)
    answered: set[tuple[int, int]] = set()

    def episode_over() -> object:
        for request in map(StepRequest.from_msg, probe.messages(protocol.STEP_REQUEST)):
            if (request.episode, request.step) not in answered:
                answered.add((request.episode, request.step))
                k = expert[request.step]
                keyframes(KeyframeCommand(request.episode, request.step, k.position,
                                          k.quaternion_xyzw, k.gripper_open, k.ignore_collision,
                                          request.observe_after_ns + 1).to_msg())
        return probe.messages(topics.EPISODE)
    summary = yaml.safe_load(env.wait(episode_over, 150, 'the episode summary', nodes)[-1].data)
    env.wait(lambda: sim.poll() is not None, 20, 'the stand-in to exit', (executor,))
    stale = [o for o in summary['outcomes'] if 'joint_states_stale' in o]
    said = sim.output().count('all episodes done')
    load = os.getloadavg()[0]
    return (f'outcomes {summary["outcomes"]} (success {summary["success"]}); stale stops: '
            f'{len(stale)}; "all episodes done" {said}x; exit {sim.poll()}; load average '
            f'{load:.1f} on {os.cpu_count()} cores',
            not stale and said == 1 and sim.poll() == 0)


CASES = (*ESTOP_CASES, stale_trajectory, table_keyframe, velocity_limit, wrong_frame,
         scene_episode, latched_estop, malformed_keyframes, malformed_images, frame_flood)
