"""One loader from plain mappings (YAML files, checkpoints, node parameters) to frozen dataclasses.

Each config used to have its own hand-written loader, and they disagreed: one coerced ints to
floats, another passed YAML 1.1's string '5e-4' on to a TypeError deep in a constructor, a
third took 40.0 for an int. Here the field annotations are the one rule, so a value is either
what its field says or a ConfigError naming the key path, the value and what was expected:

    optim.lr='fast': expected float, got str
    perceiver: unknown key(s) ['num_latentz'] (known: cross_dim_head, ...)

A field whose type is a dataclass is a section (a nested mapping); the dataclass's own
`__post_init__` checks run after the types are right. No rclpy, torch or file IO: callers read
their YAML and pass the mapping.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from typing import Any, Iterable, Mapping, TypeVar, Union

from gnfactor_ros.core.scene import ConfigError

T = TypeVar('T')
_NONE = type(None)


def build_dataclass(cls: type[T], values: Any, where: str = '', *, require_all: bool = False,
                    noun: str = 'key(s)', source: str = '') -> T:
    """cls from a (nested) mapping: every value coerced by its field's annotation, then cls().

    where: the key path of `values` ('' at the root, 'optim' for a section), the prefix of the
    messages. A field without a default is always required; require_all requires every field
    of cls (node parameters: their defaults live in their YAML file, not in the dataclass);
    sections below it still fall back to their defaults. noun: what the keys are called in
    messages ('parameters' for ROS nodes). source: where the mapping came from (a file), named
    first in every message.
    """
    try:
        return _build(cls, values, where, require_all, noun)
    except ConfigError as error:
        if not source:
            raise
        raise ConfigError(f'{source}: {error}') from None


def field_default(cls: type, name: str) -> Any:
    """The default of field `name` of dataclass cls: lets a CLI show it without repeating it."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise TypeError(f'{cls.__name__}.{name} has no default')
    raise TypeError(f'{cls.__name__} has no field {name!r}')


def check_keys(values: Any, known: Iterable[str], where: str, *,
               required: Iterable[str] = (), noun: str = 'key(s)') -> None:
    """Refuse unknown (and missing required) keys by name, with the known ones, so that a typo
    never silently falls back to a default."""
    label = where or 'config'
    if not isinstance(values, Mapping):
        raise ConfigError(f'{label}={values!r}: expected a mapping, got {type(values).__name__}')
    known = set(known)
    unknown = sorted((k for k in values if k not in known), key=str)
    missing = sorted(k for k in required if k not in values)
    if unknown or missing:
        problems = ([f'unknown {noun} {unknown}'] if unknown else []) + (
            [f'missing {missing}'] if missing else [])
        prefix = f'{where}: ' if where else ''
        raise ConfigError(f'{prefix}{", ".join(problems)} (known: {", ".join(sorted(known))})')


def describe(kind: Any) -> str:
    """What a value of annotation `kind` must be, in words (for messages)."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is _NONE:
        return 'null'
    if kind is Any:
        return 'any value'
    if origin is Union or origin is types.UnionType:
        return ' or '.join(describe(a) for a in args)
    if origin is typing.Literal:
        return f'one of {list(args)}'
    if origin in (tuple, list):
        if origin is list or args[-1] is Ellipsis:
            return f'a list of {describe(args[0])}'
        if len(set(args)) == 1:
            return f'a list of {len(args)} {describe(args[0])}'
        return f'a list of ({", ".join(describe(a) for a in args)})'
    if kind in (tuple, list):
        return 'a list'
    if dataclasses.is_dataclass(kind):
        return f'{kind.__name__} (a mapping)'
    return getattr(kind, '__name__', str(kind))


def coerce(kind: Any, value: Any, path: str, what: str = '') -> Any:
    """value as annotation `kind` says, or ConfigError '<path>=<value>: expected ...'.

    what: the expectation a wrong type is told, when it is wider than `kind` (`X | None`).
    """
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    what = what or describe(kind)
    if kind is Any:
        return value
    if origin is Union or origin is types.UnionType:
        return _coerce_union(kind, args, value, path)
    if origin is typing.Literal:
        # 1 == True == 1.0 in Python: membership must also match the type.
        if any(value == a and type(value) is type(a) for a in args):
            return value
    elif origin in (tuple, list) or kind in (tuple, list):
        return _coerce_sequence(origin or kind, args, value, path, what)
    elif dataclasses.is_dataclass(kind) and isinstance(kind, type):
        return _build(kind, value, path, False, 'key(s)', what)
    elif kind is bool:
        if type(value) is bool:
            return value
    elif kind is int:
        # bool is an int to Python, and 40.0 an int to nobody: both are refused.
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
    elif kind is float:
        return _coerce_float(value, path, what)
    elif kind is str:
        if isinstance(value, str):
            return value
    elif kind is _NONE:
        if value is None:
            return None
    elif isinstance(kind, type):
        if isinstance(value, kind):
            return value
    else:
        raise TypeError(f'{path}: unsupported config type {kind!r}')
    raise _expected(path, value, what)


def _build(cls: type[T], values: Any, where: str, require_all: bool, noun: str,
           what: str = '') -> T:
    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise _expected(where or 'config', values, what or describe(cls))
    fields = [f for f in dataclasses.fields(cls) if f.init]
    required = [f.name for f in fields if require_all or (
        f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)]
    check_keys(values, (f.name for f in fields), where, required=required, noun=noun)
    # The modules use `from __future__ import annotations`: the annotations are strings.
    hints = typing.get_type_hints(cls)
    kwargs = {name: coerce(hints[name], value, f'{where}.{name}' if where else name)
              for name, value in values.items()}
    return cls(**kwargs)


def _coerce_union(kind: Any, args: tuple, value: Any, path: str) -> Any:
    if value is None and _NONE in args:
        return None
    options = [a for a in args if a is not _NONE]
    if len(options) == 1:
        # `X | None`: X's own checks (items, finite numbers), told that null would do too.
        return coerce(options[0], value, path, describe(kind))
    for option in options:
        try:
            return coerce(option, value, path)
        except ConfigError:
            continue
    raise _expected(path, value, describe(kind))


def _coerce_sequence(origin: type, args: tuple, value: Any, path: str, what: str) -> tuple:
    # A str is a sequence too, but 'abc' for a list of names is a mistake, not ('a', 'b', 'c').
    if not isinstance(value, (list, tuple)):
        raise _expected(path, value, what)
    if not args:
        return tuple(value)
    if origin is list or args[-1] is Ellipsis:
        return tuple(coerce(args[0], v, f'{path}[{i}]') for i, v in enumerate(value))
    if len(value) != len(args):
        raise _expected(path, value, what)
    return tuple(coerce(a, v, f'{path}[{i}]') for i, (a, v) in enumerate(zip(args, value)))


def _coerce_float(value: Any, path: str, what: str) -> float:
    if isinstance(value, bool):
        raise _expected(path, value, what)
    if isinstance(value, numbers.Real):
        number = float(value)
    elif isinstance(value, str):
        # A YAML 1.1 float needs a dot (and a signed exponent): PyYAML reads 5e-4 as a str.
        try:
            number = float(value)
        except ValueError:
            raise _expected(path, value, what) from None
    else:
        raise _expected(path, value, what)
    if not math.isfinite(number):
        # .inf / .nan would switch checks such as `value > limit` off.
        raise ConfigError(f'{path}={value!r}: expected a finite number')
    return number


def _expected(path: str, value: Any, expected: str) -> ConfigError:
    return ConfigError(f'{path}={value!r}: expected {expected}, got {type(value).__name__}')
