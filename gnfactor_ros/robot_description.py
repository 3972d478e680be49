"""Where the xArm7 description lives: the URDF and meshes of the PyPI package example-robot-data.

One source of truth for the arm: the motion core (Pinocchio) and the simulated cell (MuJoCo)
both load this file; nothing in the project hand-types link lengths or limits. The wheel is a
cmeel package without a Python module, so its files are found through the installed
distribution's record, never through a hard-coded site-packages path.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import metadata
from pathlib import Path

DISTRIBUTION = 'example-robot-data'
_URDF_IN_WHEEL = 'cmeel.prefix/share/example-robot-data/robots/xarm_description/urdf/xarm7.urdf'
PACKAGE_URI_PREFIX = 'package://example-robot-data/'


class RobotDescriptionError(FileNotFoundError):
    """The robot description package is missing or incomplete."""


@lru_cache(maxsize=None)
def xarm7_urdf_path() -> Path:
    """Absolute path of example-robot-data's xarm7.urdf."""
    try:
        distribution = metadata.distribution(DISTRIBUTION)
    except metadata.PackageNotFoundError as error:
        raise RobotDescriptionError(
            f'the PyPI package {DISTRIBUTION!r} is not installed: it ships the xArm7 URDF; '
            'run scripts/setup.sh (or pip install -r requirements.txt)') from error
    path = Path(distribution.locate_file(_URDF_IN_WHEEL))
    if not path.is_file():
        raise RobotDescriptionError(f'{DISTRIBUTION} {distribution.version} has no {path}: '
                                    f'expected {_URDF_IN_WHEEL} inside the wheel')
    return path


def package_share_dir() -> Path:
    """The folder that `package://example-robot-data/...` mesh URIs resolve against."""
    return xarm7_urdf_path().parents[3]          # .../share/example-robot-data


def resolve_package_uri(uri: str) -> Path:
    """Map a `package://example-robot-data/...` URI of the URDF to an absolute file path."""
    if not uri.startswith(PACKAGE_URI_PREFIX):
        raise ValueError(f'mesh URI {uri!r}: expected one starting with {PACKAGE_URI_PREFIX!r}')
    return package_share_dir() / uri[len(PACKAGE_URI_PREFIX):]
