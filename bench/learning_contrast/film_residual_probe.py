"""Is the FiLM's language input what keeps a policy from following the instruction?

    python bench/learning_contrast/film_residual_probe.py CHECKPOINT CACHE white|raw [STEPS]

The trained policy is frozen; a zero-initialized residual projection is added to its FiLM
(heads.language_film), fed the instruction's mean token as is ('raw') or whitened over the
cache's training instructions ('white'), and trained alone (Adam 3e-3, batch 4) on the
first-step samples of open_drawer and turn_tap of a cache built with instruction
alternatives. Then the first keyframes on 6 held-out layouts (training/first_keyframes.py).
Results of 2026-12-22 (PerAct + alternatives, 300 steps): film_residual_probe_*.log here and
bench/RESULTS.md.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from gnfactor_ros.model.checkpoint import load_checkpoint
from gnfactor_ros.model.heads import LanguageFiLM, masked_token_mean
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.training.cache import DatasetCache
from gnfactor_ros.training.dataset import collate, TrainingDataset
from gnfactor_ros.training.evaluate import CheckpointPolicy, episode_seed
from gnfactor_ros.training.first_keyframes import first_keyframe_choices, summarize

TASKS = ('open_drawer', 'turn_tap')


class ResidualProjection(nn.Module):
    """old(l) + new(z(l)): z the identity ('raw') or the whitening ('white')."""

    def __init__(self, old: nn.Linear, mean: torch.Tensor | None,
                 basis: torch.Tensor | None) -> None:
        super().__init__()
        self.old, self.mean, self.basis = old, mean, basis      # basis (K, D) or None
        width = old.in_features if basis is None else basis.shape[0]
        self.new = nn.Linear(width, old.out_features)
        nn.init.zeros_(self.new.weight)
        nn.init.zeros_(self.new.bias)

    @property
    def weight(self) -> torch.Tensor:          # LanguageFiLM asks whether it trains
        return self.new.weight

    def forward(self, pooled: torch.Tensor) -> torch.Tensor:
        z = pooled if self.basis is None else (pooled - self.mean) @ self.basis.T
        return self.old(pooled) + self.new(z)


def main(checkpoint: str, cache_dir: str, mode: str, steps: int) -> None:
    torch.set_num_threads(1)
    policy, _ = load_checkpoint(checkpoint)
    cache = DatasetCache(Path(cache_dir))
    data = TrainingDataset(cache, policy.config)
    items = [p for p, i in enumerate(data.indices)
             if cache.entry(i)['step'] == 0 and cache.entry(i)['bag'].startswith(TASKS)]
    print(mode, len(items), 'first-step samples', flush=True)
    film = next(m for m in policy.modules() if isinstance(m, LanguageFiLM))
    pooled = torch.stack([masked_token_mean(t[None], m[None])[0]
                          for t, m in (data._lang(s) for s in cache.instructions)])  # (I, D)
    mean = basis = None
    if mode == 'white':
        mean = pooled.mean(0)
        _, s, vt = torch.linalg.svd(pooled - mean, full_matrices=False)
        keep = s > 1e-4 * s[0]
        basis = vt[keep] / s[keep, None] * np.sqrt(len(pooled))              # (K, D)
    film.project = ResidualProjection(film.project, mean, basis)
    for p in policy.parameters():
        p.requires_grad_(False)
    for p in film.project.new.parameters():
        p.requires_grad_(True)
    optimizer = torch.optim.Adam(film.project.new.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    policy.train()
    began = time.time()
    for step in range(steps):
        batch = collate([data[int(i)] for i in rng.choice(items, 4)])
        loss, _ = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 25 == 0:
            print(step, round(float(loss.detach()), 3), round(time.time() - began), flush=True)
    policy.eval()
    cell = SimCell(render='front')
    choices = first_keyframe_choices(CheckpointPolicy(policy), cell, tasks=list(TASKS),
                                     layouts=[episode_seed(0, e) for e in range(6)],
                                     progress=False)
    print(mode, steps, json.dumps(summarize(choices)), flush=True)


if __name__ == '__main__':
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 300)
