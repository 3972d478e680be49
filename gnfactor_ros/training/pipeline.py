"""Demo bags -> dataset cache -> trained checkpoint (`gnfactor train`, `gnfactor bench learning`).

Under torchrun, rank 0 builds (or validates) the cache first and the other ranks then find it
complete, so no two processes write it at once.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import torch

from gnfactor_ros.training import distributed
from gnfactor_ros.training.augment import augment_sample
from gnfactor_ros.training.dataset import build_dataset, DatasetConfig, TrainingDataset
from gnfactor_ros.training.trainer import train, TrainConfig, TrainResult


def sample_augmentation(config: TrainConfig) -> Callable | None:
    """The dataset's Augment callable (sample, rng) -> sample, or None when there is none.

    Zero ranges (a cell whose demos already cover its layouts) mean no augmentation at all: the
    samples stay bit-exact instead of passing through an identity transform.
    """
    scene, ranges = config.model_config.scene, config.model_config.augment
    if not config.augment or (ranges.translation_m <= 0 and ranges.yaw_deg <= 0
                              and ranges.scale <= 1):
        return None

    def shift(sample, rng):  # noqa: ANN001, ANN202 - the dataset's Augment callable
        return augment_sample(sample, rng, ranges, scene)
    return shift


def train_from_bags(config: TrainConfig, bags: Path, cache_dir: Path,
                    dataset_config: DatasetConfig, *, resume: bool = True,
                    progress: bool = True) -> TrainResult:
    """Build or reuse the cache of `bags` in cache_dir, then train config (resuming when asked).

    A finished run (its last.pt at config.steps) resumes to a no-op, so callers can re-run the
    same command to pick up where an interrupted one stopped.
    """
    context = distributed.init_distributed(config.device)
    progress = progress and context.is_main
    if context.is_main:
        cache = build_dataset(bags, cache_dir, dataset_config, progress=progress)
    distributed.barrier(context)
    if not context.is_main:
        cache = build_dataset(bags, cache_dir, dataset_config, progress=False)
    device = context.device if context.device.type == 'cuda' else torch.device('cpu')
    policy_model = config.policy_config              # no rays for the baseline
    dataset = TrainingDataset(cache, policy_model, augment=sample_augmentation(config),
                              num_rays=config.num_rays, seed=config.seed, device=device)
    render_dataset = TrainingDataset(cache, policy_model, augment=None,
                                     num_rays=config.num_rays, seed=config.seed, device=device,
                                     language=dataset.language)
    result = train(config, dataset, resume=resume, render_dataset=render_dataset,
                   progress=progress)
    if context.is_main or not os.environ.get('RANK'):
        print(f'trained {config.baseline or "gnfactor"} ({config.model_config.name}) to step '
              f'{result.step} on {len(dataset)} samples (cache {cache_dir}, manifest '
              f'{cache.manifest_hash[:12]})')
        print(f'checkpoint: {result.checkpoint}')
        print(f'log:        {result.csv}')
        print(f'curves:     {result.curves}')
        if result.renders:
            print(f'renders:    {result.renders[-1].parent} ({len(result.renders)} PNGs, last '
                  f'PSNR {result.logs.get("render_psnr", float("nan")):.2f} dB)')
    return result
