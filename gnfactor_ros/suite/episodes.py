"""The episode runner of the step protocol (data/protocol.py), without rclpy.

One runner for every closed-loop profile: EpisodeRunner is the executor's `request_steps`, on the
simulated cell exactly as on a real one. An episode starts with each new /instruction once joint
states arrived and a policy listens for step requests; the runner asks for step k of episode e
(a latched StepRequest observing after now), and StepSequencer decides which MotionStatus ends
that step and when a step that got no word for `step_timeout_s` counts as failed (a dead policy
must not hang the cell; a restarted one answers the latched request). A step ends with the first
FINISHED status of the outstanding (episode, step), except a 'rejected'/'duplicate_step' one
(that answers a repeated keyframe, not the step). 'executing' restarts the timeout.
Every start, ended step and end goes out as an EpisodeEvent on /gnfactor/episode.

With `judge_timeout_s` > 0 the runner waits, after each ended step, for a StepJudgement (did
the task succeed?) for up to that long: success ends the episode, otherwise the next step
follows (max_steps ends it). On the sim cell the judge is SimEpisodes, xarm7_sim's side: it
resets the cell for each planned episode (publishing its instruction, which starts the runner's
next episode), answers `step_ended` with the task's success check after the cell comes to rest,
records each `ended` and resets the next. A real cell has no judge by default (0) or an
operator's tool as one.
All times are integer nanoseconds of the node's clock.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from gnfactor_ros.data.protocol import (EPISODE, EpisodeEvent, MotionStatus, STEP_JUDGEMENT,
                                        STEP_REQUEST, StepJudgement, StepRequest)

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
    judge_timeouts: int = 0                # steps the judge said nothing about in time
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


class EpisodeRunner:
    """Episodes of the step protocol: requests, step ends, judgements, events (module doc)."""

    def __init__(self, *, max_steps: int, step_timeout_s: float,
                 judge_timeout_s: float = 0.0) -> None:
        if not judge_timeout_s >= 0:
            raise ValueError(f'judge_timeout_s={judge_timeout_s}: expected >= 0')
        self.sequencer = StepSequencer(max_steps=max_steps, step_timeout_s=step_timeout_s)
        self.judge_timeout_ns = int(judge_timeout_s * 1e9)
        self.instructions = 0            # /instruction messages seen
        self.ready = False               # joint states arrived
        self.policy_listening = False    # a subscriber on the step requests
        self.running = False
        self.ended: list[EpisodeEvent] = []
        self._started = -1               # the episode index last started
        self._judging: tuple[int, int, int] | None = None     # (episode, step, deadline_ns)

    def _maybe_start(self, now_ns: int) -> Messages:
        episode = self.instructions - 1
        if not (self.ready and self.policy_listening) or episode < 0 \
                or episode == self._started:
            return []
        out = self._end(False, 'new_instruction') if self.running else []
        self._started, self.running = episode, True
        request = self.sequencer.begin(episode, now_ns, now_ns)
        return out + [(EPISODE, EpisodeEvent('started', episode, 0).to_msg()),
                      (STEP_REQUEST, request.to_msg())]

    def on_instruction(self, now_ns: int) -> Messages:
        """A new instruction: the next episode (step 0), once joint states and a policy are
        there; an episode still running ends ('new_instruction')."""
        self.instructions += 1
        return self._maybe_start(now_ns)

    def on_joint_states(self, now_ns: int) -> Messages:
        self.ready = True
        return self._maybe_start(now_ns)

    def on_policy_listening(self, now_ns: int) -> Messages:
        self.policy_listening = True
        return self._maybe_start(now_ns)

    def on_status(self, status: MotionStatus, now_ns: int) -> Messages:
        if not self.running or self._judging is not None \
                or not self.sequencer.ends_step(status, now_ns):
            return []
        return self._step_ended(now_ns)

    def on_judgement(self, judgement: StepJudgement, now_ns: int) -> Messages:
        """The verdict on the step being judged (any other is stale and ignored)."""
        if self._judging is None or (judgement.episode, judgement.step) != self._judging[:2]:
            return []
        self._judging = None
        return self._next(judgement.success, now_ns)

    def abort(self, reason: str, now_ns: int) -> Messages:
        """End the running episode now as a failure, e.g. a collision stop (the in-process
        evaluator's forced-contact rule); nothing while none runs."""
        if not self.running:
            return []
        if not reason:
            raise ValueError("abort reason='': expected why the episode ends")
        return self._end(False, reason)

    def tick(self, now_ns: int) -> Messages:
        if self._judging is not None:
            if now_ns < self._judging[2]:
                return []
            self._judging = None
            self.sequencer.tally.judge_timeouts += 1
            return self._next(False, now_ns)
        if self.running and self.sequencer.timed_out(now_ns):
            return self._step_ended(now_ns)
        return []

    def _step_ended(self, now_ns: int) -> Messages:
        r = self.sequencer.request
        out = [(EPISODE, EpisodeEvent('step_ended', r.episode, r.step).to_msg())]
        if self.judge_timeout_ns > 0:
            self._judging = (r.episode, r.step, now_ns + self.judge_timeout_ns)
            return out
        return out + self._next(False, now_ns)

    def _next(self, success: bool, now_ns: int) -> Messages:
        step = self.sequencer.request.step
        request = self.sequencer.next(success, now_ns, now_ns)
        if request is not None:
            return [(STEP_REQUEST, request.to_msg())]
        return self._end(success, 'success' if success else 'max_steps', step)

    def _end(self, success: bool, reason: str, step: int | None = None) -> Messages:
        if step is None:                 # a new instruction: the step that was running
            step = self.sequencer.request.step if self.sequencer.request is not None else 0
        event = EpisodeEvent('ended', self.sequencer.episode, step, success, reason,
                             asdict(self.sequencer.tally))
        self.running, self._judging, self.sequencer.request = False, None, None
        self.ended.append(event)
        return [(EPISODE, event.to_msg())]


class SimEpisodes:
    """xarm7_sim's side of the episodes on the simulated cell: the world and the judge."""

    def __init__(self, live: object, specs: list[EpisodeSpec]) -> None:
        if not specs:
            raise ValueError('no episodes to run: expected at least one task')
        self.live = live
        self.specs = specs
        self.records: list[dict] = []
        self.index = -1
        self.done = False
        self.bound: int | None = None    # the runner's number of the episode being played
        self._start_ns = 0

    def start(self, now_ns: int) -> Messages:
        """Reset the cell for the next planned episode; its /instruction starts the runner's."""
        self.index += 1
        spec = self.specs[self.index]
        out = self.live.reset(spec.task, spec.variation, spec.seed, spec.variant, now_ns)
        self.bound = None
        self._start_ns = self.live.stamp_ns
        self._expert = self.live.cell.expert_keyframes()
        return out

    def tick(self, now_ns: int) -> Messages:
        return [] if self.done else self.live.advance(now_ns)

    def on_event(self, event: EpisodeEvent, now_ns: int) -> Messages:
        if self.done or self.index < 0:
            return []
        if event.event == 'started':
            # The runner's episode for the instruction of this reset (a restarted runner
            # starts again from the latched instruction: the newest start is the one).
            self.bound = event.episode
            return []
        if event.episode != self.bound:
            return []
        if event.event == 'step_ended':
            out = self.live.advance(now_ns) + self.live.rest()
            verdict = StepJudgement(event.episode, event.step, bool(self.live.cell.success()))
            return out + [(STEP_JUDGEMENT, verdict.to_msg())]
        out = self.live.finish(self._summary(event))
        if self.index + 1 < len(self.specs):
            return out + self.start(now_ns)
        self.done = True
        return out

    def _summary(self, ended: EpisodeEvent) -> dict:
        from gnfactor_ros.sim.recorder import keyframe_dict   # MuJoCo only where a cell runs
        spec = self.specs[self.index]
        tally = {**asdict(EpisodeTally()), **(ended.tally or {})}
        summary = {'task': spec.task, 'variation': spec.variation, 'variant': spec.variant,
                   'seed': spec.seed, 'instruction': self.live.cell.instruction,
                   'success': ended.success, 'end': ended.reason,
                   'duration_s': round((self.live.stamp_ns - self._start_ns) * 1e-9, 3),
                   'camera_frames': self.live.frames,
                   'expert_keyframes': [keyframe_dict(k) for k in self._expert],
                   'episode': self.index, 'runner_episode': ended.episode, **tally}
        self.records.append(summary)
        return summary

    def results(self) -> dict:
        """The results file: every episode and the success rate per task."""
        return results_summary(self.records)


def results_summary(records: list[dict]) -> dict:
    keys = ('episode', 'task', 'variation', 'variant', 'seed', 'success', 'steps', 'refusals',
            'rejections', 'stops', 'timeouts', 'judge_timeouts', 'end', 'outcomes')
    tasks = sorted({r['task'] for r in records})
    rate = {t: sum(r['success'] for r in records if r['task'] == t)
            / sum(r['task'] == t for r in records) for t in tasks}
    return {'episodes': [{k: r[k] for k in keys} for r in records],
            'success_rate': {t: round(v, 4) for t, v in rate.items()},
            'overall_success_rate': round(sum(r['success'] for r in records)
                                          / max(1, len(records)), 4)}
