"""Backend registries for language encoders and 2D teachers, resolved lazily.

A backend is named by a string in the configs ('clip', 'sd_vae_decoder', ...). The registry maps it
to 'module:Class' and imports the module only when the backend is built, so that importing the
package (or validating a config) never pays for transformers or diffusers (seconds of import
time) and a machine without them can still use the offline defaults' configs.
"""

from __future__ import annotations

import importlib

from gnfactor_ros.core.scene import ConfigError

_PACKAGE = 'gnfactor_ros.foundation'

_LANGUAGE: dict[str, str | type] = {
    'clip': f'{_PACKAGE}.clip_text:ClipTextEncoder',
    'minilm': f'{_PACKAGE}.minilm:MiniLMEncoder',
}

_TEACHERS: dict[str, str | type] = {
    'sd_vae_decoder': f'{_PACKAGE}.sd:SdVaeDecoderTeacher',
    'sd_unet': f'{_PACKAGE}.sd:SdUnetTeacher',
    'clip_vision': f'{_PACKAGE}.vision:ClipVisionTeacher',
    'dino': f'{_PACKAGE}.vision:DinoTeacher',
    'sim_semantic': f'{_PACKAGE}.sim_semantic:SimSemanticTeacher',
}


def language_backends() -> tuple[str, ...]:
    """Names of the registered language-encoder backends."""
    return tuple(sorted(_LANGUAGE))


def teacher_backends() -> tuple[str, ...]:
    """Names of the registered 2D teacher backends."""
    return tuple(sorted(_TEACHERS))


def register_language_backend(name: str, target: str | type) -> None:
    """Add (or replace) a language backend: a LanguageEncoder subclass or 'module:Class'."""
    _LANGUAGE[name] = target


def register_teacher_backend(name: str, target: str | type) -> None:
    """Add (or replace) a teacher backend: a Teacher subclass or 'module:Class'."""
    _TEACHERS[name] = target


def _resolve(table: dict[str, str | type], kind: str, name: str) -> type:
    if name not in table:
        raise ConfigError(f'{kind} backend {name!r}: expected one of {sorted(table)}')
    target = table[name]
    if isinstance(target, str):
        module_name, _, class_name = target.partition(':')
        target = getattr(importlib.import_module(module_name), class_name)
        table[name] = target
    return target


def language_class(name: str) -> type:
    """The LanguageEncoder subclass registered as `name` (imports its module)."""
    return _resolve(_LANGUAGE, 'language encoder', name)


def teacher_class(name: str) -> type:
    """The Teacher subclass registered as `name` (imports its module)."""
    return _resolve(_TEACHERS, 'teacher', name)
