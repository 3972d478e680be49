"""Closed-loop evaluation on the simulated cell's step API, and keyframe metrics on held-out bags.

A policy under evaluation implements EvalPolicy: reset(instruction) once per episode, then
act(observation, step) once per keyframe step (None = do nothing this step). The loop resets the
cell and runs the episode with the executor's own EpisodeRunner (suite/episodes.py, the runner
of the sim and real profiles): up to episode_step_limit keyframes (max_steps, or 1.25x the
expert's keyframes for that episode when more), each executed (a refused plan is a wasted step),
the task's success check as the judge after every step.

Episode seeds: 100_000 + 1_000 * seed + episode. The shipped demo bags use layout seeds 0..2
and `gnfactor sim record` counts up from --first-seed (0), so evaluation layouts never repeat a
training layout unless someone records more than 100_000 demos. Episode e of a task uses
variation e mod the task's variation count, so 25 episodes cover every variation; or it cycles
through a given list (e.g. the variations the training bags cover, demo_variations).
"""

from __future__ import annotations

import collections
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping, Protocol, Sequence

import numpy as np
import torch
from tqdm import tqdm

from gnfactor_ros.core.action_coding import ActionCoder, ContinuousAction
from gnfactor_ros.core.camera import depth_from_millimetres
from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.data.protocol import (EPISODE, EpisodeEvent, MotionStatus, STEP_REQUEST,
                                        StepJudgement, StepRequest)
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.sim.cell import Observation, SimCell
from gnfactor_ros.sim.tasks import task_class
from gnfactor_ros.suite.episodes import EpisodeRunner
from gnfactor_ros.suite.keyframe_pipeline import KeyframePipeline, KeyframeQuery, language_encoder
from gnfactor_ros.training.eval_report import EpisodeRecord, EvalResults, FORCED_CONTACT_M

LOG = logging.getLogger(__name__)
EVAL_SEED_BASE = 100_000
# An episode may take this many steps per keyframe of its own expert when that is more than
# max_steps. Why: 'stack 3 blocks' takes the expert 16 keyframes, so the learning bench's flat
# 10 made half of the stack_blocks episodes impossible for any policy.
STEPS_PER_EXPERT_KEYFRAME = 1.25
IDLE_STEP_S = 1.0                     # what a do-nothing step lets pass (about one keyframe move)


def episode_seed(seed: int, episode: int) -> int:
    """The cell's layout seed of evaluation episode `episode` under evaluation seed `seed`."""
    if not 0 <= episode < 1_000 or seed < 0:
        raise ValueError(f'seed {seed}, episode {episode}: expected seed >= 0 and '
                         '0 <= episode < 1000')
    return EVAL_SEED_BASE + 1_000 * seed + episode


class EvalPolicy(Protocol):
    """What evaluate() drives: one instance for all episodes."""

    def reset(self, instruction: str) -> None: ...

    def act(self, observation: Observation, step: int) -> ContinuousAction | None: ...


class DoNothingPolicy:
    """The reference floor: never moves."""

    needs_images = False

    def __init__(self, cell: SimCell | None = None) -> None:
        del cell

    def reset(self, instruction: str) -> None:
        del instruction

    def act(self, observation: Observation, step: int) -> ContinuousAction | None:
        return None


class ScriptedExpertPolicy:
    """The task's scripted keyframes for the episode just reset, in order; None after the last."""

    needs_images = False

    def __init__(self, cell: SimCell) -> None:
        self.cell = cell
        self._keyframes: list[ContinuousAction] = []

    def reset(self, instruction: str) -> None:
        del instruction                   # the cell knows the episode's task and variation
        self._keyframes = list(self.cell.expert_keyframes())

    def act(self, observation: Observation, step: int) -> ContinuousAction | None:
        return self._keyframes[step] if step < len(self._keyframes) else None


class CheckpointPolicy:
    """A GNFactor policy (checkpoint file or in-memory) acting on the front RGB-D camera.

    It acts through the keyframe pipeline (suite.keyframe_pipeline), the stages the camera_ingest,
    voxelizer and policy nodes wrap: evaluation scores the code the cell runs, depth clip and
    grid check included.
    """

    needs_images = True

    def __init__(self, checkpoint: str | Path | GNFactorPolicy,
                 device: str | torch.device = 'cpu', *, camera: str = 'front',
                 precision: str = 'fp32', translation_decode: str = 'local_mean',
                 gripper_clearance: bool = False) -> None:
        """gripper_clearance: send the most likely keyframe near the argmax whose gripper
        clears the table (the cell's default motion config, config/xarm7.yaml), not an argmax
        the planner refuses at every remaining step (model/policy.py). Off by default: it
        solved 2-7 more of 450 episodes but drove into the cabinet in 3-8 more
        (bench/RESULTS.md)."""
        self.device = torch.device(device)
        if isinstance(checkpoint, GNFactorPolicy):
            self.policy, self.described = checkpoint.to(self.device).eval(), 'in-memory policy'
        else:
            from gnfactor_ros.model.checkpoint import load_checkpoint
            self.policy, info = load_checkpoint(checkpoint, device=self.device)
            self.described = f'checkpoint {checkpoint} (step {info.step})'
        self.policy.precision = precision              # validated by the policy
        self.policy.translation_decode = translation_decode
        self.policy.gripper_clearance = None
        if gripper_clearance:
            from gnfactor_ros.motion.config import load_motion_config
            from gnfactor_ros.motion.gripper_clearance import GripperClearance
            self.policy.gripper_clearance = GripperClearance.from_motion_config(
                load_motion_config('xarm7')).clearance
        self.config = self.policy.config
        self.camera = camera
        perceiver = self.config.perceiver
        self.pipeline = KeyframePipeline(
            self.policy, encoder=language_encoder(perceiver.lang_dim, perceiver.lang_tokens),
            device=self.device)
        self._instruction = ''

    def reset(self, instruction: str) -> None:
        self._instruction = instruction
        self.pipeline.reset()

    def predict(self, query: KeyframeQuery) -> ContinuousAction:
        """One keyframe: the pipeline's deprojection, voxelization and select_action."""
        prediction = self.pipeline.predict(query)
        return ContinuousAction(prediction.position, prediction.quaternion_xyzw,
                                prediction.gripper_open, prediction.ignore_collision)

    def act(self, observation: Observation, step: int) -> ContinuousAction:
        if self.camera not in observation.images:
            raise ValueError(f'observation has no {self.camera!r} images (has '
                             f'{sorted(observation.images)}): run the cell with render=front')
        image = observation.images[self.camera]
        return self.predict(KeyframeQuery(
            image.rgb, image.depth, observation.calibration.cameras[self.camera],
            observation.instruction, bool(observation.gripper_open),
            tuple(float(f) for f in observation.finger_positions), step))


@dataclass(frozen=True)
class EpisodeOutcome:
    """One closed-loop episode as the loop saw it."""

    success: bool                         # the task check held and the arm never went through
    steps: int                            # keyframe steps used (the limit when it failed)
    refusals: tuple[str, ...]             # the planner's reasons, one per wasted step
    penetration_m: float                  # deepest arm contact over the episode
    forced: bool                          # ended by a contact deeper than FORCED_CONTACT_M


def episode_step_limit(max_steps: int, expert_keyframes: int,
                       per_expert_keyframe: float = STEPS_PER_EXPERT_KEYFRAME) -> int:
    """The keyframe steps an episode gets: max_steps, or per_expert_keyframe x its expert's
    keyframe count (rounded up) when that is more; per_expert_keyframe 0: max_steps flat."""
    if max_steps < 1 or expert_keyframes < 0 or per_expert_keyframe < 0:
        raise ValueError(f'max_steps={max_steps}, expert_keyframes={expert_keyframes}, '
                         f'per_expert_keyframe={per_expert_keyframe}: expected >= 1, >= 0, >= 0')
    return max(max_steps, math.ceil(per_expert_keyframe * expert_keyframes))


def run_episode(cell: SimCell, policy: EvalPolicy, task: str, variation: int, seed: int,
                variant: str, max_steps: int,
                steps_per_expert_keyframe: float = STEPS_PER_EXPERT_KEYFRAME) -> EpisodeOutcome:
    """Reset, then the real cell's episode runner in process, until success or the episode's
    step limit (episode_step_limit: max_steps, more for an episode whose expert needs more).

    suite.episodes.EpisodeRunner, as the executor runs it on a real cell and in the sim profile,
    asks for each step; the policy answers, the cell executes the keyframe (a refused plan is a
    wasted step) and reports the step's MotionStatus; the task's success check is the judge. A
    step the policy answers with nothing (None, or a refused grid: the policy node then sends no
    keyframe) lets IDLE_STEP_S pass and ends as the runner's step timeout. A contact deeper
    than FORCED_CONTACT_M aborts the episode as a failure, as a real arm's collision detection
    would stop it: any success from there on would be the kinematic arm's, not the policy's.
    The runner's clock is the loop's own (nothing sleeps): a step without a keyframe moves it
    by the step timeout, an executed step by 1 ns.
    """
    observation = cell.reset(task, variation, seed, variant)
    limit = episode_step_limit(max_steps, len(cell.expert_keyframes()),
                               steps_per_expert_keyframe)
    policy.reset(observation.instruction)
    runner = EpisodeRunner(max_steps=limit, step_timeout_s=IDLE_STEP_S,
                           judge_timeout_s=IDLE_STEP_S)
    now = 0
    pending = collections.deque(runner.on_joint_states(now) + runner.on_policy_listening(now)
                                + runner.on_instruction(now))
    refusals: list[str] = []
    deepest = 0.0
    while pending:
        topic, msg = pending.popleft()
        if topic == STEP_REQUEST:
            request = StepRequest.from_msg(msg)
            try:
                action = policy.act(observation, request.step)
            except Rejected as refused:
                refusals.append(f'policy_{refused.cause}')
                action = None
            if action is None:
                observation = cell.idle(IDLE_STEP_S)
                now += runner.sequencer.timeout_ns
                pending.extend(runner.tick(now))                  # the step's timeout
                continue
            result = cell.execute(action)
            observation = result.observation
            deepest = max(deepest, result.penetration_m)
            if not result.executed:
                refusals.append(result.refusal)
            now += 1
            pending.extend(runner.on_status(MotionStatus(
                request.episode, request.step, 'done' if result.executed else 'refused',
                '' if result.executed else result.refusal), now))
        elif topic == EPISODE:
            event = EpisodeEvent.from_msg(msg)
            if event.event == 'step_ended':
                pending.extend(runner.abort('forced_contact', now) if deepest > FORCED_CONTACT_M
                               else runner.on_judgement(StepJudgement(
                                   event.episode, event.step, bool(cell.success())), now))
            elif event.event == 'ended':
                return EpisodeOutcome(bool(event.success), event.step + 1, tuple(refusals),
                                      deepest, event.reason == 'forced_contact')
    raise RuntimeError(f'episode runner of {task} seed {seed} went quiet before it ended')


def evaluate(policy_factory: Callable[[SimCell], EvalPolicy], *, tasks: Sequence[str],
             episodes_per_task: int = 25, seeds: Sequence[int] = (0, 1, 2),
             variants: Sequence[str] = ('train',), max_steps: int = 25, progress: bool = True,
             cell: SimCell | None = None,
             variations: Mapping[str, Sequence[int]] | None = None,
             steps_per_expert_keyframe: float = STEPS_PER_EXPERT_KEYFRAME) -> EvalResults:
    """Every (seed, variant, task, episode) closed loop; the factory gets the cell once.

    Each episode gets episode_step_limit(max_steps, its expert's keyframes,
    steps_per_expert_keyframe) steps; steps_per_expert_keyframe 0 gives every one max_steps.

    variations: per task, the variations its episodes cycle through (default: all of them);
    e.g. only those the training demos cover (demo_variations).

    The cell renders the front camera unless the factory says `needs_images = False` (the
    reference policies), which makes their evaluation physics-only.
    """
    if episodes_per_task < 1 or max_steps < 1 or not seeds or not tasks or not variants:
        raise ValueError(f'episodes_per_task={episodes_per_task}, max_steps={max_steps}, '
                         f'seeds={list(seeds)}, tasks={list(tasks)}, variants={list(variants)}:'
                         ' expected >= 1 of each')
    cycles = {task: list((variations or {}).get(task, range(len(task_class(task).variations))))
              for task in tasks}
    for task, cycle in cycles.items():
        count = len(task_class(task).variations)
        if not cycle or not all(0 <= v < count for v in cycle):
            raise ValueError(f'variations of {task}: {cycle}: expected some of 0..{count - 1}')
    own = cell is None
    if own:
        cell = SimCell(render='front' if getattr(policy_factory, 'needs_images', True)
                       else 'none')
    records = []
    try:
        policy = policy_factory(cell)
        total = len(seeds) * len(variants) * len(tasks) * episodes_per_task
        bar = tqdm(total=total, desc='eval episodes', disable=not progress)
        for seed in seeds:
            torch.manual_seed(seed)
            for variant in variants:
                for task in tasks:
                    for episode in range(episodes_per_task):
                        variation = cycles[task][episode % len(cycles[task])]
                        layout = episode_seed(seed, episode)
                        outcome = run_episode(cell, policy, task, variation, layout, variant,
                                              max_steps, steps_per_expert_keyframe)
                        records.append(EpisodeRecord(
                            task, variation, variant, seed, layout, outcome.success,
                            outcome.steps, len(outcome.refusals), outcome.refusals,
                            round(1000 * outcome.penetration_m, 2), outcome.forced))
                        bar.update()
                        bar.set_postfix(success=f'{np.mean([r.success for r in records]):.2f}')
        bar.close()
    finally:
        if own:
            cell.close()
    return EvalResults(tuple(records), max_steps=max_steps)


def demo_variations(bags: Sequence[Path]) -> dict[str, list[int]]:
    """Per task, the variations that simulated demo bags cover (their /sim/episode records).

    Reads only each bag's metadata.yaml (its custom_data): decoding the frames, as load_episode
    does, took 300 s for the 480 demo bags on a loaded 2-core machine, this 17 s.
    """
    import yaml
    from gnfactor_ros.data.bag_reader import custom_data
    loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)              # libyaml when present
    found: dict[str, set[int]] = {}
    for bag in bags:
        record = yaml.load(custom_data(Path(bag)).get('episode', '{}'), Loader=loader) or {}
        if 'task' not in record:
            raise ValueError(f'bag {bag}: no /sim/episode record with its task and variation '
                             '(expected a bag recorded by gnfactor sim record)')
        found.setdefault(record['task'], set()).add(int(record['variation']))
    return {task: sorted(v) for task, v in found.items()}


class BagExpertPredictor:
    """Offline reference: a demo bag's own expert keyframes (its /sim/episode record)."""

    def __init__(self) -> None:
        self._keyframes: dict[str, list[ContinuousAction]] = {}

    def predict(self, query: KeyframeQuery) -> ContinuousAction:
        if query.bag not in self._keyframes:
            import yaml
            from gnfactor_ros.data.bag_reader import custom_data
            record = yaml.safe_load(custom_data(Path(query.bag)).get('episode', '{}'))
            self._keyframes[query.bag] = [ContinuousAction(
                np.asarray(k['position']), np.asarray(k['quaternion_xyzw']),
                bool(k['gripper_open']), bool(k['ignore_collision']))
                for k in (record or {}).get('expert_keyframes', [])]
        keyframes = self._keyframes[query.bag]
        if query.step >= len(keyframes):
            raise ValueError(f'bag {query.bag}: no expert keyframe {query.step} in /sim/episode '
                             f'({len(keyframes)} recorded)')
        return keyframes[query.step]


def bag_queries(bag: Path, demo) -> Iterable[KeyframeQuery]:
    """The policy inputs of a demo's steps: the front frame that starts each step."""
    from gnfactor_ros.data.bag_reader import load_episode
    episode = load_episode(bag, images=True)
    if episode.calibration is None or episode.rgb is None:
        raise ValueError(f'bag {bag}: no calibration or front RGB-D (needed for offline metrics)')
    camera = episode.calibration.cameras['front']
    for index, step in enumerate(demo.steps):
        frame = min(int(np.searchsorted(episode.stamps_ns, step.observe_after_ns, side='right')),
                    len(episode.stamps_ns) - 1)
        yield KeyframeQuery(episode.rgb[frame], depth_from_millimetres(episode.depth_mm[frame]),
                            camera, episode.instruction, bool(episode.gripper_open[frame]),
                            tuple(float(f) for f in episode.finger_positions[frame]), index,
                            str(bag))


def offline_metrics(predictor, bags: Sequence[Path], *, coder: ActionCoder | None = None,
                    progress: bool = True) -> dict:
    """Keyframe-level scores of predictor.predict(KeyframeQuery) on demo bags.

    The steps and the scoring are the replay monitor's (data.demo_steps.demo_episode and
    suite.monitor.ReplayScorer): translation error in cm, rotation as PerAct's 5-degree bins
    all equal, gripper state. Returns ReplayScorer.summary() with a mean translation error added.
    """
    from gnfactor_ros.data.demo_steps import demo_episode
    from gnfactor_ros.suite.monitor import ReplayScorer
    from gnfactor_ros.data.protocol import KeyframeCommand
    if coder is None:
        config = getattr(predictor, 'config', None)
        if config is None:
            from gnfactor_ros.model.config import load_config
            config = load_config('cpu')
        coder = ActionCoder(config.scene)           # 72 bins per axis: PerAct's 5 degrees
    bags = [Path(b) for b in bags]
    demos = [demo_episode(bag) for bag in bags]
    scorer = ReplayScorer(demos, coder)
    pairs: list[tuple[ContinuousAction, object]] = []
    for index, (bag, demo) in enumerate(tqdm(list(zip(bags, demos)), desc='offline bags',
                                             disable=not progress)):
        scorer.on_bag_status({'state': 'playing', 'index': index})
        if hasattr(predictor, 'reset'):
            predictor.reset(demo.instruction)
        for query in bag_queries(bag, demo):
            action = predictor.predict(query)
            pairs.append((action, demo.steps[query.step]))
            scorer.on_keyframe(KeyframeCommand(
                index, query.step, np.asarray(action.position, dtype=np.float64),
                np.asarray(action.quaternion_xyzw, dtype=np.float64),
                bool(action.gripper_open), bool(action.ignore_collision), 0))
    summary = scorer.summary()
    errors = [s.translation_cm for s in scorer.scores.values()]
    summary['all']['translation_cm_mean'] = round(float(np.mean(errors)), 2) if errors else None
    summary['all'].update(keyframe_precision(pairs, coder))
    summary['all'].update(first_step_misses(
        [(step, s.translation_cm) for (_, step), s in scorer.scores.items()]))
    return summary


def first_step_misses(errors: Sequence[tuple[int, float]], miss_cm: float = 3.0) -> dict:
    """Shares of (step, translation error cm) further than miss_cm off: an episode's first
    keyframe vs the later ones. The first is where the instruction alone decides (which drawer,
    which colour); the later ones can follow the gripper. At 5000 steps the shipped policies
    missed 38-52% of their own demos' first keyframes and 5-6% of the later ones."""
    first = [e > miss_cm for step, e in errors if step == 0]
    later = [e > miss_cm for step, e in errors if step > 0]
    return {'first_keyframe_miss_3cm': round(float(np.mean(first)), 3) if first else None,
            'later_keyframe_miss_3cm': round(float(np.mean(later)), 3) if later else None}


def keyframe_precision(pairs: Sequence[tuple[ContinuousAction, object]],
                       coder: ActionCoder) -> dict:
    """The per-keyframe metrics that predict closed-loop success (issue 12's audit: 1 cm of
    translation noise costs 29 points of success, 20 deg of yaw 4): fractions of predictions
    (action, target step with position / quaternion_xyzw / gripper_open) with the exact
    translation voxel, translation within 1 cm, rotation within 10 deg, the right gripper.

    rotation_within_10deg_half_turn also counts a keyframe turned half a turn about the gripper's
    own z (the approach axis; the fingers slide along y) as right: the two fingers swap and the
    grasp is the same one, which the plain metric calls 180 degrees wrong."""
    from gnfactor_ros.core.rotation import quaternion_angular_distance, quaternion_multiply
    if not pairs:
        return {}
    half_turn_z = np.array([0.0, 0.0, 1.0, 0.0])               # xyzw: pi about the body's z
    voxel, within_cm, within_deg, within_deg_half, gripper = [], [], [], [], []
    for action, target in pairs:
        predicted = coder.encode(np.asarray(action.position), np.asarray(action.quaternion_xyzw),
                                 bool(action.gripper_open), False)
        expected = coder.encode(np.asarray(target.position), np.asarray(target.quaternion_xyzw),
                                bool(target.gripper_open), False)
        voxel.append(np.array_equal(predicted.translation_index, expected.translation_index))
        within_cm.append(np.linalg.norm(np.asarray(action.position) - target.position) <= 0.01)
        predicted_q, target_q = (np.asarray(action.quaternion_xyzw),
                                 np.asarray(target.quaternion_xyzw))
        degrees = np.degrees(quaternion_angular_distance(predicted_q, target_q))
        flipped = np.degrees(quaternion_angular_distance(
            predicted_q, quaternion_multiply(target_q, half_turn_z)))
        within_deg.append(degrees <= 10.0)
        within_deg_half.append(min(degrees, flipped) <= 10.0)
        gripper.append(bool(action.gripper_open) == bool(target.gripper_open))
    return {'translation_voxel_accuracy': round(float(np.mean(voxel)), 3),
            'translation_within_1cm': round(float(np.mean(within_cm)), 3),
            'rotation_within_10deg': round(float(np.mean(within_deg)), 3),
            'rotation_within_10deg_half_turn': round(float(np.mean(within_deg_half)), 3),
            'gripper_accuracy_keyframe': round(float(np.mean(gripper)), 3)}
