"""Node parameters: one frozen dataclass per node, defaults in config/<node>.yaml (ROS format).

The YAML is a normal ROS 2 parameters file, so on a real install `ros2 run gnfactor_ros <node>
--ros-args --params-file config/<node>.yaml` and our launcher read the same file:

    camera_ingest:
      ros__parameters:
        camera: front
        ...

Defaults live only in that file (one source); the dataclass gives names, types, descriptions
(field metadata, shown by `ros2 param describe`) and validation (`__post_init__`). A node
declares every field as a parameter with the file's value as default, then builds the config
from the values it got: command-line `-p` overrides land here too.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from gnfactor_ros.core.config_loader import build_dataclass
from gnfactor_ros.paths import config_dir

C = TypeVar('C')


def param(description: str) -> Any:
    """A dataclass field that is a node parameter with this description (no default here)."""
    return dataclasses.field(metadata={'description': description})


def description(cls: type, name: str) -> str:
    return next(f.metadata.get('description', '') for f in dataclasses.fields(cls)
                if f.name == name)


def field_types(cls: type) -> dict[str, type]:
    """Field name -> its type (str, int, float, bool, or list[str] / list[float] / list[int])."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def node_file(node: str, path: Path | None = None) -> Path:
    return Path(path) if path is not None else config_dir() / f'{node}.yaml'


def node_defaults(node: str, path: Path | None = None) -> dict[str, Any]:
    """The ros__parameters of `node` in config/<node>.yaml (or `path`)."""
    file = node_file(node, path)
    if not file.is_file():
        raise FileNotFoundError(f'parameter file {file}: not found (expected config/{node}.yaml)')
    data = yaml.safe_load(file.read_text()) or {}
    section = data.get(node, data.get('/**', {}))
    if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
        raise ValueError(f'{file}: expected "{node}: ros__parameters: {{...}}"')
    return dict(section['ros__parameters'])


def build_config(cls: type[C], values: dict[str, Any]) -> C:
    """cls(**values) with types coerced (ints are accepted for floats: `-p rate:=2`), floats
    finite, then the dataclass's own checks (`__post_init__`); unknown or missing names raise
    ValueError naming them and the known ones (core/config_loader.py)."""
    return build_dataclass(cls, values, cls.__name__, require_all=True, noun='parameters')


def load_node_config(cls: type[C], node: str, overrides: dict[str, Any] | None = None,
                     path: Path | None = None) -> C:
    """The node's config from its YAML defaults plus overrides (what the node would get)."""
    values = node_defaults(node, path)
    values.update(overrides or {})
    return build_config(cls, values)
