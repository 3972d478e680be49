"""`gnfactor info`: a configuration's shapes and parameter counts per module."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import torch
from torch import nn

from gnfactor_ros.model.batch import BatchKey, random_batch
from gnfactor_ros.model.config import GNFactorConfig, load_config
from gnfactor_ros.model.policy import GNFactorPolicy

HELP = "print a model config's tensor shapes and parameter counts per module"


@dataclass(frozen=True)
class ModuleInfo:
    name: str
    parameters: int
    input_shapes: str
    output_shapes: str


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', default='cpu', help="model config: 'cpu', 'paper' or a path")
    parser.add_argument('--no-forward', action='store_true',
                        help='parameter counts only (skip the batch-1 forward that finds shapes)')
    parser.add_argument('--device', default='cuda' if torch.cuda.is_available() else 'cpu')


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _describe(value: object) -> str:
    if isinstance(value, torch.Tensor):
        return 'x'.join(str(d) for d in value.shape)
    if isinstance(value, (tuple, list)):
        return ', '.join(_describe(v) for v in value if v is not None)
    if hasattr(value, '__dataclass_fields__'):
        parts = [f'{k}={_describe(getattr(value, k))}' for k in value.__dataclass_fields__
                 if isinstance(getattr(value, k), torch.Tensor)]
        nested = [f'{k}({_describe(getattr(value, k))})' for k in value.__dataclass_fields__
                  if hasattr(getattr(value, k), '__dataclass_fields__')]
        return ', '.join(parts + nested)
    return type(value).__name__


def module_table(config: GNFactorConfig, *, forward: bool,
                 device: torch.device) -> list[ModuleInfo]:
    """Per top-level module: parameters and (optionally) the shapes of a batch-1 pass."""
    policy = GNFactorPolicy(config).to(device).eval()
    modules = {'encoder (3D UNet)': policy.encoder, 'perceiver (Perceiver IO)': policy.perceiver,
               'heads (Q trans/rot/open/collide)': policy.heads}
    if policy.language_query is not None:
        modules['language voxel query'] = policy.language_query
    if policy.language_film is not None:
        modules['language FiLM (heads)'] = policy.language_film
    if policy.renderer is not None:
        modules['neural feature field'] = policy.renderer
    shapes: dict[str, tuple[str, str]] = {}
    if forward:
        def recorder(name: str):
            def hook(module: nn.Module, args: tuple, output: object) -> None:
                shapes[name] = (_describe(args), _describe(output))
            return hook
        hooks = [m.register_forward_hook(recorder(name)) for name, m in modules.items()]
        batch = random_batch(config, 1, device, num_rays=min(64, config.render.rays_per_step))
        with torch.no_grad():
            out = policy.encode_and_act(batch[BatchKey.GRID], batch[BatchKey.PROPRIO],
                                        batch[BatchKey.LANG_TOKENS], batch[BatchKey.LANG_MASK])
            if policy.renderer is not None:
                policy.render(out.volume, batch)
        for hook in hooks:
            hook.remove()
    rows = [ModuleInfo(name, count_parameters(m), *shapes.get(name, ('', '')))
            for name, m in modules.items()]
    rows.append(ModuleInfo('total', count_parameters(policy), '', ''))
    return rows


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    n = config.scene.voxel_size
    print(f'config {config.name!r}: {n}^3 voxels over {config.scene.bounds_min} .. '
          f'{config.scene.bounds_max} m, {config.num_tokens} Perceiver tokens '
          f'({config.patch_grid}^3 voxel patches + {config.perceiver.lang_tokens} language), '
          f'{config.perceiver.num_latents} x {config.perceiver.latent_dim} latents, '
          f'neural field {"on" if config.use_neural_field else "off (PerAct baseline)"}')
    rows = module_table(config, forward=not args.no_forward, device=torch.device(args.device))
    width = max(len(r.name) for r in rows)
    print(f'{"module":<{width}}  {"parameters":>12}  input -> output (batch 1)')
    for row in rows:
        shapes = f'{row.input_shapes} -> {row.output_shapes}' if row.input_shapes else ''
        print(f'{row.name:<{width}}  {row.parameters:>12,}  {shapes}')
    return 0
