"""Model configurations: the paper's numbers are exact, bad values and unknown keys are named."""

import dataclasses

import pytest
import yaml

from gnfactor_ros.core.scene import ConfigError, SceneConfig
from gnfactor_ros.model.config import config_from_dict, GNFactorConfig, load_config


def test_paper_config_has_every_reference_number():
    config = load_config('paper')
    assert config.scene.voxel_size == 100
    assert config.scene.resolution == pytest.approx((0.01, 0.01, 0.01))
    assert config.encoder.channels == (8, 16, 32, 64) and config.encoder.out_channels == 128
    assert config.field.pe_frequencies == 6 and config.field.hidden_dim == 512
    assert config.field.num_blocks == 5 and config.field.feature_dim == 512
    assert config.render.rays_per_step == 512
    assert (config.render.num_coarse, config.render.num_fine_depth,
            config.render.num_fine_extra) == (64, 32, 32)
    assert (config.render.near, config.render.far) == (0.1, 4.0)
    p = config.perceiver
    assert (p.num_latents, p.latent_dim, p.depth, p.self_heads, p.self_dim_head) == \
        (2048, 512, 6, 8, 64)
    assert config.num_tokens == 8077 and p.token_dim == 256 and p.lang_dim == 512
    assert config.heads.rotation_bins == 72
    assert (config.loss.lambda_recon, config.loss.lambda_feat) == (0.01, 0.01)
    assert (config.optim.lr, config.optim.weight_decay, config.optim.batch_size) == \
        (5e-4, 1e-6, 2)


def test_paper_yaml_equals_the_dataclass_defaults():
    # The defaults are the paper's values, so a partial YAML can never drift from the paper.
    assert dataclasses.replace(load_config('paper'), name='paper') == GNFactorConfig()


def test_cpu_config_is_the_same_architecture_smaller():
    paper, cpu = load_config('paper'), load_config('cpu')
    assert cpu.scene.voxel_size < paper.scene.voxel_size
    assert cpu.num_tokens < paper.num_tokens
    assert cpu.use_neural_field and cpu.heads.rotation_bins == paper.heads.rotation_bins
    # Bounds are per cell: the cpu config is the simulated cell's, the paper's is RLBench's.
    assert cpu.scene.bounds_min != paper.scene.bounds_min


def test_unknown_keys_are_named(tmp_path):
    values = yaml.safe_load(open(load_config.__globals__['config_dir']() / 'model_cpu.yaml'))
    values['perceiver']['num_latentz'] = 3
    with pytest.raises(ConfigError, match=r"perceiver: unknown key\(s\) \['num_latentz'\]"):
        config_from_dict(values)
    with pytest.raises(ConfigError, match='lerning_rate'):
        config_from_dict({'lerning_rate': 1})


@pytest.mark.parametrize('kwargs, message', [
    (dict(bounds_min=(0.5, 0, 0), bounds_max=(0.5, 1, 1)), 'axis x: min 0.5 >= max 0.5'),
    (dict(voxel_size=1), 'voxel_size=1'),
    (dict(channel_order='rgbxyz'), "'rgbxyz'"),
])
def test_bad_scene_values_are_named(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        SceneConfig(**kwargs)


def test_voxel_size_must_divide_into_patches():
    with pytest.raises(ConfigError, match='voxel_size=42 is not divisible by .*patch_size=5'):
        config_from_dict({'scene': {'voxel_size': 42}})


def test_missing_config_lists_the_available_ones():
    with pytest.raises(ConfigError, match=r"'nope' not found.*\['cpu', 'paper'\]"):
        load_config('nope')


def test_language_conditioned_field_width_must_match_the_tokens():
    with pytest.raises(ConfigError, match=r'field.language_dim=100: expected 0 .*token_dim=256'):
        config_from_dict({'field': {'language_dim': 100}})
