"""The trainer: loss falls, logs and renders are written, resume is bit for bit, the PerAct
baseline has no field, and two gloo processes give the gradients (and weights) of one process.

The model is the cpu config shrunk further (16^3 voxels, a few channels) so a step takes tens of
milliseconds; the dataset is in memory and draws its rays from the global RNG like the real one.
"""

import dataclasses
import datetime
import os
import socket

import numpy as np

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from gnfactor_ros.model.batch import random_batch
from gnfactor_ros.model.checkpoint import read_checkpoint
from gnfactor_ros.model.config import config_from_dict, load_config
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.training.distributed import DistributedContext, wrap_model
from gnfactor_ros.training.sample import TargetViews
from gnfactor_ros.training.trainer import (batch_indices, compute_gradients, sample_weights,
                                           train, TrainConfig)
from gnfactor_ros.training.logs import CsvLog

CPU = torch.device('cpu')


def tiny_config(perturb=True):
    values = load_config('cpu').to_dict()
    values['scene']['voxel_size'] = 16
    values['encoder'].update(channels=[4, 4, 8, 8], out_channels=8)
    values['perceiver'].update(patch_size=4, patch_channels=8, num_latents=16, latent_dim=16,
                               depth=1, self_heads=2, self_dim_head=8, cross_dim_head=8,
                               lang_tokens=8, lang_dim=16, out_channels=8)
    values['field'].update(hidden_dim=16, num_blocks=1, feature_dim=8)
    values['render'].update(rays_per_step=16, num_coarse=8, num_fine_depth=4, num_fine_extra=4,
                            perturb=perturb)
    values['heads'].update(mlp_hidden=16)
    values['optim'].update(warmup_steps=2)          # runs of a dozen steps
    return config_from_dict(values)


class _Cache:
    """Stands in for DatasetCache.load(i).views: one downward-looking 12 x 16 view."""

    def load(self, index):
        config = tiny_config()
        centre = (np.array(config.scene.bounds_min) + np.array(config.scene.bounds_max)) / 2
        pose = np.eye(4)
        pose[:3, :3] = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]]).T  # columns x, y, z
        pose[:3, 3] = centre + [0, 0, 1.0]
        k = np.array([[10.0, 0, 7.5], [0, 10.0, 5.5], [0, 0, 1]])
        image = np.random.default_rng(index).integers(0, 255, (1, 12, 16, 3), dtype=np.uint8)
        return type('Raw', (), {'views': TargetViews(images=image, intrinsics=k[None],
                                                     camera_to_base=pose[None], features=None,
                                                     names=('top',))})()


class TinyDataset:
    """Items of random_batch; random_rays draws 16 of 32 rays per item from the global RNG."""

    def __init__(self, config, size=4, random_rays=True):
        batch = random_batch(config, size, CPU, num_rays=32)
        self.items = [{k: v[i] for k, v in batch.items()} for i in range(size)]
        self.random_rays = random_rays
        self.manifest_hash = 'tiny-manifest'
        self.instructions = ['stack the blocks']
        self.cache = _Cache()

    def __len__(self):
        return len(self.items)

    def __getitem__(self, index):
        chosen = torch.randperm(32)[:16] if self.random_rays else torch.arange(16)
        return {k: v[chosen] if k.startswith('ray_') else v for k, v in self.items[index].items()}


def _run(tmp_path, name, **kwargs):
    settings = dict(model_config=tiny_config(), out=tmp_path / name, steps=4, batch_size=2,
                    checkpoint_every=2, log_every=1, render_every=0, num_rays=16)
    settings.update(kwargs)
    dataset = TinyDataset(settings['model_config'], random_rays=kwargs.pop('random_rays', True))
    settings.pop('random_rays', None)
    return train(TrainConfig(**settings), dataset, progress=False)


def _rows(path):
    return CsvLog(path, resume_step=10 ** 9).rows


def test_config_is_validated_and_defaults_come_from_the_model():
    config = TrainConfig(model_config=tiny_config(), out='run')
    assert config.batch_size == 2 and config.steps == 5000 and config.num_rays == 16
    assert TrainConfig(model_config=tiny_config(), out='r', baseline='peract').policy_config \
        .use_neural_field is False
    with pytest.raises(ValueError, match='batch_size'):
        TrainConfig(model_config=tiny_config(), out='r', batch_size=0)
    with pytest.raises(ValueError, match='baseline'):
        TrainConfig(model_config=tiny_config(), out='r', baseline='rvt')


def test_first_step_weight_draws_first_keyframes_that_much_more_often():
    class Steps:                                   # 3 first keyframes among 12 items
        def __len__(self):
            return 12

        def keyframe_steps(self):
            return [0, 1, 2, 3] * 3

    assert sample_weights(Steps(), 1.0) is None                       # uniform as before
    weights = sample_weights(Steps(), 3.0)
    assert weights.tolist() == [3.0, 1.0, 1.0, 1.0] * 3
    draws = [i for step in range(4000) for i in batch_indices(12, 2, 0, step, weights)]
    first = np.mean([i % 4 == 0 for i in draws])
    # 9 of 18 weight units: half of the draws (uniform: a quarter).
    assert 0.45 < first < 0.55, first
    assert all(len(set(batch_indices(12, 2, 0, s, weights))) == 2 for s in range(50))
    assert batch_indices(12, 2, 0, 7, weights) == batch_indices(12, 2, 0, 7, weights)  # resume
    with pytest.raises(ValueError, match='first_step_weight=0'):
        TrainConfig(model_config=tiny_config(), out='r', first_step_weight=0)
    with pytest.raises(ValueError, match='keyframe_steps'):
        sample_weights([1, 2], 2.0)


def test_loss_falls_and_csv_curves_renders_checkpoint_are_written(tmp_path):
    result = _run(tmp_path, 'gnf', steps=12, render_every=6, checkpoint_every=6, log_every=3,
                  random_rays=False)
    rows = _rows(result.csv)
    assert [r['step'] for r in rows] == [3, 6, 9, 12]
    # The action loss: the reconstruction term's stratified jitter (lambda_recon 3) moves the
    # total by about as much as a dozen steps lower it.
    assert rows[-1]['loss_action'] < rows[0]['loss_action'] - 0.05
    assert {'loss_recon', 'loss_action', 'psnr', 'lr', 'seconds'} <= set(rows[0])
    assert [r['step'] for r in rows if 'render_psnr' in r] == [6, 12]
    assert result.curves.read_bytes()[:4] == b'\x89PNG'
    assert [p.name for p in result.renders] == ['step_000006.png', 'step_000012.png']
    assert all(p.read_bytes()[:4] == b'\x89PNG' for p in result.renders)
    payload = read_checkpoint(result.checkpoint)
    assert payload['step'] == 12 and payload['data_manifest_hash'] == 'tiny-manifest'
    assert payload['extra']['instructions'] == ['stack the blocks']
    assert payload['extra']['train_config']['batch_size'] == 2
    assert (tmp_path / 'gnf' / 'checkpoints' / 'step_000006.pt').is_file()


def test_resume_continues_bit_for_bit(tmp_path):
    whole = _run(tmp_path, 'whole', steps=4, log_every=2)
    _run(tmp_path, 'split', steps=2, log_every=2)
    resumed = _run(tmp_path, 'split', steps=4, log_every=2)
    rows_whole, rows_split = _rows(whole.csv), _rows(resumed.csv)
    assert [r['step'] for r in rows_split] == [2, 4]
    for a, b in zip(rows_whole, rows_split):
        assert a['loss'] == b['loss'] and a['loss_recon'] == b['loss_recon']
    assert resumed.logs['loss'] == whole.logs['loss']
    left = read_checkpoint(whole.checkpoint)['model']
    right = read_checkpoint(resumed.checkpoint)['model']
    assert all(torch.equal(left[k], right[k]) for k in left)
    with pytest.raises(ValueError, match='manifest'):
        dataset = TinyDataset(tiny_config())
        dataset.manifest_hash = 'other'
        train(TrainConfig(model_config=tiny_config(), out=tmp_path / 'split', steps=5,
                          batch_size=2, render_every=0), dataset, progress=False)


def test_resume_accepts_a_checkpoint_older_than_a_defaulted_field_only(tmp_path):
    first = _run(tmp_path, 'old', steps=2)
    for path in first.checkpoint.parent.glob('*.pt'):   # step_*.pt and last.pt
        payload = torch.load(path, weights_only=False)
        del payload['config']['augment']['scale']    # written before augment.scale existed
        torch.save(payload, path)
    resumed = _run(tmp_path, 'old', steps=4)          # its default (1.0) is what it trained with
    assert read_checkpoint(resumed.checkpoint)['step'] == 4
    changed = dataclasses.replace(tiny_config(), augment=dataclasses.replace(
        tiny_config().augment, scale=1.2))
    with pytest.raises(ValueError, match=r"differs in \['augment'\]"):
        _run(tmp_path, 'old', steps=6, model_config=changed)


def test_peract_baseline_has_no_field(tmp_path):
    result = _run(tmp_path, 'peract', steps=2, baseline='peract', render_every=1)
    payload = read_checkpoint(result.checkpoint)
    assert payload['config']['use_neural_field'] is False
    assert not [k for k in payload['model'] if k.startswith('renderer')]
    assert not {'loss_recon', 'psnr', 'render_psnr'} & set(_rows(result.csv)[-1])
    assert result.renders == ()


def _free_port():
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def _worker(rank, port, train_port, out):
    torch.set_num_threads(1)
    config = tiny_config(perturb=False)
    # Both groups give up after 120 s: a lost peer fails the test instead of hanging CI.
    dist.init_process_group('gloo', init_method=f'tcp://127.0.0.1:{port}', rank=rank,
                            world_size=2, timeout=datetime.timedelta(seconds=120))
    context = DistributedContext(rank=rank, world_size=2, local_rank=rank, device=CPU)
    torch.manual_seed(0)
    model = wrap_model(GNFactorPolicy(config), context)
    batch = random_batch(config, 4, CPU)
    shard = torch.tensor(context.shard(range(4)))
    compute_gradients(model, {k: v[shard] for k, v in batch.items()})
    compute_gradients(model, {k: v[shard] for k, v in batch.items()})  # DDP's 2nd-pass checks
    grads = {n: p.grad.clone() for n, p in model.module.named_parameters()}
    dist.destroy_process_group()
    os.environ.update(RANK=str(rank), WORLD_SIZE='2', LOCAL_RANK=str(rank),
                      MASTER_ADDR='127.0.0.1', MASTER_PORT=str(train_port),
                      GNFACTOR_DIST_TIMEOUT_S='120')
    train(TrainConfig(model_config=config, out=out / 'ddp', steps=2, batch_size=4,
                      render_every=0), TinyDataset(config), progress=False)
    if rank == 0:
        torch.save(grads, out / 'grads.pt')


def test_two_gloo_processes_match_one_process(tmp_path):
    """The same global batch of 4 split over two gloo ranks gives one process's gradient.

    BatchNorm statistics are per process on CPU (no SyncBatchNorm there), so the one-process
    reference is the mean of its gradients on the two shards, each shard its own BN batch; the
    shards are the trainer's own (global position j -> rank j % 2).
    """
    config = tiny_config(perturb=False)
    # Two separately chosen free ports: port + 1 may be one of gloo's own connections.
    ports = {_free_port()}
    while len(ports) < 2:
        ports.add(_free_port())
    mp.spawn(_worker, args=(*sorted(ports), tmp_path), nprocs=2, join=True)
    torch.manual_seed(0)
    policy = GNFactorPolicy(config)
    batch = random_batch(config, 4, CPU)
    reference = {}
    # One thread, as each rank: the oneDNN kernels' sums follow the thread count, and this
    # tiny BatchNorm'd model turns that float rounding into ~1e-3 relative gradient changes.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for rank in range(2):
            shard = torch.tensor(DistributedContext(rank, 2, rank, CPU).shard(range(4)))
            compute_gradients(policy, {k: v[shard] for k, v in batch.items()})
            for name, parameter in policy.named_parameters():
                reference[name] = reference.get(name, 0) + parameter.grad / 2
    finally:
        torch.set_num_threads(threads)
    grads = torch.load(tmp_path / 'grads.pt')
    assert set(grads) == set(reference)
    for name, expected in reference.items():
        torch.testing.assert_close(grads[name], expected, rtol=1e-4, atol=1e-5)
    # And the whole trainer under torchrun-style env vars: rank 0 alone wrote the checkpoint.
    payload = read_checkpoint(tmp_path / 'ddp' / 'checkpoints' / 'last.pt')
    assert payload['step'] == 2 and payload['extra']['world_size'] == 2
    assert [r['step'] for r in _rows(tmp_path / 'ddp' / 'train_log.csv')] == [2]


def test_curves_are_running_means_of_the_logged_rows():
    from gnfactor_ros.training.logs import smoothed
    assert smoothed([1.0, 2.0, 3.0, 4.0, 5.0], window=2).tolist() == [1.0, 1.5, 2.5, 3.5, 4.5]
    assert smoothed([4.0, 0.0, 8.0], window=10).tolist() == [4.0, 2.0, 4.0]
