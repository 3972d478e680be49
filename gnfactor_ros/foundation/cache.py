"""On-disk caches: language embeddings per instruction, teacher feature maps per view.

Layout: <root>/<sha1(identity)[:16]>/ holds a manifest.json with the full identity string (backend,
model folder + digest or hub id + revision, and every config value that changes the output) and
one .npz per entry, so a changed model, backend or setting lands in another directory: a miss.

Feature files (numpy .npz, uncompressed, no pickles; written atomically):
  stride   int64 0-d         input pixels per feature pixel
  content  str 0-d           sha1 of the view's inputs (image, segmentation, descriptions, ...)
  features float16 (h, w, C) dense storage, or, when the map has few distinct feature vectors
  index    uint8/uint16 (h, w) + palette float16 (K, C): palette[index] is the map (lossless
           after the float16 cast: sim_semantic maps have one vector per object).
Size per view (float16, 2 bytes a value): sd_vae_decoder on a 128x128 view: 128*128*512*2 =
16 MiB dense (pool 4: 32*32*512*2 = 1 MiB); sim_semantic on 128x128 with K objects:
128*128*1 + K*384*2 bytes, about 18 KiB for 4 objects (dense would be 12 MiB).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import torch

from gnfactor_ros.core.atomic import atomic_write
from gnfactor_ros.foundation.teacher import FeatureMap, TeacherIdentity

_SAFE = re.compile(r'[^A-Za-z0-9._-]+')


def sha1(text: str) -> str:
    """Hex sha1 of a string."""
    return hashlib.sha1(text.encode()).hexdigest()


def _open_directory(root: str | Path, identity: str) -> Path:
    directory = Path(root) / sha1(identity)[:16]
    manifest = directory / 'manifest.json'
    if manifest.is_file():
        stored = json.loads(manifest.read_text()).get('identity')
        if stored != identity:
            raise ValueError(f'cache {directory}: manifest identity {stored!r} differs from '
                             f'{identity!r}; expected one identity per directory')
    else:
        directory.mkdir(parents=True, exist_ok=True)
        atomic_write(manifest, lambda f: f.write(json.dumps({'identity': identity}).encode()))
    return directory


class EmbeddingCache:
    """Language embeddings on disk, one .npz per instruction."""

    def __init__(self, root: str | Path, identity: str) -> None:
        self.identity = identity
        self.directory = _open_directory(root, identity)

    def _path(self, instruction: str) -> Path:
        return self.directory / f'{sha1(instruction)[:24]}.npz'

    def load(self, instruction: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """(tokens (T, D) float32, mask (T,) bool, pooled (D,) float32), or None on a miss."""
        path = self._path(instruction)
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            if str(data['instruction']) != instruction:
                return None
            return (torch.from_numpy(data['tokens']), torch.from_numpy(data['mask']),
                    torch.from_numpy(data['pooled']))

    def store(self, instruction: str, tokens: torch.Tensor, mask: torch.Tensor,
              pooled: torch.Tensor) -> None:
        """Write one embedding (tokens (T, D), mask (T,), pooled (D,))."""
        arrays = {'instruction': np.array(instruction),
                  'tokens': tokens.detach().cpu().float().numpy(),
                  'mask': mask.detach().cpu().numpy().astype(bool),
                  'pooled': pooled.detach().cpu().float().numpy()}
        atomic_write(self._path(instruction), lambda f: np.savez(f, **arrays))


def _palette(features: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(index (h, w), palette (K, C)) when that is under half the dense size, else None."""
    h, w, c = features.shape
    # One opaque 2C-byte item per pixel, so np.unique compares whole feature vectors.
    rows = np.ascontiguousarray(features.reshape(h * w, c))                  # (h * w, C)
    rows = rows.view(np.dtype((np.void, 2 * c))).ravel()                     # (h * w,)
    unique, inverse = np.unique(rows, return_inverse=True)                   # (K,), (h * w,)
    k = len(unique)
    index_dtype = np.uint8 if k <= 256 else np.uint16
    if k > 65536 or k * c * 2 + h * w * index_dtype().itemsize > features.nbytes // 2:
        return None
    palette = unique.view(np.float16).reshape(k, c)                          # (K, C)
    return inverse.reshape(h, w).astype(index_dtype), palette                # (h, w), (K, C)


class FeatureCache:
    """Teacher feature maps on disk, one .npz per (view id, instruction if the teacher uses it)."""

    def __init__(self, root: str | Path, identity: TeacherIdentity) -> None:
        self.identity = identity.key
        self.backend = identity.backend
        self.model = identity.model
        self.directory = _open_directory(root, identity.key)

    def path(self, view_id: str, instruction: str = '') -> Path:
        """File of one view: a readable prefix of the id plus a hash of id and instruction."""
        if not isinstance(view_id, str) or not view_id:
            raise ValueError(f'view_id {view_id!r}: expected a non-empty string')
        readable = _SAFE.sub('_', view_id)[:80]
        return self.directory / f'{readable}-{sha1(view_id + chr(0) + instruction)[:12]}.npz'

    def content_hash(self, view_id: str, instruction: str = '') -> str | None:
        """The content hash stored with a view, or None when the view is not cached."""
        path = self.path(view_id, instruction)
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            return str(data['content'])

    def load(self, view_id: str, instruction: str = '',
             device: torch.device | str | None = None) -> FeatureMap | None:
        """The cached map (float16) of a view, or None on a miss.  # features (h, w, C)"""
        path = self.path(view_id, instruction)
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            if 'features' in data:
                features = data['features']
            else:
                features = data['palette'][data['index'].astype(np.int64)]   # (h, w, C)
            stride = int(data['stride'])
        tensor = torch.from_numpy(np.ascontiguousarray(features))
        return FeatureMap(features=tensor.to(device) if device is not None else tensor,
                          stride=stride, backend=self.backend, model=self.model)

    def store(self, view_id: str, feature_map: FeatureMap, *, content_hash: str = '',
              instruction: str = '') -> int:
        """Write a view's map as float16 (palette-compressed when that is smaller); bytes."""
        features = feature_map.features.detach().cpu().to(torch.float16).numpy()
        arrays: dict[str, np.ndarray] = {'stride': np.array(feature_map.stride, np.int64),
                                         'content': np.array(content_hash)}
        compact = _palette(features)
        if compact is None:
            arrays['features'] = features
        else:
            arrays['index'], arrays['palette'] = compact
        path = self.path(view_id, instruction)
        atomic_write(path, lambda f: np.savez(f, **arrays))
        return path.stat().st_size
