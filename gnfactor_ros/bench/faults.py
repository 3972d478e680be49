"""`gnfactor bench faults`: the faults of issue 13 injected for real, one table row each.

A case is a small function of a FaultEnv returning (observed, passed); `@fault` names it, says
what is expected and bounds it with a timeout, and FaultCase.run returns the row (case,
expected, observed, passed). Where the fault is about nodes, the case starts real node
processes (gnfactor_ros.launch: the launcher's own command lines and environment) on a private
ROS_DOMAIN_ID and talks to them over DDS through a Probe (gnfactor_ros.ros.probe); where it is
about a validator, it calls the validator on the bad input. The cases live in:

- faults_processes: the launcher and node processes (signals, parameters, bags, cwd, waiting);
- faults_nodes: the executor and stand-in, and camera_ingest, over DDS (shared rigs);
- faults_inputs: the validators (grids, the stand-in's rules, bags, --set, checkpoints).

Timeouts: every wait is bounded (FaultEnv.wait), and a case still running at its timeout_s is
interrupted by SIGALRM (main thread only), raised as CaseTimeout: a BaseException, so the
broad `except Exception` of the code under test cannot swallow it. What a case starts (nodes,
probes) is closed after it, outside the alarm, so a timeout never leaves a node running; the
rigs several cases share are closed at the end of the run. Nodes are started from the main
thread: their parent-death signal (launch.process) fires when the thread that forked exits.
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
import time
from pathlib import Path

from gnfactor_ros.bench import faults_inputs, faults_nodes, faults_processes
from gnfactor_ros.bench.fault_case import COLUMNS, Fault, FaultCase, FaultEnv, ORDER

LOG = logging.getLogger(__name__)


def all_cases() -> list[FaultCase]:
    """Every case, in the order of the issue's items (the original probe's cases after)."""
    order = {name: index for index, name in enumerate(ORDER)}
    cases = [*faults_processes.CASES, *faults_nodes.CASES, *faults_inputs.CASES]
    return sorted(cases, key=lambda c: order.get(c.case.split(':')[0], len(order)))


def _matches(case: FaultCase, word: str) -> bool:
    """An item ('2', '2:', 'probe') selects its cases; any other word is looked up in names."""
    item = case.case.split(':')[0]
    if word.rstrip(':') in ORDER:
        return item == word.rstrip(':')
    return word.lower() in case.case.lower()


def select(cases: list[FaultCase], words: list[str]) -> list[FaultCase]:
    """The cases of any of `words` (all when none); ValueError when none matches."""
    if not words:
        return cases
    chosen = [c for c in cases if any(_matches(c, w) for w in words)]
    if not chosen:
        raise ValueError(f'fault cases {words}: none matches (cases: '
                         + '; '.join(c.case for c in cases) + ')')
    return chosen


def run_faults(cases: list[FaultCase], *, work: Path | None = None) -> list[Fault]:
    """Run the cases one after the other (in a temporary folder unless `work`)."""
    with contextlib.ExitStack() as stack:
        if work is None:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(
                prefix='gnfactor_faults_')))
        folder = Path(work)
        folder.mkdir(parents=True, exist_ok=True)
        env = FaultEnv(folder)
        results = []
        try:
            for case in cases:
                start = time.monotonic()
                results.append(case.run(env))
                row = results[-1]
                LOG.info('%s %s (%.1f s): %s', 'PASS' if row.passed else 'FAIL', row.case,
                         time.monotonic() - start, row.observed)
        finally:
            env.close()
    return results


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def markdown_table(results: list[Fault]) -> str:
    lines = ['| ' + ' | '.join(COLUMNS) + ' |', '|---|---|---|:-:|']
    lines += [f'| {_cell(r.case)} | {_cell(r.expected)} | {_cell(r.observed)} | '
              f'{"yes" if r.passed else "NO"} |' for r in results]
    return '\n'.join(lines)


def count_line(results: list[Fault]) -> str:
    return f'{sum(r.passed for r in results)} of {len(results)} pass'
