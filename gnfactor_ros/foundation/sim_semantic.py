"""sim_semantic: the simulator's segmentation painted with language embeddings of its objects.

The offline default teacher for the simulated cell. It is NOT Stable Diffusion and is never
presented as such: it is a vision-language-ALIGNED feature that needs no image weights. Every
pixel gets the language encoder's pooled embedding (MiniLM by default: unit-norm, 384-d, the cpu
config's field.feature_dim) of its object's description from the simulator ('red button', 'top
drawer handle', 'table'). Pixels whose id has no description, including id 0 (background / no
return by convention), get the embedding of config.background ('background').

What it keeps of the paper's idea: the field distills a feature in which the instruction's words
and the objects they name are close, so the volume learns where 'the red block' is. What it lacks:
appearance, parts and anything the descriptions do not say; objects with equal descriptions are
indistinguishable. The image itself is only checked for shape.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from gnfactor_ros.foundation.config import TeacherConfig
from gnfactor_ros.foundation.language import (
    LanguageEncoder, build_language_encoder, language_identity)
from gnfactor_ros.foundation.loading import ModelSource
from gnfactor_ros.foundation.registry import language_class
from gnfactor_ros.foundation.teacher import Teacher


def pixel_descriptions(ids: np.ndarray, descriptions: Mapping[int, str],
                       background: str) -> list[str]:
    """The description of each id in `ids`; missing or empty ones -> background."""
    texts = []
    for object_id in ids.tolist():
        text = descriptions.get(int(object_id), '')
        if not isinstance(text, str):
            raise ValueError(f'descriptions[{object_id}]={text!r}: expected a string')
        texts.append(text.strip() or background)
    return texts


class SimSemanticTeacher(Teacher):
    """Per-pixel pooled language embedding of the pixel's object description (stride 1)."""

    backend = 'sim_semantic'
    needs_segmentation = True

    @classmethod
    def _source_for(cls, config: TeacherConfig) -> ModelSource | None:
        return None                              # no image model: the encoder has the weights

    @classmethod
    def _name_for(cls, config: TeacherConfig, source: ModelSource | None) -> str:
        # Named as what it is: the segmentation painted by this language encoder.
        language = config.language
        model = language.model or language_class(language.backend).default_model
        return f'sim_semantic[{language.backend}:{model}]'

    @classmethod
    def _model_identity_for(cls, config: TeacherConfig, source: ModelSource | None) -> str:
        return language_identity(config.language)

    @classmethod
    def _params_for(cls, config: TeacherConfig) -> dict[str, object]:
        return {'pool': config.pool, 'background': config.background}

    def _load(self) -> None:
        self.encoder: LanguageEncoder = build_language_encoder(self.config.language)
        self.channels = self.encoder.dim

    def _compute(self, image: torch.Tensor, segmentation: np.ndarray | None,
                 descriptions: Mapping[int, str] | None,
                 instruction: str) -> tuple[torch.Tensor, int]:
        segmentation = np.asarray(segmentation)
        height, width = image.shape[2], image.shape[3]
        if segmentation.shape != (height, width) or segmentation.dtype.kind not in 'iu':
            raise ValueError(f'segmentation {segmentation.shape} {segmentation.dtype}: expected '
                             f'({height}, {width}) integer object ids matching the image')
        if not isinstance(descriptions, Mapping):
            raise ValueError(f'descriptions {type(descriptions).__name__}: expected a mapping '
                             'object id -> description')
        ids, inverse = np.unique(segmentation, return_inverse=True)      # (K,), (H * W,)
        texts = pixel_descriptions(ids, descriptions, self.config.background)
        embeddings = self.encoder.encode_many(texts)
        table = torch.stack([e.pooled for e in embeddings]).to(self.device)   # (K, D)
        index = torch.as_tensor(inverse.reshape(height, width), device=self.device)  # (H, W)
        return table[index], 1                                           # (H, W, D)

    def embed_text(self, text: str) -> torch.Tensor:
        """The pooled embedding of any text in this teacher's feature space.  # (D,)"""
        return self.encoder.encode(text).pooled
