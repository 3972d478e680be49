"""Scripted-expert episodes on the simulated cell, optionally recorded as demo bags.

Bags are never overwritten. A recording that stopped part way (a crash, Ctrl-C) resumes with
resume=True: a bag with its metadata.yaml is complete (rosbags writes it last, at close) and is
kept; a bag folder without one is the episode that was being recorded, and is recorded again
(equal seeds give equal episodes). Resuming assumes the same options (orbit) as the first run.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.data.bag_reader import custom_data
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.recorder import EpisodeRecorder, keyframe_dict
from gnfactor_ros.sim.tasks import task_class

LOG = logging.getLogger(__name__)
# An alternative instruction whose first keyframe is this close to the episode's adds nothing.
ALTERNATIVE_MIN_DISTANCE_M = 0.02


@dataclass(frozen=True)
class EpisodeResult:
    task: str
    variation: int
    variant: str
    seed: int
    instruction: str
    success: bool
    keyframes: tuple[ContinuousAction, ...]     # the expert's
    refusals: tuple[str, ...]                   # messages of refused steps (none expected)
    duration_s: float                           # simulated time
    frames: int                                 # camera frames recorded (0 when not recording)
    bag: Path | None
    recorded_before: bool = False               # resumed: the bag was there, complete


def bag_name(task: str, variation: int, seed: int, variant: str = 'train') -> str:
    suffix = '' if variant == 'train' else f'_{variant}'
    return f'{task}_v{variation:02d}_s{seed:04d}{suffix}'


def _scene_state(cell: SimCell) -> tuple[np.ndarray, ...]:
    """What the cameras see of a reset cell: the placed bodies, colours and joint state."""
    model, data = cell.physics.model, cell.physics.data
    return (model.body_pos.copy(), model.body_quat.copy(), model.geom_rgba.copy(),
            data.qpos.copy())


def instruction_alternatives(cell: SimCell, task: str, variation: int, seed: int, *,
                             variant: str = 'train') -> list[dict]:
    """The other instructions that fit this episode's first observation, with the expert's
    first keyframe for each: [{'variation', 'instruction', 'first_keyframe'}, ...].

    Why: a layout is recorded with one instruction, so a policy can fit the first keyframe
    (where the instruction alone picks the drawer, the tap, the target) from the layout and
    never read the instruction. Measured on the shipped pair: on held-out layouts both sent
    every instruction of a layout to the same drawer and the same tap (turn_tap 6 of 12 right,
    exactly chance). Two sources, both with this episode's very first observation: the task's
    other objects in this scene (another button's or block's colour, another target of the
    slide: Task.other_first_keyframes), and the cell reset with another variation and the
    same seed where that gives the identical scene
    (bodies, colours, joints: open_drawer, turn_tap).
    The cell is left reset to another variation: reset it before running the episode.
    """
    count = len(task_class(task).variations)
    if count < 2:
        return []
    listeners, cell.listeners = cell.listeners, []     # no recorder sees these resets
    try:
        cell.reset(task, variation, seed, variant)
        scene = _scene_state(cell)
        first = cell.expert_keyframes()[0]
        instance = cell.task
        candidates = list(cell.other_first_keyframes())     # other objects in this scene
        for other in range(count):
            if other == variation or any(v == other for v, _ in candidates):
                continue
            cell.reset(task, other, seed, variant)
            if not all(np.array_equal(a, b) for a, b in zip(scene, _scene_state(cell))):
                continue
            candidates.append((other, cell.expert_keyframes()[0]))
        found = []
        for other, keyframe in candidates:
            if np.linalg.norm(np.asarray(keyframe.position) - np.asarray(first.position)) \
                    < ALTERNATIVE_MIN_DISTANCE_M:
                continue                    # the same first keyframe: nothing to contrast
            found.append({'variation': other, 'instruction': instance.instruction(other),
                          'first_keyframe': keyframe_dict(keyframe)})
        return found
    finally:
        cell.listeners = listeners


def run_expert_episode(cell: SimCell, task: str, variation: int, seed: int, *,
                       variant: str = 'train', bag: Path | None = None,
                       orbit: bool = True) -> EpisodeResult:
    """Reset, execute the expert's keyframes, check success; record a bag when `bag` is set
    (its /sim/episode record also lists the instruction_alternatives of its first frame)."""
    recorder = None
    alternatives = instruction_alternatives(cell, task, variation, seed, variant=variant) \
        if bag is not None else []
    if bag is not None:
        recorder = EpisodeRecorder(cell, bag, orbit=orbit)
        cell.listeners = [recorder]
    try:
        cell.reset(task, variation, seed, variant)
        keyframes = cell.expert_keyframes()
        refusals = []
        for index, keyframe in enumerate(keyframes):
            result = cell.execute(keyframe, final=index == len(keyframes) - 1)
            if not result.executed:
                refusals.append(f'{result.refusal}: {result.message}')
                LOG.warning('%s seed %d: expert keyframe refused (%s)', task, seed,
                            refusals[-1])
        success = cell.success()
        if recorder is not None:
            recorder.finish({
                'task': task, 'variation': variation, 'variant': variant, 'seed': seed,
                'instruction': cell.instruction, 'success': success,
                'duration_s': round(cell.physics.time, 3), 'camera_frames': recorder.frames,
                'expert_keyframes': [keyframe_dict(k) for k in keyframes],
                'instruction_alternatives': alternatives})
    finally:
        cell.listeners = []
    return EpisodeResult(task, variation, variant, seed, cell.instruction, success,
                         tuple(keyframes), tuple(refusals), cell.physics.time,
                         recorder.frames if recorder else 0, bag)


def demo_paths(task: str, episodes: int, out: Path, *, variant: str = 'train',
               first_seed: int = 0) -> list[Path]:
    """The bags record_demos writes: seeds first.., variation = seed mod the task's count."""
    count = len(task_class(task).variations)
    return [Path(out) / bag_name(task, seed % count, seed, variant)
            for seed in range(first_seed, first_seed + episodes)]


def refuse_existing(paths: list[Path]) -> None:
    """FileExistsError (one line naming the first) when any of these bags exists."""
    existing = [p for p in paths if p.exists()]
    if existing:
        raise FileExistsError(f'{existing[0]} exists already ({len(existing)} of {len(paths)} '
                              f'bags): bags are never overwritten; resume (--resume) keeps '
                              f'the complete ones and records the rest')


def recorded_result(path: Path) -> EpisodeResult:
    """The result of a complete demo bag, from its metadata (the /sim/episode summary)."""
    summary = yaml.safe_load(custom_data(path)['episode'])
    keyframes = tuple(ContinuousAction(np.array(k['position']), np.array(k['quaternion_xyzw']),
                                       k['gripper_open'], k['ignore_collision'])
                      for k in summary['expert_keyframes'])
    return EpisodeResult(summary['task'], summary['variation'], summary['variant'],
                         summary['seed'], summary['instruction'], summary['success'], keyframes,
                         (), summary['duration_s'], summary['camera_frames'], path,
                         recorded_before=True)


def _remove_unfinished(path: Path) -> None:
    """Remove a bag folder the recorder left without metadata.yaml, and nothing else."""
    if not path.is_dir() or any(f.suffix not in ('.mcap', '.tmp') for f in path.iterdir()):
        raise FileExistsError(f'{path} exists and is not an unfinished demo bag: remove it or '
                              f'record into another folder')
    LOG.warning('%s: unfinished (no metadata.yaml), recording it again', path)
    shutil.rmtree(path)


def record_demos(task: str, episodes: int, out: Path, *, variant: str = 'train',
                 first_seed: int = 0, orbit: bool = True, progress: bool = True,
                 cell: SimCell | None = None, resume: bool = False) -> list[EpisodeResult]:
    """`episodes` expert demos of `task` as bags under `out`, cycling through its variations;
    an existing bag is refused before anything is recorded, unless resume (module docstring)."""
    if episodes < 1:
        raise ValueError(f'episodes={episodes}: expected >= 1')
    count = len(task_class(task).variations)
    out = Path(out)
    paths = demo_paths(task, episodes, out, variant=variant, first_seed=first_seed)
    if not resume:
        refuse_existing(paths)
    out.mkdir(parents=True, exist_ok=True)
    own = cell is None
    cell = cell or SimCell(render='none')
    results = []
    try:
        bar = tqdm(range(episodes), desc=f'record {task}', unit='episode', disable=not progress)
        for i in bar:
            seed, path = first_seed + i, paths[i]
            if (path / 'metadata.yaml').is_file():
                results.append(recorded_result(path))
                continue
            if path.exists():
                _remove_unfinished(path)
            results.append(run_expert_episode(cell, task, seed % count, seed, variant=variant,
                                              bag=path, orbit=orbit))
            bar.set_postfix(success=f'{sum(r.success for r in results)}/{len(results)}')
    finally:
        if own:
            cell.close()
    return results
