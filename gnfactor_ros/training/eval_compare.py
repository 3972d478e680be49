"""Two evaluations of the same episodes, compared episode by episode (paired).

Two decodings of one checkpoint, or two checkpoints, run on the same layouts: most episodes end
the same way under both, so the seeds' spread overstates how uncertain their difference is. The
paired comparison counts the episodes only one of them solved and tests those discordant pairs
with the exact McNemar test (two-sided binomial, p = 0.5): under "no difference", each
discordant episode is a fair coin.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

from gnfactor_ros.training.eval_report import ALL, EvalResults, EpisodeRecord


@dataclass(frozen=True)
class PairedRow:
    """One (variant, task) or (variant, 'all') comparison of `first` against `second`."""

    variant: str
    task: str
    episodes: int
    first_successes: int
    second_successes: int
    only_first: int                       # episodes only the first solved
    only_second: int
    p_value: float                        # exact two-sided McNemar on the discordant pairs
    first_forced: int
    second_forced: int
    first_refused_episodes: int           # episodes with at least one refused keyframe
    second_refused_episodes: int


def mcnemar_exact_p(only_first: int, only_second: int) -> float:
    """Two-sided exact p of the discordant counts under p = 0.5 (1.0 when there are none)."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(comb(n, i) for i in range(min(only_first, only_second) + 1))
    return min(1.0, 2.0 * tail / 2 ** n)


def _key(record: EpisodeRecord) -> tuple:
    return (record.variant, record.task, record.seed, record.episode_seed, record.variation)


def _row(variant: str, task: str, pairs: list[tuple[EpisodeRecord, EpisodeRecord]]) -> PairedRow:
    only_first = sum(a.success and not b.success for a, b in pairs)
    only_second = sum(b.success and not a.success for a, b in pairs)
    return PairedRow(variant, task, len(pairs), sum(a.success for a, _ in pairs),
                     sum(b.success for _, b in pairs), only_first, only_second,
                     mcnemar_exact_p(only_first, only_second),
                     sum(a.forced for a, _ in pairs), sum(b.forced for _, b in pairs),
                     sum(a.refusals > 0 for a, _ in pairs), sum(b.refusals > 0 for _, b in pairs))


def paired_comparison(first: EvalResults, second: EvalResults) -> list[PairedRow]:
    """Rows per variant: every task, then 'all'. Both must hold exactly the same episodes
    (variant, task, seed, layout seed, variation), else ValueError naming the difference."""
    a = {_key(r): r for r in first.records}
    b = {_key(r): r for r in second.records}
    if a.keys() != b.keys():
        missing, extra = sorted(a.keys() - b.keys()), sorted(b.keys() - a.keys())
        raise ValueError(f'the evaluations cover different episodes: {len(missing)} only in the '
                         f'first (e.g. {missing[:2]}), {len(extra)} only in the second (e.g. '
                         f'{extra[:2]}); expected the same (variant, task, seed, layout seed, '
                         'variation) in both')
    rows = []
    for variant in first.variants():
        mine = [(a[k], b[k]) for k in a if k[0] == variant]
        for task in first.tasks():
            pairs = [(x, y) for x, y in mine if x.task == task]
            if pairs:
                rows.append(_row(variant, task, pairs))
        rows.append(_row(variant, ALL, mine))
    return rows


def paired_markdown(rows: list[PairedRow], first_name: str, second_name: str) -> str:
    """A table of the rows: successes, discordant episodes, p, forced and refused episodes."""
    lines = [f'Paired on the same episodes: A = {first_name}, B = {second_name}. Only A / only '
             'B: episodes one of them solved; p: exact McNemar test on those.', '',
             '| variant | task | episodes | A solved | B solved | only A | only B | p | '
             'forced A / B | episodes with refusals A / B |',
             '|---|---|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in rows:
        task = f'**{r.task}**' if r.task == ALL else r.task
        lines.append(f'| {r.variant} | {task} | {r.episodes} | {r.first_successes} | '
                     f'{r.second_successes} | {r.only_first} | {r.only_second} | '
                     f'{r.p_value:.3f} | {r.first_forced} / {r.second_forced} | '
                     f'{r.first_refused_episodes} / {r.second_refused_episodes} |')
    return '\n'.join(lines) + '\n'
