"""Scripted-expert episodes on the simulated cell, optionally recorded as demo bags."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.recorder import EpisodeRecorder, keyframe_dict
from gnfactor_ros.sim.tasks import task_class

LOG = logging.getLogger(__name__)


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


def bag_name(task: str, variation: int, seed: int, variant: str = 'train') -> str:
    suffix = '' if variant == 'train' else f'_{variant}'
    return f'{task}_v{variation:02d}_s{seed:04d}{suffix}'


def run_expert_episode(cell: SimCell, task: str, variation: int, seed: int, *,
                       variant: str = 'train', bag: Path | None = None,
                       orbit: bool = True) -> EpisodeResult:
    """Reset, execute the expert's keyframes, check success; record a bag when `bag` is set."""
    recorder = None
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
                'expert_keyframes': [keyframe_dict(k) for k in keyframes]})
    finally:
        cell.listeners = []
    return EpisodeResult(task, variation, variant, seed, cell.instruction, success,
                         tuple(keyframes), tuple(refusals), cell.physics.time,
                         recorder.frames if recorder else 0, bag)


def record_demos(task: str, episodes: int, out: Path, *, variant: str = 'train',
                 first_seed: int = 0, orbit: bool = True, progress: bool = True,
                 cell: SimCell | None = None) -> list[EpisodeResult]:
    """`episodes` expert demos of `task` as bags under `out`, cycling through its variations."""
    if episodes < 1:
        raise ValueError(f'episodes={episodes}: expected >= 1')
    count = len(task_class(task).variations)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    own = cell is None
    cell = cell or SimCell(render='none')
    results = []
    try:
        bar = tqdm(range(episodes), desc=f'record {task}', unit='episode', disable=not progress)
        for i in bar:
            seed = first_seed + i
            variation = seed % count
            path = out / bag_name(task, variation, seed, variant)
            results.append(run_expert_episode(cell, task, variation, seed, variant=variant,
                                              bag=path, orbit=orbit))
            bar.set_postfix(success=f'{sum(r.success for r in results)}/{len(results)}')
    finally:
        if own:
            cell.close()
    return results
