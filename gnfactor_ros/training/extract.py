"""One demo bag -> its training samples (manifest entries + arrays), for training/cache.py.

The keyframe steps are the replay scorer's (data.demo_steps.demo_episode): step k observes the
front frame that starts it (frame 0, then keyframe k-1's frame) and predicts keyframe k's TCP
pose and gripper. ignore_collision comes from the expert keyframes of /sim/episode when the bag
has them (False otherwise). Target views are the other cameras' colour images stamped EXACTLY
at the observation frame, with their camera_info K and the calibration's camera_to_base; a view
the teacher cannot run on (sim_semantic without a segmentation image at that stamp) is left
out, so a sample may have no views (views None).

With DatasetConfig.demo_stride = n > 0 (PerAct's demo augmentation), every n-th front frame
after a step's first frame and before its keyframe is a sample too: the observation of that
frame, the step's keyframe as the target, no target views (the field's views exist at rest
frames only). Their ids add the frame: '<bag>-<step>-f<frame>'.

With DatasetConfig.instruction_alternatives (off by default), a bag whose /sim/episode record lists
instruction_alternatives (sim/demos.py: other instructions its first frame can follow, and the
expert's first keyframe for each) gives one more sample per alternative: step 0's observation,
the other instruction, that keyframe as the target, no target views. Ids add the variation:
'<bag>-000-i<variation>'. Bags without the list (a real cell's) give what they always gave.

The front cloud is the keyframe pipeline's frame -> cloud stage (suite.keyframe_pipeline) with
the default DepthClip, the deprojection the cell's camera_ingest and the evaluation run; a frame
with no depth left is kept as an empty sample (allow_empty), as before, so the cached samples
and the manifest do not change.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml

from gnfactor_ros.core.camera import depth_from_millimetres
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import bag_topics, load_episode, read_messages
from gnfactor_ros.data.demo_steps import demo_episode
from gnfactor_ros.suite.keyframe_pipeline import FrameToCloud
from gnfactor_ros.foundation import Teacher, TeacherView, precompute_features

LOG = logging.getLogger(__name__)
# An expert keyframe matches a discovered one within this distance (same gripper state).
MATCH_TOLERANCE_M = 0.02
_COLOR_SUFFIX = '/color/image_raw'


def _ignore_collision(expert: list[dict], steps: tuple) -> list[bool]:
    """Per step the expert's flag: by index when the counts and poses agree, else nearest."""
    if not expert:
        return [False] * len(steps)
    positions = np.array([e['position'] for e in expert], dtype=np.float64)     # (K, 3)
    distance = np.linalg.norm(positions[None] - np.array([s.position for s in steps])[:, None],
                              axis=-1)                                          # (S, K)
    if len(expert) == len(steps) and all(
            distance[i, i] < MATCH_TOLERANCE_M
            and bool(expert[i]['gripper_open']) == steps[i].gripper_open
            for i in range(len(steps))):
        return [bool(e.get('ignore_collision', False)) for e in expert]
    flags = []
    for i, step in enumerate(steps):
        same = [k for k in range(len(expert)) if bool(expert[k]['gripper_open'])
                == step.gripper_open and distance[i, k] < MATCH_TOLERANCE_M]
        k = min(same, key=lambda j: distance[i, j]) if same else None
        flags.append(bool(expert[k].get('ignore_collision', False)) if k is not None else False)
    LOG.info('expert keyframes (%d) and discovered steps (%d) differ: matched by pose',
             len(expert), len(steps))
    return flags


def _read_stamps(path: Path, cameras: list[str], policy: str,
                 stamps: set[int]) -> tuple[dict, dict, dict]:
    """(images[stamp][topic] = msg, object descriptions, the /sim/episode record) in one bag
    pass."""
    wanted = {topics.depth_topic(policy), topics.OBJECT_DESCRIPTIONS, topics.EPISODE}
    for name in [policy, *cameras]:
        wanted |= {topics.color_topic(name), topics.color_info_topic(name),
                   topics.segmentation_topic(name)}
    images: dict[int, dict[str, object]] = {s: {} for s in stamps}
    descriptions: dict[int, str] = {}
    record: dict = {}
    for item in read_messages(path, wanted):
        if item.topic == topics.OBJECT_DESCRIPTIONS:
            descriptions = {int(k): str(v) for k, v in (yaml.safe_load(item.msg.data)
                                                        or {}).items()}
        elif item.topic == topics.EPISODE:
            record = yaml.safe_load(item.msg.data) or {}
        else:
            stamp = messages.stamp_ns(item.msg)
            if stamp in images:
                images[stamp][item.topic] = item.msg
    return images, descriptions, record


def _depth_metres(msg: object) -> np.ndarray:
    depth = messages.image_array(msg)
    return depth_from_millimetres(depth) if depth.dtype == np.uint16 \
        else depth.astype(np.float32)


def _choose(names: list[str], keep: int) -> list[str]:
    """keep names evenly spaced over the sorted list (all when keep is 0 or enough)."""
    if keep == 0 or len(names) <= keep:
        return names
    return [names[i] for i in np.unique(np.linspace(0, len(names) - 1, keep).round().astype(int))]


def _alternative_sample(entry: dict, arrays: dict[str, np.ndarray],
                        alternative: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """The first step's observation with another instruction and that instruction's first
    keyframe (sim/demos.py instruction_alternatives); no target views: the field learns the
    scene from the step's own sample, and the two would pull on it alike."""
    keyframe = alternative['first_keyframe']
    views = {k: v[:0] for k, v in arrays.items() if k.startswith('view_')}
    return ({**entry, 'id': f'{entry["id"]}-i{int(alternative["variation"]):02d}',
             'instruction': str(alternative['instruction']), 'instruction_alternative': True,
             'keyframe_position': [float(v) for v in keyframe['position']],
             'keyframe_quaternion': [float(v) for v in keyframe['quaternion_xyzw']],
             'keyframe_gripper_open': bool(keyframe['gripper_open']),
             'keyframe_ignore_collision': bool(keyframe['ignore_collision']),
             'views': [], 'view_stamps': [], 'feature_ids': []},
            {**arrays, **views})


def extract_bag(path: Path, name: str, config, teacher: Teacher,
                feature_root: Path) -> Iterator[tuple[dict, dict[str, np.ndarray]]]:
    """(manifest entry, arrays) per keyframe step of one bag; teacher maps go to feature_root."""
    policy = config.camera
    demo = demo_episode(path)
    episode = load_episode(path, policy)
    calibration = episode.calibration
    if calibration is None or policy not in calibration.cameras:
        raise ValueError(f'bag {path}: no {topics.CALIBRATION} entry for camera {policy!r}')
    first_frames = [int(np.searchsorted(episode.stamps_ns, s.observe_after_ns, side='right'))
                    for s in demo.steps]
    # (step, observation frame, demo-augmented?) of every sample, in frame order per step.
    observations = []
    for step, (first, demo_step) in enumerate(zip(first_frames, demo.steps)):
        observations.append((step, first, False))
        if config.demo_stride:
            keyframe = int(np.searchsorted(episode.stamps_ns, demo_step.keyframe_ns))
            observations += [(step, f, True)
                             for f in range(first + config.demo_stride, keyframe,
                                            config.demo_stride)]
    stamps = [int(episode.stamps_ns[f]) for _, f, _ in observations]
    cameras = sorted(t[1:-len(_COLOR_SUFFIX)] for t in bag_topics(path)
                     if t.endswith(_COLOR_SUFFIX) and t != topics.color_topic(policy))
    images, descriptions, record = _read_stamps(path, cameras, policy, set(stamps))
    ignore = _ignore_collision(list(record.get('expert_keyframes') or []), demo.steps)
    alternatives = list(record.get('instruction_alternatives') or []) \
        if config.instruction_alternatives else []
    needs_segmentation = teacher.needs_segmentation
    instruction = demo.instruction if teacher.uses_instruction else ''
    front = calibration.cameras[policy]
    frame_to_cloud = FrameToCloud()
    pending: list[tuple[dict, dict]] = []
    views: list[TeacherView] = []
    skipped = 0
    for (step, frame, augmented), stamp in zip(observations, stamps):
        demo_step = demo.steps[step]
        at = images[stamp]
        rgb = messages.image_array(at[topics.color_topic(policy)])
        cloud = frame_to_cloud.deproject(rgb, _depth_metres(at[topics.depth_topic(policy)]),
                                         front.intrinsics, front.camera_to_base,
                                         allow_empty=True)        # points (M, 3), colors (M, 3)
        available = []
        for cam in cameras if not augmented else ():
            if topics.color_topic(cam) not in at or topics.color_info_topic(cam) not in at \
                    or cam not in calibration.cameras:
                continue
            if needs_segmentation and (topics.segmentation_topic(cam) not in at
                                       or not descriptions):
                skipped += 1
                continue
            available.append(cam)
        chosen = _choose(available, config.views_per_sample)
        view_ids = [f'{name}/{stamp}/{cam}' for cam in chosen]
        view_images = [messages.image_array(at[topics.color_topic(c)]) for c in chosen]
        for view_id, cam, image in zip(view_ids, chosen, view_images):
            seg = at.get(topics.segmentation_topic(cam))
            views.append(TeacherView(view_id, image,
                                     messages.image_array(seg) if seg is not None else None,
                                     descriptions or None, demo.instruction))
        entry = {
            'id': f'{name}-{step:03d}' + (f'-f{frame:04d}' if augmented else ''),
            'bag': name, 'step': step, 'frame': frame, 'demo_augmented': augmented,
            'stamp_ns': stamp, 'episode_keyframes': len(demo.steps),
            'instruction': demo.instruction,
            'gripper_open': bool(episode.gripper_open[frame]),
            'finger_positions': [float(v) for v in episode.finger_positions[frame]],
            'keyframe_position': [float(v) for v in demo_step.position],
            'keyframe_quaternion': [float(v) for v in demo_step.quaternion_xyzw],
            'keyframe_gripper_open': bool(demo_step.gripper_open),
            'keyframe_ignore_collision': ignore[step],
            'views': chosen, 'view_stamps': [stamp] * len(chosen),
            'feature_ids': view_ids, 'feature_instruction': instruction}
        shape = (0, *(rgb.shape[:2]), 3)
        arrays = {
            'points': cloud.points.astype(np.float32), 'colors': cloud.colors,
            'view_images': np.stack(view_images) if view_images else np.zeros(shape, np.uint8),
            'view_intrinsics': np.array([messages.intrinsics_from_camera_info(
                at[topics.color_info_topic(c)]).matrix for c in chosen]).reshape(-1, 3, 3),
            'view_camera_to_base': np.array([calibration.cameras[c].camera_to_base
                                             for c in chosen]).reshape(-1, 4, 4),
            'view_stamps': np.array([stamp] * len(chosen), dtype=np.int64)}
        pending.append((entry, arrays))
        if step == 0 and not augmented:
            pending += [_alternative_sample(entry, arrays, alternative)
                        for alternative in alternatives]
    if skipped:
        LOG.info('bag %s: %d views without segmentation at their stamp left out (teacher %s '
                 'needs it)', name, skipped, teacher.backend)
    precompute_features(teacher, views, feature_root, progress=False)
    yield from pending
