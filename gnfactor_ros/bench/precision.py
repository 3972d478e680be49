"""`gnfactor bench precision`: does the bf16 path pick the fp32 path's keyframes, and how fast?

Agreement: every keyframe step of every bag (the offline metrics' steps: training.evaluate's
bag_queries, through the keyframe pipeline's frame -> cloud -> grid stages) is predicted by
each checkpoint with the fp32 path and with each bf16 variant; the discrete keyframe (the
translation voxel among the keyframe box, the three rotation bins, gripper, collision) is
compared field by field. Each disagreement is listed with fp32's top-2 margin, absolute and
relative to the larger |Q| of the two: bf16 keeps 8 significant bits (relative steps of 2^-8 =
0.4%), so a flip whose relative margin is below NEAR_TIE is a near-tie that bf16 anywhere in the
network may tip. A rotation, gripper or collision flip on a step whose voxel flipped too may only
follow it ('local' heads read the features at the chosen voxel): the variant is run again with
fp32's voxel forced, and `own` says whether the flip survives.

Speed: the same forwards (batch 1, no grad) interleaved in one loop per thread count, medians.

Variants: 'bf16' is select_action's path (GNFactorPolicy.encode_and_act precision='bf16': the
encoder's first block in bf16); 'bf16 encoder' runs the whole voxel encoder in bf16 (faster,
more flips); 'bf16 whole network' is autocast around the whole forward, the previous bf16 path.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import torch
from tqdm import tqdm

from gnfactor_ros.bench.timing import measure_round_robin, Timing
from gnfactor_ros.model.batch import BatchKey, make_proprio, random_batch
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.heads import QOutput, translation_argmax
from gnfactor_ros.model.policy import GNFactorPolicy, inference_autocast

LOG = logging.getLogger(__name__)
NEAR_TIE = 1e-2                  # relative top-2 margin below which bf16 rounding may flip a Q
FIELDS = ('translation', 'rotation', 'gripper', 'collision')
VARIANTS = ('bf16', 'bf16 encoder', 'bf16 whole network')
DEFAULT_CHECKPOINTS = ('package://gnfactor_ros/models/cpu/gnfactor.pt',
                       'package://gnfactor_ros/models/cpu/peract.pt')


@dataclass(frozen=True)
class StepInput:
    """One keyframe step's network input, as the keyframe pipeline builds it."""

    bag: str
    step: int
    grid: torch.Tensor                    # (10, N, N, N) float32
    proprio: torch.Tensor                 # (4,)
    lang_tokens: torch.Tensor             # (L, D)
    lang_mask: torch.Tensor               # (L,) bool


@dataclass(frozen=True)
class Flip:
    """One field of one step where a bf16 variant chose differently from fp32."""

    bag: str
    step: int
    field: str
    fp32: str                             # the choice, e.g. voxel '(20, 11, 4)' or bins '[0, 36]'
    bf16: str
    margin: float                         # fp32's top-2 Q margin (the smallest over flipped axes)
    relative_margin: float                # margin / max(|top-1 Q|, |top-2 Q|)
    own: bool                             # still flips with fp32's voxel forced (not a follower)

    @property
    def near_tie(self) -> bool:
        return self.relative_margin < NEAR_TIE


@dataclass(frozen=True)
class Agreement:
    """One checkpoint and variant over all steps."""

    checkpoint: str
    variant: str
    steps: int
    equal: dict[str, int]                 # per field and 'all': steps where bf16 == fp32
    flips: tuple[Flip, ...]
    near_tie_steps: int                   # steps where some fp32 top-2 margin is a near-tie


def step_inputs(bags: Sequence[Path], *, config_name: str = 'cpu',
                progress: bool = True) -> list[StepInput]:
    """The network input of every keyframe step of the bags (the offline metrics' steps)."""
    from gnfactor_ros.data.demo_steps import demo_episode
    from gnfactor_ros.suite.keyframe_pipeline import CloudToGrid, FrameToCloud, language_encoder
    from gnfactor_ros.training.evaluate import bag_queries
    config = load_config(config_name)
    frame_to_cloud, cloud_to_grid = FrameToCloud(), CloudToGrid(config.scene)
    encoder = language_encoder(config.perceiver.lang_dim, config.perceiver.lang_tokens)
    inputs = []
    for bag in tqdm(list(bags), desc='precision bags', disable=not progress):
        for query in bag_queries(Path(bag), demo_episode(Path(bag))):
            camera = query.camera
            cloud = frame_to_cloud.deproject(query.rgb, query.depth_m, camera.intrinsics,
                                             camera.camera_to_base)
            grid = cloud_to_grid.voxelize(cloud.points, cloud.colors).grid  # (10, N, N, N)
            language = encoder.encode(query.instruction)
            inputs.append(StepInput(
                Path(bag).name, query.step, grid.float(),
                make_proprio(query.gripper_open, query.finger_positions, query.step,
                             config.episode_keyframes), language.tokens, language.mask))
    return inputs


def forward(policy: GNFactorPolicy, batch: tuple[torch.Tensor, ...], variant: str,
            target_index: torch.Tensor | None = None) -> QOutput:
    """One no-grad forward of `variant` ('fp32' or one of VARIANTS): fp32 Q values.

    batch: grid (1, 10, N, N, N), proprio (1, 4), tokens (1, L, D), mask (1, L).
    """
    if variant not in ('fp32', *VARIANTS):
        raise ValueError(f'variant {variant!r}: expected fp32 or one of {VARIANTS}')
    with torch.no_grad():
        if variant == 'bf16 encoder':
            grid, proprio, tokens, mask = batch
            encoder_in = policy.encoder_input(grid, tokens, mask)          # (1, 10 + K, ...)
            with inference_autocast(policy.device, 'bf16'):
                volume = policy.encoder(encoder_in).float()                # (1, C_v, N, N, N)
            v_pt = policy.perceiver(volume, proprio, tokens, mask)         # (1, C_pt, N, N, N)
            fused = (torch.cat([volume, v_pt], dim=1) if policy.language_film is None
                     else policy.language_film((volume, v_pt), tokens, mask))
            q = policy.heads(fused, proprio, target_index=target_index,
                             voxel_mask=policy.keyframe_mask)
        else:
            whole = variant == 'bf16 whole network'
            with inference_autocast(policy.device, 'bf16' if whole else 'fp32'):
                q = policy.encode_and_act(*batch, target_index=target_index,
                                          precision='bf16' if variant == 'bf16' else 'fp32').q
    return QOutput(*(logits.float() for logits in (q.translation, q.rotation, q.gripper,
                                                   q.collision)))


@dataclass(frozen=True)
class _Choice:
    """The discrete keyframe of one forward and the Q vectors it was chosen from."""

    values: dict[str, tuple[int, ...]]    # field -> chosen index (rotation: one per axis)
    q: dict[str, torch.Tensor]            # field -> (K,) or (3, R) fp32 Q values
    voxel: torch.Tensor                   # (1, 3) int64, the chosen translation voxel


def _choose(policy: GNFactorPolicy, q: QOutput) -> _Choice:
    """select_action's decoding: the masked Q_trans argmax and the three argmaxes."""
    translation = q.translation.masked_fill(~policy.keyframe_mask, float('-inf'))  # (1,N,N,N)
    voxel = translation_argmax(translation)                              # (1, 3)
    values = {'translation': tuple(voxel[0].tolist()),
              'rotation': tuple(q.rotation[0].argmax(dim=1).tolist()),
              'gripper': (int(q.gripper[0].argmax()),),
              'collision': (int(q.collision[0].argmax()),)}
    vectors = {'translation': translation[0].flatten(), 'rotation': q.rotation[0],
               'gripper': q.gripper[0], 'collision': q.collision[0]}
    return _Choice(values, vectors, voxel)


def top2_margin(q: torch.Tensor) -> tuple[float, float]:
    """(K,) Q values -> (top-1 minus top-2, that over max(|top-1|, |top-2|))."""
    top = q.topk(2).values                                               # (2,)
    gap = float(top[0] - top[1])
    return gap, gap / max(float(top.abs().max()), 1e-12)


def _flip(step: StepInput, field: str, fp32: _Choice, bf16: _Choice, own: bool) -> Flip:
    q = fp32.q[field]
    if field == 'rotation':
        axes = [a for a in range(3) if fp32.values[field][a] != bf16.values[field][a]]
        margins = min((top2_margin(q[a]) for a in axes), key=lambda m: m[1])
    else:
        margins = top2_margin(q)

    def text(values: tuple[int, ...]) -> str:
        return str(values[0]) if len(values) == 1 else str(list(values))
    return Flip(step.bag, step.step, field, text(fp32.values[field]), text(bf16.values[field]),
                *margins, own)


def agreement(policy: GNFactorPolicy, inputs: Sequence[StepInput], variants: Sequence[str],
              *, name: str, progress: bool = True) -> list[Agreement]:
    """Per variant, how many steps each field (and all four) equals the fp32 path's choice."""
    device = policy.device
    counts = {v: dict.fromkeys((*FIELDS, 'all'), 0) for v in variants}
    flips: dict[str, list[Flip]] = {v: [] for v in variants}
    near_ties = 0
    for step in tqdm(inputs, desc=f'precision {name}', disable=not progress):
        batch = tuple(t[None].to(device) for t in (step.grid, step.proprio, step.lang_tokens,
                                                   step.lang_mask))
        reference = _choose(policy, forward(policy, batch, 'fp32'))
        near_ties += _smallest_relative_margin(reference) < NEAR_TIE
        for variant in variants:
            choice = _choose(policy, forward(policy, batch, variant))
            same = {f: choice.values[f] == reference.values[f] for f in FIELDS}
            for field, equal in same.items():
                counts[variant][field] += equal
            counts[variant]['all'] += all(same.values())
            forced = None
            for field in (f for f in FIELDS if not same[f]):
                own = True
                if field != 'translation' and not same['translation']:
                    if forced is None:                # fp32's voxel read by the 'local' heads
                        forced = _choose(policy, forward(policy, batch, variant,
                                                         reference.voxel.to(device)))
                    own = forced.values[field] != reference.values[field]
                flips[variant].append(_flip(step, field, reference, choice, own))
    return [Agreement(name, v, len(inputs), counts[v], tuple(flips[v]), near_ties)
            for v in variants]


def _smallest_relative_margin(choice: _Choice) -> float:
    """The closest call of one decoding: min relative top-2 margin over the 6 argmaxes."""
    q = choice.q
    vectors = [q['translation'], *q['rotation'], q['gripper'], q['collision']]
    return min(top2_margin(v)[1] for v in vectors)


def agreement_table(results: Sequence[Agreement]) -> str:
    """Markdown: per checkpoint and variant, the share of steps equal to fp32 per field."""
    lines = ['| checkpoint | variant | steps | translation | rotation | gripper | collision | '
             'all four | flips | of them near-ties (rel. margin < 1e-2) | of them following '
             'a voxel flip | steps with an fp32 near-tie |',
             '|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in results:
        cells = ' | '.join(f'{r.equal[f] / r.steps:.1%} ({r.equal[f]})' for f in (*FIELDS, 'all'))
        near = sum(f.near_tie for f in r.flips)
        followers = sum(not f.own for f in r.flips)
        lines.append(f'| {r.checkpoint} | {r.variant} | {r.steps} | {cells} | {len(r.flips)} | '
                     f'{near} | {followers} | {r.near_tie_steps} |')
    return '\n'.join(lines)


def flips_table(results: Sequence[Agreement]) -> str:
    """Markdown: every disagreement with fp32's top-2 margin."""
    lines = ['| checkpoint | variant | bag | step | field | fp32 | bf16 | fp32 top-2 margin | '
             'relative | own flip |', '|---|---|---|---:|---|---|---|---:|---:|---|']
    for r in results:
        for f in r.flips:
            lines.append(f'| {r.checkpoint} | {r.variant} | {f.bag} | {f.step} | {f.field} | '
                         f'{f.fp32} | {f.bf16} | {f.margin:.4g} | {f.relative_margin:.2e} | '
                         f'{"yes" if f.own else "no: follows the voxel"} |')
    return '\n'.join(lines) if len(lines) > 2 else 'no disagreements'


@dataclass(frozen=True)
class SpeedRow:
    """fp32 and each variant's forward, interleaved at one thread count."""

    config: str
    threads: int
    timings: dict[str, Timing]            # 'fp32' and each variant


def speed(config_names: Sequence[str], threads: Sequence[int], *, repeats: int,
          slow_repeats: int, device: str = 'cpu') -> list[SpeedRow]:
    """fp32 vs each variant, batch 1, random weights and inputs, interleaved in one loop."""
    rows = []
    before = torch.get_num_threads()
    try:
        for name in config_names:
            config = load_config(name)
            torch.manual_seed(0)
            policy = GNFactorPolicy(config).to(device).eval()
            batch = random_batch(config, 1, torch.device(device))
            inputs = tuple(batch[k] for k in (BatchKey.GRID, BatchKey.PROPRIO,
                                              BatchKey.LANG_TOKENS, BatchKey.LANG_MASK))
            variants = ('fp32', *VARIANTS)
            calls: list[Callable[[], object]] = [
                (lambda v=v: forward(policy, inputs, v)) for v in variants]
            for count in threads:
                torch.set_num_threads(count)
                timings = measure_round_robin(
                    calls, repeats=slow_repeats if name == 'paper' else repeats)
                rows.append(SpeedRow(name, count, dict(zip(variants, timings))))
    finally:
        torch.set_num_threads(before)
    return rows


def speed_table(rows: Sequence[SpeedRow]) -> str:
    """Markdown: medians (ms) and fp32 / variant ratios (> 1 = faster than fp32)."""
    lines = ['| config | threads | repeats | fp32 (ms) | ' + ' | '.join(
        f'{v} (ms) | speed-up' for v in VARIANTS) + ' |',
        '|---|---:|---:|---:|' + '---:|---:|' * len(VARIANTS)]
    for r in rows:
        fp32 = r.timings['fp32'].median_s
        cells = ' | '.join(f'{1e3 * r.timings[v].median_s:.1f} | '
                           f'{fp32 / r.timings[v].median_s:.2f}x' for v in VARIANTS)
        lines.append(f'| {r.config} | {r.threads} | {r.timings["fp32"].repeats} | '
                     f'{1e3 * fp32:.1f} | {cells} |')
    return '\n'.join(lines)


def run_precision(checkpoints: Sequence[str | Path], bags: Sequence[Path], *,
                  configs: Sequence[str], threads: Sequence[int], repeats: int,
                  slow_repeats: int, device: str = 'cpu', progress: bool = True) -> str:
    """The three tables (agreement, disagreements, speed) as one markdown text."""
    from gnfactor_ros.model.checkpoint import load_checkpoint
    from gnfactor_ros.paths import resolve_package_path
    results: list[Agreement] = []
    inputs: dict[str, list[StepInput]] = {}              # per model config: the same grids
    for checkpoint in checkpoints:
        policy, _ = load_checkpoint(resolve_package_path(checkpoint), device=device)
        name = policy.config.name
        if name not in inputs:
            inputs[name] = step_inputs(bags, config_name=name, progress=progress)
        results += agreement(policy, inputs[name], VARIANTS, name=Path(str(checkpoint)).name,
                             progress=progress)
    steps = ', '.join(f'{len(v)} keyframe steps ({k} config)' for k, v in inputs.items())
    parts = [f'Agreement with fp32 over {len(bags)} bags, {steps}:', agreement_table(results),
             'Disagreements (margin: fp32 top-2 Q gap; own flip: still flips with fp32\'s voxel '
             'forced):', flips_table(results)]
    if configs:
        rows = speed(configs, threads, repeats=repeats, slow_repeats=slow_repeats,
                     device=device)
        parts += ['Forward (batch 1, no grad, random weights), medians, variants interleaved:',
                  speed_table(rows)]
    return '\n\n'.join(parts)
