"""Finding and loading pretrained weights: a hub id or a local folder, with one clear error.

Nothing can be downloaded on the machines this project is built on, so the real loading code must
fail in one readable sentence that says which id or folder was tried and how to provide the
weights. A model's identity (part of every cache key) is its resolved folder plus a digest of the
folder's config contents and its files' sizes and modification times, or the hub id plus revision.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TypeVar

import torch

T = TypeVar('T')

_OFFLINE_VALUES = ('1', 'true', 'yes', 'on')


class MissingModelError(FileNotFoundError):
    """Pretrained weights are not where the configuration says (or cannot be fetched)."""


def hub_offline() -> bool:
    """True when the environment forbids hub access (HF_HUB_OFFLINE / TRANSFORMERS_OFFLINE).

    Read at every load, not at import: huggingface_hub reads these variables once when it is
    imported, so a later setting (a test, a launcher) would otherwise be ignored and the loader
    would retry the network for tens of seconds before failing.
    """
    return any(os.environ.get(name, '').strip().lower() in _OFFLINE_VALUES
               for name in ('HF_HUB_OFFLINE', 'TRANSFORMERS_OFFLINE'))


def folder_digest(folder: Path) -> str:
    """Hex digest of a model folder: every file's relative path, size and mtime, and the text of
    its JSON configs, so that replacing or touching the weights changes every cache key."""
    digest = hashlib.sha1()
    for path in sorted(p for p in folder.rglob('*') if p.is_file()):
        stat = path.stat()
        relative = path.relative_to(folder).as_posix()
        digest.update(f'{relative}\0{stat.st_size}\0{stat.st_mtime_ns}\0'.encode())
        if path.suffix == '.json' and stat.st_size < 1_000_000:
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class ModelSource:
    """Where a model's weights come from: a local folder or a hub id (+ revision)."""

    spec: str                   # as written in the config
    config_key: str             # the config field to set, for messages ('teacher.model')
    folder: Path | None = None  # resolved local folder, None for a hub id
    revision: str | None = None

    @property
    def name(self) -> str:
        """What to pass to from_pretrained: the folder path or the hub id."""
        return str(self.folder) if self.folder is not None else self.spec

    def identity(self) -> str:
        """Stable identity for cache keys."""
        if self.folder is not None:
            return f'folder:{self.folder}#{folder_digest(self.folder)}'
        return f'hub:{self.spec}@{self.revision or "main"}'


def _how_to_provide(source: ModelSource) -> str:
    hub_id = source.spec if source.folder is None else 'ORG/NAME'
    return (f'No weights can be downloaded here: download them once on a machine with internet '
            f'(e.g. `hf download {hub_id} --local-dir DIR`, or from_pretrained(...) then '
            f'save_pretrained(DIR)), copy DIR to this machine and set {source.config_key}: DIR.')


def missing_message(source: ModelSource, detail: str) -> str:
    """The one message for a model that cannot be loaded: what was tried, and what to do."""
    if source.folder is not None or _looks_like_path(source.spec):
        tried = f'local folder {source.name!r}'
    else:
        offline = ' (offline: only the local Hugging Face cache was searched)' \
            if hub_offline() else ''
        tried = f'hub id {source.spec!r} revision {source.revision or "main"!r}{offline}'
    return f'{source.config_key}: could not load {tried}: {detail}. {_how_to_provide(source)}'


def _looks_like_path(spec: str) -> bool:
    # Hub ids are 'name' or 'org/name'; anything absolute, relative or deeper is a folder.
    return spec.startswith(('/', '.', '~')) or spec.endswith('/') or spec.count('/') > 1


def resolve_source(spec: str, *, config_key: str, revision: str | None = None) -> ModelSource:
    """A ModelSource for `spec`: an existing folder, else a hub id; a missing path raises."""
    if not spec.strip():
        raise MissingModelError(f'{config_key}: empty model; expected a hub id or a local folder')
    path = Path(spec).expanduser()
    if path.is_dir():
        return ModelSource(spec=spec, config_key=config_key, folder=path.resolve(),
                           revision=revision)
    source = ModelSource(spec=spec, config_key=config_key, revision=revision)
    if path.exists():
        raise MissingModelError(missing_message(source, 'it is a file, expected a folder'))
    if _looks_like_path(spec):
        raise MissingModelError(missing_message(source, 'no such folder'))
    return source


def load_pretrained(loader: Callable[..., T], source: ModelSource, *, subfolder: str = '',
                    local_files_only: bool = False, **kwargs: Any) -> T:
    """Call loader (a from_pretrained) on the source; any missing file -> MissingModelError."""
    if source.folder is not None and subfolder and not (source.folder / subfolder).is_dir():
        raise MissingModelError(missing_message(
            source, f'it has no {subfolder!r} subfolder (expected the diffusers/transformers '
                    'layout that save_pretrained writes)'))
    if subfolder:
        kwargs['subfolder'] = subfolder
    if source.folder is None and source.revision:
        kwargs['revision'] = source.revision
    try:
        return loader(source.name, local_files_only=local_files_only or hub_offline(), **kwargs)
    except OSError as error:
        detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        where = f' (subfolder {subfolder!r})' if subfolder else ''
        raise MissingModelError(missing_message(source, f'{detail}{where}')) from None


def torch_dtype(name: str) -> torch.dtype:
    """'float32' / 'float16' / 'bfloat16' -> the torch dtype."""
    return {'float32': torch.float32, 'float16': torch.float16, 'bfloat16': torch.bfloat16}[name]
