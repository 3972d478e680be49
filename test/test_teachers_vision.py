"""clip_vision and dino teachers end to end on tiny random ViTs saved to a folder."""

import numpy as np
import pytest
import torch

from gnfactor_ros.foundation import TeacherConfig, build_teacher
from gnfactor_ros.foundation.vision import CLIP_MEAN, CLIP_STD


def write_tiny_clip_vision(folder, seed=0):
    from transformers import CLIPVisionConfig, CLIPVisionModel
    torch.manual_seed(seed)
    CLIPVisionModel(CLIPVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                                     num_attention_heads=4, image_size=32,
                                     patch_size=8)).save_pretrained(folder)
    return str(folder)


def image(height=32, width=32, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


@pytest.fixture(scope='module')
def clip_vision(tmp_path_factory):
    folder = write_tiny_clip_vision(tmp_path_factory.mktemp('clip_vision'))
    return build_teacher(TeacherConfig(backend='clip_vision', model=folder, device='cpu',
                                       image_size=32))


def test_clip_vision_gives_its_patch_tokens_on_the_patch_grid(clip_vision):
    view = image()
    feature_map = clip_vision.features(view)
    assert feature_map.features.shape == (4, 4, 32) and feature_map.stride == 8
    assert feature_map.features.dtype == torch.float32
    x = torch.from_numpy(view).permute(2, 0, 1)[None].float() / 255.0
    x = (x - torch.tensor(CLIP_MEAN).view(1, 3, 1, 1)) / torch.tensor(CLIP_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        tokens = clip_vision.model(pixel_values=x).last_hidden_state[0, 1:]   # (16, 32)
    torch.testing.assert_close(feature_map.features, tokens.reshape(4, 4, 32))


def test_clip_vision_resizes_so_the_grid_lands_on_whole_pixels(clip_vision):
    # 64x48 view, target 32: stride 16 -> model input 32x24 (4x3 patches), positions interpolated
    feature_map = clip_vision.features(image(48, 64))
    assert feature_map.features.shape == (3, 4, 32) and feature_map.stride == 16
    again = clip_vision.features(image(48, 64))
    assert torch.equal(feature_map.features, again.features)


def test_dino_loads_dinov2_and_vit_checkpoints_through_automodel(tmp_path):
    from transformers import Dinov2Config, Dinov2Model, ViTConfig, ViTModel
    torch.manual_seed(0)
    small = {'hidden_size': 16, 'intermediate_size': 32, 'num_hidden_layers': 1,
             'num_attention_heads': 2, 'image_size': 16, 'patch_size': 4}
    Dinov2Model(Dinov2Config(**small)).save_pretrained(tmp_path / 'dinov2')
    ViTModel(ViTConfig(**small)).save_pretrained(tmp_path / 'dino_v1')
    for name in ('dinov2', 'dino_v1'):
        teacher = build_teacher(TeacherConfig(backend='dino', model=str(tmp_path / name),
                                              device='cpu', image_size=16))
        feature_map = teacher.features(image(16, 16))
        assert feature_map.features.shape == (4, 4, 16) and feature_map.stride == 4, name
        assert feature_map.backend == 'dino' and torch.isfinite(feature_map.features).all()
        assert not torch.allclose(feature_map.features[0, 0], feature_map.features[3, 3])
