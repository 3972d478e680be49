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
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from gnfactor_ros.paths import config_dir

C = TypeVar('C')
_SCALARS = (str, int, float, bool)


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


def _coerce(cls: type, name: str, kind: type, value: Any) -> Any:
    """The value as the field's type; ints are accepted for floats (`-p rate:=2`); a float
    must be finite (`.inf` / `.nan` would switch checks such as `value > limit` off)."""
    where = f'{cls.__name__}.{name}={value!r}'
    origin = typing.get_origin(kind)
    if origin in (list, tuple):
        (item,) = set(typing.get_args(kind)) - {Ellipsis}
        if not isinstance(value, (list, tuple)):
            raise ValueError(f'{where}: expected a list of {item.__name__}')
        return tuple(_coerce(cls, name, item, v) for v in value)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is float and isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f'{where}: expected a finite number')
    if kind in _SCALARS and type(value) is not kind:
        raise ValueError(f'{where}: expected {kind.__name__}, got {type(value).__name__}')
    if isinstance(kind, types.UnionType) or kind not in _SCALARS:
        raise TypeError(f'{where}: unsupported parameter type {kind}')
    return value


def build_config(cls: type[C], values: dict[str, Any]) -> C:
    """cls(**values) with types coerced, floats finite, then the dataclass's own checks
    (`__post_init__`); unknown or missing names raise ValueError naming them and the known
    ones."""
    kinds = field_types(cls)
    unknown = sorted(set(values) - set(kinds))
    missing = sorted(set(kinds) - set(values))
    if unknown or missing:
        problems = ([f'unknown parameters {unknown}'] if unknown else []) + (
            [f'missing {missing}'] if missing else [])
        raise ValueError(f'{cls.__name__}: {", ".join(problems)} '
                         f'(known: {", ".join(sorted(kinds))})')
    return cls(**{name: _coerce(cls, name, kinds[name], values[name]) for name in kinds})


def load_node_config(cls: type[C], node: str, overrides: dict[str, Any] | None = None,
                     path: Path | None = None) -> C:
    """The node's config from its YAML defaults plus overrides (what the node would get)."""
    values = node_defaults(node, path)
    values.update(overrides or {})
    return build_config(cls, values)
