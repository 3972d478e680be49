"""torch.distributed for training: one process per device, launched by torchrun.

torchrun sets RANK, WORLD_SIZE and LOCAL_RANK; without them training runs in one process and
nothing here touches torch.distributed. Every rank builds the same model from the same seed, draws
the same global batch indices and takes its own disjoint shard (global position j goes to rank
j % world), so DistributedDataParallel's gradient average over equal shards is exactly the
gradient of the mean loss over the whole global batch, except for one thing: the voxel encoder
normalizes with BatchNorm, whose statistics are per process. On CUDA the wrapper converts it to
SyncBatchNorm (statistics over the global batch: multi-GPU = one GPU on the same batch); torch has
no SyncBatchNorm on CPU, so a gloo run's gradient is the mean of the per-shard gradients (plain DDP
semantics; the test checks exactly that). Rank 0 alone writes logs and checkpoints.
"""

from __future__ import annotations

import datetime
import logging
import os
from dataclasses import dataclass
from typing import Sequence, TypeVar

import torch
import torch.distributed as dist

logger = logging.getLogger(__name__)

T = TypeVar('T')


@dataclass(frozen=True)
class DistributedContext:
    """Where this process sits in the job (world_size 1 = plain single-process training)."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the one process that logs, renders and checkpoints."""
        return self.rank == 0

    def shard(self, items: Sequence[T]) -> list[T]:
        """This rank's disjoint share of a global batch (global position j -> rank j % world)."""
        if len(items) % self.world_size:
            raise ValueError(f'global batch of {len(items)} does not split evenly over '
                             f'{self.world_size} processes: use a batch size divisible by it')
        return list(items[self.rank::self.world_size])


def launched_by_torchrun() -> bool:
    return 'RANK' in os.environ and 'WORLD_SIZE' in os.environ


def init_distributed(device: str | torch.device) -> DistributedContext:
    """Join the torchrun job when there is one (nccl on CUDA, gloo on CPU), else run alone.

    On CUDA each process takes the GPU of its LOCAL_RANK, whatever index `device` named.
    """
    device = torch.device(device)
    if not launched_by_torchrun() or int(os.environ['WORLD_SIZE']) == 1:
        return DistributedContext(rank=0, world_size=1, local_rank=0, device=device)
    rank, world = int(os.environ['RANK']), int(os.environ['WORLD_SIZE'])
    local_rank = int(os.environ.get('LOCAL_RANK', rank))
    if device.type == 'cuda':
        device = torch.device('cuda', local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        # A peer that never comes (a dead rank) fails the job after this many seconds instead
        # of torch's 30 minutes: GNFACTOR_DIST_TIMEOUT_S (default 600).
        timeout = datetime.timedelta(seconds=float(os.environ.get('GNFACTOR_DIST_TIMEOUT_S',
                                                                  '600')))
        dist.init_process_group(backend='nccl' if device.type == 'cuda' else 'gloo',
                                timeout=timeout)
    logger.info('distributed training: rank %d of %d on %s', rank, world, device)
    return DistributedContext(rank=rank, world_size=world, local_rank=local_rank, device=device)


def wrap_model(model: torch.nn.Module, context: DistributedContext) -> torch.nn.Module:
    """DistributedDataParallel around the model when the job has several processes."""
    if not context.enabled:
        return model
    device_ids = None
    if context.device.type == 'cuda':
        device_ids = [context.device.index]
        # Converts the BatchNorm children in place: the policy's attributes and state_dict keys
        # stay the same, so checkpoints of a multi-GPU run load into a plain policy.
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    return torch.nn.parallel.DistributedDataParallel(model, device_ids=device_ids)


def unwrap_model(model: torch.nn.Module) -> torch.nn.Module:
    """The plain module inside a DDP wrapper (what checkpoints store)."""
    return model.module if isinstance(model, torch.nn.parallel.DistributedDataParallel) else model


def mean_over_ranks(values: dict[str, float], context: DistributedContext) -> dict[str, float]:
    """Average loggable floats over the ranks so the logs describe the whole global batch."""
    if not context.enabled or not values:
        return values
    keys = sorted(values)
    tensor = torch.tensor([values[k] for k in keys], dtype=torch.float64,
                          device=context.device if context.device.type == 'cuda' else 'cpu')
    dist.all_reduce(tensor)
    tensor /= context.world_size
    return dict(zip(keys, tensor.tolist()))


def barrier(context: DistributedContext) -> None:
    if context.enabled:
        dist.barrier()


def shutdown(context: DistributedContext) -> None:
    if context.enabled and dist.is_initialized():
        dist.destroy_process_group()
