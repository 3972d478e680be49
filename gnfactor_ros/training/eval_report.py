"""Evaluation results: episode records, per-task success over seeds, markdown / YAML / JSON / PNG.

Success of a task under one seed is the fraction of its episodes that succeeded; the table gives
the mean and the standard deviation of that fraction over the seeds (population std, ddof=0:
the seeds run are the whole set reported, and one seed gives std 0 rather than NaN). The 'all'
row averages the tasks with equal weight within each seed first, then over the seeds.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

ALL = 'all'
# The simulated arm is kinematic and infinitely strong, so a keyframe inside a cabinet drives the
# hand through it (and can drag a drawer open from inside). A real arm stops at the surface. An
# episode whose arm went deeper than this into anything fails, whatever the task check says. The
# scripted experts' deepest contact is 5.4 mm (fingers squeezing a grasped handle or block).
FORCED_CONTACT_M = 0.02


@dataclass(frozen=True)
class EpisodeRecord:
    """One closed-loop episode."""

    task: str
    variation: int
    variant: str
    seed: int                             # evaluation seed (the mean/std is over these)
    episode_seed: int                     # the cell's layout seed
    success: bool
    steps: int                            # keyframe steps used (the limit when it failed)
    refusals: int                         # refused plans (wasted steps)
    refusal_reasons: tuple[str, ...] = ()
    penetration_mm: float = 0.0           # deepest arm contact over the episode
    forced: bool = False                  # ended (failed) by a contact through an object


@dataclass(frozen=True)
class SuccessRow:
    """One (variant, task) cell of the table."""

    variant: str
    task: str
    episodes: int
    per_seed: dict[int, float]            # seed -> success rate in [0, 1]
    mean: float
    std: float
    steps_mean: float
    refusals: int
    forced: int = 0                       # episodes ended by a contact through an object


@dataclass(frozen=True)
class EvalResults:
    records: tuple[EpisodeRecord, ...]
    max_steps: int = 25

    def variants(self) -> list[str]:
        return list(dict.fromkeys(r.variant for r in self.records))

    def tasks(self) -> list[str]:
        return list(dict.fromkeys(r.task for r in self.records))

    def summary(self) -> list[SuccessRow]:
        """Rows per variant: every task, then the 'all' row."""
        rows = []
        for variant in self.variants():
            mine = [r for r in self.records if r.variant == variant]
            seeds = sorted({r.seed for r in mine})
            task_rows = [_row(variant, task, [r for r in mine if r.task == task], seeds)
                         for task in self.tasks()]
            task_rows = [row for row in task_rows if row.episodes]
            # 'all': the equal-weight task mean within each seed, then over the seeds.
            per_seed = {s: float(np.mean([row.per_seed[s] for row in task_rows
                                          if s in row.per_seed])) for s in seeds}
            values = np.array(list(per_seed.values()))
            rows += task_rows
            rows.append(SuccessRow(variant, ALL, len(mine), per_seed, float(values.mean()),
                                   float(values.std()),
                                   float(np.mean([r.steps for r in mine])),
                                   sum(r.refusals for r in mine),
                                   sum(r.forced for r in mine)))
        return rows

    @classmethod
    def from_dict(cls, data: dict) -> 'EvalResults':
        """The inverse of to_dict (results.json / results.yaml as write_report wrote them)."""
        records = tuple(EpisodeRecord(**dict(r, refusal_reasons=tuple(r['refusal_reasons'])))
                        for r in data['episodes'])
        return cls(records, max_steps=int(data['max_steps']))

    def to_dict(self) -> dict:
        return {'max_steps': self.max_steps,
                'summary': [asdict(row) for row in self.summary()],
                'episodes': [dict(asdict(r), refusal_reasons=list(r.refusal_reasons))
                             for r in self.records]}


def _row(variant: str, task: str, records: list[EpisodeRecord], seeds: list[int]) -> SuccessRow:
    per_seed = {s: float(np.mean([r.success for r in records if r.seed == s]))
                for s in seeds if any(r.seed == s for r in records)}
    values = np.array(list(per_seed.values())) if per_seed else np.zeros(1)
    return SuccessRow(variant, task, len(records), per_seed, float(values.mean()),
                      float(values.std()),
                      float(np.mean([r.steps for r in records])) if records else 0.0,
                      sum(r.refusals for r in records), sum(r.forced for r in records))


def markdown(results: EvalResults, *, title: str = 'Closed-loop evaluation',
             offline: dict | None = None) -> str:
    """The success table (task x variant, mean ± std over seeds, %), details, offline metrics."""
    rows = results.summary()
    variants = results.variants()
    cell = {(r.variant, r.task): r for r in rows}
    seeds = sorted({r.seed for r in results.records})
    lines = [f'# {title}', '',
             f'Success rate (%), mean ± std over seeds {seeds}; episodes per task and seed: '
             f'{_episodes_per_seed(results)}; at most {results.max_steps} keyframe steps '
             "(more where the episode's expert needs more: evaluate.episode_step_limit).", '',
             '| task | ' + ' | '.join(variants) + ' |',
             '|---|' + '---:|' * len(variants)]
    for task in [*results.tasks(), ALL]:
        values = [cell.get((v, task)) for v in variants]
        lines.append(f'| {task} | ' + ' | '.join(
            f'{100 * r.mean:.1f} ± {100 * r.std:.1f}' if r else '-' for r in values) + ' |')
    lines += ['', 'Refusals: keyframes the planner refused (wasted steps). Forced: episodes '
              f'ended as failures when the arm went more than {1000 * FORCED_CONTACT_M:.0f} mm '
              'into something (the simulated arm cannot be stopped; a real one would be).', '',
              '| variant | task | episodes | success per seed (%) | mean steps | refusals '
              '| forced |', '|---|---|---:|---|---:|---:|---:|']
    for r in rows:
        per_seed = ', '.join(f'{100 * v:.0f}' for v in r.per_seed.values())
        lines.append(f'| {r.variant} | {r.task} | {r.episodes} | {per_seed} | '
                     f'{r.steps_mean:.1f} | {r.refusals} | {r.forced} |')
    if offline:
        lines += ['', '## Offline keyframe metrics (held-out bags)', '',
                  '| task | steps | translation error median (cm) | rotation accuracy (5° bins) '
                  '| gripper accuracy |', '|---|---:|---:|---:|---:|']
        for r in [*offline.get('per_task', []), offline.get('all', {})]:
            if r.get('answered'):
                lines.append(f"| {r['task']} | {r['answered']} | {r['translation_cm_median']} "
                             f"| {100 * r['rotation_accuracy']:.1f}% "
                             f"| {100 * r['gripper_accuracy']:.1f}% |")
    return '\n'.join(lines) + '\n'


def _episodes_per_seed(results: EvalResults) -> int:
    counts: dict[tuple, int] = {}
    for r in results.records:
        key = (r.variant, r.task, r.seed)
        counts[key] = counts.get(key, 0) + 1
    return max(counts.values()) if counts else 0


def plot_success(results: EvalResults, path: Path, *, title: str = '') -> Path:
    """Bar chart: success per task (and all), one bar per variant, std over seeds as errors."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    cell = {(r.variant, r.task): r for r in results.summary()}
    tasks, variants = [*results.tasks(), ALL], results.variants()
    width = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(tasks)), 4.0))
    x = np.arange(len(tasks))
    for i, variant in enumerate(variants):
        rows = [cell.get((variant, t)) for t in tasks]
        ax.bar(x + (i - (len(variants) - 1) / 2) * width,
               [100 * r.mean if r else 0 for r in rows], width,
               yerr=[100 * r.std if r else 0 for r in rows], capsize=3, label=variant)
    ax.set_xticks(x, tasks, rotation=20, ha='right')
    ax.set_ylim(0, 105)
    ax.set_ylabel('success (%)')
    ax.set_title(title or 'closed-loop success per task (mean ± std over seeds)')
    ax.legend(title='variant', fontsize=8)
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(results: EvalResults, out: Path, *, title: str = 'Closed-loop evaluation',
                 offline: dict | None = None, extra: dict | None = None) -> dict[str, Path]:
    """results.md, results.yaml, results.json and success.png in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = dict(extra or {}, **results.to_dict())
    if offline is not None:
        data['offline'] = offline
    paths = {'md': out / 'results.md', 'yaml': out / 'results.yaml',
             'json': out / 'results.json', 'png': out / 'success.png'}
    paths['md'].write_text(markdown(results, title=title, offline=offline))
    paths['yaml'].write_text(yaml.safe_dump(data, sort_keys=False))
    paths['json'].write_text(json.dumps(data, indent=1))
    plot_success(results, paths['png'], title=title)
    return paths
