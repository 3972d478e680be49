"""`gnfactor bench learning`: GNFactor vs the PerAct baseline, same demos, same budget, one table.

Both policies train from the same bags and dataset cache with the same steps, batch and seed
(`--baseline peract` is the same network with the neural field off), then both are evaluated
closed loop on the simulated cell on the same episodes, and offline on held-out demo bags
recorded from layout seeds the training bags do not use. The table puts them side by side with
the GNFactor / PerAct ratio next to the paper's (RLBench, 10 tasks: 31.7% vs 20.4%, 1.55x).

Every stage resumes: a finished training run reloads to a no-op, so an interrupted bench picks
up where it stopped when the same command runs again.
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gnfactor_ros.training.eval_report import ALL, EvalResults, write_report

PAPER_RLBENCH = {'peract': 20.4, 'gnfactor': 31.7}        # multi-task success (%), Table 1
POLICIES = ('gnfactor', 'peract')
LATE_ROWS = 50                       # a batch of 2 makes one row noisy: average the last ones
HELDOUT_FIRST_SEED = 50_000          # held-out demo layouts (training: 0.., evaluation: 100000..)


@dataclass(frozen=True)
class LearningBenchConfig:
    """The whole comparison. The defaults are the shipped models/cpu run (cpu config, 2 cores)."""

    bags: Path | None = None               # None: record demos_per_task demos into OUT/demos
    demos_per_task: int = 20               # the paper's 20 demos per task (seeds 0..19)
    # Of those, the first orbit_demos_per_task carry the 19 orbit views (field supervision);
    # the rest are recorded without them (action samples only). None: all of them.
    orbit_demos_per_task: int | None = None
    out: Path = Path('out/bench_learning')
    model_config: str = 'cpu'
    tasks: tuple[str, ...] = ()            # () = every task of the simulated cell
    steps: int = 5000                      # models/cpu: these, then resumed to 8000
    batch_size: int | None = None          # None: the model config's optim.batch_size
    episodes: int = 25                     # closed-loop episodes per task and seed (train)
    seeds: tuple[int, ...] = (0, 1, 2)
    variants: tuple[str, ...] = ('train',)
    # Generalization variants (distractor, larger, ...): episodes per task and seed, on these
    # seeds. At 5 episodes on one seed (30 per variant) one episode moves a variant by 3.3
    # points and the GNFactor / PerAct ratio by about 0.1x between trainings.
    generalization: tuple[str, ...] = ('distractor', 'larger', 'smaller', 'new_position')
    generalization_episodes: int = 5
    generalization_seeds: tuple[int, ...] = (0,)
    # Success against training steps: every curve_every steps' checkpoint, curve_episodes per
    # task on seed 0 (0: no curve).
    curve_every: int = 500
    curve_episodes: int = 3
    max_steps: int = 10                    # keyframe steps per episode (demos use 4-8)
    # ... or this many per keyframe of the episode's expert when more ('stack 3 blocks': 16 ->
    # 20 steps); training.evaluate.STEPS_PER_EXPERT_KEYFRAME. 0: max_steps for every episode.
    steps_per_expert_keyframe: float = 1.25
    variations: str = 'demos'              # 'demos': those the training bags cover; 'all'
    heldout_per_task: int = 1              # held-out demo bags per task (offline metrics)
    # The training set also holds each first frame once per other instruction it can follow
    # (DatasetConfig.instruction_alternatives; listed by bags from `gnfactor sim record`).
    instruction_alternatives: bool = True
    device: str = 'cpu'
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, 'out', Path(self.out))
        object.__setattr__(self, 'bags', Path(self.bags) if self.bags is not None
                           else self.out / 'demos')
        object.__setattr__(self, 'generalization', tuple(self.generalization))
        object.__setattr__(self, 'seeds', tuple(self.seeds))
        object.__setattr__(self, 'generalization_seeds', tuple(self.generalization_seeds))
        object.__setattr__(self, 'variants', tuple(self.variants))
        from gnfactor_ros.sim.tasks import TASKS, VARIANTS
        object.__setattr__(self, 'tasks', tuple(self.tasks) or tuple(TASKS))
        unknown = sorted(set(self.tasks) - set(TASKS)) + sorted(
            set(self.variants + self.generalization) - set(VARIANTS))
        if unknown:
            raise ValueError(f'learning bench tasks/variants {unknown}: expected tasks from '
                             f'{list(TASKS)} and variants from {list(VARIANTS)}')
        for name in ('steps', 'episodes', 'max_steps', 'generalization_episodes',
                     'curve_every'):
            if getattr(self, name) < 1:
                raise ValueError(f'learning bench {name}={getattr(self, name)}: expected >= 1')
        if self.steps_per_expert_keyframe < 0:
            raise ValueError('learning bench steps_per_expert_keyframe='
                             f'{self.steps_per_expert_keyframe}: expected >= 0')
        if self.variations not in ('demos', 'all'):
            raise ValueError(f"learning bench variations={self.variations!r}: expected 'demos' "
                             "(the training bags' variations) or 'all'")
        if self.orbit_demos_per_task is not None \
                and not 0 <= self.orbit_demos_per_task <= self.demos_per_task:
            raise ValueError(f'learning bench orbit_demos_per_task={self.orbit_demos_per_task}: '
                             f'expected 0..demos_per_task={self.demos_per_task}')
        if self.demos_per_task < 0 or self.curve_episodes < 0:
            raise ValueError(f'learning bench demos_per_task={self.demos_per_task}, '
                             f'curve_episodes={self.curve_episodes}: expected >= 0')
        if self.generalization and not self.generalization_seeds:
            raise ValueError(f'learning bench generalization={list(self.generalization)} with '
                             'no generalization_seeds: expected at least one seed')
        if self.heldout_per_task < 0 or not self.seeds or not self.variants:
            raise ValueError(f'learning bench heldout_per_task={self.heldout_per_task}, '
                             f'seeds={self.seeds}, variants={self.variants}: expected >= 0 '
                             'held-out bags and at least one seed and variant')


@dataclass(frozen=True)
class PolicyOutcome:
    """One trained policy's numbers."""

    name: str                              # 'gnfactor' | 'peract'
    checkpoint: Path
    train_seconds: float
    final_logs: dict[str, float]          # the last logged row
    late_action_loss: float               # loss_action, mean of the last LATE_ROWS logged rows
    results: EvalResults
    offline: dict | None
    curve: tuple[dict, ...] = ()           # {'step', 'success', 'episodes'} sorted by step


@dataclass(frozen=True)
class LearningBenchResult:
    outcomes: dict[str, PolicyOutcome]
    table: str                             # the markdown comparison
    paths: dict[str, Path]


def record_heldout_bags(config: LearningBenchConfig) -> list[Path]:
    """Held-out expert demos of every task, recorded once into OUT/heldout_bags, then reused.

    New layouts (seeds from HELDOUT_FIRST_SEED up) of the first variations, 0..per_task-1,
    which the shipped demo bags cover: offline metrics measure new scenes, not new words.
    """
    from gnfactor_ros.sim.cell import SimCell
    from gnfactor_ros.sim.demos import record_demos
    from gnfactor_ros.sim.tasks import task_class
    if config.heldout_per_task == 0:
        return []
    folder = config.out / 'heldout_bags'
    folder.mkdir(parents=True, exist_ok=True)
    done = folder / 'done.json'
    wanted = {'per_task': config.heldout_per_task, 'tasks': list(config.tasks)}
    with open(folder / '.lock', 'w') as lock:       # two `--only` runs on one OUT: one records
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (done.is_file() and json.loads(done.read_text()) == wanted):
            cell = SimCell(render='none')
            try:
                for task in config.tasks:
                    # The recorder uses variation seed mod count: start at variation 0.
                    count = len(task_class(task).variations)
                    record_demos(task, config.heldout_per_task, folder,
                                 first_seed=-(-HELDOUT_FIRST_SEED // count) * count,
                                 orbit=False, progress=config.progress, cell=cell)
            finally:
                cell.close()
            done.write_text(json.dumps(wanted))
    return sorted(p for p in folder.iterdir() if p.is_dir())


def record_training_demos(config: LearningBenchConfig) -> Path:
    """The training bags: --bags as given, or demos_per_task expert demos of every task
    recorded once into OUT/demos (layout seeds 0.., variation = seed mod count, as
    `gnfactor sim record`), then reused; a lock keeps two `--only` runs from both recording."""
    from gnfactor_ros.sim.cell import SimCell
    from gnfactor_ros.sim.demos import record_demos
    folder = config.out / 'demos'
    if config.bags != folder:
        return config.bags
    folder.mkdir(parents=True, exist_ok=True)
    done = folder / 'done.json'
    orbit = config.demos_per_task if config.orbit_demos_per_task is None \
        else config.orbit_demos_per_task
    wanted = {'per_task': config.demos_per_task, 'tasks': list(config.tasks)}
    if orbit != config.demos_per_task:
        wanted['orbit_per_task'] = orbit
    with open(config.out / '.demos.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (done.is_file() and json.loads(done.read_text()) == wanted):
            if config.demos_per_task < 1:
                raise ValueError(f'learning bench: no --bags and demos_per_task='
                                 f'{config.demos_per_task}: expected bags or >= 1 demos')
            shutil.rmtree(folder)                  # an interrupted recording starts over
            folder.mkdir(parents=True)
            cell = SimCell(render='none')
            try:
                for task in config.tasks:
                    # Seeds 0..orbit-1 with the orbit views, orbit..N-1 without.
                    if orbit:
                        record_demos(task, orbit, folder, orbit=True,
                                     progress=config.progress, cell=cell)
                    if config.demos_per_task > orbit:
                        record_demos(task, config.demos_per_task - orbit, folder,
                                     first_seed=orbit, orbit=False,
                                     progress=config.progress, cell=cell)
            finally:
                cell.close()
            done.write_text(json.dumps(wanted))
    return folder


def train_policy(config: LearningBenchConfig, name: str):
    """Train (or resume to the end) one of the two policies; returns its TrainResult."""
    from gnfactor_ros.model.config import load_config
    from gnfactor_ros.training.pipeline import train_from_bags
    from gnfactor_ros.training.trainer import TrainConfig
    train_config = TrainConfig(
        model_config=load_config(config.model_config), out=config.out / name,
        steps=config.steps, batch_size=config.batch_size, seed=config.seed,
        device=config.device, baseline='' if name == 'gnfactor' else name,
        checkpoint_every=max(1, min(config.curve_every, config.steps)),
        render_every=max(1, min(500, config.steps)))
    return train_from_bags(train_config, config.bags, config.out / 'cache',
                           dataset_config(config), progress=config.progress)


def dataset_config(config: LearningBenchConfig):
    """The DatasetConfig both policies train on (one cache: they differ only in the field)."""
    from gnfactor_ros.training.dataset import DatasetConfig
    return DatasetConfig(model_config=config.model_config,
                         instruction_alternatives=config.instruction_alternatives)


def evaluate_policy(config: LearningBenchConfig, name: str, checkpoint: Path,
                    heldout: list[Path]) -> tuple[EvalResults, dict | None]:
    """Closed loop (train variants, then generalization) + offline, each stage reused while its
    checkpoint and settings hold: OUT/<name>/eval and OUT/<name>/eval_generalization, so that
    more generalization episodes do not re-run the train evaluation."""
    from gnfactor_ros.model.checkpoint import read_checkpoint
    from gnfactor_ros.suite.bag_play_plan import bag_sequence
    from gnfactor_ros.training.evaluate import CheckpointPolicy, demo_variations, offline_metrics
    variations = (demo_variations(bag_sequence(config.bags)) if config.variations == 'demos'
                  else None)
    common = {'checkpoint_step': int(read_checkpoint(checkpoint)['step']),
              'variations': variations, 'tasks': list(config.tasks),
              'max_steps': config.max_steps,
              'steps_per_expert_keyframe': config.steps_per_expert_keyframe}
    policy = None

    def loaded() -> CheckpointPolicy:               # only when some stage has to run
        nonlocal policy
        policy = policy or CheckpointPolicy(checkpoint, config.device)
        return policy

    main_settings = {**common, 'episodes': config.episodes, 'seeds': list(config.seeds),
                     'variants': list(config.variants), 'heldout': [p.name for p in heldout]}
    results, offline = _cached_evaluation(
        config, name, 'eval', main_settings, loaded,
        lambda p: offline_metrics(p, heldout, progress=config.progress) if heldout else None)
    if config.generalization:
        general_settings = {**common, 'episodes': config.generalization_episodes,
                            'seeds': list(config.generalization_seeds),
                            'variants': list(config.generalization)}
        general, _ = _cached_evaluation(config, name, 'eval_generalization', general_settings,
                                        loaded, lambda p: None)
        results = EvalResults(results.records + general.records, max_steps=config.max_steps)
    return results, offline


def _cached_evaluation(config: LearningBenchConfig, name: str, stage: str, settings: dict,
                       policy, offline) -> tuple[EvalResults, dict | None]:
    """evaluate() on settings' episodes, or OUT/<name>/<stage>/results.json when it was written
    with the same settings. policy() loads the policy; offline(policy) adds offline metrics."""
    from gnfactor_ros.training.evaluate import evaluate
    saved = config.out / name / stage / 'results.json'
    if saved.is_file():
        data = json.loads(saved.read_text())
        if data.get('bench_settings') == settings:
            print(f'{name}: reusing the evaluation in {saved.parent}')
            return EvalResults.from_dict(data), data.get('offline')
    predictor = policy()
    results = evaluate(lambda cell: predictor, tasks=settings['tasks'],
                       episodes_per_task=settings['episodes'], seeds=tuple(settings['seeds']),
                       variants=tuple(settings['variants']), max_steps=settings['max_steps'],
                       steps_per_expert_keyframe=settings['steps_per_expert_keyframe'],
                       progress=config.progress, variations=settings['variations'])
    metrics = offline(predictor)
    write_report(results, saved.parent, title=f'Closed-loop evaluation: {name} ({stage})',
                 offline=metrics, extra={'policy': predictor.described,
                                         'bench_settings': settings})
    return results, metrics


def success_curve(config: LearningBenchConfig, name: str) -> list[dict]:
    """Closed-loop success of every curve_every-th checkpoint of one policy, sorted by step.

    curve_episodes per task on seed 0, the train variant; each point is saved to
    OUT/<name>/curve.json and reused while its settings hold.
    """
    from gnfactor_ros.suite.bag_play_plan import bag_sequence
    from gnfactor_ros.training.evaluate import CheckpointPolicy, demo_variations, evaluate
    if config.curve_episodes == 0:
        return []
    folder = config.out / name / 'checkpoints'
    steps = [s for s in range(config.curve_every, config.steps + 1, config.curve_every)]
    if config.steps not in steps:
        steps.append(config.steps)
    path = config.out / name / 'curve.json'
    settings = {'episodes': config.curve_episodes, 'tasks': list(config.tasks),
                'max_steps': config.max_steps, 'variations': config.variations,
                'steps_per_expert_keyframe': config.steps_per_expert_keyframe}
    saved = json.loads(path.read_text()) if path.is_file() else {}
    points = saved.get('points', {}) if saved.get('settings') == settings else {}
    variations = (demo_variations(bag_sequence(config.bags)) if config.variations == 'demos'
                  else None)
    for step in steps:
        checkpoint = folder / f'step_{step:06d}.pt'
        if str(step) in points or not checkpoint.is_file():
            continue
        policy = CheckpointPolicy(checkpoint, config.device)
        results = evaluate(lambda cell: policy, tasks=list(config.tasks),
                           episodes_per_task=config.curve_episodes, seeds=(0,),
                           variants=('train',), max_steps=config.max_steps,
                           steps_per_expert_keyframe=config.steps_per_expert_keyframe,
                           progress=config.progress, variations=variations)
        points[str(step)] = {'step': step, 'episodes': len(results.records),
                             'success': float(np.mean([r.success for r in results.records]))}
        path.write_text(json.dumps({'settings': settings, 'points': points}, indent=1))
    return sorted(points.values(), key=lambda p: p['step'])


def plot_success_curves(outcomes: dict[str, PolicyOutcome], path: Path) -> Path:
    """Closed-loop success (%) against training steps, one line per policy."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, colour in (('peract', '#8c8c8c'), ('gnfactor', '#1f77b4')):
        curve = outcomes[name].curve if name in outcomes else ()
        if curve:
            ax.plot([p['step'] for p in curve], [100 * p['success'] for p in curve], 'o-',
                    color=colour, label=f"{name} ({curve[0]['episodes']} episodes per point)")
    ax.set_xlabel('training step')
    ax.set_ylabel('closed-loop success (%)')
    ax.set_ylim(0, 105)
    ax.set_title('Success against training steps (train variant, seed 0)')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_learning_bench(config: LearningBenchConfig,
                       only: tuple[str, ...] = POLICIES) -> LearningBenchResult | None:
    """Train both, evaluate both, write OUT/results.md, results.json and comparison.png.

    only: run just these policies (e.g. one per GPU or machine on a shared OUT); the table is
    written by the run that finds both trained and evaluated (a last run without `only` does).
    Returns None when the table could not be written yet.
    """
    unknown = sorted(set(only) - set(POLICIES))
    if unknown or not only:
        raise ValueError(f'learning bench only={list(only)}: expected some of {list(POLICIES)}')
    config.out.mkdir(parents=True, exist_ok=True)
    record_training_demos(config)
    heldout = record_heldout_bags(config)
    outcomes = {}
    for name in POLICIES:
        if name not in only:
            continue
        began = time.monotonic()
        trained = train_policy(config, name)
        seconds = float(trained.logs.get('seconds', time.monotonic() - began))
        results, offline = evaluate_policy(config, name, trained.checkpoint, heldout)
        curve = tuple(success_curve(config, name))
        outcomes[name] = PolicyOutcome(name, trained.checkpoint, seconds, dict(trained.logs),
                                       late_mean(trained.csv, 'loss_action'), results, offline,
                                       curve)
    if set(outcomes) != set(POLICIES):
        return None
    table = comparison_markdown(config, outcomes)
    paths = {'md': config.out / 'results.md', 'json': config.out / 'results.json',
             'png': config.out / 'comparison.png', 'curve': config.out / 'success_vs_steps.png'}
    paths['md'].write_text(table)
    paths['json'].write_text(json.dumps(_to_json(config, outcomes), indent=1))
    plot_comparison(outcomes, paths['png'])
    plot_success_curves(outcomes, paths['curve'])
    return LearningBenchResult(outcomes, table, paths)


def ship(result: LearningBenchResult, config: LearningBenchConfig, folder: Path) -> list[Path]:
    """Deployment checkpoints of both policies plus their logs and the comparison, in folder.

    folder/<policy>.pt loads with load_checkpoint (no optimizer: it cannot resume training);
    the repository's models/cpu/ is written this way.
    """
    from gnfactor_ros.model.checkpoint import export_checkpoint
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, outcome in result.outcomes.items():
        written.append(export_checkpoint(outcome.checkpoint, folder / f'{name}.pt'))
        run = config.out / name
        for source, target in ((run / 'train_log.csv', f'{name}_train_log.csv'),
                               (run / 'curves.png', f'{name}_curves.png'),
                               (run / 'eval' / 'results.md', f'{name}_eval.md'),
                               (run / 'eval_generalization' / 'results.md',
                                f'{name}_eval_generalization.md'),
                               (run / 'eval' / 'success.png', f'{name}_success.png')):
            if source.is_file():
                written.append(Path(shutil.copyfile(source, folder / target)))
        renders = sorted((run / 'renders').glob('*.png'))
        if renders:
            written.append(Path(shutil.copyfile(renders[-1], folder / f'{name}_render.png')))
    for path in result.paths.values():              # results.md/.json, comparison.png
        written.append(Path(shutil.copyfile(path, folder / path.name)))
    return written


def late_mean(csv_path: Path, key: str, rows: int = LATE_ROWS) -> float:
    """The mean of `key` over the last `rows` rows of a train_log.csv that have it."""
    with open(csv_path, newline='') as handle:
        values = [float(r[key]) for r in csv.DictReader(handle) if r.get(key)]
    return float(np.mean(values[-rows:])) if values else float('nan')


def _success(outcome: PolicyOutcome, variant: str) -> dict[str, tuple[float, float]]:
    return {r.task: (100 * r.mean, 100 * r.std) for r in outcome.results.summary()
            if r.variant == variant}


def ratio_text(gnfactor: float, peract: float) -> str:
    """GNFactor / PerAct success, or why there is no ratio (PerAct at 0%)."""
    if peract > 0:
        return f'{gnfactor / peract:.2f}x'
    return 'n/a (PerAct 0%)' if gnfactor > 0 else 'n/a (both 0%)'


def comparison_markdown(config: LearningBenchConfig, outcomes: dict[str, PolicyOutcome]) -> str:
    gn, pa = outcomes['gnfactor'], outcomes['peract']
    lines = ['# GNFactor vs PerAct on the simulated xArm7 cell', '',
             f'Same demos ({config.bags}), same budget: {config.steps} training steps each '
             f'(config `{config.model_config}`, seed {config.seed}); closed loop on the same '
             f'{config.episodes} episodes per task and seed, seeds {list(config.seeds)}, at most '
             f'{config.max_steps} keyframe steps (or {config.steps_per_expert_keyframe}x the '
             "episode's expert keyframes when more), "
             + ('the variations the training demos cover' if config.variations == 'demos'
                else 'every variation of each task')
             + '. Success rate (%), mean ± std over seeds.', '']
    for variant in gn.results.variants():
        a, b = _success(gn, variant), _success(pa, variant)
        lines += [f'## Variant `{variant}`', '']
        if variant in config.generalization:
            seeds = list(config.generalization_seeds)
            lines += [f'Generalization: {config.generalization_episodes} episodes per task and '
                      f'seed, seeds {seeds}' + (' (std 0).' if len(seeds) == 1 else '.'), '']
        lines += [
                  '| task | PerAct | GNFactor | GNFactor / PerAct |', '|---|---:|---:|---:|']
        for task in [t for t in a if t != ALL] + [ALL]:
            label = f'**{task}**' if task == ALL else task
            lines.append(f'| {label} | {b[task][0]:.1f} ± {b[task][1]:.1f} | '
                         f'{a[task][0]:.1f} ± {a[task][1]:.1f} | '
                         f'{ratio_text(a[task][0], b[task][0])} |')
        lines.append('')
    paper = PAPER_RLBENCH
    lines += [f'Paper reference (RLBench, 10 tasks, 20 demos each, 100k steps on GPUs): PerAct '
              f'{paper["peract"]}%, GNFactor {paper["gnfactor"]}%, '
              f'{ratio_text(paper["gnfactor"], paper["peract"])}.', '']
    general = [v for v in gn.results.variants() if v in config.generalization]
    if general:
        mean_gn = np.mean([_success(gn, v)[ALL][0] for v in general])
        mean_pa = np.mean([_success(pa, v)[ALL][0] for v in general])
        lines += [f'Generalization, mean over {general}: PerAct {mean_pa:.1f}%, GNFactor '
                  f'{mean_gn:.1f}%, {ratio_text(mean_gn, mean_pa)}.', '']
    lines += ['## Success against training steps (seed 0, train variant)', '',
              '| policy | ' + ' | '.join(f"step {p['step']}" for p in gn.curve) + ' | best |',
              '|---|' + '---:|' * (len(gn.curve) + 1)]
    for outcome in (pa, gn):
        best = max(outcome.curve, key=lambda p: (p['success'], -p['step'])) if outcome.curve \
            else None
        cells = [f"{100 * p['success']:.1f}" for p in outcome.curve][:len(gn.curve)]
        cells += [''] * (len(gn.curve) - len(cells))
        lines.append(f'| {outcome.name} | ' + ' | '.join(cells) + ' | '
                     + (f"step {best['step']} ({100 * best['success']:.1f}%)" if best else '-')
                     + ' |')
    lines += ['', 'The tables above evaluate the LAST checkpoint (as the paper does); the best '
              'one is named for reference, never picked on the evaluation episodes.', '',
              '## Per-keyframe metrics on held-out demo bags', '',
              '| policy | exact voxel | translation <= 1 cm | rotation <= 10 deg '
              '| ... or half a turn about the gripper z | gripper |',
              '|---|---:|---:|---:|---:|---:|']
    for outcome in (pa, gn):
        off = (outcome.offline or {}).get('all', {})
        if 'translation_voxel_accuracy' in off:
            half = off.get('rotation_within_10deg_half_turn')     # not in older evaluations
            lines.append(f"| {outcome.name} | {100 * off['translation_voxel_accuracy']:.1f}% | "
                         f"{100 * off['translation_within_1cm']:.1f}% | "
                         f"{100 * off['rotation_within_10deg']:.1f}% | "
                         + (f'{100 * half:.1f}%' if half is not None else '-') + ' | '
                         f"{100 * off['gripper_accuracy_keyframe']:.1f}% |")
    lines += ['', '## Training and offline keyframe metrics (held-out demo bags)', '',
              '| policy | training time | action loss (last 50 logs) '
              '| translation error median (cm) '
              '| rotation accuracy | gripper accuracy | forced-contact episodes |',
              '|---|---:|---:|---:|---:|---:|---:|']
    for outcome in (pa, gn):
        off = (outcome.offline or {}).get('all', {})
        forced = sum(r.forced for r in outcome.results.records)
        lines.append(
            f'| {outcome.name} | {outcome.train_seconds / 60:.1f} min | '
            f'{outcome.late_action_loss:.2f} | '
            f'{off.get("translation_cm_median", "-")} | '
            + (f'{100 * off["rotation_accuracy"]:.1f}% | {100 * off["gripper_accuracy"]:.1f}%'
               if off.get('answered') else '- | -') + f' | {forced} |')
    return '\n'.join(lines) + '\n'


def plot_comparison(outcomes: dict[str, PolicyOutcome], path: Path) -> Path:
    """Grouped bars per task: PerAct next to GNFactor, std over seeds as error bars (train)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    variant = outcomes['gnfactor'].results.variants()[0]
    rows = {name: _success(o, variant) for name, o in outcomes.items()}
    tasks = [t for t in rows['gnfactor'] if t != ALL] + [ALL]
    x = np.arange(len(tasks))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(tasks)), 4.0))
    for offset, name, colour in ((-0.2, 'peract', '#8c8c8c'), (0.2, 'gnfactor', '#1f77b4')):
        ax.bar(x + offset, [rows[name][t][0] for t in tasks], 0.4,
               yerr=[rows[name][t][1] for t in tasks], capsize=3, label=name, color=colour)
    ax.set_xticks(x, tasks, rotation=20, ha='right')
    ax.set_ylim(0, 105)
    ax.set_ylabel('success (%)')
    ax.set_title(f'GNFactor vs PerAct, same demos and budget ({variant} variant)')
    ax.legend()
    ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _to_json(config: LearningBenchConfig, outcomes: dict[str, PolicyOutcome]) -> dict:
    settings = {k: (str(v) if isinstance(v, Path) else v)
                for k, v in dataclasses.asdict(config).items()}
    return {'config': settings, 'paper_rlbench': PAPER_RLBENCH,
            'policies': {name: {'checkpoint': str(o.checkpoint), 'train_seconds': o.train_seconds,
                                'final_logs': o.final_logs,
                                'late_action_loss': o.late_action_loss, 'offline': o.offline,
                                'success_vs_steps': list(o.curve),
                                **o.results.to_dict()} for name, o in outcomes.items()}}
