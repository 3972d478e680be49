"""`gnfactor bench suite`: the node suite's latency through DDS next to the same stages called
in process, on the same frames of a shipped bag.

Through DDS, camera_ingest, voxelizer and policy (trigger every_frame) run as their own
processes on a private ROS_DOMAIN_ID; a probe publishes one front frame at a time (colour,
aligned depth, camera_info, stamped now) and waits for its keyframe, so the numbers are latency,
not queueing. Each hop is timed at the probe by the arrival of the message carrying the frame's
stamp: ingest = points - publish, voxelizer = grid - points, policy = keyframe - grid, end to end
= keyframe - publish (the probe's own subscription is one more DDS hop inside each number). The
in-process reference calls the nodes' pure stages (CameraIngest, VoxelizerStage, PolicyRunner)
on the same messages, without serialization, transport or the nodes' 10 ms processing timers.
Executor planning: a keyframe to the linear_motion_executor (with the xarm7_sim stand-in
publishing joint states) until its 'executing' status, next to LinearMotionPlanner.plan.
Idle CPU: the three perception nodes started and sent no frames, their CPU time per second,
at their defaults next to the 10 ms polling they did before they processed on input.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np

from gnfactor_ros.bench.timing import Row, timing_of
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.data.clouds import POINT_CLOUD2
from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment
from gnfactor_ros.motion import LinearMotionPlanner, load_motion_config
from gnfactor_ros.paths import share_dir
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.probe import Probe
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.camera_ingest import CameraIngest, CameraIngestConfig
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.data.demo_steps import demo_episode
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.suite.policy_runner import PolicyConfig, PolicyRunner
from gnfactor_ros.suite.voxelizer_node import VoxelizerConfig, VoxelizerStage
from gnfactor_ros.foundation.random_models import write_tiny_clip

LOG = logging.getLogger(__name__)
STAGES = ('ingest', 'voxelizer', 'policy', 'end to end')
DEFAULT_BAG = 'push_button_v00_s0000'
PAPER_CLIP_WIDTH = 512            # the paper config's lang_dim: CLIP ViT-B text tokens


@dataclass(frozen=True)
class Frame:
    """One front frame of the bag (rosbags messages), restamped before each use."""

    color: object
    depth: object
    info: object


@dataclass(frozen=True)
class BagInputs:
    frames: list[Frame]
    calibration: object
    instruction: object
    gripper: object


def load_inputs(bag: Path, count: int) -> BagInputs:
    """The first `count` front frames with their depth and camera_info, and the context."""
    wanted = {topics.color_topic('front'), topics.depth_topic('front'),
              topics.depth_info_topic('front'), topics.CALIBRATION, topics.INSTRUCTION,
              topics.GRIPPER_STATES}
    by_stamp: dict[int, dict[str, object]] = {}
    context: dict[str, object] = {}
    for item in read_messages(bag, wanted):
        if item.topic in (topics.CALIBRATION, topics.INSTRUCTION, topics.GRIPPER_STATES):
            context.setdefault(item.topic, item.msg)
        else:
            by_stamp.setdefault(messages.stamp_ns(item.msg), {})[item.topic] = item.msg
    frames = [Frame(parts[topics.color_topic('front')], parts[topics.depth_topic('front')],
                    parts[topics.depth_info_topic('front')])
              for _, parts in sorted(by_stamp.items()) if len(parts) == 3][:count]
    if len(frames) < count:
        raise ValueError(f'bag {bag}: {len(frames)} complete front frames, expected {count}')
    return BagInputs(frames, context[topics.CALIBRATION], context[topics.INSTRUCTION],
                     context[topics.GRIPPER_STATES])


def _restamp(frame: Frame, stamp_ns: int) -> Frame:
    for msg in (frame.color, frame.depth, frame.info):
        msg.header = messages.header(stamp_ns, msg.header.frame_id)
    return frame


def _policy_params(config: str, language_model: str) -> dict[str, object]:
    return {'model_config': config, 'trigger': 'every_frame', 'language_model': language_model}


def in_process(inputs: BagInputs, config: str, language_model: str) -> dict[str, list[float]]:
    """Seconds per stage of the nodes' pure stages, frame by frame."""
    ingest = CameraIngest(load_node_config(CameraIngestConfig, 'camera_ingest',
                                           {'max_age_s': 0.0}))
    voxelizer = VoxelizerStage(load_node_config(VoxelizerConfig, 'voxelizer',
                                                {'model_config': config}))
    runner = PolicyRunner(load_node_config(PolicyConfig, 'policy',
                                           _policy_params(config, language_model)))
    ingest.on_calibration(inputs.calibration)
    runner.on_scene(voxelizer.scene_msg())                  # what the voxelizer node latches
    runner.on_instruction(inputs.instruction)
    runner.on_gripper(inputs.gripper)
    times: dict[str, list[float]] = {stage: [] for stage in STAGES}
    for index, frame in enumerate(inputs.frames):
        stamp = time.time_ns()
        _restamp(frame, stamp)
        start = time.perf_counter()
        ingest.on_camera_info(frame.info)
        ingest.on_color(frame.color, stamp)
        ingest.on_depth(frame.depth, stamp)
        cloud = ingest.step()
        after_ingest = time.perf_counter()
        grid = voxelizer.voxelize(cloud)
        after_voxelizer = time.perf_counter()
        runner.on_grid(grid)
        if runner.step(time.time_ns()) is None:
            raise RuntimeError(f'in-process policy gave no keyframe for frame {index}')
        end = time.perf_counter()
        if index == 0:
            continue                      # warm-up (first forward, caches)
        for stage, seconds in zip(STAGES, (after_ingest - start, after_voxelizer - after_ingest,
                                           end - after_voxelizer, end - start)):
            times[stage].append(seconds)
    return times


def through_dds(inputs: BagInputs, config: str, language_model: str, *, domain_id: int,
                log_dir: Path, timeout_s: float) -> dict[str, list[float]]:
    """Seconds per hop through real node processes (see the module docstring)."""
    env = ros_environment(domain_id, log_dir)
    nodes = [NodeProcess('camera_ingest', node_command('camera_ingest'), env),
             NodeProcess('voxelizer', node_command('voxelizer',
                                                   params={'model_config': config}), env),
             NodeProcess('policy', node_command('policy', params=_policy_params(
                 config, language_model)), env)]
    os.environ['ROS_DOMAIN_ID'], os.environ['ROS_LOG_DIR'] = str(domain_id), str(log_dir)
    probe = Probe('suite_bench')
    try:
        arrivals = {topic: probe.subscribe(topic, msgtype, qos_profile) for topic, msgtype,
                    qos_profile in ((protocol.POINTS, POINT_CLOUD2, qos.SENSOR),
                                    (protocol.VOXEL_GRID, POINT_CLOUD2, qos.SENSOR),
                                    (protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE))}
        diagnostics = probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        publish = {name: probe.publisher(topic, messages.IMAGE if 'image' in topic
                                         else messages.CAMERA_INFO, qos.SENSOR)
                   for name, topic in (('color', topics.color_topic('front')),
                                       ('depth', topics.depth_topic('front')),
                                       ('info', topics.depth_info_topic('front')))}
        probe.publisher(topics.CALIBRATION, messages.STRING, qos.LATCHED)(inputs.calibration)
        probe.publisher(topics.INSTRUCTION, messages.STRING, qos.LATCHED)(inputs.instruction)
        gripper = probe.publisher(topics.GRIPPER_STATES, messages.JOINT_STATE, qos.STATE)
        _wait(lambda: {s.name for _, m in list(diagnostics) for s in m.status} >=
              {f'gnfactor_ros: {n.label}' for n in nodes}, 120.0, 'all nodes ready', nodes)
        time.sleep(1.0)                   # let the publishers match
        gripper(inputs.gripper)
        times: dict[str, list[float]] = {stage: [] for stage in STAGES}
        for index, frame in enumerate(inputs.frames):
            stamp = probe.now_ns()
            _restamp(frame, stamp)
            sent = time.monotonic()
            for name in ('info', 'depth', 'color'):
                publish[name](getattr(frame, name))
            hops = [_wait(lambda topic=topic: _arrival(arrivals[topic], topic, stamp),
                          timeout_s, f'{topic} of frame {index}', nodes)
                    for topic in (protocol.POINTS, protocol.VOXEL_GRID, protocol.KEYFRAME)]
            if index == 0:
                continue
            points, grid, keyframe = hops
            for stage, seconds in zip(STAGES, (points - sent, grid - points, keyframe - grid,
                                               keyframe - sent)):
                times[stage].append(seconds)
            time.sleep(0.05)
        # The policy's forward as the node itself timed it (separates compute from transport).
        time.sleep(1.5)
        policy = next(values for _, m in reversed(list(diagnostics))
                      if (values := diagnostic_values(m).get('gnfactor_ros: policy')))
        times['forward in the policy node'] = [float(policy['latency.predict.median_ms']) / 1e3]
        return times
    finally:
        probe.close()
        for node in nodes:
            node.stop()


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a running process (Linux /proc)."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rpartition(')')[2].split()     # after the command's (name)
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def idle_cpu(config: str, *, backstop_period_s: float | None, windows: int, domain_id: int,
             log_dir: Path) -> list[float]:
    """CPU seconds per wall second of camera_ingest + voxelizer + policy, started and left
    without camera frames, summed over the three, one sample per 1 s window.

    backstop_period_s: the nodes' process_period_s (None = their default); 0.01 is how often
    they polled before they processed on input (SuiteNode.process_on_input).
    """
    extra = {} if backstop_period_s is None else {'process_period_s': backstop_period_s}
    env = ros_environment(domain_id, log_dir)
    nodes = [NodeProcess('camera_ingest', node_command('camera_ingest', params=extra), env),
             NodeProcess('voxelizer', node_command('voxelizer', params={
                 'model_config': config, **extra}), env),
             NodeProcess('policy', node_command('policy', params={
                 **_policy_params(config, ''), **extra}), env)]
    os.environ['ROS_DOMAIN_ID'], os.environ['ROS_LOG_DIR'] = str(domain_id), str(log_dir)
    probe = Probe('suite_bench_idle')
    try:
        diagnostics = probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        _wait(lambda: {s.name for _, m in list(diagnostics) for s in m.status} >=
              {f'gnfactor_ros: {n.label}' for n in nodes}, 120.0, 'all nodes ready', nodes)
        probe.close()                     # the probe's own executor out of the measurement
        time.sleep(2.0)                   # start-up work (model warm-up, discovery) settles
        samples = []
        before = sum(_cpu_seconds(n.process.pid) for n in nodes)
        for _ in range(windows):
            start = time.monotonic()
            time.sleep(1.0)
            after = sum(_cpu_seconds(n.process.pid) for n in nodes)
            samples.append((after - before) / (time.monotonic() - start))
            before = after
        return samples
    finally:
        probe.close()
        for node in nodes:
            node.stop()


def _arrival(store: list, topic: str, stamp: int) -> float | None:
    for received, msg in list(store):
        got = (protocol.KeyframeCommand.from_msg(msg).source_stamp_ns
               if topic == protocol.KEYFRAME else messages.stamp_ns(msg))
        if got == stamp:
            return received
    return None


def _wait(condition, timeout_s: float, what: str, nodes: list[NodeProcess]) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        dead = [n for n in nodes if n.poll() is not None]
        if dead:
            raise RuntimeError(f'{dead[0].label} exited while waiting for {what}:\n'
                               f'{dead[0].output()[-2000:]}')
        time.sleep(0.02)           # arrival times come from the callbacks, not from here
    raise RuntimeError(f'timed out after {timeout_s} s waiting for {what}')


def _poses() -> list[tuple[np.ndarray, np.ndarray]]:
    """Two reachable TCP poses (the first demo keyframes of the shipped push_button bag)."""
    demo = demo_episode(share_dir('bags') / DEFAULT_BAG)
    return [(s.position, s.quaternion_xyzw) for s in (demo.steps[0], demo.steps[2])]


def executor_in_process(moves: int) -> list[float]:
    """Seconds of LinearMotionPlanner.plan between the two poses, from the arm at each."""
    planner = LinearMotionPlanner(load_motion_config())
    q = np.array(load_motion_config().robot.home)
    times = []
    for index in range(moves + 1):
        position, quaternion = _poses()[index % 2]
        start = time.perf_counter()
        result = planner.plan(q, position, quaternion, True)
        if index:
            times.append(time.perf_counter() - start)
        if not result.ok:
            raise RuntimeError(f'benchmark pose {index % 2} refused: {result.message}')
        q = np.array(result.plan.points[-1].positions)
    return times


def executor_through_dds(moves: int, *, domain_id: int, log_dir: Path,
                         while_executing: Callable[[int, dict[str, NodeProcess]], None]
                         | None = None) -> tuple[list[float], list[str]]:
    """Seconds from a keyframe's publication to the executor's 'executing' status, and how
    each move ended ('done', or 'stopped:<reason>' when a loaded machine starved the arm: the
    next move then plans from where it halted, so the timing stays what it measures).

    A benchmark move that is refused or rejected is an error (both poses are reachable).
    while_executing(move, nodes by label), when given, runs once each move is executing (a test
    stalls the arm there)."""
    env = ros_environment(domain_id, log_dir)
    nodes = [NodeProcess('xarm7_sim', node_command('xarm7_sim'), env),
             NodeProcess('linear_motion_executor', node_command('linear_motion_executor'),
                         env)]
    os.environ['ROS_DOMAIN_ID'], os.environ['ROS_LOG_DIR'] = str(domain_id), str(log_dir)
    probe = Probe('suite_bench_executor')
    try:
        statuses = probe.subscribe(protocol.MOTION_STATUS, messages.STRING, qos.STATUS)
        diagnostics = probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        keyframe = probe.publisher(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        _wait(lambda: {s.name for _, m in list(diagnostics) for s in m.status} >=
              {f'gnfactor_ros: {n.label}' for n in nodes}, 60.0, 'the arm and executor', nodes)
        time.sleep(1.0)
        times, endings = [], []
        for index in range(moves + 1):
            position, quaternion = _poses()[index % 2]
            sent = time.monotonic()
            keyframe(protocol.KeyframeCommand(0, index, position, quaternion, True, False,
                                              probe.now_ns()).to_msg())

            def status(states: tuple[str, ...], index: int = index):
                return next(((t, s) for t, m in list(statuses)
                             if (s := protocol.MotionStatus.from_msg(m)).step == index
                             and s.state in states), None)
            executing, answer = _wait(lambda: status(('executing', 'refused', 'rejected')),
                                      30.0, f'the status of move {index}', nodes)
            if answer.state != 'executing':
                raise RuntimeError(f'benchmark move {index} {answer.state} ({answer.reason}): '
                                   f'{answer.message}')
            if while_executing is not None:
                while_executing(index, {n.label: n for n in nodes})
            _, end = _wait(lambda: status(('done', 'stopped')), 30.0, f'move {index} ended',
                           nodes)
            endings.append('done' if end.state == 'done' else f'stopped:{end.reason}')
            if index:
                times.append(executing - sent)
        return times, endings
    finally:
        probe.close()
        for node in nodes:
            node.stop()


def bench_node_suite(configs: tuple[str, ...], *, frames: int, quick: bool,
                     domain_id: int = 211, include_executor: bool = True) -> list[Row]:
    """Rows per config and stage: through DDS (value) vs in process (reference)."""
    inputs = load_inputs(share_dir('bags') / DEFAULT_BAG, 2 if quick else frames + 1)
    rows = []
    with tempfile.TemporaryDirectory(prefix='gnfactor_suite_bench_') as scratch:
        clip = write_tiny_clip(Path(scratch) / 'clip', hidden=PAPER_CLIP_WIDTH)
        for offset, config in enumerate(configs):
            language = clip if config == 'paper' else ''
            reference = in_process(inputs, config, language)
            measured = through_dds(inputs, config, language, domain_id=domain_id + offset,
                                   log_dir=Path(scratch) / 'ros',
                                   timeout_s=120.0 if config == 'paper' else 30.0)
            inside = measured['forward in the policy node'][0]
            rows.append(Row('suite', f'{config} policy forward inside the node', timing_of(
                [inside]), 'in-process policy stage', timing_of(reference['policy']),
                note='median from the node\'s /diagnostics (latency.predict)',
                ratio_override=inside / timing_of(reference['policy']).median_s))
            for stage in STAGES:
                dds, ref = timing_of(measured[stage]), timing_of(reference[stage])
                rows.append(Row('suite', f'{config} {stage}, DDS', dds, 'in-process call', ref,
                                note=f'p95 {dds.p95_s * 1e3:.1f} ms vs {ref.p95_s * 1e3:.1f} '
                                     f'ms; ratio = overhead of the node hop',
                                ratio_override=dds.median_s / ref.median_s))
        if 'cpu' in configs:
            windows = 2 if quick else 10
            default, polling = (timing_of(idle_cpu(
                'cpu', backstop_period_s=period, windows=windows,
                domain_id=domain_id + len(configs) + offset, log_dir=Path(scratch) / 'ros'))
                for offset, period in ((1, None), (2, 0.01)))
            rows.append(Row('suite', 'idle camera_ingest + voxelizer + policy, CPU ms per s',
                            default, 'the same polling every 10 ms (previous)', polling,
                            note=f'{default.median_s * 1e3 / 10:.1f}% vs '
                                 f'{polling.median_s * 1e3 / 10:.1f}% of one core, medians '
                                 f'of {windows} 1 s windows; no frames sent; ratio = saving',
                            ratio_override=polling.median_s / max(default.median_s, 1e-9)))
        if include_executor:
            moves = 2 if quick else frames
            times, endings = executor_through_dds(moves, domain_id=domain_id + len(configs),
                                                  log_dir=Path(scratch) / 'ros')
            dds, ref = timing_of(times), timing_of(executor_in_process(moves))
            stopped = [e for e in endings if e != 'done']
            rows.append(Row('suite', 'executor planning, DDS (keyframe -> executing)', dds,
                            'LinearMotionPlanner.plan', ref,
                            note=f'p95 {dds.p95_s * 1e3:.1f} ms vs {ref.p95_s * 1e3:.1f} ms; '
                                 '6 cm moves between two demo keyframes' + (
                                     f'; {len(stopped)} of {len(endings)} moves stopped '
                                     f'({", ".join(sorted(set(stopped)))})' if stopped else ''),
                            ratio_override=dds.median_s / ref.median_s))
    return rows
