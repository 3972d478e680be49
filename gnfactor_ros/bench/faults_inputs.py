"""Fault cases about validators: each bad input straight into the package's own check.

Grids (what the policy runs before the model), the stand-in's trajectory rules and limits on an
injected clock, broken bags (every way test/test_bad_bags.py breaks a copy of a shipped bag),
`--set` overrides and a checkpoint that would run code when unpickled.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from gnfactor_ros.bench.fault_case import fault, FaultEnv
from gnfactor_ros.paths import share_dir

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000      # a node clock in ns (ROS time)
SHORT_BAG = 'push_button_v02_s0002'     # the shortest shipped bag (3.8 s)


def short_bag() -> Path:
    return share_dir('bags') / SHORT_BAG


# -- voxel grids ---------------------------------------------------------------------------------
def _policy_input(msg: object, scene: object) -> object:
    """What the policy runner does with a grid message before the model (policy_runner.py:
    decode, then the keyframe pipeline's grid -> keyframe stage checks it)."""
    from gnfactor_ros.data.clouds import cloud_to_grid
    from gnfactor_ros.suite.keyframe_pipeline import GridToKeyframe
    return GridToKeyframe.checked(cloud_to_grid(msg, scene), scene)       # (10, N, N, N)


def _garbage_message(grid: object, scene: object, field: str, value: float) -> object:
    """The grid's message with `field` of its first voxel record set to `value` (what a broken
    voxelizer or a foreign publisher could send; the message cannot carry every tensor fault:
    occupancy is implied by a record being there)."""
    from gnfactor_ros.data.clouds import grid_to_cloud
    msg = grid_to_cloud(grid, scene, 1)
    offset = next(f.offset for f in msg.fields if f.name == field)
    records = np.frombuffer(bytes(msg.data), np.uint8).copy().reshape(-1, msg.point_step)
    records[0, offset:offset + 4] = np.frombuffer(np.float32(value).tobytes(), np.uint8)
    msg.data = records.reshape(-1)
    return msg


@fault('6: NaN / inf / absurd / empty voxel grids',
       'each refused with its cause (grid_not_finite, grid_out_of_range, grid_out_of_bounds, '
       'empty_grid), as the policy decodes a message and as a tensor; a good grid passes')
def garbage_grids(env: FaultEnv) -> tuple[str, bool]:
    import torch

    from gnfactor_ros.core.camera import CameraIntrinsics
    from gnfactor_ros.core.scene import SceneConfig
    from gnfactor_ros.core.synthetic_scene import render_tabletop
    from gnfactor_ros.data.clouds import grid_to_cloud
    from gnfactor_ros.suite.keyframe_pipeline import CloudToGrid, FrameToCloud
    from gnfactor_ros.core.grid_check import check_grid
    from gnfactor_ros.core.rejection import Rejected
    # A small scene of its own (24^3 voxels): the check does not depend on the model config.
    scene = SceneConfig(voxel_size=24, bounds_min=(0.1, -0.3, -0.05),
                        bounds_max=(0.7, 0.3, 0.55))
    frame = render_tabletop(48, 48, seed=0, scene=scene)
    # The good grid is the keyframe pipeline's, as the nodes would build it.
    cloud = FrameToCloud().deproject(frame.rgb, frame.depth, CameraIntrinsics.from_matrix(
        frame.intrinsics, 48, 48), frame.camera_to_base)
    grid = CloudToGrid(scene).voxelize(cloud.points, cloud.colors).grid    # (10, N, N, N)
    i, j, k = (int(v) for v in torch.nonzero(grid[9])[0])                 # an occupied voxel

    def edited(channel: int, value: float) -> torch.Tensor:
        out = grid.clone()
        out[channel, i, j, k] = value
        return out
    tensors = [('grid_not_finite', edited(2, float('nan'))),
               ('grid_not_finite', edited(4, float('inf'))),
               ('grid_out_of_range', edited(9, 0.5)), ('grid_out_of_range', edited(5, 255.0)),
               ('grid_out_of_bounds', edited(0, 1e6)), ('empty_grid', torch.zeros_like(grid))]
    message_cases = [('grid_not_finite', 'z', float('nan')), ('grid_not_finite', 'x', np.inf),
                     ('grid_out_of_range', 'r', 3.0), ('grid_out_of_bounds', 'x', 1e6)]
    checks = [(cause, 'tensor', lambda g=g: check_grid(g, scene)) for cause, g in tensors]
    checks += [(cause, 'message', lambda f=f, v=v: _policy_input(
        _garbage_message(grid, scene, f, v), scene)) for cause, f, v in message_cases]
    checks.append(('empty_grid', 'message', lambda: _policy_input(
        grid_to_cloud(torch.zeros_like(grid), scene, 1), scene)))
    wrong = []
    for cause, path, check in checks:
        try:
            check()
            wrong.append(f'{cause} ({path}) accepted')
        except Rejected as refused:
            if refused.cause != cause:
                wrong.append(f'{cause} ({path}) refused as {refused.cause}')
    passes = bool(torch.equal(_policy_input(grid_to_cloud(grid, scene, 1), scene), grid))
    observed = (f'{len(checks) - len(wrong)} of {len(checks)} refused with the expected cause'
                + (f' ({"; ".join(wrong)})' if wrong else '') + f'; good grid passes: {passes}')
    return observed, not wrong and passes


# -- the stand-in's rules ------------------------------------------------------------------------
def _planner() -> object:
    from gnfactor_ros.motion.config import load_motion_config
    from gnfactor_ros.motion.planner import LinearMotionPlanner
    return LinearMotionPlanner(load_motion_config())


@fault('3: a stop handled before the older trajectory it cancels (stand-in, injected clock)',
       'the trajectory refused [superseded_by_stop], the arm holds; a newer one runs')
def stop_wins(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.data import topics
    from gnfactor_ros.data import trajectory_messages as tm
    from gnfactor_ros.sim.live import StandInArm
    from gnfactor_ros.core.rejection import Rejected
    planner = _planner()
    home = planner.model.home
    start = planner.model.fk(home)
    result = planner.plan(home, start.position + [0.0, 0.25, -0.1], start.quaternion, True)
    if not result.ok:
        return f'no plan to test with: {result.message}', False
    arm = StandInArm(planner.config, finger_travel_m=0.04, start_ns=T0)
    now = T0 + 10 * MS

    def tick(ms: int = 10) -> np.ndarray:
        nonlocal now
        now += ms * MS
        return np.array(dict(arm.advance(now))[topics.JOINT_STATES].position)
    tick()
    stamp = now
    # Reordered delivery: the stop (stamped 100 ms after the trajectory) is handled first.
    arm.on_trajectory(tm.empty_trajectory(stamp_ns=stamp + 100 * MS), now)
    tick(100)
    try:
        arm.on_trajectory(tm.trajectory_msg(result.plan, stamp), now)
        cause = 'accepted'
    except Rejected as refused:
        cause = refused.cause
    held = all(np.array_equal(tick(), home) for _ in range(30))
    newer = 'executing' in arm.on_trajectory(tm.trajectory_msg(result.plan, now), now)
    return (f'older trajectory: {cause}; arm held at home for 0.3 s: {held}; a newer one '
            f'runs: {newer}'), cause == 'superseded_by_stop' and held and newer


@fault('5: stand-in position / acceleration limits between points (logic)',
       'refused [position_limit] naming joint4, [acceleration_limit] naming joint1; '
       'nothing moves')
def standin_limits(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.motion.plan import JointTrajectoryPlan
    from gnfactor_ros.motion.standin import XArm7StandIn
    planner = _planner()
    home = planner.model.home
    zero = np.zeros((2, 7))
    # joint4 (limit 3.927 rad) at 3.90 at both points, moving up at 0.5 rad/s at the first:
    # the quintic between them passes the limit though neither point does.
    start = home.copy()
    start[3] = 3.90
    up = zero.copy()
    up[0, 3] = 0.5
    over = JointTrajectoryPlan.from_arrays(planner.joint_names, np.array([0.0, 0.5]),
                                           np.stack([start, start]), up, zero,
                                           planner.gripper_command(True))
    # 1 rad/s on joint1 reversed within 0.1 s: within the velocity limit, 20 rad/s^2.
    turn = zero.copy()
    turn[0, 0], turn[1, 0] = 1.0, -1.0
    reverse = JointTrajectoryPlan.from_arrays(planner.joint_names, np.array([0.0, 0.1]),
                                              np.stack([home, home]), turn, zero,
                                              planner.gripper_command(True))
    seen, ok = [], True
    for plan, positions, cause, joint in ((over, start, 'position_limit', 'joint4'),
                                          (reverse, home, 'acceleration_limit', 'joint1')):
        arm = XArm7StandIn(planner.config, positions=positions)
        answer = arm.execute(plan, 0.0)
        still = arm.state(1.0).positions == tuple(positions)
        named = joint in answer.reason
        seen.append(f'[{answer.cause or "accepted"}] naming {joint}: {named}, still: {still}')
        ok = ok and not answer.accepted and answer.cause == cause and named and still
    return '; '.join(seen), ok


# -- bags ----------------------------------------------------------------------------------------
def _mcap(bag: Path) -> Path:
    return bag / f'{SHORT_BAG}.mcap'


def _cut(bag: Path) -> None:
    data = _mcap(bag).read_bytes()
    _mcap(bag).write_bytes(data[:len(data) // 2])


def _damage_a_chunk(bag: Path) -> None:
    data = bytearray(_mcap(bag).read_bytes())
    middle = len(data) // 2
    data[middle:middle + 4000] = bytes(4000)            # the summary at the end stays intact
    _mcap(bag).write_bytes(bytes(data))


def _edit_metadata(edit: Callable[[dict], object]) -> Callable[[Path], None]:
    def apply(bag: Path) -> None:
        path = bag / 'metadata.yaml'
        meta = yaml.safe_load(path.read_text())
        edit(meta['rosbag2_bagfile_information'])
        path.write_text(yaml.safe_dump(meta))
    return apply


def _no_messages(bag: Path) -> None:
    from gnfactor_ros.data import topics
    from gnfactor_ros.data.bag_writer import BagWriter
    shutil.rmtree(bag)
    with BagWriter(bag) as writer:                       # a valid bag, closed without a message
        writer.add_topic(next(t for t in topics.cell_topics() if t.name == topics.INSTRUCTION))


# kind -> (how to break a copy of the short bag, what its one line must say)
BAD_BAGS: dict[str, tuple[Callable[[Path], object], str]] = {
    'truncated': (_cut, f'truncated: {SHORT_BAG}.mcap'),
    'zero_bytes': (lambda b: _mcap(b).write_bytes(b''), f'empty: {SHORT_BAG}.mcap has 0 bytes'),
    'not_mcap': (lambda b: _mcap(b).write_bytes(b'PK\x03\x04 a zip, not a bag' * 100),
                 'not an mcap file'),
    'no_messages': (_no_messages, 'empty: no messages'),
    'damaged_chunk': (_damage_a_chunk, 'corrupt: '),
    'metadata_garbage': (lambda b: (b / 'metadata.yaml').write_text('{{{: [ : not yaml'),
                         'metadata.yaml is not valid YAML'),
    'metadata_not_utf8': (lambda b: (b / 'metadata.yaml').write_bytes(
        b'rosbag2_bagfile_information: \xff\xfe\x80'), 'metadata.yaml is not UTF-8'),
    'metadata_other_schema': (lambda b: (b / 'metadata.yaml').write_text('name: a bag\n'),
                              'missing key rosbag2_bagfile_information'),
    'metadata_missing_key': (_edit_metadata(lambda m: m.pop('relative_file_paths')),
                             'missing key rosbag2_bagfile_information.relative_file_paths'),
    'metadata_wrong_type': (_edit_metadata(lambda m: m.update(message_count='many')),
                            "message_count is 'many', expected int"),
    'metadata_lists_a_missing_file': (
        _edit_metadata(lambda m: m.update(relative_file_paths=['gone.mcap'])),
        "lists ['gone.mcap'], not in the folder"),
    'no_metadata': (lambda b: (b / 'metadata.yaml').unlink(), 'no metadata.yaml'),
}


def bad_bag(folder: Path, kind: str, name: str | None = None) -> Path:
    """A copy of the short shipped bag in `folder`, broken the way `kind` says."""
    bag = folder / (name or kind)
    shutil.copytree(short_bag(), bag)
    BAD_BAGS[kind][0](bag)
    return bag


def one_line_naming(text: str, bag: Path, problem: str) -> bool:
    return '\n' not in text.strip() and str(bag) in text and problem in text


@fault('8: bad bags (truncated, empty, corrupt chunk, garbage metadata.yaml: 12 kinds)',
       'reading each raises one line naming the bag and the problem')
def bad_bags_named(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.data.bag_check import BadBag
    from gnfactor_ros.data.bag_reader import read_messages
    folder = env.folder('bad_bags')
    wrong = []
    for kind, (_, problem) in BAD_BAGS.items():
        bag = bad_bag(folder, kind)
        try:
            for _ in read_messages(bag):
                pass
            wrong.append(f'{kind}: read without error')
        except BadBag as error:
            if not one_line_naming(str(error), bag, problem):
                wrong.append(f'{kind}: {error}')
    named = len(BAD_BAGS) - len(wrong)
    return (f'{named} of {len(BAD_BAGS)} named in one line'
            + (f' ({"; ".join(wrong)})' if wrong else '')), not wrong


def folder_with_bad_bags(env: FaultEnv, *kinds: str) -> Path:
    """a_good, one bad bag per kind (b<i>_<kind>), z_good: sorted in that order."""
    folder = env.folder('bags')
    (folder / 'a_good').symlink_to(short_bag())
    for index, kind in enumerate(kinds):
        bad_bag(folder, kind, f'b{index}_{kind}')
    (folder / 'z_good').symlink_to(short_bag())
    return folder


@fault('8: training on a folder with one bad bag',
       'refused in one line naming the bad bag, before any sample is written')
def training_refuses(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.training.cache import build_dataset, DatasetConfig
    folder = folder_with_bad_bags(env, 'metadata_wrong_type')
    cache = env.folder('cache')
    try:
        build_dataset(folder, cache, DatasetConfig(), progress=False)
        return 'the dataset was built', False
    except ValueError as error:
        text = str(error)
    named = one_line_naming(text, folder / 'b0_metadata_wrong_type', 'message_count is')
    written = (cache / 'manifest.json').exists()
    shown = text.replace(f'{folder}/', '')[:140]
    return f'"{shown}..."; one line naming it: {named}; cache written: {written}', \
        named and not written


# -- parameters and checkpoints ------------------------------------------------------------------
@fault('7: unknown / non-finite / inconsistent parameter by --set (profile check)',
       'refused by name before any node starts (the known names listed)')
def set_overrides(env: FaultEnv) -> tuple[str, bool]:
    from gnfactor_ros.launch.profiles import load_profile
    cases = (('replay', 'policy.top_kk=5', "unknown parameters ['top_kk'] (known: "),
             ('sim', 'linear_motion_executor.stale_after_s=.inf',
              'stale_after_s=inf: expected a finite'),
             ('sim', 'camera_ingest.min_depth_m=.nan',
              'min_depth_m=nan: expected a finite'),
             ('sim', 'linear_motion_executor.model_config=paper',
              "model_config differs between voxelizer='cpu', policy='cpu', "
              "linear_motion_executor='paper'"))
    seen, ok = [], True
    for profile, override, words in cases:
        try:
            load_profile(profile, [override])
            seen.append(f'{override}: accepted')
            ok = False
        except ValueError as error:
            found = words in str(error)
            seen.append(f'{override}: {"named" if found else error}')
            ok = ok and found
    return '; '.join(seen), ok


class _Payload:
    """Unpickling this would create `marker`: the stand-in for code a checkpoint could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return os.mkdir, (str(self.marker),)


@fault('probe: malicious pickle checkpoint',
       'refused as not readable (weights_only), its payload never runs')
def malicious_checkpoint(env: FaultEnv) -> tuple[str, bool]:
    import torch

    from gnfactor_ros.model.checkpoint import CheckpointError, read_checkpoint
    folder = env.folder('pickle')
    path, marker, control = folder / 'evil.pt', folder / 'ran', folder / 'ran_control'
    torch.save({'format': 'gnfactor_ros.checkpoint', 'version': 1,
                'model': _Payload(marker)}, path)
    try:
        read_checkpoint(path)
        refused = 'loaded'
    except CheckpointError as error:
        refused = 'refused: not readable' if 'not readable' in str(error) else f'refused: {error}'
    # The control: a plain unpickling of the same kind of file does run the payload.
    control_path = folder / 'control.pt'
    torch.save({'model': _Payload(control)}, control_path)
    torch.load(control_path, weights_only=False)
    ran = marker.exists()
    return (f'{refused}; payload ran: {ran} (a plain torch.load runs it: {control.exists()})',
            refused == 'refused: not readable' and not ran and control.exists())


CASES = (garbage_grids, stop_wins, standin_limits, bad_bags_named, training_refuses,
         set_overrides, malicious_checkpoint)
