"""Precompute a teacher's feature maps over a dataset's views, so training never runs it.

Views come as TeacherView records or plain tuples: (view_id, image), (view_id, image,
segmentation, descriptions) or (view_id, image, segmentation, descriptions, instruction). A view
whose file already holds the same content hash (image, segmentation, descriptions and, for a
teacher that uses it, the instruction) is skipped without running the teacher; a different teacher
identity (backend, model, settings) is a different cache directory, so it always recomputes.
Training opens the same directory with open_feature_cache(config, root), which loads no weights.
See gnfactor_ros.foundation.cache for the file format and the size per view.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Union

import numpy as np
from tqdm import tqdm

from gnfactor_ros.foundation.cache import FeatureCache
from gnfactor_ros.foundation.config import TeacherConfig
from gnfactor_ros.foundation.teacher import FeatureMap, Teacher, describe_teacher


@dataclass(frozen=True)
class TeacherView:
    """One view to run a teacher on."""

    view_id: str
    image: np.ndarray                                # (H, W, 3) uint8
    segmentation: np.ndarray | None = None           # (H, W) integer object ids
    descriptions: Mapping[int, str] | None = None    # object id -> description
    instruction: str = ''                            # used by instruction-aware teachers only


ViewLike = Union[TeacherView, tuple]


def as_view(item: ViewLike) -> TeacherView:
    """A TeacherView from a TeacherView or a (view_id, image[, seg, desc[, instruction]])."""
    if isinstance(item, TeacherView):
        return item
    if not isinstance(item, tuple) or len(item) not in (2, 4, 5):
        size = len(item) if isinstance(item, tuple) else type(item).__name__
        raise ValueError(f'view {size}: expected a TeacherView or a tuple (view_id, image'
                         '[, segmentation, descriptions[, instruction]])')
    return TeacherView(*item)


def content_hash(view: TeacherView, *, uses_instruction: bool) -> str:
    """sha1 over everything that determines the view's features for a fixed teacher."""
    digest = hashlib.sha1()
    image = np.ascontiguousarray(view.image)
    digest.update(f'{image.shape}{image.dtype}'.encode() + image.tobytes())
    if view.segmentation is not None:
        segmentation = np.ascontiguousarray(view.segmentation)
        digest.update(f'{segmentation.shape}{segmentation.dtype}'.encode())
        digest.update(segmentation.tobytes())
    if view.descriptions is not None:
        digest.update(json.dumps({str(k): v for k, v in view.descriptions.items()},
                                 sort_keys=True).encode())
    if uses_instruction:
        digest.update(b'\0instruction\0' + view.instruction.encode())
    return digest.hexdigest()


def feature_cache(teacher: Teacher, root: str | Path) -> FeatureCache:
    """The cache directory under root for this teacher's identity."""
    return FeatureCache(root, teacher.description)


def open_feature_cache(config: TeacherConfig, root: str | Path) -> FeatureCache:
    """The same directory from a config alone (training: no teacher weights are loaded)."""
    return FeatureCache(root, describe_teacher(config))


@dataclass(frozen=True)
class PrecomputeReport:
    """What a precompute pass did."""

    computed: int          # views that ran the teacher
    reused: int            # views already cached with the same content
    bytes_written: int
    directory: Path


def _ensure(teacher: Teacher, cache: FeatureCache,
            view: TeacherView) -> tuple[FeatureMap | None, int]:
    """(map, bytes written) after computing a stale or missing view; (None, 0) when cached."""
    instruction = view.instruction if teacher.uses_instruction else ''
    expected = content_hash(view, uses_instruction=teacher.uses_instruction)
    if cache.content_hash(view.view_id, instruction) == expected:
        return None, 0
    feature_map = teacher.features(view.image, view.segmentation, view.descriptions,
                                   instruction=view.instruction)
    written = cache.store(view.view_id, feature_map, content_hash=expected,
                          instruction=instruction)
    return feature_map, written


def cached_features(teacher: Teacher, cache: FeatureCache, view: ViewLike) -> FeatureMap:
    """The view's map: from the cache (float16), or computed and stored.  # (h, w, C)"""
    record = as_view(view)
    feature_map, _ = _ensure(teacher, cache, record)
    if feature_map is not None:
        return feature_map
    instruction = record.instruction if teacher.uses_instruction else ''
    return cache.load(record.view_id, instruction, device=teacher.device)


def precompute_features(teacher: Teacher, views: Iterable[ViewLike], root: str | Path, *,
                        progress: bool = True, total: int | None = None) -> PrecomputeReport:
    """Run the teacher over views (progress bar), caching each map as float16 under root."""
    cache = feature_cache(teacher, root)
    computed = reused = written = 0
    bar = tqdm(views, total=total, disable=not progress, unit='view',
               desc=f'teacher {teacher.backend}')
    for item in bar:
        feature_map, size = _ensure(teacher, cache, as_view(item))
        computed += feature_map is not None
        reused += feature_map is None
        written += size
        bar.set_postfix(computed=computed, reused=reused)
    return PrecomputeReport(computed=computed, reused=reused, bytes_written=written,
                            directory=cache.directory)
