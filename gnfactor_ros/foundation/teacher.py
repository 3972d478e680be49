"""The 2D teacher interface: image (H, W, 3) uint8 -> feature map (h, w, C) with its stride.

The neural field renders one feature per ray (pixel) of a target view and regresses it onto the
teacher's feature at that pixel: feature pixel (i, j) covers input pixels [i s, (i + 1) s) x
[j s, (j + 1) s) for the map's integer stride s. To keep that exact, a teacher never resamples
its features: it resizes the INPUT image so that the model's own feature grid lands on whole input
pixels (plan_resize), then optionally average-pools the map (config.pool) to save cache space.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from typing import ClassVar, Mapping

import numpy as np
import torch
import torch.nn.functional as F

from gnfactor_ros.foundation.config import TeacherConfig
from gnfactor_ros.core.device import resolve_device
from gnfactor_ros.foundation.loading import ModelSource, resolve_source, torch_dtype
from gnfactor_ros.foundation.registry import teacher_class

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class FeatureMap:
    """A teacher's features of one image."""

    features: torch.Tensor   # (h, w, C) float32 (computed) or float16 (from the cache)
    stride: int              # input pixels per feature pixel, per axis
    backend: str
    model: str               # the model as configured (folder or hub id)

    def __post_init__(self) -> None:
        if self.features.ndim != 3 or self.features.dtype not in (torch.float16, torch.float32):
            raise ValueError(f'FeatureMap.features {tuple(self.features.shape)} '
                             f'{self.features.dtype}: expected (h, w, C) float16 or float32')
        if int(self.stride) != self.stride or self.stride < 1:
            raise ValueError(f'FeatureMap.stride={self.stride}: expected an integer >= 1')

    @property
    def channels(self) -> int:
        """Feature width C."""
        return int(self.features.shape[2])


@dataclass(frozen=True)
class ResizePlan:
    """How an image is resized for a model whose feature grid has `native_stride`."""

    stride: int   # input pixels per feature pixel of the result
    height: int   # image size fed to the model
    width: int


def plan_resize(height: int, width: int, *, native_stride: int, multiple: int,
                short_side: int) -> ResizePlan:
    """Pick the integer output stride s (a common divisor of H and W) whose model input
    (H / s * native_stride, W / s * native_stride) has its shorter side closest to short_side
    (ties: the larger input) and is a multiple of `multiple` (the model's total downsampling).

    Paper case: 128 x 128 views, Stable Diffusion VAE decoder tap (native stride 4), 512 -> s = 1,
    the image goes in at 512 x 512 and the map is 128 x 128, as the official code's Resize(512).
    """
    best: tuple[float, int] | None = None
    for stride in range(1, math.gcd(height, width) + 1):
        if height % stride or width % stride:
            continue
        model_h, model_w = height // stride * native_stride, width // stride * native_stride
        if model_h % multiple or model_w % multiple:
            continue
        score = (abs(min(model_h, model_w) - short_side), stride)
        if best is None or score < best:
            best = score
    if best is None:
        raise ValueError(f'image {width}x{height}: no integer feature stride gives a model input '
                         f'that is a multiple of {multiple} px at native stride {native_stride}; '
                         'expected image sides with a common even divisor (e.g. 128x128)')
    stride = best[1]
    return ResizePlan(stride=stride, height=height // stride * native_stride,
                      width=width // stride * native_stride)


def image_to_tensor(image: np.ndarray | torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 (H, W, 3) -> float (1, 3, H, W) in [0, 1] on device.  # (1, 3, H, W)"""
    tensor = torch.as_tensor(np.asarray(image) if not isinstance(image, torch.Tensor) else image)
    if tensor.dtype != torch.uint8 or tensor.ndim != 3 or tensor.shape[2] != 3:
        raise ValueError(f'image {tuple(tensor.shape)} {tensor.dtype}: expected (H, W, 3) uint8')
    if tensor.shape[0] < 1 or tensor.shape[1] < 1:
        raise ValueError(f'image {tuple(tensor.shape)}: expected a non-empty image')
    return tensor.to(device).permute(2, 0, 1).unsqueeze(0).float() / 255.0   # (1, 3, H, W)


def resize_image(image: torch.Tensor, plan: ResizePlan) -> torch.Tensor:
    """Antialiased bilinear resize, as torchvision's Resize(antialias=True).  # (B, 3, h, w)"""
    if tuple(image.shape[-2:]) == (plan.height, plan.width):
        return image
    return F.interpolate(image, size=(plan.height, plan.width), mode='bilinear',
                         align_corners=False, antialias=True)


def pool_map(features: torch.Tensor, pool: int) -> torch.Tensor:
    """Average-pool (h, w, C) by `pool` per axis.  # (h / pool, w / pool, C)"""
    if pool == 1:
        return features
    h, w, _ = features.shape
    if h % pool or w % pool:
        raise ValueError(f'teacher.pool={pool}: the {h}x{w} feature map is not divisible by it')
    pooled = F.avg_pool2d(features.permute(2, 0, 1).unsqueeze(0), pool)   # (1, C, h/p, w/p)
    return pooled[0].permute(1, 2, 0)


@dataclass(frozen=True)
class TeacherIdentity:
    """What a teacher config denotes, known without loading any weights (cache keys)."""

    backend: str
    model: str                  # readable: the model as configured
    key: str                    # backend | model identity | settings that change the output
    source: ModelSource | None  # None for teachers without an image model (sim_semantic)


class Teacher:
    """Base class: validation, pooling, identity; subclasses load a model and implement
    _compute(image (1, 3, H, W) in [0, 1], ...) -> (features (h, w, C), stride)."""

    backend: ClassVar[str] = ''
    default_model: ClassVar[str] = ''
    default_image_size: ClassVar[int] = 0
    uses_instruction: ClassVar[bool] = False      # the features depend on the instruction
    needs_segmentation: ClassVar[bool] = False    # features(...) needs segmentation+descriptions

    def __init__(self, config: TeacherConfig) -> None:
        self.config = config
        self.device = resolve_device(config.device)
        self.dtype = torch_dtype(config.dtype)
        self.image_size = config.image_size or self.default_image_size
        self.model_calls = 0          # images that went through the model (cache hits: none)
        self.channels = 0             # set by _load
        self.description = self.describe(config)
        self.source = self.description.source
        self._load()

    @property
    def identity(self) -> str:
        """The full cache identity (TeacherIdentity.key)."""
        return self.description.key

    @property
    def model_name(self) -> str:
        """The model as configured (folder or hub id)."""
        return self.description.model

    @classmethod
    def describe(cls, config: TeacherConfig) -> TeacherIdentity:
        """Backend, model and cache key of a teacher built from config (loads no weights)."""
        source = cls._source_for(config)
        params = json.dumps(cls._params_for(config), sort_keys=True)
        return TeacherIdentity(backend=cls.backend, model=cls._name_for(config, source),
                               key=f'{cls.backend}|{cls._model_identity_for(config, source)}|'
                                   f'{params}', source=source)

    @classmethod
    def _source_for(cls, config: TeacherConfig) -> ModelSource | None:
        return resolve_source(config.model or cls.default_model, config_key='teacher.model',
                              revision=config.revision)

    @classmethod
    def _name_for(cls, config: TeacherConfig, source: ModelSource | None) -> str:
        return source.spec if source is not None else ''

    @classmethod
    def _model_identity_for(cls, config: TeacherConfig, source: ModelSource | None) -> str:
        return source.identity() if source is not None else ''

    @classmethod
    def _params_for(cls, config: TeacherConfig) -> dict[str, object]:
        """Config values that change the features (part of the cache key)."""
        return {'image_size': config.image_size or cls.default_image_size, 'pool': config.pool,
                'dtype': config.dtype}

    def _load(self) -> None:
        raise NotImplementedError

    def _compute(self, image: torch.Tensor, segmentation: np.ndarray | None,
                 descriptions: Mapping[int, str] | None,
                 instruction: str) -> tuple[torch.Tensor, int]:
        raise NotImplementedError

    def features(self, image: np.ndarray | torch.Tensor, segmentation: np.ndarray | None = None,
                 descriptions: Mapping[int, str] | None = None, *,
                 instruction: str = '') -> FeatureMap:
        """The teacher's feature map of one view.  # features (h, w, C) float32"""
        tensor = image_to_tensor(image, self.device)
        if self.needs_segmentation and (segmentation is None or descriptions is None):
            raise ValueError(f'teacher {self.backend!r} needs segmentation and descriptions '
                             f'(got segmentation={type(segmentation).__name__}, '
                             f'descriptions={type(descriptions).__name__})')
        if not isinstance(instruction, str):
            raise ValueError(f'instruction {instruction!r}: expected a string')
        with torch.no_grad():
            features, stride = self._compute(tensor, segmentation, descriptions, instruction)
            self.model_calls += 1
            features = pool_map(features.float(), self.config.pool)
        return FeatureMap(features=features.contiguous(), stride=stride * self.config.pool,
                          backend=self.backend, model=self.model_name)


def describe_teacher(config: TeacherConfig) -> TeacherIdentity:
    """The identity of config's teacher without loading it (to open its feature cache)."""
    return teacher_class(config.backend).describe(config)


def build_teacher(config: TeacherConfig) -> Teacher:
    """The teacher for config.backend (loads its model; raises MissingModelError if absent)."""
    teacher = teacher_class(config.backend)(config)
    LOG.info('teacher %s: %s (C=%d)', config.backend, teacher.model_name, teacher.channels)
    return teacher
