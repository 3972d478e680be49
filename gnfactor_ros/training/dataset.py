"""The training dataset: cached RawSamples -> augmented, voxelized, coded batch items.

build_dataset / DatasetCache / DatasetConfig live in training/cache.py (re-exported here).
TrainingDataset(cache, model) gives one dict per sample with BatchKey keys and no batch
dimension; collate() stacks them. An item is a pure function of (seed, index, epoch): set
`dataset.epoch` (or call set_epoch) before each epoch, so a resumed run draws the same
augmentation, target view and rays.

With the neural field on, a sample without target views (training/extract.py: views are
recorded at rest frames only, so a demo-augmented frame has none) still trains the action heads:
its item carries placeholder rays and ray_valid 0, which the reconstruction loss leaves out
(model/losses.py), and samples with views carry ray_valid 1. only_with_views=True keeps only
the samples with views.
"""

from __future__ import annotations

import logging
from typing import Callable, Sequence

import numpy as np
import torch

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.model.batch import BatchKey, make_proprio
from gnfactor_ros.model.config import GNFactorConfig
from gnfactor_ros.model.rays import sample_ray_batch
from gnfactor_ros.foundation import (LanguageEncoder, LanguageEncoderConfig,
                                     build_language_encoder, language_backend_for_width)
from gnfactor_ros.training.cache import DatasetCache, DatasetConfig, build_dataset
from gnfactor_ros.training.sample import RawSample

__all__ = ['DatasetCache', 'DatasetConfig', 'TrainingDataset', 'build_dataset', 'collate',
           'language_backend_for']

LOG = logging.getLogger(__name__)
Augment = Callable[[RawSample, np.random.Generator], RawSample]


def language_backend_for(model: GNFactorConfig) -> str:
    """The language encoder backend whose token width matches the model's perceiver."""
    return language_backend_for_width(model.perceiver.lang_dim)


class TrainingDataset(torch.utils.data.Dataset):
    """Batch items of a DatasetCache for one model config (module docstring)."""

    def __init__(self, cache: DatasetCache, model: GNFactorConfig, *,
                 augment: Augment | None = None, num_rays: int | None = None, seed: int = 0,
                 device: str | torch.device = 'cpu', language: LanguageEncoder | None = None,
                 only_with_views: bool | None = None) -> None:
        self.cache = cache
        self.model = model
        self.augment = augment
        self.num_rays = int(num_rays or model.render.rays_per_step)
        self.seed = int(seed)
        self.epoch = 0
        self.device = torch.device(device)
        if self.num_rays <= 0:
            raise ValueError(f'num_rays={num_rays}: expected > 0')
        self.voxelizer = Voxelizer(model.scene, device=self.device)
        self.coder = ActionCoder(model.scene, rotation_bins=model.heads.rotation_bins)
        if language is None:
            language = build_language_encoder(LanguageEncoderConfig(
                backend=language_backend_for(model), max_tokens=model.perceiver.lang_tokens,
                device=str(self.device), cache_dir=str(cache.directory / 'language')))
        self.language = language
        self._tokens: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        self.rays = model.use_neural_field
        with_views = [i for i in range(len(cache)) if cache.entry(i)['views']]
        self.indices = with_views if only_with_views else list(range(len(cache)))
        if self.rays and len(with_views) < len(self.indices):
            LOG.info('dataset: %d of %d samples have target views; the others train the action '
                     'heads only (ray_valid 0)', len(with_views), len(self.indices))
        if not self.indices or (self.rays and not with_views):
            raise ValueError(f'dataset cache {cache.directory}: no samples'
                             + (' with target views (the neural field needs some)'
                                if self.rays or only_with_views else ''))

    def feature_statistics(self, max_views: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-channel mean and std (F,) float32 of the teacher features over the training set.

        Over up to max_views target views spread evenly over the samples (deterministic);
        std is floored at 1e-3 so a constant channel does not blow up. Computed once.
        """
        if getattr(self, '_feature_statistics', None) is None:
            views = [(i, v) for i in self.indices
                     for v in range(len(self.cache.entry(i)['views']))]
            if not views:
                raise ValueError(f'dataset cache {self.cache.directory}: no target views, so no '
                                 'teacher feature statistics')
            chosen = [views[k] for k in np.unique(np.linspace(0, len(views) - 1, max_views)
                                                  .round().astype(int))]
            total = total_sq = None
            count = 0
            for index, view in chosen:
                features = self.cache.load(index, views=[view]).views.features
                flat = features.reshape(-1, features.shape[-1]).astype(np.float64)  # (h w, F)
                total = flat.sum(0) if total is None else total + flat.sum(0)
                squares = (flat ** 2).sum(0)
                total_sq = squares if total_sq is None else total_sq + squares
                count += flat.shape[0]
            mean = total / count
            std = np.sqrt(np.maximum(total_sq / count - mean ** 2, 0.0))
            self._feature_statistics = (torch.from_numpy(mean).float(),
                                        torch.from_numpy(np.maximum(std, 1e-3)).float())
        return self._feature_statistics

    def instruction_tokens(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The distinct instructions of the items, sorted: tokens (I, L, D) float32, mask (I, L).

        What the FiLM's whitening is fitted to (GNFactorPolicy.set_instruction_statistics).
        """
        texts = sorted({self.cache.entry(i)['instruction'] for i in self.indices})
        tokens, masks = zip(*(self._lang(text) for text in texts))
        return torch.stack(tokens), torch.stack(masks)

    def keyframe_steps(self) -> list[int]:
        """The demo step (0 = the episode's first keyframe) each item predicts, in item order."""
        return [int(self.cache.entry(i)['step']) for i in self.indices]

    def set_epoch(self, epoch: int) -> None:
        """Items of the next epoch draw from (seed, index, epoch)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.indices)

    def _lang(self, instruction: str) -> tuple[torch.Tensor, torch.Tensor]:
        if instruction not in self._tokens:
            embedding = self.language.encode(instruction)
            self._tokens[instruction] = (embedding.tokens.float().to(self.device),   # (L, D)
                                         embedding.mask.bool().to(self.device))      # (L,)
        return self._tokens[instruction]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        seeds = np.random.SeedSequence([self.seed, int(index), self.epoch]).generate_state(2)
        rng = np.random.default_rng(int(seeds[0]))
        generator = torch.Generator().manual_seed(int(seeds[1]))
        views = len(self.cache.entry(self.indices[index])['views'])
        # The target view is drawn before loading: only its feature map is read.
        chosen = [int(rng.integers(views))] if self.rays and views else []
        sample = self.cache.load(self.indices[index], views=chosen)
        if self.augment is not None:
            sample = self.augment(sample, rng)
        grid = self.voxelizer.voxelize(sample.points, sample.colors).grid      # (10, N, N, N)
        tokens, mask = self._lang(sample.instruction)
        action = self.coder.encode(sample.keyframe_position, sample.keyframe_quaternion,
                                   sample.keyframe_gripper_open,
                                   sample.keyframe_ignore_collision)
        item = {
            BatchKey.GRID: grid,
            # One episode length for training and evaluation: the model's, not the demo's.
            BatchKey.PROPRIO: make_proprio(sample.gripper_open, sample.finger_positions,
                                           sample.step, self.model.episode_keyframes
                                           ).to(self.device),
            BatchKey.LANG_TOKENS: tokens, BatchKey.LANG_MASK: mask,
            BatchKey.TRANSLATION_INDEX: torch.as_tensor(action.translation_index,
                                                        dtype=torch.int64, device=self.device),
            BatchKey.ROTATION_INDEX: torch.as_tensor(action.rotation_index, dtype=torch.int64,
                                                     device=self.device),
            BatchKey.GRIPPER_OPEN: torch.tensor(action.gripper_open, device=self.device),
            BatchKey.IGNORE_COLLISION: torch.tensor(action.ignore_collision,
                                                    device=self.device),
        }
        if self.rays:
            has_views = sample.views is not None and len(sample.views.names) > 0
            item.update(self._ray_item(sample, generator) if has_views
                        else self._placeholder_rays())
            item[BatchKey.RAY_VALID] = torch.tensor(float(has_views), device=self.device)
        return item

    def _placeholder_rays(self) -> dict[str, torch.Tensor]:
        """Rays for a sample without views: straight down through the scene box, zero targets.
        ray_valid 0 keeps them out of the loss; real geometry keeps the renderer finite."""
        scene, r = self.model.scene, self.num_rays
        centre = (torch.tensor(scene.bounds_min) + torch.tensor(scene.bounds_max)) / 2
        top = torch.tensor([float(centre[0]), float(centre[1]), float(scene.bounds_max[2]) + 1.0])
        return {BatchKey.RAY_ORIGINS: top.expand(r, 3).clone().to(self.device),      # (R, 3)
                BatchKey.RAY_DIRECTIONS: torch.tensor([0.0, 0.0, -1.0]).expand(r, 3)
                .clone().to(self.device),                                         # (R, 3)
                BatchKey.RAY_RGB: torch.zeros(r, 3, device=self.device),            # (R, 3)
                BatchKey.RAY_FEATURE: torch.zeros(r, self.model.field.feature_dim,
                                                  device=self.device)}            # (R, F)

    def _ray_item(self, sample: RawSample, generator: torch.Generator) -> dict[str, torch.Tensor]:
        views, v = sample.views, 0
        if views.features is None:
            raise ValueError(f'sample {sample.bag} step {sample.step}: views without teacher '
                             'features; the neural field needs them')
        features = torch.from_numpy(views.features[v:v + 1].astype(np.float32))  # (1, h, w, F)
        if features.shape[-1] != self.model.field.feature_dim:
            raise ValueError(f'teacher features have {features.shape[-1]} channels; the model '
                             f'field.feature_dim is {self.model.field.feature_dim}')
        image = torch.from_numpy(views.images[v:v + 1]).float() / 255.0        # (1, H, W, 3)
        batch = sample_ray_batch(
            image.to(self.device), torch.from_numpy(views.intrinsics[v:v + 1]).to(self.device),
            torch.from_numpy(views.camera_to_base[v:v + 1]).to(self.device), self.num_rays,
            features=features.to(self.device), generator=generator)
        return {BatchKey.RAY_ORIGINS: batch.rays.origins[0].float(),            # (R, 3)
                BatchKey.RAY_DIRECTIONS: batch.rays.directions[0].float(),      # (R, 3)
                BatchKey.RAY_RGB: batch.rgb[0].float(),                         # (R, 3)
                BatchKey.RAY_FEATURE: batch.feature[0].float()}                 # (R, F)


def collate(items: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack items into a batch dict: every key gains a leading batch dimension."""
    if not items:
        raise ValueError('collate: expected at least one item')
    keys = set(items[0])
    for item in items[1:]:
        if set(item) != keys:
            raise ValueError(f'collate: items have different keys {sorted(keys)} and '
                             f'{sorted(item)} (a sample without target views among ones with?)')
    return {k: torch.stack([item[k] for item in items]) for k in items[0]}
