"""Where the package's data folders (config/, bags/, models/, msgs_doc/) are, checkout or install.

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


PACKAGE_URL = f'package://{PACKAGE_NAME}/'


def resolve_package_path(path: str | Path) -> Path:
    """`package://gnfactor_ros/<folder>/<file>` (ROS's resource URL) -> that file in share_dir.

    Anything else is returned as a Path unchanged, so config files can name either a shipped
    file (found wherever the package is installed) or a path on this machine.
    """
    text = str(path)
    if text.startswith('package://') and not text.startswith(PACKAGE_URL):
        raise ValueError(f'{text!r}: only {PACKAGE_URL}<folder>/<file> URLs are resolved here')
    if not text.startswith(PACKAGE_URL):
        return Path(text)
    folder, _, rest = text[len(PACKAGE_URL):].partition('/')
    if not folder or not rest:
        raise ValueError(f'{text!r}: expected {PACKAGE_URL}<folder>/<file>')
    return share_dir(folder) / rest


def config_dir() -> Path:
    return share_dir('config')
