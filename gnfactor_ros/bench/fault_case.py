"""The fault suite's case machinery: a case, its environment and its timeout (bench/faults.py
runs them; faults_processes, faults_nodes and faults_inputs define them).

A case is a small function of a FaultEnv returning (observed, passed); `@fault` names it, says
what is expected and bounds it with a timeout, and FaultCase.run returns the row (case,
expected, observed, passed). Every wait is bounded (FaultEnv.wait), and a case still running at
its timeout_s is interrupted by SIGALRM (main thread only), raised as CaseTimeout: a
BaseException, so the broad `except Exception` of the code under test cannot swallow it.
"""

from __future__ import annotations

import itertools
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NamedTuple

from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment

LOG = logging.getLogger(__name__)
COLUMNS = ('case', 'expected', 'observed', 'pass')
# A case's name starts with the issue item it checks ('7: ...'), or 'probe: ' for the faults
# that already passed in the original probe; the table follows this order.
ORDER = tuple(str(item) for item in range(1, 13)) + ('probe',)
POLL_S = 0.05


class Fault(NamedTuple):
    """One row of the table: (case, expected, observed, passed)."""

    case: str
    expected: str
    observed: str
    passed: bool


class CaseFailed(Exception):
    """A wait ran out or a node died: the text is the observation."""


class CaseTimeout(BaseException):
    """The case ran past its timeout_s (SIGALRM)."""


class _alarm:
    """Raise CaseTimeout in the main thread after `seconds`; elsewhere only the waits bound."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self._armed = threading.current_thread() is threading.main_thread()

    def __enter__(self) -> None:
        if self._armed:
            self._saved = signal.signal(signal.SIGALRM, self._fire)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc: object) -> None:
        if self._armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._saved)

    @staticmethod
    def _fire(signum: int, frame: object) -> None:
        raise CaseTimeout


@dataclass(frozen=True)
class FaultCase:
    """A fault, what should happen, and the check that injects it and observes."""

    case: str
    expected: str
    check: Callable[[FaultEnv], tuple[str, bool]]
    timeout_s: float

    def run(self, env: FaultEnv) -> Fault:
        """(case, expected, observed, passed); a timeout or an error is a failed row."""
        env.doing = 'starting'
        try:
            with _alarm(self.timeout_s):
                observed, passed = self.check(env)
        except CaseTimeout:
            observed, passed = f'timed out after {self.timeout_s:g} s ({env.doing})', False
        except CaseFailed as failed:
            observed, passed = str(failed), False
        except Exception as error:           # noqa: BLE001 - any error is this case's failure
            observed, passed = f'{type(error).__name__}: {error}', False
        finally:
            env.end_case()
        return Fault(self.case, self.expected, _one_line(observed), bool(passed))


def fault(case: str, expected: str, *,
          timeout_s: float = 60.0) -> Callable[[Callable[[FaultEnv], tuple[str, bool]]],
                                               FaultCase]:
    """Decorator: the function (env) -> (observed, passed) becomes a FaultCase."""
    def wrap(check: Callable[[FaultEnv], tuple[str, bool]]) -> FaultCase:
        return FaultCase(case, expected, check, timeout_s)
    return wrap


class _Scope:
    """Things to close, last opened first; a failing close does not stop the others."""

    def __init__(self) -> None:
        self._closers: list[Callable[[], object]] = []

    def add(self, closer: Callable[[], object]) -> None:
        self._closers.append(closer)

    def close(self) -> None:
        while self._closers:
            closer = self._closers.pop()
            try:
                closer()
            except Exception:                # noqa: BLE001 - keep closing the rest
                LOG.exception('closing a fault case resource failed')


class FaultEnv:
    """Folders, ROS domains, node processes, probes and bounded waits for the cases."""

    def __init__(self, work: Path) -> None:
        self.work = Path(work)
        self.doing = ''                           # what the case was doing (for a timeout)
        self._names = itertools.count()
        # Domain ids of this process's own (tests use the same rule with another stride).
        self._domains = itertools.count(1 + (os.getpid() * 31) % 200)
        self._case = _Scope()
        self._shared = _Scope()
        self._scope = self._case
        self._rigs: dict[str, Any] = {}

    # -- resources ---------------------------------------------------------------------------
    def folder(self, name: str) -> Path:
        path = self.work / f'{next(self._names):02d}_{name}'
        path.mkdir(parents=True)
        return path

    def domain_id(self) -> int:
        return 1 + (next(self._domains) - 1) % 232

    def on_close(self, closer: Callable[[], object]) -> None:
        """Close this after the case (or, inside a rig factory, after the run)."""
        self._scope.add(closer)

    def node(self, node: str, domain_id: int, *, extra_args: tuple[str, ...] = (),
             params_file: Path | None = None, **params: object) -> NodeProcess:
        """A node process as the launcher starts it (`python -P -m ...`), closed after."""
        command = node_command(node, params=params, params_file=params_file) + list(extra_args)
        process = NodeProcess(node, command, ros_environment(domain_id, self.work / 'ros_log'))
        self.on_close(process.stop)
        return process

    def probe(self, domain_id: int, name: str = 'fault_probe') -> Any:
        """A Probe on `domain_id` (rclpy reads the domain from the environment at init)."""
        from gnfactor_ros.ros.probe import Probe
        saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_LOG_DIR')}
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        os.environ['ROS_LOG_DIR'] = str(self.work / 'ros_log')
        try:
            probe = Probe(name)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
        self.on_close(probe.close)
        return probe

    def rig(self, name: str, factory: Callable[[FaultEnv], Any]) -> Any:
        """A rig several cases share, built on first use; a failed start fails them all."""
        if name not in self._rigs:
            self._scope = self._shared
            try:
                self._rigs[name] = factory(self)
            except BaseException as error:
                self._rigs[name] = CaseFailed(f'the {name} rig did not start: '
                                              f'{_one_line(str(error)) or type(error).__name__}')
                raise
            finally:
                self._scope = self._case
        rig = self._rigs[name]
        if isinstance(rig, CaseFailed):
            raise rig
        return rig

    def end_case(self) -> None:
        self._case.close()

    def close(self) -> None:
        self._case.close()
        self._shared.close()

    # -- waiting -----------------------------------------------------------------------------
    def wait(self, condition: Callable[[], object], timeout_s: float, what: str,
             processes: tuple[NodeProcess, ...] = ()) -> Any:
        """Poll until condition() is truthy (its value); CaseFailed on timeout or a node exit."""
        self.doing = f'waiting for {what}'
        deadline = time.monotonic() + timeout_s
        while True:
            value = condition()
            if value:
                return value
            for process in processes:
                if process.poll() is not None:
                    last = process.lines[-1] if process.lines else ''
                    raise CaseFailed(f'{process.label} exited with {process.poll()} while '
                                     f'waiting for {what}: {last[-200:]}')
            if time.monotonic() > deadline:
                raise CaseFailed(f'no {what} within {timeout_s:g} s')
            time.sleep(POLL_S)


def _one_line(text: str, limit: int = 400) -> str:
    text = ' '.join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + '...'
