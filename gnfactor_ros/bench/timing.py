"""Timing helpers for benchmarks: medians of repeated runs and markdown tables.

This machine is noisy, so every number is a median over repeats after a warm-up, and every
benchmark row is paired with a reference measured in the same run (report ratios, not absolutes).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import torch


@dataclass(frozen=True)
class BenchSettings:
    """How much to run. `quick` shrinks everything to check the suite works (tests, CI)."""

    configs: tuple[str, ...] = ('paper', 'cpu')
    repeats: int = 5
    slow_repeats: int = 3              # paper-config training steps and the plain reference
    quick: bool = False
    device: str = 'cpu'


@dataclass(frozen=True)
class Timing:
    median_s: float
    min_s: float
    repeats: int
    p95_s: float | None = None


def timing_of(samples_s: list[float]) -> Timing:
    """Median, min and 95th percentile of measured samples (seconds)."""
    if not samples_s:
        raise ValueError('timing_of: expected at least one sample')
    ordered = sorted(samples_s)
    p95 = ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]
    return Timing(median_s=statistics.median(ordered), min_s=ordered[0], repeats=len(ordered),
                  p95_s=p95)


def measure(fn: Callable[[], object], *, repeats: int, warmup: int = 1) -> Timing:
    """Median wall time of fn() over `repeats` runs after `warmup` untimed runs."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        samples.append(time.perf_counter() - start)
    return Timing(median_s=statistics.median(samples), min_s=min(samples), repeats=repeats)


def measure_round_robin(fns: Sequence[Callable[[], object]], *, repeats: int,
                        warmup: int = 1) -> list[Timing]:
    """Medians of each fn() with all of them run in turn `repeats` times: on a loaded machine
    they all see the same load (measure_interleaved for more than two)."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    samples: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, times in zip(fns, samples):
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            start = time.perf_counter()
            fn()
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            times.append(time.perf_counter() - start)
    return [timing_of(times) for times in samples]


def measure_interleaved(first: Callable[[], object], second: Callable[[], object], *,
                        repeats: int, warmup: int = 1) -> tuple[Timing, Timing]:
    """Medians of first() and second() run alternately: on a loaded machine both see the same
    load, so their ratio means more than two back-to-back medians."""
    for _ in range(warmup):
        first()
        second()
    samples: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, times in zip((first, second), samples):
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            start = time.perf_counter()
            fn()
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            times.append(time.perf_counter() - start)
    return timing_of(samples[0]), timing_of(samples[1])


@dataclass(frozen=True)
class Row:
    """One benchmark line: a case, its reference, and what the ratio means."""

    group: str
    case: str
    value: Timing
    reference_name: str
    reference: Timing | None
    note: str = ''
    ratio_override: float | None = None   # for rows whose ratio is not a speed-up (see note)

    @property
    def ratio(self) -> float | None:
        """Speed-up over the reference (> 1 = faster), unless the row sets its own ratio."""
        if self.ratio_override is not None:
            return self.ratio_override
        return None if self.reference is None else self.reference.median_s / self.value.median_s


def markdown_table(rows: list[Row]) -> str:
    lines = ['| group | case | median (ms) | reference | ref median (ms) | ratio | note |',
             '|---|---|---:|---|---:|---:|---|']
    for row in rows:
        ref = f'{row.reference.median_s * 1e3:.1f}' if row.reference else '-'
        speedup = f'{row.ratio:.2f}x' if row.ratio is not None else '-'
        lines.append(f'| {row.group} | {row.case} | {row.value.median_s * 1e3:.1f} | '
                     f'{row.reference_name} | {ref} | {speedup} | {row.note} |')
    return '\n'.join(lines)
