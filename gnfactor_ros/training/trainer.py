"""Joint training of every GNFactor loss from scratch (REFERENCE 4), resumable bit for bit.

Determinism: update s (1-based) is a pure function of the weights, the optimizer state, the seed
and s. Its batch indices come from a generator seeded by (seed, s); each item of the global batch
is fetched with the global torch / numpy / random RNGs seeded by (seed, s, its position in the
global batch), so a dataset that draws its augmentation and rays from those RNGs gives the same
item however many processes share the batch; the forward pass (stratified render jitter) runs
under a seed of (seed, s, rank). Resuming at step k therefore draws exactly the batches and jitter
of an uninterrupted run. The RNG states also travel in the checkpoint for inspection.
"""

from __future__ import annotations

import dataclasses
import logging
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from tqdm import tqdm

from gnfactor_ros.core.atomic import atomic_copy
from gnfactor_ros.model.checkpoint import read_checkpoint, save_checkpoint
from gnfactor_ros.model.config import config_from_dict, GNFactorConfig
from gnfactor_ros.model.lamb import build_optimizer, learning_rate
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.training import distributed as dist_utils
from gnfactor_ros.training.logs import CsvLog, plot_curves, render_view, save_render

logger = logging.getLogger(__name__)

BASELINES = ('', 'peract')


@dataclass(frozen=True)
class TrainConfig:
    """One training run. None sizes fall back to the model config (optim, render sections)."""

    model_config: GNFactorConfig
    out: Path
    steps: int | None = None              # None: model_config.optim.iterations
    batch_size: int | None = None         # global batch; None: model_config.optim.batch_size
    checkpoint_every: int = 500
    log_every: int = 10
    render_every: int = 500               # 0: never render
    seed: int = 0
    device: str = 'cpu'
    baseline: str = ''                    # 'peract': the same training without the field
    num_rays: int | None = None           # rays per sample; None: model_config.render
    augment: bool = True                  # the config.augment ranges (the dataset applies them)
    render_max_side: int = 64             # rendered views: pixels along the longer side
    # How much more often an episode's first keyframe is drawn than the others (1 = uniform).
    # Why: the first keyframe is where the instruction alone decides (which drawer, which
    # colour); later ones can follow the gripper. The shipped 5000-step PerAct sent 38% of its
    # own training demos' first keyframes > 3 cm off and 6% of the later ones.
    first_step_weight: float = 1.0

    def __post_init__(self) -> None:
        optim, render = self.model_config.optim, self.model_config.render
        for name, default in (('steps', optim.iterations), ('batch_size', optim.batch_size),
                              ('num_rays', render.rays_per_step)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        object.__setattr__(self, 'out', Path(self.out))
        for name in ('steps', 'batch_size', 'checkpoint_every', 'log_every', 'num_rays',
                     'render_max_side'):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f'TrainConfig.{name}={value!r}: expected an integer >= 1')
        if self.render_every < 0:
            raise ValueError(f'TrainConfig.render_every={self.render_every}: expected >= 0')
        if not (isinstance(self.first_step_weight, (int, float))
                and not isinstance(self.first_step_weight, bool)
                and 0 < self.first_step_weight < float('inf')):
            raise ValueError(f'TrainConfig.first_step_weight={self.first_step_weight!r}: '
                             'expected a number > 0 (1 = uniform sampling)')
        if self.baseline not in BASELINES:
            raise ValueError(f'TrainConfig.baseline={self.baseline!r}: expected one of '
                             f"{BASELINES} ('' = GNFactor)")

    @property
    def policy_config(self) -> GNFactorConfig:
        """The network trained: the model config, with the field off for the PerAct baseline."""
        if self.baseline == 'peract':
            return dataclasses.replace(self.model_config, use_neural_field=False)
        return self.model_config

    def to_dict(self) -> dict[str, Any]:
        """Plain values for the checkpoint (the model config travels there on its own)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                  if f.name != 'model_config'}
        values['out'] = str(self.out)
        values['model_config_name'] = self.model_config.name
        return values


@dataclass(frozen=True)
class TrainResult:
    step: int
    logs: dict[str, float]                # the last logged row
    checkpoint: Path
    csv: Path
    curves: Path
    renders: tuple[Path, ...]


def derive_seed(*parts: int) -> int:
    """A 63-bit seed from integers, well mixed (SeedSequence), the same on every platform."""
    state = np.random.SeedSequence([int(p) for p in parts]).generate_state(2, np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2 ** 32)
    random.seed(seed)


def batch_indices(dataset_size: int, batch_size: int, seed: int, step: int,
                  weights: torch.Tensor | None = None) -> list[int]:
    """The global batch of update `step`: distinct indices when the dataset has enough.

    weights (dataset_size,) > 0: drawn in proportion to them (first_step_weight) instead of
    uniformly; still a pure function of (seed, step), so a resumed run draws the same batches.
    """
    generator = torch.Generator().manual_seed(derive_seed(seed, step))
    if weights is not None:
        if weights.shape != (dataset_size,) or not bool((weights > 0).all()):
            raise ValueError(f'batch_indices weights {tuple(weights.shape)}: expected '
                             f'({dataset_size},) all > 0')
        return torch.multinomial(weights, batch_size, replacement=batch_size > dataset_size,
                                 generator=generator).tolist()
    if batch_size <= dataset_size:
        return torch.randperm(dataset_size, generator=generator)[:batch_size].tolist()
    return torch.randint(0, dataset_size, (batch_size,), generator=generator).tolist()


def sample_weights(dataset: Any, first_step_weight: float) -> torch.Tensor | None:
    """(len(dataset),) draw weights: first_step_weight at an episode's first keyframe, 1 at
    the others; None (uniform) at 1.0. The dataset says each item's step (keyframe_steps)."""
    if first_step_weight == 1.0:
        return None
    steps = _dataset_attr(dataset, 'keyframe_steps', None)
    if steps is None:
        raise ValueError(f'first_step_weight={first_step_weight}: the dataset does not say '
                         "its items' keyframe steps (keyframe_steps())")
    first = torch.tensor(steps()) == 0                                  # (len,)
    return torch.where(first, float(first_step_weight), 1.0).double()


def stack_items(items: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack per-sample dicts (no batch dim) into a batch; the dataset's own collate wins."""
    return {key: torch.stack([item[key] for item in items]) for key in items[0]}


def _collate_fn() -> Callable[[Sequence[dict[str, torch.Tensor]]], dict[str, torch.Tensor]]:
    try:
        from gnfactor_ros.training.dataset import collate
    except ImportError:
        return stack_items
    return collate


def _set_instruction_statistics(policy: GNFactorPolicy, dataset: Any) -> None:
    """Fit the FiLM's instruction whitening (heads.film_input whitened) to the training set."""
    if not policy.needs_instruction_statistics:
        return
    instruction_tokens = _dataset_attr(dataset, 'instruction_tokens', None)
    if instruction_tokens is None:
        logger.warning('heads.film_input whitened: the dataset gives no instructions '
                       '(TrainingDataset.instruction_tokens); the FiLM reads the pooled '
                       'instruction only')
        return
    tokens, mask = instruction_tokens()                  # (I, L, D), (I, L)
    if tokens.shape[0] < 2:
        logger.warning('heads.film_input whitened: the dataset has %d distinct instruction(s), '
                       'nothing to whiten; the FiLM reads the pooled instruction only',
                       tokens.shape[0])
        return
    kept = policy.set_instruction_statistics(tokens.to(policy.bounds_min.device),
                                             mask.to(policy.bounds_min.device))
    logger.info('FiLM instruction whitening: %d distinct instructions, %d directions kept',
                tokens.shape[0], kept)


def _dataset_attr(dataset: Any, name: str, default: Any) -> Any:
    """An attribute of the dataset or of its cache (TrainingDataset wraps a DatasetCache)."""
    for source in (dataset, getattr(dataset, 'cache', None)):
        if source is not None and hasattr(source, name):
            return getattr(source, name)
    return default


def fetch_batch(dataset: Any, indices: Sequence[int], positions: Sequence[int], seed: int,
                step: int, device: torch.device) -> dict[str, torch.Tensor]:
    """Items at indices, each under its own (seed, step, global position) RNG seed.

    A dataset with set_epoch (TrainingDataset: items are pure in (seed, index, epoch)) gets the
    step as its epoch, so its augmentation and rays change every step and replay on resume.
    """
    if hasattr(dataset, 'set_epoch'):
        dataset.set_epoch(step)
    items = []
    for index, position in zip(indices, positions):
        seed_everything(derive_seed(seed, step, position, 1))
        items.append(dataset[index])
    return {k: v.to(device) for k, v in _collate_fn()(items).items()}


def compute_gradients(model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, float]:
    """Zero the gradients, run the joint loss forward and backward; returns the loggable floats.

    Under DistributedDataParallel the backward averages the gradients over the ranks.
    """
    model.zero_grad(set_to_none=True)
    loss, logs = model(batch)
    loss.backward()
    return logs


def _resume(path: Path, policy: GNFactorPolicy, optimizer: torch.optim.Optimizer,
            config: TrainConfig, manifest_hash: str) -> tuple[int, float]:
    payload = read_checkpoint(path)
    # Through config_from_dict, as load_checkpoint reads it: a field added since the checkpoint
    # was written takes its default, which is what the code did before the field existed.
    if config_from_dict(payload['config']) != config.policy_config:
        different = [k for k, v in config.policy_config.to_dict().items()
                     if config_from_dict(payload['config']).to_dict().get(k) != v]
        raise ValueError(f'cannot resume from {path}: it was trained with a different model '
                         f'config (differs in {different}); use a new --out or the same config')
    if payload['data_manifest_hash'] != manifest_hash:
        raise ValueError(f'cannot resume from {path}: its data manifest '
                         f'{payload["data_manifest_hash"]!r} differs from the dataset\'s '
                         f'{manifest_hash!r} (bags or dataset settings changed); use a new --out')
    before = payload['extra'].get('train_config', {})
    for key in ('seed', 'batch_size', 'baseline', 'num_rays', 'augment'):
        if key in before and before[key] != getattr(config, key):
            logger.warning('resuming with %s=%r (checkpoint: %r): not bit-for-bit any more',
                           key, getattr(config, key), before[key])
    policy.load_state_dict(payload['model'])
    optimizer.load_state_dict(payload['optimizer'])
    rng = payload['extra'].get('rng', {})
    if 'torch' in rng:
        torch.set_rng_state(rng['torch'])
    logger.info('resumed from %s at step %d', path, payload['step'])
    return int(payload['step']), float(payload['extra'].get('elapsed_s', 0.0))


def _render_target(dataset: Any) -> tuple[dict[str, torch.Tensor], Any] | None:
    """The un-augmented first sample and its recorded extra views, or None without views."""
    load = _dataset_attr(dataset, 'load', None)
    first = int(getattr(dataset, 'indices', [0])[0])        # TrainingDataset item 0 -> cache
    views = load(first).views if load is not None else None
    if views is None or len(views.images) == 0:
        return None
    seed_everything(0)
    if hasattr(dataset, 'set_epoch'):
        dataset.set_epoch(0)
    return dataset[0], views


def train(config: TrainConfig, dataset: Any, *, resume: bool = True,
          render_dataset: Any | None = None, progress: bool = True) -> TrainResult:
    """Train on dataset (len, [i] -> dict of batch tensors without batch dim) into config.out.

    render_dataset: the un-augmented dataset (held out, ideally) whose first sample is rendered
    every render_every steps; default `dataset`. Returns the final step and the last logs.
    """
    context = dist_utils.init_distributed(config.device)
    device, main = context.device, context.is_main
    torch.manual_seed(config.seed)                          # the same initial weights everywhere
    policy = GNFactorPolicy(config.policy_config).to(device)
    optim_config = config.policy_config.optim
    optimizer = build_optimizer(policy.parameters(), optim_config)
    statistics = _dataset_attr(dataset, 'feature_statistics', None)
    if hasattr(policy, 'feature_mean'):
        if statistics is None:
            logger.warning('loss.standardize_features: the dataset gives no teacher feature '
                           'statistics (TrainingDataset.feature_statistics); training on raw '
                           'features (mean 0, std 1)')
        else:
            policy.set_feature_statistics(*(t.to(device) for t in statistics()))
    _set_instruction_statistics(policy, dataset)
    manifest_hash = str(_dataset_attr(dataset, 'manifest_hash', ''))
    checkpoints = config.out / 'checkpoints'
    last = checkpoints / 'last.pt'
    start, elapsed = 0, 0.0
    if resume and last.is_file():
        start, elapsed = _resume(last, policy, optimizer, config, manifest_hash)
    model = dist_utils.wrap_model(policy, context)
    csv_path, curves_path = config.out / 'train_log.csv', config.out / 'curves.png'
    log = CsvLog(csv_path, resume_step=start) if main else None
    renders: list[Path] = []
    target = _render_target(render_dataset or dataset) if policy.renderer is not None else None
    if main and policy.renderer is not None and target is None and config.render_every:
        logger.warning('the dataset has no extra views to render: no view renders this run')
    weights = sample_weights(dataset, config.first_step_weight)
    began, row = time.monotonic(), (log.rows[-1] if log and log.rows else {})
    title = f'{config.policy_config.name} {config.baseline or "gnfactor"}'
    bar = tqdm(range(start + 1, config.steps + 1), initial=start, total=config.steps,
               desc=f'train {config.baseline or "gnfactor"}', unit='step',
               disable=not (progress and main))
    for step in bar:
        indices = batch_indices(len(dataset), config.batch_size, config.seed, step, weights)
        positions = context.shard(range(config.batch_size))
        batch = fetch_batch(dataset, [indices[j] for j in positions], positions, config.seed,
                            step, device)
        seed_everything(derive_seed(config.seed, step, context.rank, 2))
        model.train()
        log_now = step % config.log_every == 0 or step == config.steps
        policy.measure_field_share = log_now and policy.renderer is not None
        lr = learning_rate(optim_config, step, config.steps)
        for group in optimizer.param_groups:
            group['lr'] = lr
        logs = compute_gradients(model, batch)
        if optim_config.grad_clip_norm is not None:
            logs['grad_norm'] = float(torch.nn.utils.clip_grad_norm_(
                policy.parameters(), optim_config.grad_clip_norm))
        optimizer.step()
        bar.set_postfix({k: f'{logs[k]:.3g}' for k in ('loss', 'loss_action', 'loss_recon',
                                                       'psnr') if k in logs})
        render_now = (target is not None and config.render_every
                      and (step % config.render_every == 0 or step == config.steps))
        if log_now or render_now:
            logs = dist_utils.mean_over_ranks(logs, context)
            if main:
                row = {'step': step, **logs, 'lr': optimizer.param_groups[0]['lr'],
                       'seconds': elapsed + time.monotonic() - began}
                if render_now:
                    view = render_view(policy, *target, max_side=config.render_max_side)
                    renders.append(save_render(view, config.out / 'renders' /
                                               f'step_{step:06d}.png', step=step))
                    row['render_psnr'] = view.psnr
                log.append(row)
                plot_curves(log.rows, curves_path, title=title)
        if step % config.checkpoint_every == 0 or step == config.steps:
            if main:
                _save(policy, optimizer, config, dataset, manifest_hash, step,
                      elapsed + time.monotonic() - began, context.world_size)
            dist_utils.barrier(context)
    bar.close()
    if main and log.rows:
        plot_curves(log.rows, curves_path, title=title)     # also after a no-op resume
    dist_utils.shutdown(context)
    return TrainResult(step=max(start, config.steps), logs=dict(row), checkpoint=last,
                       csv=csv_path, curves=curves_path, renders=tuple(renders))


def _save(policy: GNFactorPolicy, optimizer: torch.optim.Optimizer, config: TrainConfig,
          dataset: Any, manifest_hash: str, step: int, elapsed: float, world: int) -> Path:
    rng: dict[str, Any] = {'torch': torch.get_rng_state()}
    if torch.cuda.is_available() and policy.device.type == 'cuda':
        rng['cuda'] = torch.cuda.get_rng_state(policy.device)
    extra = {'instructions': [str(i) for i in _dataset_attr(dataset, 'instructions', [])],
             'train_config': config.to_dict(), 'rng': rng, 'elapsed_s': float(elapsed),
             'world_size': int(world), 'sampler': {'seed': config.seed, 'next_step': step + 1}}
    directory = config.out / 'checkpoints'
    path = save_checkpoint(directory / f'step_{step:06d}.pt', policy, step=step,
                           data_manifest_hash=manifest_hash, optimizer=optimizer, extra=extra)
    atomic_copy(path, directory / 'last.pt')
    logger.info('checkpoint %s (step %d)', path, step)
    return path
