"""policy: voxel grid + gripper state + instruction -> the next keyframe (GNFactor).

Thin over gnfactor_ros.suite.policy_runner. Subscribes /gnfactor/voxel_grid (used only while
the voxelizer's latched /gnfactor/voxel_scene equals the checkpoint's scene),
/xarm/gripper_states, /instruction and /gnfactor/step_request (latched); publishes
/gnfactor/keyframe (the KeyframeCommand), /gnfactor/keyframe_pose and /gnfactor/qmap_markers.
A missing checkpoint, or one trained on another grid than model_config's, stops start-up with
exit code 1 and one line naming it.
"""

from __future__ import annotations

import sys

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.clouds import POINT_CLOUD2
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import run_node, StartupError, SuiteNode
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.policy_runner import PolicyConfig, PolicyRunner, PolicyStartupError
from gnfactor_ros.suite.qmap import MARKER_ARRAY


class PolicyNode(SuiteNode):
    def __init__(self) -> None:
        super().__init__('policy', PolicyConfig)
        try:
            self.runner = PolicyRunner(self.config, self.health)
        except PolicyStartupError as error:
            raise StartupError(str(error)) from None
        if self.runner.untrained:
            self.get_logger().warning(
                '*** UNTRAINED POLICY: no checkpoint given, random weights from model_config '
                f'{self.config.model_config!r}; keyframes show the pipeline, not a skill ***')
        self._keyframe = self.raw_publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        self._pose = self.raw_publisher(protocol.KEYFRAME_POSE, messages.POSE_STAMPED,
                                        qos.STATE)
        self._markers = self.raw_publisher(protocol.QMAP_MARKERS, MARKER_ARRAY, qos.STATE)
        runner = self.runner
        kick = self.process_on_input(self._process, where=protocol.VOXEL_GRID,
                                     backstop_period_s=self.config.process_period_s)

        def then_process(callback):
            def on_message(msg: object) -> None:
                callback(msg)
                kick()
            return on_message
        for topic, msgtype, profile, callback in (
                (protocol.VOXEL_SCENE, messages.STRING, qos.LATCHED, runner.on_scene),
                (protocol.VOXEL_GRID, POINT_CLOUD2, qos.SENSOR, runner.on_grid),
                (topics.GRIPPER_STATES, messages.JOINT_STATE, qos.STATE, runner.on_gripper),
                (topics.INSTRUCTION, messages.STRING, qos.LATCHED, runner.on_instruction),
                (protocol.STEP_REQUEST, messages.STRING, qos.LATCHED, runner.on_step_request)):
            self.raw_subscription(topic, msgtype, profile, then_process(callback))
        self.get_logger().info(f'policy ready: trigger {self.config.trigger}, device '
                               f'{runner.device}, language {runner.language.model_name}')

    def _process(self) -> None:
        outputs = self.runner.step(self.now_ns())
        if outputs is None:
            return
        self._keyframe(outputs.keyframe_msg)
        self._pose(outputs.pose_msg)
        self._markers(outputs.markers_msg)
        k = outputs.keyframe
        self.get_logger().info(f'keyframe episode {k.episode} step {k.step}: '
                               f'{k.position.round(3).tolist()} open={k.gripper_open}')


def main(args: list[str] | None = None) -> int:
    return run_node(PolicyNode, args)


if __name__ == '__main__':
    sys.exit(main())
