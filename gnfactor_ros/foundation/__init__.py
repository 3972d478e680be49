"""2D foundation-model teachers and language encoders (pure: no ROS imports).

Language: build_language_encoder(LanguageEncoderConfig(backend='clip' | 'minilm')).encode(text)
-> LanguageEmbedding(tokens (77, D), mask (77,), pooled (D,)). Teachers:
build_teacher(TeacherConfig(backend=...)).features(image) -> FeatureMap(features (h, w, C),
stride). Backends: sd_vae_decoder (the official target), sd_unet, clip_vision, dino (paper
ablation) and sim_semantic (offline default: the simulator's segmentation painted with MiniLM
embeddings of object descriptions, NOT Stable Diffusion). precompute_features caches maps on disk
so that training never runs a teacher. Model-backed backends import transformers / diffusers only
when built; a missing model raises MissingModelError with what was tried and how to provide it.
"""

from gnfactor_ros.foundation.cache import EmbeddingCache, FeatureCache
from gnfactor_ros.foundation.config import (
    LanguageEncoderConfig, TeacherConfig, language_config_from_dict, teacher_config_from_dict)
from gnfactor_ros.foundation.language import (
    LanguageEmbedding, LanguageEncoder, build_language_encoder, language_backend_for_width,
    language_identity)
from gnfactor_ros.foundation.loading import MissingModelError, ModelSource, resolve_source
from gnfactor_ros.foundation.precompute import (
    PrecomputeReport, TeacherView, cached_features, feature_cache, open_feature_cache,
    precompute_features)
from gnfactor_ros.foundation.registry import (
    language_backends, register_language_backend, register_teacher_backend, teacher_backends)
from gnfactor_ros.foundation.teacher import (
    FeatureMap, ResizePlan, Teacher, TeacherIdentity, build_teacher, describe_teacher,
    plan_resize)

__all__ = [
    'EmbeddingCache', 'FeatureCache', 'FeatureMap', 'LanguageEmbedding', 'LanguageEncoder',
    'LanguageEncoderConfig', 'MissingModelError', 'ModelSource', 'PrecomputeReport', 'ResizePlan',
    'Teacher', 'TeacherConfig', 'TeacherIdentity', 'TeacherView', 'build_language_encoder',
    'build_teacher', 'cached_features', 'describe_teacher', 'feature_cache',
    'language_backend_for_width', 'language_backends',
    'language_config_from_dict', 'language_identity', 'open_feature_cache', 'plan_resize',
    'precompute_features', 'register_language_backend', 'register_teacher_backend',
    'resolve_source', 'teacher_backends', 'teacher_config_from_dict',
]
