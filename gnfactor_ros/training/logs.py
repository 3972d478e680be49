"""What a person looks at while a model trains: a CSV of every logged number, the curves as a PNG,
and novel views rendered through the neural field next to the ground truth with their PSNR.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gnfactor_ros.model.batch import BatchKey
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.model.rays import camera_rays
from gnfactor_ros.training.sample import TargetViews


class CsvLog:
    """One row per logged step; columns are the union of every row's keys, first seen first.

    Rows are kept in memory and the file is rewritten when a new column appears (a render step
    adds render_psnr), so the header always describes every row. Opening an existing log for a
    resumed run keeps only rows up to the resumed step: a crash after the last checkpoint leaves
    rows that the resumed run is about to log again.
    """

    def __init__(self, path: Path, *, resume_step: int | None = None) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, float]] = []
        self.columns: list[str] = []
        if resume_step is not None and self.path.is_file():
            with self.path.open(newline='') as handle:
                for row in csv.DictReader(handle):
                    values = {k: float(v) for k, v in row.items() if v not in ('', None)}
                    if 'step' in values:
                        values['step'] = int(values['step'])      # rewritten as it was logged
                    if values.get('step', math.inf) <= resume_step:
                        self._remember(values)
        self._rewrite()

    def _remember(self, row: dict[str, float]) -> bool:
        new = [k for k in row if k not in self.columns]
        self.columns.extend(new)
        self.rows.append(row)
        return bool(new)

    def _rewrite(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open('w', newline='') as handle:
            writer = csv.DictWriter(handle, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(self.rows)

    def append(self, row: dict[str, float]) -> None:
        if self._remember(dict(row)) or not self.path.is_file():
            self._rewrite()
            return
        with self.path.open('a', newline='') as handle:
            csv.DictWriter(handle, fieldnames=self.columns).writerow(row)


SMOOTHING = 10           # a batch of 2 makes single rows noisy; the CSV keeps every raw value


def smoothed(values: tuple[float, ...] | list[float], window: int = SMOOTHING) -> np.ndarray:
    """Trailing running mean (the first rows average what exists so far)."""
    values = np.asarray(values, dtype=np.float64)
    sums = np.cumsum(values)
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    sums[window:] = sums[window:] - sums[:-window]
    return sums / counts


def plot_curves(rows: list[dict[str, float]], path: Path, *, title: str = '') -> Path:
    """Losses (log scale) on the left, accuracies and PSNR on the right, against the step."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    psnr_axis = right.twinx()
    for key in sorted({k for row in rows for k in row}):
        points = [(row['step'], row[key]) for row in rows if key in row and 'step' in row]
        if not points:
            continue
        steps, values = zip(*points)
        if key.startswith('loss'):
            left.plot(steps, smoothed(values), label=key,
                      linewidth=2.0 if key == 'loss' else 1.0)
        elif key.startswith('acc'):
            right.plot(steps, smoothed(values), label=key)
        elif key == 'psnr':
            psnr_axis.plot(steps, smoothed(values), '--', label=key, color='grey')
        elif 'psnr' in key:
            psnr_axis.plot(steps, values, '--o' if key == 'render_psnr' else '--', label=key,
                           color='black' if key == 'render_psnr' else 'grey', markersize=3)
    left.set_yscale('log')
    left.set_xlabel('step')
    left.set_title(f'losses (running mean of {SMOOTHING} logged rows)')
    for axis, where in ((left, 'upper right'), (right, 'upper left'), (psnr_axis, 'lower right')):
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7, loc=where)
    right.set_xlabel('step')
    right.set_title('accuracies (solid), PSNR dB (dashed, right axis; render: dots)')
    figure.suptitle(title)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path


def psnr(rendered: np.ndarray, target: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of two images with values in [0, 1]."""
    mse = float(np.mean((np.asarray(rendered, np.float64) - np.asarray(target, np.float64)) ** 2))
    return -10.0 * math.log10(max(mse, 1e-10))


@dataclass(frozen=True)
class RenderedView:
    """One target view rendered through the field at a (possibly downscaled) pixel grid."""

    rgb: np.ndarray          # (h, w, 3) float in [0, 1], the field's fine (or coarse) pass
    target: np.ndarray       # (h, w, 3) float in [0, 1], the recorded view at the same pixels
    depth: np.ndarray        # (h, w) rendered distance along each ray, metres
    psnr: float
    name: str


@torch.no_grad()
def render_view(policy: GNFactorPolicy, item: dict[str, torch.Tensor], views: TargetViews,
                index: int = 0, *, max_side: int = 64, chunk: int = 4096) -> RenderedView:
    """Render views[index] from an un-augmented item (batch tensors without batch dim).

    Pixels every `stride` = ceil(max(H, W) / max_side) in both directions, rays through their
    centres exactly as training samples them. The policy is put in eval mode for the pass (no
    stratified jitter) and restored.
    """
    device = policy.device
    height, width = views.images.shape[1:3]
    stride = max(1, math.ceil(max(height, width) / max_side))
    us = torch.arange(0, width, stride)
    vs = torch.arange(0, height, stride)
    grid_v, grid_u = torch.meshgrid(vs, us, indexing='ij')                        # (h, w)
    pixels = torch.stack([grid_u, grid_v], dim=-1).reshape(1, -1, 2).float()      # (1, P, 2)
    k = torch.as_tensor(views.intrinsics[index], dtype=torch.float32)[None]
    pose = torch.as_tensor(views.camera_to_base[index], dtype=torch.float32)[None]
    rays = camera_rays(k, pose, pixels)
    was_training = policy.training
    policy.eval()
    try:
        lang, mask = item[BatchKey.LANG_TOKENS][None].to(device), None
        if BatchKey.LANG_MASK in item:
            mask = item[BatchKey.LANG_MASK][None].to(device)
        volume = policy.encode_and_act(item[BatchKey.GRID][None].to(device),
                                       item[BatchKey.PROPRIO][None].to(device), lang,
                                       mask).volume
        colours, depths = [], []
        for start in range(0, pixels.shape[1], chunk):
            part = {BatchKey.RAY_ORIGINS: rays.origins[:, start:start + chunk].to(device),
                    BatchKey.RAY_DIRECTIONS: rays.directions[:, start:start + chunk].to(device),
                    BatchKey.LANG_TOKENS: lang}
            if mask is not None:
                part[BatchKey.LANG_MASK] = mask
            final = policy.render(volume, part).final
            colours.append(final.rgb[0].float().cpu())                            # (p, 3)
            depths.append(final.depth[0].float().cpu())                           # (p,)
    finally:
        policy.train(was_training)
    h, w = len(vs), len(us)
    rgb = torch.cat(colours).reshape(h, w, 3).clamp(0, 1).numpy()
    depth = torch.cat(depths).reshape(h, w).numpy()
    target = views.images[index][::stride, ::stride].astype(np.float32) / 255.0   # (h, w, 3)
    return RenderedView(rgb=rgb, target=target, depth=depth, psnr=psnr(rgb, target),
                        name=views.names[index] if index < len(views.names) else str(index))


def save_render(view: RenderedView, path: Path, *, step: int) -> Path:
    """Ground truth | rendered RGB | rendered depth, PSNR in the title (the paper's figure)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(10, 3.6))
    for axis, image, label in zip(axes, (view.target, view.rgb, view.depth),
                                  ('ground truth', 'rendered', 'rendered depth (m)')):
        shown = axis.imshow(image, cmap='viridis' if image.ndim == 2 else None)
        axis.set_title(label)
        axis.axis('off')
        if image.ndim == 2:
            figure.colorbar(shown, ax=axis, fraction=0.046)
    figure.suptitle(f'step {step}, view {view.name}: PSNR {view.psnr:.2f} dB')
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path
