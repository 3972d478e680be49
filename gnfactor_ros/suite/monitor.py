"""suite_monitor's logic: score a run and summarize it (episodes, keyframe errors, latencies).

Replay (open loop): the demo bags that bag_play plays are read here too. For every bag the
monitor is the episode runner: it asks the policy for step k (StepRequest) observing the demo's
frame that starts step k (the first frame, then the frame where the arm rests at keyframe k-1),
and scores the answer against the demo's keyframe k, discovered with PerAct's rule on the same
frames as training (core.keyframes): translation error in cm, rotation error in degrees and as
PerAct's 5-degree bins, gripper state. bag_play's status gives the bag being played and its
restamp offset, which maps the demo's stamps onto the played ones. Bad bags (BadBag) are left
out here as bag_play leaves them out, and listed in the summary; a status is matched to its
demo by the bag's path, so the two need not agree on which bags were good.

Closed loop (sim): the executor runs the episodes and the simulated cell judges them; the monitor
collects /sim/episode.
Both: the latest /diagnostics of every node (rejections, drops, per-stage latency) and the
end-to-end latency of every keyframe (receive time - stamp of the camera frame it came from).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
import yaml

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.data.demo_steps import DemoEpisode
from gnfactor_ros.suite.bag_play_plan import played_stamp
from gnfactor_ros.core.params import param
from gnfactor_ros.data.protocol import KeyframeCommand, StepRequest


MODES = ('replay', 'sim', 'live')


@dataclass(frozen=True)
class SuiteMonitorConfig:
    mode: str = param('replay: score the bags bag_play plays; sim / live: only summarize')
    bag: str = param('replay: the bag or folder of bags bag_play plays (same value)')
    model_config: str = param('model config whose scene bounds and rotation bins score poses')
    summary_path: str = param('where the YAML summary is written (rewritten every second)')
    finish_grace_s: float = param('replay: seconds to wait after bag_play is done, then exit')

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f'suite_monitor mode={self.mode!r}: expected one of {MODES}')
        if not self.finish_grace_s >= 0:
            raise ValueError(f'finish_grace_s={self.finish_grace_s}: expected >= 0')


@dataclass
class StepScore:
    translation_cm: float
    rotation_deg: float
    rotation_bins_equal: bool
    gripper_equal: bool


class ReplayScorer:
    """Step requests for the bag being played, and scores of the answers."""

    def __init__(self, demos: list[DemoEpisode], coder: ActionCoder, *,
                 bad: tuple[str, ...] = ()) -> None:
        self.demos = demos
        self.coder = coder
        self.bad = tuple(bad)                       # 'bag <path>: <problem>' of those left out
        self._by_bag = {d.bag: i for i, d in enumerate(demos)}
        self.scores: dict[tuple[int, int], StepScore] = {}
        self._mapping = (0, 0, 1.0)                 # bag_play's restamp: offset, start, rate
        self._episode = -1

    def on_bag_status(self, status: dict) -> list[StepRequest]:
        """bag_play started bag `index`: ask for its step 0."""
        if status.get('state') != 'playing':
            return []
        # bag_play's index counts the bags it plays; the path says which demo that is.
        index = self._by_bag.get(str(status['bag']), -1) if 'bag' in status \
            else int(status['index'])
        if not 0 <= index < len(self.demos) or index == self._episode:
            return []
        self._episode = index
        self._mapping = (int(status.get('offset_ns', 0)), int(status.get('bag_start_ns', 0)),
                         float(status.get('rate', 1.0)))
        return [self._request(0)]

    def _request(self, step: int) -> StepRequest:
        offset, bag_start, rate = self._mapping
        stamp = self.demos[self._episode].steps[step].observe_after_ns
        return StepRequest(self._episode, step, played_stamp(stamp, offset,
                                                             bag_start_ns=bag_start, rate=rate))

    def on_keyframe(self, keyframe: KeyframeCommand) -> list[StepRequest]:
        """Score an answer for the current bag; ask for the next step."""
        key = (keyframe.episode, keyframe.step)
        if keyframe.episode != self._episode or key in self.scores \
                or keyframe.step >= len(self.demos[self._episode].steps):
            return []
        target = self.demos[self._episode].steps[keyframe.step]
        predicted = self.coder.encode(keyframe.position, keyframe.quaternion_xyzw,
                                      keyframe.gripper_open, keyframe.ignore_collision)
        expected = self.coder.encode(target.position, target.quaternion_xyzw,
                                     target.gripper_open, False)
        self.scores[key] = StepScore(
            translation_cm=float(np.linalg.norm(keyframe.position - target.position) * 100),
            rotation_deg=float(np.degrees(quaternion_angular_distance(
                keyframe.quaternion_xyzw, target.quaternion_xyzw))),
            rotation_bins_equal=bool(np.array_equal(predicted.rotation_index,
                                                    expected.rotation_index)),
            gripper_equal=keyframe.gripper_open == target.gripper_open)
        if keyframe.step + 1 < len(self.demos[self._episode].steps):
            return [self._request(keyframe.step + 1)]
        return []

    def summary(self) -> dict:
        expected = sum(len(d.steps) for d in self.demos)
        rows = []
        for task in sorted({d.task for d in self.demos}):
            keys = [(i, k) for i, d in enumerate(self.demos) if d.task == task
                    for k in range(len(d.steps))]
            got = [self.scores[key] for key in keys if key in self.scores]
            rows.append(_score_row(task, got, len(keys)))
        out = {'steps_expected': expected, 'steps_answered': len(self.scores),
               'per_task': rows, 'all': _score_row('all', list(self.scores.values()),
                                                   expected)}
        if self.bad:
            out['bad_bags'] = list(self.bad)
        return out


def _score_row(name: str, scores: list[StepScore], expected: int) -> dict:
    if not scores:
        return {'task': name, 'answered': 0, 'expected': expected}
    return {'task': name, 'answered': len(scores), 'expected': expected,
            'translation_cm_median': round(float(np.median([s.translation_cm
                                                            for s in scores])), 2),
            'rotation_deg_median': round(float(np.median([s.rotation_deg for s in scores])), 1),
            'rotation_accuracy': round(float(np.mean([s.rotation_bins_equal
                                                      for s in scores])), 3),
            'gripper_accuracy': round(float(np.mean([s.gripper_equal for s in scores])), 3)}


class RunBook:
    """Everything the summary reports, fed by the monitor node's callbacks."""

    def __init__(self, profile: str) -> None:
        self.profile = profile
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.end_to_end_ms: collections.deque = collections.deque(maxlen=10000)
        self.sim_episodes: list[dict] = []
        self.motion: collections.Counter[str] = collections.Counter()
        self.refusals: collections.Counter[str] = collections.Counter()
        self.keyframes = 0

    def on_diagnostics(self, statuses: dict[str, dict[str, str]]) -> None:
        self.diagnostics.update(statuses)

    def on_keyframe(self, keyframe: KeyframeCommand, now_ns: int) -> None:
        self.keyframes += 1
        self.end_to_end_ms.append((now_ns - keyframe.source_stamp_ns) / 1e6)

    def on_motion_status(self, state: str, reason: str) -> None:
        self.motion[state] += 1
        if state in ('refused', 'stopped', 'rejected'):
            self.refusals[f'{state}:{reason}'] += 1

    def on_sim_episode(self, text: str) -> None:
        data = yaml.safe_load(text)
        if isinstance(data, dict):
            self.sim_episodes.append(data)

    def summary(self, replay: ReplayScorer | None) -> dict:
        out: dict = {'profile': self.profile, 'keyframes': self.keyframes}
        untrained = any(v.get('untrained') == 'true' for v in self.diagnostics.values())
        checkpoints = sorted({v['checkpoint'] for v in self.diagnostics.values()
                              if v.get('checkpoint')})
        out['model'] = ('UNTRAINED (random weights)' if untrained
                        else 'checkpoint ' + ', '.join(checkpoints or ['?']))
        if self.end_to_end_ms:
            e2e = np.asarray(self.end_to_end_ms)
            out['end_to_end_ms'] = {'median': round(float(np.median(e2e)), 1),
                                    'p95': round(float(np.percentile(e2e, 95)), 1)}
        out['stages_ms'] = {
            f'{name.removeprefix("gnfactor_ros: ")}.{key[8:-10]}': float(value)
            for name, values in sorted(self.diagnostics.items())
            for key, value in values.items()
            if key.startswith('latency.') and key.endswith('.median_ms')}
        out['rejected'] = {
            f'{name.removeprefix("gnfactor_ros: ")}.{key[9:]}': int(value)
            for name, values in sorted(self.diagnostics.items())
            for key, value in values.items() if key.startswith('rejected.')}
        out['dropped'] = {name.removeprefix('gnfactor_ros: '): int(values['frames_dropped'])
                          for name, values in sorted(self.diagnostics.items())
                          if 'frames_dropped' in values}
        if self.motion:
            out['motion'] = dict(self.motion)
            out['refusals'] = dict(self.refusals)
        if self.sim_episodes:
            successes = [bool(e.get('success')) for e in self.sim_episodes]
            out['episodes'] = len(successes)
            out['success_rate'] = round(float(np.mean(successes)), 3)
            per_task = collections.defaultdict(list)
            for e in self.sim_episodes:
                per_task[str(e.get('task'))].append(bool(e.get('success')))
            out['per_task_success'] = {t: round(float(np.mean(v)), 3)
                                       for t, v in sorted(per_task.items())}
        if replay is not None:
            out['replay'] = replay.summary()
        return out
