"""Atomic file writes: a reader sees the old file or the whole new one, never half of one.

The new content goes to a temporary file in the target's folder (the same filesystem), which
os.replace then renames over the target: an atomic step on POSIX. A write that fails removes
its temporary file and raises; the target is left as it was. Used for checkpoints, dataset and
teacher caches and the suite summary, all of which a crash or a concurrent reader could
otherwise catch half-written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call write(binary file) on a temporary file, then rename it to path; returns path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.', suffix='.partial')
    try:
        with os.fdopen(handle, 'wb') as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return atomic_write(path, lambda f: f.write(text.encode('utf-8')))


def atomic_copy(source: str | Path, target: str | Path) -> Path:
    """Copy a file's bytes atomically (e.g. step_N.pt -> last.pt)."""
    with open(source, 'rb') as src:
        return atomic_write(target, lambda f: shutil.copyfileobj(src, f))
