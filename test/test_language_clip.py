"""The clip language backend end to end on a tiny random CLIP text model saved to a folder."""

import os

import pytest
import torch

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.foundation import (
    LanguageEncoderConfig, MissingModelError, build_language_encoder, language_identity)
from gnfactor_ros.foundation.random_models import write_tiny_clip


@pytest.fixture(scope='module')
def clip_folder(tmp_path_factory):
    return write_tiny_clip(tmp_path_factory.mktemp('clip_a'), seed=0)


def clip_config(folder, **kwargs):
    return LanguageEncoderConfig(backend='clip', model=folder, device='cpu', **kwargs)


def test_clip_tokens_are_77_by_width_float32_with_the_real_tokens_masked(clip_folder):
    encoder = build_language_encoder(clip_config(clip_folder))
    embedding = encoder.encode('press the red button')
    assert embedding.tokens.shape == (77, 32) and embedding.tokens.dtype == torch.float32
    assert embedding.backend == 'clip' and embedding.model == clip_folder
    # start + p re s s</w> the</w> red</w> b u t t o n</w> + end = 14 real tokens
    assert embedding.mask.dtype == torch.bool and int(embedding.mask.sum()) == 14
    assert embedding.mask[:14].all() and not embedding.mask[14:].any()
    # pooled = CLIP's sentence feature: the end token's final hidden state
    torch.testing.assert_close(embedding.pooled, embedding.tokens[13])


def test_clip_truncates_long_instructions_to_exactly_77_tokens(clip_folder):
    encoder = build_language_encoder(clip_config(clip_folder))
    embedding = encoder.encode('a ' * 200)
    assert embedding.tokens.shape == (77, 32) and bool(embedding.mask.all())


def test_clip_is_deterministic_across_loads_and_differs_between_texts(clip_folder):
    first = build_language_encoder(clip_config(clip_folder)).encode('open the drawer')
    second = build_language_encoder(clip_config(clip_folder)).encode('open the drawer')
    other = build_language_encoder(clip_config(clip_folder)).encode('close the jar')
    assert torch.equal(first.tokens, second.tokens)
    assert not torch.allclose(first.pooled, other.pooled)


def test_cache_hits_skip_the_model_and_a_changed_model_misses(clip_folder, tmp_path):
    cache = str(tmp_path / 'embeddings')
    encoder = build_language_encoder(clip_config(clip_folder, cache_dir=cache))
    encoder.encode('stack the blocks')
    encoder.encode('stack the blocks')
    assert encoder.model_calls == 1                      # the second call is a memory hit
    again = build_language_encoder(clip_config(clip_folder, cache_dir=cache))
    cached = again.encode('stack the blocks')
    assert again.model_calls == 0                        # a fresh encoder hits the disk cache
    assert torch.equal(cached.tokens, encoder.encode('stack the blocks').tokens)
    other_folder = write_tiny_clip(tmp_path / 'clip_b', seed=1)
    other = build_language_encoder(clip_config(other_folder, cache_dir=cache))
    other.encode('stack the blocks')
    assert other.model_calls == 1                        # another model: a miss
    assert language_identity(clip_config(clip_folder)) != language_identity(
        clip_config(other_folder))


def test_touching_the_weights_changes_the_identity(tmp_path):
    folder = write_tiny_clip(tmp_path / 'clip', seed=0)
    before = language_identity(clip_config(folder))
    weights = tmp_path / 'clip' / 'model.safetensors'
    stat = weights.stat()
    os.utime(weights, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert language_identity(clip_config(folder)) != before


def test_clip_loads_from_stable_diffusion_style_subfolders(tmp_path):
    folder = write_tiny_clip(tmp_path / 'sd', subfolder='text_encoder',
                             tokenizer_subfolder='tokenizer')
    encoder = build_language_encoder(clip_config(folder, subfolder='text_encoder',
                                                 tokenizer_subfolder='tokenizer'))
    assert encoder.encode('a robot arm open the drawer').tokens.shape == (77, 32)


def test_more_tokens_than_the_model_has_positions_is_rejected(tmp_path):
    folder = write_tiny_clip(tmp_path / 'short', positions=16)
    with pytest.raises(ConfigError, match='max_tokens=77.*16 positions'):
        build_language_encoder(clip_config(folder))


def test_a_missing_folder_says_what_was_tried_and_how_to_provide_weights(tmp_path):
    missing = str(tmp_path / 'no_such_clip')
    with pytest.raises(MissingModelError) as error:
        build_language_encoder(clip_config(missing))
    message = str(error.value)
    assert missing in message and 'local folder' in message
    assert 'language.model' in message and 'save_pretrained' in message


def test_a_hub_id_offline_fails_fast_with_one_clear_message(monkeypatch):
    monkeypatch.setenv('HF_HUB_OFFLINE', '1')
    with pytest.raises(MissingModelError) as error:
        build_language_encoder(LanguageEncoderConfig(backend='clip', device='cpu'))
    message = str(error.value)
    assert "hub id 'openai/clip-vit-base-patch32'" in message and 'offline' in message
    assert 'hf download openai/clip-vit-base-patch32' in message
    assert error.value.__cause__ is None                 # one message, no chained traceback
