"""Dataset cache: samples match the bag, reuse and rebuild, batch items for the policy."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from gnfactor_ros.core.action_coding import ActionCoder
from gnfactor_ros.core.camera import deproject_depth, depth_from_millimetres
from gnfactor_ros.core.keyframes import discover_keyframes
from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import load_episode, read_messages
from gnfactor_ros.model.batch import BatchKey
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.training.dataset import (
    DatasetConfig, TrainingDataset, build_dataset, collate)

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'push_button_v00_s0000'


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return build_dataset([BAG], tmp_path_factory.mktemp('cache'), DatasetConfig(),
                         progress=False)


@pytest.fixture(scope='module')
def episode():
    return load_episode(BAG, images=True)


@pytest.fixture(scope='module')
def model():
    return load_config('cpu')


def _tcp_at(poses: list, stamp: int) -> tuple[np.ndarray, np.ndarray]:
    before = [p for p in poses if p[0] <= stamp]
    return before[-1][1], before[-1][2]


def test_samples_match_the_bag(cache, episode, model):
    keys = discover_keyframes(episode.joint_velocities, episode.gripper_open)
    starts = [0, *keys[:-1]]
    expert = yaml.safe_load(next(read_messages(BAG, {topics.EPISODE})).msg.data)
    assert len(cache) == len(keys) == len(expert['expert_keyframes'])
    assert cache.instructions == ['push the red button']
    coder = ActionCoder(model.scene, rotation_bins=model.heads.rotation_bins)
    half_voxel = np.asarray(model.scene.resolution) / 2
    poses = [(messages.stamp_ns(m.msg), *messages.pose_arrays(m.msg))
             for m in read_messages(BAG, {topics.TCP_POSE})]
    for i, (start, key) in enumerate(zip(starts, keys)):
        sample = cache.load(i)
        assert (sample.frame, sample.step, sample.episode_keyframes) == (start, i, len(keys))
        assert sample.instruction == episode.instruction
        position, quaternion = _tcp_at(poses, int(episode.stamps_ns[key]))
        action = coder.encode(sample.keyframe_position, sample.keyframe_quaternion,
                              sample.keyframe_gripper_open, sample.keyframe_ignore_collision)
        assert action.in_bounds
        decoded = coder.decode(action)
        assert np.all(np.abs(decoded.position - position) <= half_voxel + 1e-9)
        assert np.degrees(quaternion_angular_distance(decoded.quaternion_xyzw, quaternion)) < 5
        assert sample.keyframe_gripper_open == bool(episode.gripper_open[key])
        assert sample.gripper_open == bool(episode.gripper_open[start])
        assert sample.keyframe_ignore_collision == \
            expert['expert_keyframes'][i]['ignore_collision']


def test_front_cloud_and_target_views(cache, episode):
    front = episode.calibration.cameras['front']
    with_views = 0
    for i in range(len(cache)):
        sample, entry = cache.load(i), cache.entry(i)
        depth = depth_from_millimetres(episode.depth_mm[sample.frame])
        cloud = deproject_depth(depth, front.intrinsics, front.camera_to_base,
                                colors=episode.rgb[sample.frame])
        np.testing.assert_allclose(sample.points, cloud.points, atol=1e-6)
        np.testing.assert_array_equal(sample.colors, cloud.colors)
        stamp = int(episode.stamps_ns[sample.frame])
        assert entry['stamp_ns'] == stamp
        if sample.views is None:
            continue
        with_views += 1
        assert entry['view_stamps'] == [stamp] * len(sample.views.names)
        for v, name in enumerate(sample.views.names):
            camera = episode.calibration.cameras[name]
            np.testing.assert_allclose(sample.views.camera_to_base[v], camera.camera_to_base)
            np.testing.assert_allclose(sample.views.intrinsics[v], camera.intrinsics.matrix)
        assert sample.views.images.shape == (len(sample.views.names), 128, 128, 3)
        assert sample.views.features.dtype == np.float16
        assert sample.views.features.shape[::3] == (len(sample.views.names), 384)
    # Frame 0 is a rest frame: left, right and the 19 orbit views.
    first = cache.load(0).views
    assert first is not None and len(first.names) == 21 and 'orbit_18' in first.names
    assert with_views >= 1
    one = cache.load(0, views=[3])
    assert one.views.names == (first.names[3],)
    np.testing.assert_array_equal(one.views.features[0], first.features[3])


def test_manifest_and_reuse(cache, caplog):
    manifest = json.loads((cache.directory / 'manifest.json').read_text())
    assert manifest['format'] == 1 and manifest['manifest_hash'] == cache.manifest_hash
    assert [b['name'] for b in manifest['bags']] == [BAG.name]
    assert manifest['bags'][0]['size'] > 1e6 and len(manifest['bags'][0]['hash']) == 64
    assert manifest['settings']['teacher'] == 'sim_semantic'
    assert [s['id'] for s in manifest['samples']] == cache.samples
    mtimes = {p: p.stat().st_mtime_ns for p in (cache.directory / 'samples').iterdir()}
    with caplog.at_level(logging.INFO):
        again = build_dataset(BAG.parent / BAG.name, cache.directory, DatasetConfig(),
                              progress=False)
    assert not again.built and cache.built
    assert 'reusing' in caplog.text
    assert again.manifest_hash == cache.manifest_hash
    assert {p: p.stat().st_mtime_ns for p in (cache.directory / 'samples').iterdir()} == mtimes


def test_rebuilds_on_changed_setting_or_bag(cache, tmp_path, caplog):
    directory = tmp_path / 'cache'
    shutil.copytree(cache.directory, directory)
    bag = tmp_path / BAG.name
    shutil.copytree(BAG, bag)
    copied = build_dataset([bag], directory, DatasetConfig(), progress=False)
    assert not copied.built and copied.manifest_hash == cache.manifest_hash
    with caplog.at_level(logging.WARNING):
        fewer = build_dataset([bag], directory, DatasetConfig(views_per_sample=3),
                              progress=False)
    assert fewer.built and fewer.manifest_hash != cache.manifest_hash
    # The samples it replaced are not lost silently: the warning says which setting changed.
    assert 'rebuilding' in caplog.text and 'views_per_sample 0 -> 3' in caplog.text
    assert len(fewer.load(0).views.names) == 3
    mcap = next(bag.glob('*.mcap'))
    os.utime(mcap, ns=(mcap.stat().st_atime_ns, mcap.stat().st_mtime_ns + 10**9))
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        touched = build_dataset([bag], directory, DatasetConfig(views_per_sample=3),
                                progress=False)
    assert touched.built and touched.manifest_hash != fewer.manifest_hash
    assert '1 bags changed' in caplog.text


def test_two_builds_at_once_share_one_cache(cache, tmp_path):
    """Two trainings started together on one cache folder (`bench learning --only gnfactor &
    --only peract`): one builds, the other waits and reuses it; neither deletes the other's
    samples."""
    from concurrent.futures import ThreadPoolExecutor
    directory = tmp_path / 'cache'
    with ThreadPoolExecutor(2) as pool:
        both = list(pool.map(lambda _: build_dataset([BAG], directory, DatasetConfig(),
                                                     progress=False), range(2)))
    assert sorted(c.built for c in both) == [False, True]
    assert both[0].manifest_hash == both[1].manifest_hash == cache.manifest_hash
    assert sorted(p.name for p in (directory / 'samples').iterdir()) == sorted(
        f'{s}.npz' for s in cache.samples)
    assert len(both[0].load(len(cache) - 1).views.names) > 0


def test_another_model_config_reuses_the_cache_also_one_built_before(cache, tmp_path):
    """The extraction never reads the model config, so it is not in the cache's identity; a
    cache whose hash still has it (built before) is reused too, under its own hash."""
    import hashlib
    directory = tmp_path / 'cache'
    shutil.copytree(cache.directory, directory)
    config_path = str(Path(__file__).resolve().parents[1] / 'config' / 'model_cpu.yaml')
    other = build_dataset(BAG.parent / BAG.name, directory,
                          DatasetConfig(model_config=config_path), progress=False)
    assert not other.built and other.manifest_hash == cache.manifest_hash
    # A manifest hashed the old way: model_config 'cpu' in the identity.
    manifest = json.loads((directory / 'manifest.json').read_text())
    identity = {'format': manifest['format'],
                'settings': {**DatasetConfig().identity(), 'model_config': 'cpu'},
                'bags': [{'name': b['name'], 'hash': b['hash']} for b in manifest['bags']]}
    legacy = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
    manifest['manifest_hash'] = legacy
    (directory / 'manifest.json').write_text(json.dumps(manifest))
    old = build_dataset(BAG.parent / BAG.name, directory, DatasetConfig(model_config=config_path),
                        progress=False)
    assert not old.built and old.manifest_hash == legacy      # checkpoints keep matching it
    changed = build_dataset(BAG.parent / BAG.name, directory,
                            DatasetConfig(model_config=config_path, views_per_sample=2),
                            progress=False)
    assert changed.built                                      # a real setting still rebuilds


@pytest.mark.parametrize('field, value', [('views_per_sample', -1), ('feature_pool', 0),
                                          ('teacher', 'no_such_teacher'),
                                          ('model_config', 'no_such_config'),
                                          ('demo_stride', -1), ('instruction_alternatives', 1)])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=str(value)):
        DatasetConfig(**{field: value})


def test_items_collate_into_a_policy_batch(cache, model, language):
    dataset = TrainingDataset(cache, model, augment=None, num_rays=16, seed=3,
                              language=language)
    assert 1 <= len(dataset) <= len(cache)
    # Each item's demo step, for the trainer's first_step_weight: 0, 1, ... per bag.
    steps = dataset.keyframe_steps()
    assert steps == [cache.entry(i)['step'] for i in dataset.indices] and steps[0] == 0
    assert steps == sorted(steps) and len(set(steps)) == len(steps) > 1   # one bag here
    n = model.scene.voxel_size
    item = dataset[0]
    shapes = {BatchKey.GRID: (10, n, n, n), BatchKey.PROPRIO: (4,),
              BatchKey.LANG_TOKENS: (77, 384), BatchKey.LANG_MASK: (77,),
              BatchKey.TRANSLATION_INDEX: (3,), BatchKey.ROTATION_INDEX: (3,),
              BatchKey.GRIPPER_OPEN: (), BatchKey.IGNORE_COLLISION: (),
              BatchKey.RAY_ORIGINS: (16, 3), BatchKey.RAY_DIRECTIONS: (16, 3),
              BatchKey.RAY_RGB: (16, 3), BatchKey.RAY_FEATURE: (16, 384),
              BatchKey.RAY_VALID: ()}
    assert {k: tuple(v.shape) for k, v in item.items()} == shapes
    assert item[BatchKey.GRID][9].sum() > 100                  # occupied voxels
    # Deterministic in (seed, index, epoch); another epoch draws other rays.
    again = dataset[0]
    assert all(torch.equal(item[k], again[k]) for k in item)
    dataset.set_epoch(1)
    assert not torch.equal(dataset[0][BatchKey.RAY_RGB], item[BatchKey.RAY_RGB]) or \
        not torch.equal(dataset[0][BatchKey.RAY_ORIGINS], item[BatchKey.RAY_ORIGINS])
    batch = collate([dataset[i % len(dataset)] for i in range(2)])
    assert batch[BatchKey.GRID].shape == (2, 10, n, n, n)
    torch.manual_seed(0)
    loss, logs = GNFactorPolicy(model)(batch)
    assert torch.isfinite(loss) and np.isfinite(logs['loss_recon'])


def test_baseline_items_and_augment(cache, model, language):
    baseline = dataclasses.replace(model, use_neural_field=False)

    metres = 5 * model.scene.resolution[0]                     # exactly 5 voxels along x

    def shift(sample, rng):
        return dataclasses.replace(sample, points=sample.points + np.float32([metres, 0, 0]),
                                   keyframe_position=sample.keyframe_position + [metres, 0, 0])

    plain = TrainingDataset(cache, baseline, augment=None, num_rays=16, seed=0,
                            language=language)
    moved = TrainingDataset(cache, baseline, augment=shift, num_rays=16, seed=0,
                            language=language)
    assert len(plain) == len(cache)                            # no views needed without field
    a, b = plain[0], moved[0]
    assert not any(k.startswith('ray_') for k in a)
    step = 5
    assert (b[BatchKey.TRANSLATION_INDEX] - a[BatchKey.TRANSLATION_INDEX]).tolist() == \
        [step, 0, 0]
    batch = collate([plain[i] for i in range(2)])
    loss, _ = GNFactorPolicy(baseline)(batch)
    assert torch.isfinite(loss)


def test_demo_augmentation_adds_frames_between_keyframes(cache, model, language, tmp_path):
    stride = 3
    augmented = build_dataset([BAG], tmp_path / 'cache', DatasetConfig(demo_stride=stride),
                              progress=False)
    assert augmented.manifest_hash != cache.manifest_hash
    assert 'demo_stride' not in DatasetConfig().identity()     # caches built before stay valid
    entries = [augmented.entry(i) for i in range(len(augmented))]
    keyframe_entries = [e for e in entries if not e['demo_augmented']]
    extra = [e for e in entries if e['demo_augmented']]
    assert [e['id'] for e in keyframe_entries] == cache.samples
    assert len(extra) >= len(keyframe_entries)
    first = {e['step']: e['frame'] for e in keyframe_entries}
    # A step's keyframe fires at the next step's first frame (or after the last step's).
    ends = {step: first.get(step + 1, 10 ** 9) for step in first}
    for e in extra:
        step = e['step']
        assert first[step] < e['frame'] < ends[step] and (e['frame'] - first[step]) % stride == 0
        assert e['views'] == []
        same = keyframe_entries[step]
        assert e['keyframe_position'] == same['keyframe_position']
        assert e['keyframe_gripper_open'] == same['keyframe_gripper_open']
    # The field's dataset keeps the view-less frames: they train the action heads only.
    dataset = TrainingDataset(augmented, model, augment=None, num_rays=16, seed=0,
                              language=language)
    assert len(dataset) == len(augmented)
    valid = {augmented.entry(dataset.indices[i])['demo_augmented']:
             float(dataset[i][BatchKey.RAY_VALID]) for i in range(len(dataset))}
    assert valid == {False: 1.0, True: 0.0}
    mixed = [i for i in range(len(dataset))
             if augmented.entry(dataset.indices[i])['demo_augmented']][:1] + [0]
    batch = collate([dataset[i] for i in mixed])
    torch.manual_seed(0)
    loss, logs = GNFactorPolicy(model)(batch)
    assert torch.isfinite(loss) and np.isfinite(logs['psnr'])
    assert logs['ray_valid_fraction'] == 0.5
