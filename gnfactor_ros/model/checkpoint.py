"""GNFactor checkpoints: weights + the exact config + training step + the data manifest's hash.

One file (torch.save of a plain dict, loaded with weights_only=True so a checkpoint cannot run
code). The config travels with the weights, so a checkpoint always rebuilds the network it was
trained as; loading into a different config is refused with the first mismatching tensor named.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from gnfactor_ros.model.config import config_from_dict, GNFactorConfig
from gnfactor_ros.core.atomic import atomic_write
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.paths import resolve_package_path

FORMAT = 'gnfactor_ros.checkpoint'
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, or does not fit the requested model."""


@dataclass(frozen=True)
class CheckpointInfo:
    """What a checkpoint says about itself besides its weights."""

    path: Path
    config: GNFactorConfig
    step: int
    data_manifest_hash: str
    extra: dict[str, Any]


def save_checkpoint(path: str | Path, policy: GNFactorPolicy, *, step: int,
                    data_manifest_hash: str = '', optimizer: torch.optim.Optimizer | None = None,
                    extra: dict[str, Any] | None = None) -> Path:
    """Write policy (and optionally optimizer) state atomically: never half a file on a crash."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': FORMAT, 'version': FORMAT_VERSION, 'config': policy.config.to_dict(),
        'step': int(step), 'data_manifest_hash': data_manifest_hash,
        'model': {k: v.detach().cpu() for k, v in policy.state_dict().items()},
        'optimizer': optimizer.state_dict() if optimizer is not None else None,
        'extra': extra or {},
    }
    return atomic_write(path, lambda f: torch.save(payload, f))


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict, validated for format and version (package:// URLs resolve)."""
    path = resolve_package_path(path)
    if not path.is_file():
        raise CheckpointError(f'checkpoint {str(path)!r} does not exist: expected a file written '
                              'by `gnfactor train` (save_checkpoint)')
    try:
        payload = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unpickling failure is the same user error
        raise CheckpointError(f'checkpoint {str(path)!r} is not readable: {error}') from error
    found = payload.get('format') if isinstance(payload, dict) else None
    if found != FORMAT:
        raise CheckpointError(f'{str(path)!r} is not a gnfactor_ros checkpoint (format '
                              f'{found!r}, expected {FORMAT!r})')
    if payload.get('version') != FORMAT_VERSION:
        raise CheckpointError(f'checkpoint {str(path)!r} has format version '
                              f'{payload.get("version")!r}: expected {FORMAT_VERSION}')
    return payload


def load_checkpoint(path: str | Path, *, device: str | torch.device = 'cpu',
                    expected_config: GNFactorConfig | None = None
                    ) -> tuple[GNFactorPolicy, CheckpointInfo]:
    """Rebuild the policy a checkpoint was trained as and load its weights (eval mode).

    expected_config: when given (e.g. a node's configured model), the checkpoint's config must
    equal it; otherwise the error names the first differing section.
    """
    path = resolve_package_path(path)
    payload = read_checkpoint(path)
    config = config_from_dict(payload['config'])
    if expected_config is not None and config != expected_config:
        different = [name for name in config.to_dict()
                     if config.to_dict()[name] != expected_config.to_dict()[name]]
        raise CheckpointError(f'checkpoint {str(path)!r} was trained with config '
                              f'{config.name!r}, which differs from the expected '
                              f'{expected_config.name!r} in {different}')
    policy = GNFactorPolicy(config)
    state = payload['model']
    own = policy.state_dict()
    for key, tensor in own.items():
        if key not in state:
            raise CheckpointError(f'checkpoint {str(path)!r} lacks tensor {key!r}')
        if state[key].shape != tensor.shape:
            raise CheckpointError(f'checkpoint {str(path)!r} tensor {key!r} has shape '
                                  f'{tuple(state[key].shape)}: expected {tuple(tensor.shape)}')
    unexpected = sorted(set(state) - set(own))
    if unexpected:
        raise CheckpointError(f'checkpoint {str(path)!r} has unexpected tensors {unexpected[:5]}')
    policy.load_state_dict(state)
    policy.to(device).eval()
    info = CheckpointInfo(path=Path(path), config=config, step=int(payload['step']),
                          data_manifest_hash=str(payload['data_manifest_hash']),
                          extra=dict(payload['extra']))
    return policy, info


# Training-only state, left out of a deployment checkpoint (it is 2/3 of a LAMB run's file).
TRAINING_ONLY_EXTRA = ('rng', 'sampler')


def export_checkpoint(source: str | Path, target: str | Path) -> Path:
    """A deployment copy of a training checkpoint: weights, config, step, manifest and extra
    (training instructions, train config), without the optimizer state and RNG states.

    The copy loads into the same policy (load_checkpoint) but cannot resume training.
    """
    payload = read_checkpoint(source)
    payload['optimizer'] = None
    payload['extra'] = {k: v for k, v in payload['extra'].items()
                        if k not in TRAINING_ONLY_EXTRA}
    payload['extra']['exported_from'] = str(source)
    return atomic_write(target, lambda f: torch.save(payload, f))
