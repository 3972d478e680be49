"""Where the package's data folders (config/, bags/, msgs_doc/) are, in a checkout or installed.

In a source checkout (pip install -e, or running from the tree) they sit next to the package; after
`colcon build` or a wheel install they are data_files under <prefix>/share/gnfactor_ros/.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE_NAME = 'gnfactor_ros'
_SOURCE_ROOT = Path(__file__).resolve().parents[1]


def share_dir(folder: str) -> Path:
    """The first existing `folder` among the checkout, sys.prefix and AMENT_PREFIX_PATH shares."""
    candidates = [_SOURCE_ROOT / folder, Path(sys.prefix) / 'share' / PACKAGE_NAME / folder]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE_NAME / folder)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    return candidates[0]


def config_dir() -> Path:
    return share_dir('config')
