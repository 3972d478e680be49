"""xarm7_sim: the simulated xArm7 (kinematic stand-in) or, with a scene, the whole simulated cell.

Thin over gnfactor_ros.sim.live (StandInArm, LiveCell) and gnfactor_ros.suite.episodes
(SimEpisodes). Subscribes the trajectory controller's topic, /xarm/gripper_command and the
emergency stop; publishes /xarm/joint_states, /xarm/gripper_states, /xarm/tcp_pose (100 Hz).
With scene 'cell' it also publishes the cameras, /instruction, /calibration,
/sim/object_descriptions and /sim/episode (msgs_doc/topics.md) and is the episodes' world and
judge: it resets the cell for each planned episode (its /instruction starts the episode runner's,
the executor's `request_steps`, the same runner a real cell uses), answers the runner's
`step_ended` events on /gnfactor/episode with the task's success check on
/gnfactor/step_judgement, records each `ended` one, writes results_path and exits 0 at the end.
The first episode starts once every topic of wait_for_subscribers has a subscriber (readiness
by signal), then start_delay_s.
Stamps are the node clock (scene: the episode's start on the node clock + sim time).
A trajectory runs from its header stamp, and one that is stale, superseded by a stop, too far
ahead, or beyond the joint limits is refused with its cause (sim/live.py, motion/standin.py).
A stop (the JTC's hold: one point with time_from_start 0; or an empty trajectory) is never
refused: it halts the arm where it is, and the log line says when its point was elsewhere.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.sim import recorder
from gnfactor_ros.sim.config import load_sim_config
from gnfactor_ros.sim.live import LiveCell, MAX_ADVANCE_S, StandInArm, XArm7SimConfig
from gnfactor_ros.suite.episodes import episode_plan, SimEpisodes
from gnfactor_ros.suite.waiting import SubscriberWait
from gnfactor_ros.data.protocol import (EPISODE, EpisodeEvent, GRIPPER_COMMAND, STEP_JUDGEMENT,
                                        TRAJECTORY)
from gnfactor_ros.core.rejection import Rejected


class XArm7SimNode(SuiteNode):
    def __init__(self) -> None:
        super().__init__('xarm7_sim', XArm7SimConfig)
        c = self.config
        try:
            motion = load_motion_config(c.motion_config)
            sim = load_sim_config()
        except ConfigError as error:
            raise StartupError(str(error)) from None
        specs = list(topics.cell_topics()[:3])
        if c.scene:
            self.runner = self._scene(motion, sim)
            self.arm = self.runner.live
            specs = recorder.topic_specs(self.arm.cell, orbit=c.orbit,
                                         segmentation=c.segmentation)
            period = 1.0 / sim.recording.joint_state_hz
        else:
            self.runner = None
            self.arm = StandInArm(motion, finger_travel_m=sim.gripper.finger_travel_m,
                                  start_ns=self.now_ns(),
                                  trajectory_stale_s=c.trajectory_stale_s,
                                  max_start_ahead_s=c.max_start_ahead_s)
            period = 1.0 / c.state_hz
        self._out = {s.name: self.raw_publisher(s.name, s.msgtype, qos.from_bag(s.qos))
                     for s in specs}
        if self.runner is not None:
            self._out[STEP_JUDGEMENT] = self.raw_publisher(STEP_JUDGEMENT, messages.STRING,
                                                           qos.STATUS)
        self.raw_subscription(TRAJECTORY, tm.JOINT_TRAJECTORY, qos.STATE, self._on_trajectory,
                              sent_ns=True)
        self.raw_subscription(GRIPPER_COMMAND, tm.FLOAT64, qos.STATE, self._on_gripper)
        # Any publisher QoS, the latched one from before start-up too (ros.qos).
        self.emergency_stop_subscription(self._on_estop)
        if self.runner is not None:
            self.raw_subscription(EPISODE, messages.STRING, qos.STATUS, self._on_episode)
        unknown = [t for t in c.wait_for_subscribers if t not in self._out]
        if unknown:
            raise StartupError(f'wait_for_subscribers {unknown}: not among the topics this '
                               f'node publishes {sorted(self._out)}')
        self._subscribers = SubscriberWait(
            c.wait_for_subscribers, lambda t: self._out[t].publisher.get_subscription_count(),
            time.monotonic(), timeout_s=c.ready_timeout_s)
        self._ready_ns: int | None = None
        self._running = False
        self._finished = False             # all episodes done: said and written once
        self.create_timer(period, lambda: self.guarded(self._tick, where='timer'))
        self.get_logger().info(
            f'scene {c.scene!r}: {len(self.runner.specs)} episodes of {list(c.tasks)}'
            if self.runner else 'kinematic stand-in at home, states at '
            f'{c.state_hz:g} Hz')

    def _scene(self, motion: object, sim: object) -> SimEpisodes:
        from gnfactor_ros.sim.cell import SimCell
        from gnfactor_ros.sim.tasks import task_class, VARIANTS
        c = self.config
        try:
            if c.variant not in VARIANTS:
                raise ValueError(f'variant={c.variant!r}: expected one of {list(VARIANTS)}')
            counts = {t: len(task_class(t).variations) for t in c.tasks}
            plan = episode_plan(c.tasks, c.variations, c.episodes_per_task, c.seed, c.variant,
                                counts)
        except ValueError as error:
            raise StartupError(str(error)) from None
        cell = SimCell(config=sim, motion_config=motion, render='none')
        live = LiveCell(cell, cameras=c.cameras, orbit=c.orbit, segmentation=c.segmentation,
                        max_lag_s=c.max_lag_s, max_camera_lag_s=c.max_camera_lag_s,
                        max_advance_s=MAX_ADVANCE_S, trajectory_stale_s=c.trajectory_stale_s,
                        max_start_ahead_s=c.max_start_ahead_s)
        return SimEpisodes(live, plan)

    def _publish(self, items: list[tuple[str, object]]) -> None:
        for topic, msg in items:
            self._out[topic](msg)

    def _tick(self) -> None:
        now = self.now_ns()
        if self.runner is None:
            self._publish(self.arm.advance(now))
            self._report()
            return
        if not self._running:
            if self._ready_ns is None:
                go, line = self._subscribers.poll(time.monotonic())
                if line:
                    self.get_logger().info(line)
                if not go:
                    return
                self._ready_ns = now
            if now - self._ready_ns < self.config.start_delay_s * 1e9:
                return
            self._running = True
            self._publish(self.runner.start(now))
            self._log_episode()
            return
        index = self.runner.index
        self._publish(self.runner.tick(now))
        self._report()
        self._after(index)

    def _report(self) -> None:
        """Log and count what the arm did on its own (a stall halted its trajectory)."""
        for notice in self.arm.take_notices():
            self.health.count('stall_halts')
            self.get_logger().warning(notice)

    def _after(self, index: int) -> None:
        if self._finished:
            return          # ticks and statuses until the exit: the last episode is told once
        if self.runner.index != index or self.runner.done:
            record = self.runner.records[-1]
            self.get_logger().info(f'episode {index} {record["task"]} v{record["variation"]} '
                                   f'seed {record["seed"]}: success {record["success"]} in '
                                   f'{record["steps"]} steps, {record["end"]} '
                                   f'({record["outcomes"]})')
            self.health.count('episodes')
            if not self.runner.done:
                self._log_episode()
        skipped = round(self.arm.skipped_s, 3)
        if skipped:
            self.health.counts['realtime_skipped_ms'] = int(skipped * 1e3)
        if self.arm.frames_skipped:
            self.health.counts['camera_frames_skipped'] = self.arm.frames_skipped
        if self.runner.done:
            self._finish()

    def _log_episode(self) -> None:
        spec = self.runner.specs[self.runner.index]
        self.get_logger().info(f'episode {self.runner.index}: {spec.task} v{spec.variation} '
                               f'seed {spec.seed}: {self.arm.cell.instruction!r}')

    def _finish(self) -> None:
        self._finished = True       # the exit comes 1.5 s later: ticks and statuses go on
        results = self.runner.results()
        if self.config.results_path:
            path = Path(self.config.results_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(yaml.safe_dump(results, sort_keys=False))
        self.get_logger().info(f'all episodes done: success rate {results["success_rate"]}'
                               + (f', results in {self.config.results_path}'
                                  if self.config.results_path else ''))
        # Linger a moment: the last /sim/episode and statuses must reach their subscribers
        # before this publisher disappears (a launch ends when this node exits).
        self.create_timer(1.5, lambda: self.request_exit(0))

    def _on_trajectory(self, msg: object, sent_ns: int) -> None:
        try:
            text = self.arm.on_trajectory(msg, self.now_ns(), sent_ns)
        except Rejected as refused:
            # Counted and logged (throttled) by guarded(); the latest reason stays on
            # /diagnostics, the stand-in's explicit status of what it would not run.
            self.health.info['last_refused_trajectory'] = f'[{refused.cause}] {refused}'
            raise
        finally:
            self._report()
        self.health.count('trajectories')
        self.get_logger().info(f'trajectory accepted: {text}')

    def _on_gripper(self, msg: object) -> None:
        try:
            drive = self.arm.on_gripper_command(msg, self.now_ns())
        finally:
            self._report()
        self.health.count('gripper_commands')
        self.get_logger().info(f'gripper to {drive:.3f} rad')

    def _on_estop(self, msg: object) -> None:
        now = self.now_ns()
        self.arm.on_emergency_stop(bool(msg.data), now)
        self._report()
        self.health.fault = 'emergency stop active' if msg.data else ''
        self.get_logger().warning(f'emergency stop {"ACTIVE: halted" if msg.data else "released"}'
                                  f' at {now} ns')

    def _on_episode(self, msg: object) -> None:
        if not self._running or self.runner.done:
            return
        index = self.runner.index
        self._publish(self.runner.on_event(EpisodeEvent.from_msg(msg), self.now_ns()))
        self._after(index)


def main(args: list[str] | None = None) -> int:
    return run_node(XArm7SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
