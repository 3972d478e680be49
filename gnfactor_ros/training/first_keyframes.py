"""Where a policy's first keyframe goes: its instruction's target, another instruction's, or
elsewhere.

The first keyframe of an episode is where the instruction alone decides (which drawer, which
tap, which colour); later keyframes can follow the gripper. On the evaluation layouts, every
variation of each task is reset on the same layout and the policy's first keyframe is compared
with the scripted expert's for its own instruction and for every other instruction that scene
can follow (sim/demos.py instruction_alternatives: the other drawers of the cabinet, the other
tap, the other buttons and blocks present). Outcomes, with HIT_CM:
- 'target': within HIT_CM of its own instruction's first keyframe;
- 'other_instruction': within HIT_CM of another instruction's (the instruction not followed);
- 'elsewhere': neither (the right object missed, or a place no instruction names);
- 'refused': the policy refused the frame (no keyframe).
Measured on the shipped pair before instruction-contrastive samples: both sent every instruction
of a layout to the same drawer and the same tap (bench/RESULTS.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.demos import instruction_alternatives
from gnfactor_ros.sim.tasks import task_class

HIT_CM = 3.0
OUTCOMES = ('target', 'other_instruction', 'elsewhere', 'refused')


@dataclass(frozen=True)
class FirstKeyframeChoice:
    """One (task, layout, instruction): where the policy's first keyframe went."""

    task: str
    layout: int                       # the cell's layout seed
    variation: int
    instruction: str
    outcome: str                      # one of OUTCOMES
    error_cm: float                   # to its own instruction's first keyframe (nan: refused)
    nearest_other_cm: float           # to the nearest other instruction's (inf: none)


def first_keyframe_choices(policy, cell: SimCell, *, tasks: Sequence[str],
                           layouts: Sequence[int],
                           variations: Mapping[str, Sequence[int]] | None = None,
                           progress: bool = True) -> list[FirstKeyframeChoice]:
    """Every (task, layout, variation) first keyframe of `policy` (an EvalPolicy: reset, act).

    variations: per task, the variations to ask for (default all; e.g. demo_variations)."""
    if not tasks or not layouts:
        raise ValueError(f'first_keyframe_choices tasks={list(tasks)}, layouts={list(layouts)}: '
                         'expected at least one of each')
    jobs = [(task, layout, variation) for task in tasks for layout in layouts
            for variation in (variations or {}).get(task, range(len(task_class(task).variations)))]
    choices = []
    for task, layout, variation in tqdm(jobs, desc='first keyframes', disable=not progress):
        others = [np.asarray(a['first_keyframe']['position'])
                  for a in instruction_alternatives(cell, task, variation, layout)]
        observation = cell.reset(task, variation, layout)
        target = np.asarray(cell.expert_keyframes()[0].position)
        policy.reset(observation.instruction)
        try:
            action = policy.act(observation, 0)
        except Rejected:
            action = None
        if action is None:
            choices.append(FirstKeyframeChoice(task, layout, variation, observation.instruction,
                                               'refused', math.nan, math.inf))
            continue
        position = np.asarray(action.position, dtype=np.float64)
        error = 100.0 * float(np.linalg.norm(position - target))
        other = min((100.0 * float(np.linalg.norm(position - o)) for o in others),
                    default=math.inf)
        outcome = 'target' if error <= HIT_CM else (
            'other_instruction' if other <= HIT_CM else 'elsewhere')
        choices.append(FirstKeyframeChoice(task, layout, variation, observation.instruction,
                                           outcome, round(error, 2), round(other, 2)))
    return choices


def summarize(choices: Sequence[FirstKeyframeChoice]) -> dict[str, dict[str, float]]:
    """Per task and 'all': the count of each outcome, the share on target, the median error."""
    out = {}
    for task in sorted({c.task for c in choices}) + ['all']:
        rows = [c for c in choices if task in ('all', c.task)]
        counts = {o: sum(c.outcome == o for c in rows) for o in OUTCOMES}
        errors = [c.error_cm for c in rows if not math.isnan(c.error_cm)]
        out[task] = {**counts, 'n': len(rows),
                     'target_share': round(counts['target'] / len(rows), 3),
                     'median_error_cm': round(float(np.median(errors)), 2) if errors else None}
    return out


def choices_markdown(choices: Sequence[FirstKeyframeChoice], title: str) -> str:
    """The summary as a table: one row per task, then all."""
    summary = summarize(choices)
    lines = [f'## First keyframes: {title}', '',
             f'Within {HIT_CM:g} cm of its own instruction\'s first keyframe (target), of '
             'another instruction\'s of the same scene (other instruction), or neither.', '',
             '| task | n | target | other instruction | elsewhere | refused | median error |',
             '|---|---:|---:|---:|---:|---:|---:|']
    for task, s in summary.items():
        name = f'**{task}**' if task == 'all' else task
        lines.append(f"| {name} | {s['n']} | {s['target']} ({100 * s['target_share']:.0f}%) "
                     f"| {s['other_instruction']} | {s['elsewhere']} | {s['refused']} "
                     f"| {s['median_error_cm']} cm |")
    return '\n'.join(lines) + '\n'


def choices_json(choices: Sequence[FirstKeyframeChoice]) -> dict:
    """Summary and every choice; inf and nan distances as null (plain JSON)."""
    def finite(row: dict) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in row.items()}
    return {'hit_cm': HIT_CM, 'summary': summarize(choices),
            'choices': [finite(asdict(c)) for c in choices]}
