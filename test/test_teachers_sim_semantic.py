"""sim_semantic on a rendered scene: the segmentation painted with MiniLM embeddings."""

import numpy as np
import pytest
import torch

from gnfactor_ros.core.synthetic_scene import FIRST_BOX_ID, TABLE_ID, render_tabletop
from gnfactor_ros.model.config import load_config
from gnfactor_ros.foundation import TeacherConfig, build_teacher


@pytest.fixture(scope='module')
def teacher():
    return build_teacher(TeacherConfig(device='cpu'))


@pytest.fixture(scope='module')
def frame():
    return render_tabletop(64, 64, seed=0)


def cosine(a, b):
    return float(torch.nn.functional.cosine_similarity(a, b, dim=-1))


def test_the_rendered_scene_has_ids_and_descriptions(frame):
    ids = set(np.unique(frame.segmentation).tolist())
    assert ids == {0, TABLE_ID, FIRST_BOX_ID, FIRST_BOX_ID + 1, FIRST_BOX_ID + 2}
    assert frame.descriptions[TABLE_ID] == 'table'
    assert frame.descriptions[FIRST_BOX_ID] == 'red block'
    red = frame.segmentation == FIRST_BOX_ID
    assert (frame.rgb[red] == frame.boxes[0].colour).all()
    assert (frame.depth[frame.segmentation == 0] == 0).all()   # background = no return


def test_features_are_per_pixel_at_the_cpu_configs_feature_width(teacher, frame):
    feature_map = teacher.features(frame.rgb, frame.segmentation, frame.descriptions)
    assert feature_map.features.shape == (64, 64, 384) and feature_map.stride == 1
    assert feature_map.channels == load_config('cpu').field.feature_dim
    assert feature_map.backend == 'sim_semantic'
    assert feature_map.model.startswith('sim_semantic[minilm:')
    assert 'diffusion' not in feature_map.model.lower()


def test_pixels_of_the_same_object_share_one_feature_and_objects_differ(teacher, frame):
    features = teacher.features(frame.rgb, frame.segmentation, frame.descriptions).features
    per_object = {}
    for object_id in np.unique(frame.segmentation).tolist():
        pixels = features[torch.from_numpy(frame.segmentation == object_id)]   # (P, 384)
        assert (pixels == pixels[0]).all(), object_id
        per_object[object_id] = pixels[0]
    assert cosine(per_object[FIRST_BOX_ID], per_object[TABLE_ID]) < 0.9
    assert cosine(per_object[FIRST_BOX_ID], per_object[FIRST_BOX_ID + 1]) < 0.99


def test_the_instructions_target_is_closer_to_the_instruction_than_the_table(teacher, frame):
    features = teacher.features(frame.rgb, frame.segmentation, frame.descriptions).features
    instruction = teacher.embed_text('pick up the red block')
    red = features[torch.from_numpy(frame.segmentation == FIRST_BOX_ID)][0]
    table = features[torch.from_numpy(frame.segmentation == TABLE_ID)][0]
    green = features[torch.from_numpy(frame.segmentation == FIRST_BOX_ID + 1)][0]
    assert cosine(red, instruction) > cosine(table, instruction) + 0.2
    assert cosine(red, instruction) > cosine(green, instruction)


def test_unknown_ids_and_background_get_the_background_description(teacher, frame):
    segmentation = frame.segmentation.copy()
    segmentation[:4, :4] = 99                                    # an id without description
    features = teacher.features(frame.rgb, segmentation, frame.descriptions).features
    background = teacher.embed_text('background')
    torch.testing.assert_close(features[0, 0], background)
    no_return = features[torch.from_numpy(frame.segmentation == 0)][0]
    torch.testing.assert_close(no_return, background)


def test_descriptions_are_embedded_once_then_cached(teacher, frame):
    teacher.features(frame.rgb, frame.segmentation, frame.descriptions)
    calls = teacher.encoder.model_calls
    teacher.features(frame.rgb, frame.segmentation, frame.descriptions)
    assert teacher.encoder.model_calls == calls


def test_bad_segmentation_inputs_are_named(teacher, frame):
    with pytest.raises(ValueError, match='needs segmentation and descriptions'):
        teacher.features(frame.rgb)
    with pytest.raises(ValueError, match=r'segmentation \(32, 32\).*\(64, 64\)'):
        teacher.features(frame.rgb, frame.segmentation[:32, :32], frame.descriptions)
    with pytest.raises(ValueError, match=r'image \(64, 64\) torch.uint8: expected \(H, W, 3\)'):
        teacher.features(frame.rgb[..., 0], frame.segmentation, frame.descriptions)
