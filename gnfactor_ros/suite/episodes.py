"""The episode runner of the step protocol (data/protocol.py), without rclpy.

StepSequencer is the core both runners share: it asks for step k of episode e (a latched
StepRequest), decides which MotionStatus ends that step, and when a step that got no word for
`step_timeout_s` counts as failed (a dead policy must not hang the suite; a restarted one
answers the latched request). A step ends with the first FINISHED status of the outstanding
(episode, step), except a 'rejected'/'duplicate_step' one (that answers a repeated keyframe,
not the step, which the first keyframe's own status ends). 'executing' restarts the timeout.
- SceneEpisodes (xarm7_sim with a scene): runs a list of simulated episodes on a LiveCell;
  after every ended step it checks the task's success; success or step + 1 >= max_steps ends
  the episode (/sim/episode), otherwise it requests step + 1 observing after the latest frame.
- CellEpisodes (the executor's `request_steps`, a real cell): no success check; an episode
  starts with each new /instruction once joint states arrived and ends after max_steps.
All times are integer nanoseconds of the node's clock.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from gnfactor_ros.data.protocol import MotionStatus, STEP_REQUEST, StepRequest

Messages = list[tuple[str, object]]


@dataclass(frozen=True)
class EpisodeSpec:
    task: str
    variation: int
    seed: int
    variant: str = 'train'


def episode_plan(tasks: tuple[str, ...], variations: tuple[int, ...], episodes_per_task: int,
                 seed: int, variant: str, variation_counts: dict[str, int]) -> list[EpisodeSpec]:
    """Episodes task by task, seeds seed, seed + 1, ...; variations: () cycles each task's
    (seed % count, like `gnfactor sim record`), one value is used for all, else one per task."""
    if episodes_per_task < 1:
        raise ValueError(f'episodes_per_task={episodes_per_task}: expected >= 1')
    if len(variations) not in (0, 1, len(tasks)):
        raise ValueError(f'variations={list(variations)}: expected [], one value or one per '
                         f'task ({len(tasks)})')
    specs = []
    for index, task in enumerate(tasks):
        count = variation_counts[task]
        for i in range(episodes_per_task):
            s = seed + i
            v = (s % count if not variations
                 else variations[0] if len(variations) == 1 else variations[index])
            if not 0 <= v < count:
                raise ValueError(f'variation {v} of {task}: expected 0..{count - 1}')
            specs.append(EpisodeSpec(task, v, s, variant))
    return specs


@dataclass
class EpisodeTally:
    """What happened to the steps of one episode."""

    steps: int = 0                         # ended steps, timeouts included
    refusals: int = 0
    rejections: int = 0
    stops: int = 0
    timeouts: int = 0
    outcomes: list[str] = field(default_factory=list)   # 'done', 'refused:unreachable', ...


class StepSequencer:
    """Outstanding request, which status ends it, timeouts (see the module docstring)."""

    def __init__(self, *, max_steps: int, step_timeout_s: float) -> None:
        if max_steps < 1 or not step_timeout_s > 0:
            raise ValueError(f'max_steps={max_steps}, step_timeout_s={step_timeout_s}: '
                             'expected >= 1 and > 0')
        self.max_steps = max_steps
        self.timeout_ns = int(step_timeout_s * 1e9)
        self.episode = -1
        self.request: StepRequest | None = None
        self.tally = EpisodeTally()
        self._deadline = 0

    def begin(self, episode: int, now_ns: int, observe_after_ns: int) -> StepRequest:
        """Step 0 of a new episode."""
        self.episode, self.tally = episode, EpisodeTally()
        return self._ask(0, now_ns, observe_after_ns)

    def _ask(self, step: int, now_ns: int, observe_after_ns: int) -> StepRequest:
        self.request = StepRequest(self.episode, step, int(observe_after_ns))
        self._deadline = now_ns + self.timeout_ns
        return self.request

    def ends_step(self, status: MotionStatus, now_ns: int) -> bool:
        """Whether status ends the outstanding step (and count it)."""
        r = self.request
        if r is None or (status.episode, status.step) != (r.episode, r.step):
            return False
        if status.state == 'executing':
            self._deadline = now_ns + self.timeout_ns
            return False
        if status.state == 'rejected' and status.reason == 'duplicate_step':
            return False
        t = self.tally
        t.refusals += status.state == 'refused'
        t.rejections += status.state == 'rejected'
        t.stops += status.state == 'stopped'
        t.outcomes.append(status.state + (f':{status.reason}' if status.reason else ''))
        return self._end()

    def timed_out(self, now_ns: int) -> bool:
        """Whether the outstanding step got no word for step_timeout_s (it then ends, failed)."""
        if self.request is None or now_ns < self._deadline:
            return False
        self.tally.timeouts += 1
        self.tally.outcomes.append('timeout')
        return self._end()

    def _end(self) -> bool:
        self.tally.steps += 1
        return True

    def next(self, success: bool, now_ns: int, observe_after_ns: int) -> StepRequest | None:
        """After an ended step: the next request, or None when the episode is over."""
        step = self.request.step + 1
        if success or step >= self.max_steps:
            self.request = None
            return None
        return self._ask(step, now_ns, observe_after_ns)


class SceneEpisodes:
    """Runs simulated episodes on a LiveCell (sim/live.py) and scores them."""

    def __init__(self, live: object, specs: list[EpisodeSpec], *, max_steps: int,
                 step_timeout_s: float) -> None:
        if not specs:
            raise ValueError('no episodes to run: expected at least one task')
        self.live = live
        self.specs = specs
        self.sequencer = StepSequencer(max_steps=max_steps, step_timeout_s=step_timeout_s)
        self.records: list[dict] = []
        self.index = -1
        self.done = False
        self._start_ns = 0

    def start(self, now_ns: int) -> Messages:
        """Reset the next episode: its latched topics, first frame and step 0's request."""
        self.index += 1
        spec = self.specs[self.index]
        out = self.live.reset(spec.task, spec.variation, spec.seed, spec.variant, now_ns)
        self._start_ns = self.live.stamp_ns
        self._expert = self.live.cell.expert_keyframes()
        first = self.live.last_frame_ns if self.live.last_frame_ns is not None else now_ns
        request = self.sequencer.begin(self.index, now_ns, first - 1)
        return out + [(STEP_REQUEST, request.to_msg())]

    def tick(self, now_ns: int) -> Messages:
        if self.done:
            return []
        out = self.live.advance(now_ns)
        if self.sequencer.timed_out(now_ns):
            out += self._after_step(now_ns)
        return out

    def on_status(self, status: MotionStatus, now_ns: int) -> Messages:
        if self.done or not self.sequencer.ends_step(status, now_ns):
            return []
        return self._after_step(now_ns)

    def _after_step(self, now_ns: int) -> Messages:
        out = self.live.advance(now_ns) + self.live.rest()
        success = bool(self.live.cell.success())
        latest = self.live.last_frame_ns if self.live.last_frame_ns is not None else now_ns
        request = self.sequencer.next(success, now_ns, latest)
        if request is not None:
            return out + [(STEP_REQUEST, request.to_msg())]
        out += self.live.finish(self._summary(success))
        if self.index + 1 < len(self.specs):
            return out + self.start(now_ns)
        self.done = True
        return out

    def _summary(self, success: bool) -> dict:
        from gnfactor_ros.sim.recorder import keyframe_dict   # MuJoCo only where a cell runs
        spec, tally = self.specs[self.index], self.sequencer.tally
        summary = {'task': spec.task, 'variation': spec.variation, 'variant': spec.variant,
                   'seed': spec.seed, 'instruction': self.live.cell.instruction,
                   'success': success,
                   'duration_s': round((self.live.stamp_ns - self._start_ns) * 1e-9, 3),
                   'camera_frames': self.live.frames,
                   'expert_keyframes': [keyframe_dict(k) for k in self._expert],
                   'episode': self.index, **asdict(tally)}
        self.records.append(summary)
        return summary

    def results(self) -> dict:
        """The results file: every episode and the success rate per task."""
        return results_summary(self.records)


def results_summary(records: list[dict]) -> dict:
    keys = ('episode', 'task', 'variation', 'variant', 'seed', 'success', 'steps', 'refusals',
            'rejections', 'stops', 'timeouts', 'outcomes')
    tasks = sorted({r['task'] for r in records})
    rate = {t: sum(r['success'] for r in records if r['task'] == t)
            / sum(r['task'] == t for r in records) for t in tasks}
    return {'episodes': [{k: r[k] for k in keys} for r in records],
            'success_rate': {t: round(v, 4) for t, v in rate.items()},
            'overall_success_rate': round(sum(r['success'] for r in records)
                                          / max(1, len(records)), 4)}


class CellEpisodes:
    """The executor's `request_steps` runner for a real cell (no success check)."""

    def __init__(self, *, max_steps: int, step_timeout_s: float) -> None:
        self.sequencer = StepSequencer(max_steps=max_steps, step_timeout_s=step_timeout_s)
        self.instructions = 0            # /instruction messages seen
        self.ready = False               # joint states arrived
        self._started = -1               # the episode index last started

    def _maybe_start(self, now_ns: int) -> StepRequest | None:
        episode = self.instructions - 1
        if not self.ready or episode < 0 or episode == self._started:
            return None
        self._started = episode
        return self.sequencer.begin(episode, now_ns, now_ns)

    def on_instruction(self, now_ns: int) -> StepRequest | None:
        """A new instruction: the next episode (step 0), once joint states are there."""
        self.instructions += 1
        return self._maybe_start(now_ns)

    def on_joint_states(self, now_ns: int) -> StepRequest | None:
        self.ready = True
        return self._maybe_start(now_ns)

    def on_status(self, status: MotionStatus, now_ns: int) -> StepRequest | None:
        if not self.sequencer.ends_step(status, now_ns):
            return None
        return self.sequencer.next(False, now_ns, now_ns)

    def tick(self, now_ns: int) -> StepRequest | None:
        if not self.sequencer.timed_out(now_ns):
            return None
        return self.sequencer.next(False, now_ns, now_ns)
