"""Precompute and the feature cache: hits skip the teacher, a changed model or backend misses."""

import dataclasses

import numpy as np
import pytest
import torch

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.foundation import (
    FeatureCache, FeatureMap, TeacherConfig, TeacherIdentity, TeacherView, build_teacher,
    cached_features, open_feature_cache, plan_resize, precompute_features,
    teacher_config_from_dict)
from gnfactor_ros.foundation.precompute import as_view
from test_teachers_sd import write_tiny_vae
from test_teachers_vision import write_tiny_clip_vision


def views(count, seed=0, size=16):
    rng = np.random.default_rng(seed)
    return [(f'episode0/view{i}', rng.integers(0, 256, (size, size, 3), dtype=np.uint8))
            for i in range(count)]


def vae_config(folder):
    return TeacherConfig(backend='sd_vae_decoder', model=str(folder), device='cpu', image_size=32)


@pytest.fixture
def vae_folder(tmp_path):
    write_tiny_vae(tmp_path / 'sd_a', seed=0)
    return tmp_path / 'sd_a'


def test_precompute_caches_every_view_and_a_rerun_skips_the_teacher(vae_folder, tmp_path):
    teacher = build_teacher(vae_config(vae_folder))
    report = precompute_features(teacher, views(3), tmp_path / 'cache', progress=False)
    assert (report.computed, report.reused, teacher.model_calls) == (3, 0, 3)
    # 16x16x16 float16 = 8 KiB per view plus the npz header
    assert 3 * 16 * 16 * 16 * 2 <= report.bytes_written < 3 * (16 * 16 * 16 * 2 + 2048)
    again = precompute_features(teacher, views(3), tmp_path / 'cache', progress=False, total=3)
    assert (again.computed, again.reused, teacher.model_calls) == (0, 3, 3)


def test_training_reads_the_cache_from_the_config_alone(vae_folder, tmp_path):
    teacher = build_teacher(vae_config(vae_folder))
    view_id, view = views(1)[0]
    precompute_features(teacher, [(view_id, view)], tmp_path / 'cache', progress=False)
    cache = open_feature_cache(vae_config(vae_folder), tmp_path / 'cache')   # no weights loaded
    loaded = cache.load(view_id)
    assert loaded.features.dtype == torch.float16 and loaded.stride == 1
    torch.testing.assert_close(loaded.features.float(), teacher.features(view).features,
                               atol=2e-3, rtol=2e-3)
    assert cache.load('episode0/never_seen') is None


def test_a_changed_model_or_backend_misses(vae_folder, tmp_path):
    root = tmp_path / 'cache'
    precompute_features(build_teacher(vae_config(vae_folder)), views(2), root, progress=False)
    write_tiny_vae(tmp_path / 'sd_b', seed=1)
    other_model = build_teacher(vae_config(tmp_path / 'sd_b'))
    report = precompute_features(other_model, views(2), root, progress=False)
    assert report.computed == 2 and other_model.model_calls == 2
    clip = build_teacher(TeacherConfig(backend='clip_vision', device='cpu', image_size=16,
                                       model=write_tiny_clip_vision(tmp_path / 'clip')))
    assert precompute_features(clip, views(2), root, progress=False).computed == 2
    changed_setting = build_teacher(dataclasses.replace(vae_config(vae_folder), pool=2))
    assert precompute_features(changed_setting, views(2), root, progress=False).computed == 2
    assert len({p.name for p in root.iterdir()}) == 4          # one directory per identity


def test_a_changed_image_under_the_same_view_id_is_recomputed(vae_folder, tmp_path):
    teacher = build_teacher(vae_config(vae_folder))
    (view_id, first), (_, second) = views(2)
    precompute_features(teacher, [(view_id, first)], tmp_path, progress=False)
    assert precompute_features(teacher, [(view_id, second)], tmp_path, progress=False).computed
    cache = open_feature_cache(vae_config(vae_folder), tmp_path)
    fresh = cached_features(teacher, cache, (view_id, second))
    assert teacher.model_calls == 2                               # cached_features hit the cache
    torch.testing.assert_close(fresh.features.float(), teacher.features(second).features,
                               atol=2e-3, rtol=2e-3)


def test_piecewise_constant_maps_are_stored_as_a_palette_losslessly(tmp_path):
    identity = TeacherIdentity(backend='sim_semantic', model='m', key='k', source=None)
    cache = FeatureCache(tmp_path, identity)
    table = torch.randn(3, 384)
    ids = torch.randint(0, 3, (128, 128))
    palette_map = FeatureMap(features=table[ids], stride=1, backend='sim_semantic', model='m')
    size = cache.store('palette', palette_map)
    assert size < 128 * 128 + 3 * 384 * 2 + 4096                  # vs 12 MiB dense
    torch.testing.assert_close(cache.load('palette').features, table[ids].half(), rtol=0, atol=0)
    dense = FeatureMap(features=torch.randn(8, 8, 4), stride=2, backend='x', model='m')
    assert cache.store('dense', dense) >= 8 * 8 * 4 * 2
    torch.testing.assert_close(cache.load('dense').features, dense.features.half())


def test_sd_unet_caches_per_instruction(tmp_path):
    identity = TeacherIdentity(backend='sd_unet', model='m', key='k', source=None)
    cache = FeatureCache(tmp_path, identity)
    assert cache.path('view', 'open the drawer') != cache.path('view', 'close the drawer')
    assert cache.path('a/b c', '').name.startswith('a_b_c-')


@pytest.mark.parametrize('height, width, native, multiple, short, expected', [
    (128, 128, 4, 8, 512, (1, 512, 512)),      # the paper: 128 -> 512 -> 128x128 features
    (480, 640, 4, 8, 512, (4, 480, 640)),      # the real cell's colour camera
    (60, 80, 4, 8, 512, (1, 240, 320)),        # 80x60 rendering views: stride 1, upsampled x4
    (128, 128, 16, 16, 224, (8, 256, 256)),    # ViT-B/16 on a 128 view: 16x16 patches
])
def test_plan_resize_puts_feature_pixels_on_whole_input_pixels(height, width, native, multiple,
                                                               short, expected):
    plan = plan_resize(height, width, native_stride=native, multiple=multiple, short_side=short)
    assert (plan.stride, plan.height, plan.width) == expected
    assert plan.height // native * plan.stride == height


def test_impossible_sizes_and_bad_maps_are_named():
    with pytest.raises(ValueError, match='image 127x127'):
        plan_resize(127, 127, native_stride=4, multiple=8, short_side=512)
    with pytest.raises(ValueError, match=r'FeatureMap.features \(4, 4\)'):
        FeatureMap(features=torch.zeros(4, 4), stride=1, backend='x', model='m')
    with pytest.raises(ValueError, match='view 3: expected a TeacherView'):
        as_view(('a', None, None))
    assert TeacherView('v', np.zeros((2, 2, 3), np.uint8)).instruction == ''


@pytest.mark.parametrize('change, message', [
    ({'backend': 'sd_xl'}, "teacher.backend='sd_xl'"),
    ({'pool': 0}, 'teacher.pool=0'),
    ({'dtype': 'int8'}, "teacher.dtype='int8'"),
    ({'unet_timestep': 1000}, 'teacher.unet_timestep=1000'),
])
def test_bad_teacher_config_values_are_named(change, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(TeacherConfig(), **change)


def test_teacher_configs_from_yaml_mappings_reject_unknown_keys():
    config = teacher_config_from_dict({'backend': 'sd_vae_decoder',
                                       'language': {'backend': 'clip'}})
    assert config.language.backend == 'clip'
    with pytest.raises(ConfigError, match=r"\['stride'\]"):
        teacher_config_from_dict({'stride': 4})
