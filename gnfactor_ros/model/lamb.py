"""LAMB (You et al. 2019, "Large Batch Optimization for Deep Learning", Algorithm 2).

Per parameter tensor w with gradient g, at step t:
    m = b1 m + (1 - b1) g                 v = b2 v + (1 - b2) g^2
    m_hat = m / (1 - b1^t)                v_hat = v / (1 - b2^t)
    r = m_hat / (sqrt(v_hat) + eps) + weight_decay * w
    trust = ||w|| / ||r||   (1 where either norm is 0)
    w = w - lr * trust * r
This is the paper's rule and the default. PerAct and the official GNFactor code train with a copy
of cybertronai's pytorch-lamb, which drops the bias correction ("paper v3 does not use
debiasing") and clamps ||w|| to [0, 10]: `Lamb(..., bias_correction=False, max_weight_norm=10.0)`
reproduces it.

Why our own: torch-optimizer (the usual package) installs next to torch 2.13 without pulling
another torch, but it is archived upstream and its Lamb is the same debias-free, clamped variant,
so it cannot serve as the reference for Algorithm 2; the tests check a transcription of the rule.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

import torch
from torch.optim import Optimizer

from gnfactor_ros.model.config import OptimConfig


class Lamb(Optimizer):
    """Layer-wise adaptive moments optimizer (LAMB) with a per-tensor trust ratio."""

    def __init__(self, params: Iterable[torch.Tensor] | Iterable[dict], lr: float = 1e-3, *,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-6,
                 weight_decay: float = 0.0, bias_correction: bool = True,
                 max_weight_norm: float | None = None) -> None:
        if not (math.isfinite(lr) and lr >= 0.0):
            raise ValueError(f'Lamb lr={lr}: expected a finite value >= 0')
        if len(betas) != 2 or not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f'Lamb betas={betas}: expected two values in [0, 1)')
        if not (math.isfinite(eps) and eps >= 0.0):
            raise ValueError(f'Lamb eps={eps}: expected a finite value >= 0')
        if not (math.isfinite(weight_decay) and weight_decay >= 0.0):
            raise ValueError(f'Lamb weight_decay={weight_decay}: expected a finite value >= 0')
        if max_weight_norm is not None and not max_weight_norm > 0.0:
            raise ValueError(f'Lamb max_weight_norm={max_weight_norm}: expected None or > 0')
        defaults = dict(lr=lr, betas=tuple(betas), eps=eps, weight_decay=weight_decay,
                        bias_correction=bias_correction, max_weight_norm=max_weight_norm)
        super().__init__(params, defaults)

    @torch.no_grad()
    def step(self, closure: Callable[[], torch.Tensor] | None = None) -> torch.Tensor | None:
        """Apply one LAMB update to every parameter that has a gradient; returns closure()."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group['betas']
            for p in group['params']:
                if p.grad is None:
                    continue  # frozen or unused this step: no moments, no decay, no move
                grad = p.grad
                if grad.is_sparse:
                    # Skipping silently would leave an embedding untrained without a word.
                    raise ValueError(f'Lamb got a sparse gradient for a parameter of shape '
                                     f'{tuple(p.shape)}: expected dense gradients')
                state = self.state[p]
                if not state:
                    state['step'] = 0
                    state['exp_avg'] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state['exp_avg_sq'] = torch.zeros_like(p,
                                                           memory_format=torch.preserve_format)
                state['step'] += 1
                m, v = state['exp_avg'], state['exp_avg_sq']
                m.mul_(beta1).add_(grad, alpha=1.0 - beta1)
                v.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
                if group['bias_correction']:
                    t = state['step']
                    m_hat, v_hat = m / (1.0 - beta1 ** t), v / (1.0 - beta2 ** t)
                else:
                    m_hat, v_hat = m, v
                r = m_hat / (v_hat.sqrt() + group['eps'])
                if group['weight_decay'] != 0.0:
                    r.add_(p, alpha=group['weight_decay'])
                w_norm = torch.linalg.vector_norm(p)
                if group['max_weight_norm'] is not None:
                    w_norm = w_norm.clamp(max=group['max_weight_norm'])
                r_norm = torch.linalg.vector_norm(r)
                # torch.where keeps the ratio on the device: no host sync per tensor.
                trust = torch.where((w_norm > 0) & (r_norm > 0), w_norm / r_norm,
                                    torch.ones_like(w_norm))
                p.add_(r * trust, alpha=-group['lr'])
        return loss


def build_optimizer(parameters: Iterable[torch.Tensor],
                    config: OptimConfig) -> torch.optim.Optimizer:
    """The training optimizer exactly as the config says: LAMB (paper or official) or AdamW."""
    if config.optimizer == 'adamw':
        return torch.optim.AdamW(parameters, lr=config.lr, betas=config.betas, eps=config.eps,
                                 weight_decay=config.weight_decay)
    return Lamb(parameters, lr=config.lr, betas=config.betas, eps=config.eps,
                weight_decay=config.weight_decay, bias_correction=config.bias_correction,
                max_weight_norm=config.max_weight_norm)


def learning_rate(config: OptimConfig, step: int, total_steps: int) -> float:
    """The lr of update `step` (1-based) of `total_steps`: warmup, then constant or cosine.

    A pure function of the step, so a resumed run continues the same schedule.
    """
    if step < 1 or total_steps < 1:
        raise ValueError(f'learning_rate step={step}, total_steps={total_steps}: expected >= 1')
    if config.warmup_steps and step <= config.warmup_steps:
        return config.lr * step / config.warmup_steps
    if config.schedule == 'constant':
        return config.lr
    span = max(1, total_steps - config.warmup_steps)
    progress = min(1.0, (step - config.warmup_steps) / span)
    floor = config.final_lr_ratio * config.lr
    return floor + (config.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))
