"""suite_monitor: runs replay episodes from the demo bags, and summarizes any run to a file.

Thin over gnfactor_ros.suite.monitor. In `replay` mode it is the episode runner for the bags that
bag_play plays (step requests at the demo's own step frames) and scores the policy's keyframes
against the demo's; it exits by itself `finish_grace_s` after bag_play reports done. In `sim`
and `live` mode it only listens. The summary (YAML) is rewritten every second and on exit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.core.atomic import atomic_write_text
from gnfactor_ros.data.demo_steps import demo_episode
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_check import BadBag, refuse_if_none_readable
from gnfactor_ros.model.config import load_config
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.bag_play_plan import bag_sequence, resolve_bag
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.suite.monitor import ReplayScorer, RunBook, SuiteMonitorConfig


class SuiteMonitor(SuiteNode):
    def __init__(self) -> None:
        super().__init__('suite_monitor', SuiteMonitorConfig)
        cfg = self.config
        self.book = RunBook(cfg.mode)
        self.scorer = None
        if cfg.mode == 'replay':
            try:
                demos, bad = self._demos(bag_sequence(resolve_bag(cfg.bag)))
            except (ValueError, FileNotFoundError) as error:
                raise StartupError(f'replay bags {cfg.bag!r}: {error}') from None
            scene = load_config(cfg.model_config).scene
            self.scorer = ReplayScorer(demos, ActionCoder(scene), bad=bad)
            self.get_logger().info(f'replay: {len(demos)} demo bags, '
                                   f'{sum(len(d.steps) for d in demos)} keyframe steps')
        self._request = self.raw_publisher(protocol.STEP_REQUEST, messages.STRING, qos.LATCHED)
        self._done_at: float | None = None
        self.raw_subscription(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE,
                              self._on_keyframe)
        self.raw_subscription(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE,
                              lambda m: self.book.on_diagnostics(diagnostic_values(m)))
        self.raw_subscription(protocol.MOTION_STATUS, messages.STRING, qos.STATUS,
                              self._on_motion_status)
        self.raw_subscription(topics.EPISODE, messages.STRING, qos.LATCHED,
                              lambda m: self.book.on_sim_episode(m.data))
        self.raw_subscription(protocol.BAG_PLAY_STATUS, messages.STRING, qos.LATCHED,
                              self._on_bag_status)
        self.create_timer(1.0, self._tick)

    def _demos(self, paths: list[Path]) -> tuple[list, tuple[str, ...]]:
        """The demos of the readable bags and the reasons of the bad ones (bag_play skips
        those too); BadBag when a single bag, or every bag, is bad."""
        demos, bad = [], []
        for path in paths:
            try:
                demos.append(demo_episode(path))
            except BadBag as error:
                bad.append(error)
        refuse_if_none_readable(paths, bad)
        for error in bad:
            self.get_logger().error(f'skipping {error}')
        return demos, tuple(str(e) for e in bad)

    def _on_keyframe(self, msg: object) -> None:
        keyframe = protocol.KeyframeCommand.from_msg(msg)
        self.book.on_keyframe(keyframe, self.now_ns())
        if self.scorer is not None:
            self._send(self.scorer.on_keyframe(keyframe))

    def _on_motion_status(self, msg: object) -> None:
        status = protocol.MotionStatus.from_msg(msg)
        self.book.on_motion_status(status.state, status.reason)

    def _on_bag_status(self, msg: object) -> None:
        status = yaml.safe_load(msg.data)
        if not isinstance(status, dict):
            raise ValueError(f'bag_play status {msg.data[:80]!r}: expected a YAML mapping')
        if self.scorer is not None:
            self._send(self.scorer.on_bag_status(status))
        if status.get('state') == 'done' and self._done_at is None:
            self._done_at = self.get_clock().now().nanoseconds / 1e9

    def _send(self, requests: list[protocol.StepRequest]) -> None:
        for request in requests:
            self._request(request.to_msg())

    def _tick(self) -> None:
        self.write_summary()
        if self._done_at is not None and self.config.mode == 'replay':
            if self.get_clock().now().nanoseconds / 1e9 - self._done_at >= \
                    self.config.finish_grace_s:
                self.get_logger().info(f'bag_play done: summary in {self.config.summary_path}')
                self.request_exit(0)

    def write_summary(self) -> None:
        # Atomic: the launcher reads it as the node exits and never sees half a file.
        atomic_write_text(self.config.summary_path,
                          yaml.safe_dump(self.book.summary(self.scorer), sort_keys=False))

    def destroy_node(self) -> None:
        self.write_summary()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(SuiteMonitor, args)


if __name__ == '__main__':
    sys.exit(main())
