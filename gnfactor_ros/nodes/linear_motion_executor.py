"""linear_motion_executor: keyframe -> straight-line JointTrajectory + gripper, monitored to done.

Thin over gnfactor_ros.suite.executor (MotionExecutor: the state machine and every check) and,
with request_steps, the episodes (suite.episodes.EpisodeRunner: the one runner of the sim and the
real profile). Subscribes /gnfactor/keyframe, /xarm/joint_states, /xarm/gripper_states, the
emergency stop (and /instruction, /gnfactor/step_judgement with request_steps). Publishes the
trajectory controller's JointTrajectory (stamped with its start, trajectory_lead_s ahead; a stop
is the JTC's hold, one point at the latest joint state, time_from_start 0, stamp 0: dated by its
DDS source timestamp), /xarm/gripper_command (Float64 drive target), the latched
/gnfactor/motion_status (and /gnfactor/step_request, /gnfactor/episode with request_steps).
Joint states, gripper states (and the instruction, a policy listening for step requests) that do
not come (no arm driver) are named in a throttled log line.
"""

from __future__ import annotations

import sys
import time

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.suite.episodes import EpisodeRunner
from gnfactor_ros.suite.executor import (ExecutorConfig, MotionExecutor, Outputs,
                                         outside_arm_workspace)
from gnfactor_ros.data.protocol import (EPISODE, EpisodeEvent, GRIPPER_COMMAND, KEYFRAME,
                                        KeyframeCommand, MOTION_STATUS, STEP_JUDGEMENT,
                                        STEP_REQUEST, StepJudgement, StepRequest, TRAJECTORY)
from gnfactor_ros.suite.waiting import Expected, InputWatch


EARLY_WAIT_S = 2.0        # how long a keyframe that came before any joint state is held


class LinearMotionExecutorNode(SuiteNode):
    def __init__(self) -> None:
        super().__init__('linear_motion_executor', ExecutorConfig)
        self._early: tuple[object, float] | None = None     # (keyframe, arrival) before states
        c = self.config
        try:
            motion = load_motion_config(c.motion_config)
            self.logic = MotionExecutor(c, LinearMotionPlanner(motion))
        except ConfigError as error:
            raise StartupError(str(error)) from None
        outside = outside_arm_workspace(self.logic, motion)
        if outside:
            self.get_logger().warning(
                f'the {c.model_config!r} policy can put keyframes outside the arm\'s workspace '
                f'({outside}): the planner will refuse those (outside_workspace)')
        self._trajectory = self.raw_publisher(TRAJECTORY, tm.JOINT_TRAJECTORY, qos.STATE)
        self._gripper = self.raw_publisher(GRIPPER_COMMAND, tm.FLOAT64, qos.STATE)
        self._status = self.raw_publisher(MOTION_STATUS, messages.STRING, qos.STATUS)
        self.raw_subscription(KEYFRAME, messages.JOINT_STATE, qos.STATE, self._on_keyframe)
        # What a cell without its arm driver (or with another topic name) waits for, said.
        expected = {'joints': Expected(f'joint states on {topics.JOINT_STATES} from the arm '
                                       'driver'),
                    'gripper': Expected(f'gripper states on {topics.GRIPPER_STATES}')}
        if c.request_steps:
            expected['instruction'] = Expected(f'an instruction on {topics.INSTRUCTION} to '
                                               'start an episode', latched=True)
            expected['policy'] = Expected(f'a policy subscribed to {STEP_REQUEST}',
                                          latched=True)
        self.waiting = InputWatch(expected, self._now())
        self.raw_subscription(topics.JOINT_STATES, messages.JOINT_STATE, qos.STATE,
                              self._on_joint_state, sent_ns=True)
        self.raw_subscription(topics.GRIPPER_STATES, messages.JOINT_STATE, qos.STATE,
                              self._on_gripper_state)
        # Any publisher QoS, the latched one from before start-up too (ros.qos).
        self.emergency_stop_subscription(self._on_estop)
        self.episodes = None
        if c.request_steps:
            self.episodes = EpisodeRunner(max_steps=c.max_steps, step_timeout_s=c.step_timeout_s,
                                          judge_timeout_s=c.judge_timeout_s)
            self._out = {STEP_REQUEST: self.raw_publisher(STEP_REQUEST, messages.STRING,
                                                          qos.LATCHED),
                         EPISODE: self.raw_publisher(EPISODE, messages.STRING, qos.STATUS)}
            self.raw_subscription(STEP_JUDGEMENT, messages.STRING, qos.STATUS,
                                  self._on_judgement)
            self.raw_subscription(topics.INSTRUCTION, messages.STRING, qos.LATCHED,
                                  self._on_instruction)
        self.create_timer(1.0 / c.monitor_hz, lambda: self.guarded(self._tick, where='monitor'))
        self.get_logger().info(f'planning with {c.motion_config}, keyframes inside '
                               f'{self.logic.box_min.tolist()}..{self.logic.box_max.tolist()} '
                               f'(model_config {c.model_config})'
                               + (', requesting steps' if c.request_steps else ''))

    def _now(self) -> float:
        return self.now_ns() * 1e-9

    def _on_keyframe(self, msg: object) -> None:
        if self.logic.q is None and self._early is None:
            # Discovery may connect the policy before the arm: hold the keyframe until the
            # first joint state (up to EARLY_WAIT_S), then judge it as usual.
            self._early = (msg, self._now())
            return
        self._early = None
        self.health.count('keyframes')
        start = time.perf_counter()
        out = self.logic.on_keyframe(msg, self._now())
        if out.status is not None and out.status.state in ('executing', 'refused'):
            self.health.latency('plan', time.perf_counter() - start)   # checks + IK + Ruckig
        if out.trajectory is not None:
            stamp = messages.stamp_ns(msg)
            if stamp > 0:
                self.health.latency('camera_to_trajectory', (self.now_ns() - stamp) * 1e-9)
            k = KeyframeCommand.from_msg(msg)
            self.get_logger().info(f'episode {k.episode} step {k.step}: {out.status.message}')
        self._apply(out)

    def _on_joint_state(self, msg: object, sent_ns: int = 0) -> None:
        now = self._now()
        self.waiting.seen('joints', now)
        self.logic.on_joint_state(msg, now, sent_ns * 1e-9 if sent_ns > 0 else None)
        if self._early is not None:
            self._on_keyframe(self._early[0])
        if self.episodes is not None and not self.episodes.ready:
            self._ask(self.episodes.on_joint_states(self.now_ns()))

    def _on_gripper_state(self, msg: object) -> None:
        self.waiting.seen('gripper', self._now())
        self.logic.on_gripper_state(msg, self._now())

    def _on_instruction(self, msg: object) -> None:
        self.waiting.seen('instruction', self._now())
        self._ask(self.episodes.on_instruction(self.now_ns()))

    def _on_estop(self, msg: object) -> None:
        self._apply(self.logic.on_emergency_stop(bool(msg.data), self._now()))

    def _tick(self) -> None:
        if self._early is not None and self._now() - self._early[1] > EARLY_WAIT_S:
            self._on_keyframe(self._early[0])          # still no joint states: rejected
        self._apply(self.logic.tick(self._now()))
        self.health.fault = self.logic.fault(self._now())
        self.say_waiting(self.waiting, self._now())
        if self.episodes is not None:
            if not self.episodes.policy_listening \
                    and self._out[STEP_REQUEST].publisher.get_subscription_count() > 0:
                self.waiting.seen('policy', self._now())
                self._ask(self.episodes.on_policy_listening(self.now_ns()))
            self._ask(self.episodes.tick(self.now_ns()))

    def _apply(self, out: Outputs) -> None:
        """Publish what the state machine decided, in order: stop, trajectory, gripper, status."""
        if out.stop:
            self._trajectory(self.logic.stop_msg())
            self.health.count('stops')
        if out.trajectory is not None:
            self._trajectory(tm.trajectory_msg(out.trajectory, round(out.start * 1e9)))
            self.health.count('trajectories')
        if out.gripper is not None:
            self._gripper(tm.gripper_command_msg(out.gripper))
        if out.status is not None:
            self._status(out.status.to_msg())
            self.health.count(f'status.{out.status.state}')
            if out.status.state in ('refused', 'stopped'):
                self.get_logger().warning(f'{out.status.state} [{out.status.reason}] episode '
                                          f'{out.status.episode} step {out.status.step}: '
                                          f'{out.status.message}')
            if self.episodes is not None:
                self._ask(self.episodes.on_status(out.status, self.now_ns()))
        if out.rejection is not None:
            self.reject(out.rejection.cause, str(out.rejection))

    def _on_judgement(self, msg: object) -> None:
        self._ask(self.episodes.on_judgement(StepJudgement.from_msg(msg), self.now_ns()))

    def _ask(self, out: list[tuple[str, object]]) -> None:
        """Publish the runner's step requests and episode events, and say them."""
        for topic, msg in out:
            self._out[topic](msg)
            if topic == STEP_REQUEST:
                request = StepRequest.from_msg(msg)
                self.get_logger().info(f'requesting episode {request.episode} step '
                                       f'{request.step}')
                continue
            event = EpisodeEvent.from_msg(msg)
            if event.event == 'ended':
                self.health.count(f'episodes.{event.reason}')
                self.get_logger().info(f'episode {event.episode} ended: {event.reason} after '
                                       f'{event.tally["steps"]} steps {event.tally["outcomes"]}')


def main(args: list[str] | None = None) -> int:
    return run_node(LinearMotionExecutorNode, args)


if __name__ == '__main__':
    sys.exit(main())
