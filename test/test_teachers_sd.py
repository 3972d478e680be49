"""Stable Diffusion teachers end to end on tiny random diffusers models saved to a folder."""

import numpy as np
import pytest
import torch

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.foundation import MissingModelError, TeacherConfig, build_teacher
from gnfactor_ros.foundation.random_models import write_tiny_clip


def write_tiny_vae(folder, seed=0):
    """3 levels (8, 16, 16): latent at 1/4, decoder up_blocks[1] at 1/2 with 16 channels."""
    from diffusers import AutoencoderKL
    torch.manual_seed(seed)
    vae = AutoencoderKL(in_channels=3, out_channels=3, latent_channels=4, layers_per_block=1,
                        down_block_types=('DownEncoderBlock2D',) * 3,
                        up_block_types=('UpDecoderBlock2D',) * 3,
                        block_out_channels=(8, 16, 16), norm_num_groups=4, sample_size=32)
    vae.save_pretrained(folder / 'vae')
    return vae.eval()


def write_tiny_unet(folder, seed=0):
    from diffusers import UNet2DConditionModel
    torch.manual_seed(seed)
    UNet2DConditionModel(sample_size=8, in_channels=4, out_channels=4, layers_per_block=1,
                         down_block_types=('CrossAttnDownBlock2D', 'DownBlock2D'),
                         up_block_types=('UpBlock2D', 'CrossAttnUpBlock2D'),
                         block_out_channels=(16, 32), cross_attention_dim=32,
                         attention_head_dim=4, norm_num_groups=4).save_pretrained(folder / 'unet')


@pytest.fixture(scope='module')
def sd_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp('sd')
    write_tiny_vae(folder)
    write_tiny_unet(folder)
    write_tiny_clip(folder, subfolder='text_encoder', tokenizer_subfolder='tokenizer')
    return folder


def image(height=16, width=16, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def vae_config(folder, **kwargs):
    return TeacherConfig(backend='sd_vae_decoder', model=str(folder), device='cpu',
                         image_size=32, **kwargs)


def test_vae_decoder_tap_is_up_block_1_resnet_1_at_the_views_resolution(sd_folder):
    teacher = build_teacher(vae_config(sd_folder))
    feature_map = teacher.features(image())
    # 16x16 view -> resized to 32 (as 128 -> 512) -> latent 8 -> tap at 16x16 = stride 1
    assert feature_map.features.shape == (16, 16, 16) and feature_map.stride == 1
    assert feature_map.features.dtype == torch.float32 and teacher.channels == 16
    assert feature_map.backend == 'sd_vae_decoder' and feature_map.model == str(sd_folder)


def test_vae_decoder_feature_equals_the_decoders_own_forward_at_that_layer(sd_folder):
    teacher = build_teacher(vae_config(sd_folder))
    view = image(seed=3)
    captured = []
    layer = teacher.vae.decoder.up_blocks[1].resnets[1]
    hook = layer.register_forward_hook(lambda module, inputs, output: captured.append(output))
    x = torch.from_numpy(view).permute(2, 0, 1)[None].float() / 255.0
    x = torch.nn.functional.interpolate(x, size=(32, 32), mode='bilinear', antialias=True)
    with torch.no_grad():
        teacher.vae(x * 2 - 1, sample_posterior=False)          # clean latent: posterior mode
    hook.remove()
    torch.testing.assert_close(teacher.features(view).features,
                               captured[0][0].permute(1, 2, 0))


def test_vae_decoder_is_deterministic_and_depends_on_the_image(sd_folder):
    first = build_teacher(vae_config(sd_folder)).features(image(seed=1)).features
    second = build_teacher(vae_config(sd_folder)).features(image(seed=1)).features
    other = build_teacher(vae_config(sd_folder)).features(image(seed=2)).features
    assert torch.equal(first, second) and not torch.allclose(first, other)


def test_pooling_and_non_square_views_keep_whole_pixel_strides(sd_folder):
    pooled = build_teacher(vae_config(sd_folder, pool=2)).features(image())
    assert pooled.features.shape == (8, 8, 16) and pooled.stride == 2
    wide = build_teacher(vae_config(sd_folder)).features(image(16, 24))
    assert wide.features.shape == (16, 24, 16) and wide.stride == 1


def test_a_bad_tap_is_rejected_with_the_models_layout(sd_folder):
    with pytest.raises(ConfigError, match='vae_decoder_block=5.*3 up-blocks'):
        build_teacher(vae_config(sd_folder, vae_decoder_block=5))


def test_unet_feature_is_caption_conditioned_and_deterministic(sd_folder):
    config = TeacherConfig(backend='sd_unet', model=str(sd_folder), device='cpu',
                           image_size=32, unet_block=0)
    teacher = build_teacher(config)
    view = image(seed=4)
    drawer = teacher.features(view, instruction='open the drawer')
    # 16x16 view -> 32 input -> latent 8 -> UNet 4 -> up_blocks[0] (+upsampler) at 8x8
    assert drawer.features.shape == (8, 8, 32) and drawer.stride == 2
    again = build_teacher(config).features(view, instruction='open the drawer')
    other = teacher.features(view, instruction='stack the blocks')
    assert torch.equal(drawer.features, again.features)
    assert not torch.allclose(drawer.features, other.features)
    assert teacher.text.model_calls == 2                  # captions go through the CLIP encoder


def test_a_folder_without_the_unet_names_the_missing_subfolder(tmp_path):
    write_tiny_vae(tmp_path)
    with pytest.raises(MissingModelError, match="no 'unet' subfolder.*teacher.model"):
        build_teacher(TeacherConfig(backend='sd_unet', model=str(tmp_path), device='cpu'))


def test_a_missing_sd_folder_says_which_folder_and_how_to_provide_it(tmp_path):
    missing = tmp_path / 'stable-diffusion-v1-3'
    with pytest.raises(MissingModelError) as error:
        build_teacher(vae_config(missing))
    assert str(missing) in str(error.value) and 'download them once' in str(error.value)


# diffusers' own hub call passes a deprecated argument; not ours to fix.
@pytest.mark.filterwarnings('ignore:The `local_dir_use_symlinks` argument is deprecated')
def test_a_hub_id_offline_fails_fast_with_one_clear_message(monkeypatch):
    monkeypatch.setenv('HF_HUB_OFFLINE', '1')
    config = TeacherConfig(backend='sd_vae_decoder', device='cpu')
    with pytest.raises(MissingModelError) as error:
        build_teacher(config)
    message = str(error.value)
    assert "hub id 'CompVis/stable-diffusion-v1-4'" in message and 'teacher.model' in message
    assert error.value.__cause__ is None
