"""The language-encoder interface: instruction -> (77, D) token features + mask, cached.

The policy projects these tokens to its width (perceiver.lang_dim is D: 512 for CLIP ViT-B/32's
text tower in the paper config, 384 for MiniLM in the cpu config). Every backend pads or truncates
to exactly `max_tokens` (77, CLIP's context length), so the policy's token count never depends on
the instruction. Embeddings are cached per instruction string, in memory and optionally on disk;
the key includes the backend and the model identity, so a changed model misses.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import ClassVar, Sequence

import torch

from gnfactor_ros.foundation.cache import EmbeddingCache
from gnfactor_ros.foundation.config import LanguageEncoderConfig
from gnfactor_ros.core.device import resolve_device
from gnfactor_ros.foundation.loading import load_pretrained, ModelSource, resolve_source
from gnfactor_ros.foundation.registry import language_class

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class LanguageEmbedding:
    """One encoded instruction."""

    tokens: torch.Tensor   # (T, D) float32 token features, T = max_tokens (77)
    mask: torch.Tensor     # (T,) bool, True at real tokens (start, words, end), False at padding
    pooled: torch.Tensor   # (D,) float32 sentence feature (clip: end token; minilm: unit mean)
    backend: str
    model: str             # the model as configured (folder or hub id)

    def __post_init__(self) -> None:
        if self.tokens.ndim != 2 or self.tokens.dtype != torch.float32:
            raise ValueError(f'LanguageEmbedding.tokens {tuple(self.tokens.shape)} '
                             f'{self.tokens.dtype}: expected (T, D) float32')
        if self.mask.shape != self.tokens.shape[:1] or self.mask.dtype != torch.bool:
            raise ValueError(f'LanguageEmbedding.mask {tuple(self.mask.shape)} {self.mask.dtype}:'
                             f' expected ({self.tokens.shape[0]},) bool')
        if self.pooled.shape != self.tokens.shape[1:]:
            raise ValueError(f'LanguageEmbedding.pooled {tuple(self.pooled.shape)}: expected '
                             f'({self.tokens.shape[1]},)')

    @property
    def dim(self) -> int:
        """Token feature width D."""
        return int(self.tokens.shape[1])


@dataclass(frozen=True)
class EncodedBatch:
    """What a backend's model returns for a batch of texts."""

    tokens: torch.Tensor   # (B, T, D)
    mask: torch.Tensor     # (B, T) bool
    pooled: torch.Tensor   # (B, D)


class LanguageEncoder:
    """Base class: caching and validation; subclasses load a model and implement _embed."""

    backend: ClassVar[str] = ''
    default_model: ClassVar[str] = ''

    def __init__(self, config: LanguageEncoderConfig) -> None:
        self.config = config
        self.max_tokens = config.max_tokens
        self.device = resolve_device(config.device)
        self.model_calls = 0          # forward passes of the model (cache hits do not count)
        self.dim = 0                  # set by _load
        self.source = self._source_for(config)
        self._load()
        self.identity = self._identity_for(config, self.source)
        self._memory: dict[str, LanguageEmbedding] = {}
        self._disk = EmbeddingCache(config.cache_dir, self.identity) if config.cache_dir else None

    @property
    def model_name(self) -> str:
        """The model as configured (folder or hub id)."""
        return self.source.spec

    @classmethod
    def _source_for(cls, config: LanguageEncoderConfig) -> ModelSource:
        return resolve_source(config.model or cls.default_model, config_key='language.model',
                              revision=config.revision)

    @classmethod
    def _identity_for(cls, config: LanguageEncoderConfig, source: ModelSource) -> str:
        return (f'{cls.backend}|{source.identity()}|sub={config.subfolder}|'
                f'tok={config.tokenizer_subfolder}|T={config.max_tokens}')

    @classmethod
    def identity_for(cls, config: LanguageEncoderConfig) -> str:
        """The cache identity of an encoder built from config, without loading its model."""
        return cls._identity_for(config, cls._source_for(config))

    def _load(self) -> None:
        raise NotImplementedError

    def _embed(self, texts: list[str]) -> EncodedBatch:
        raise NotImplementedError

    def encode(self, instruction: str) -> LanguageEmbedding:
        """Token features of one instruction (cached).  # tokens (T, D), mask (T,), pooled (D,)"""
        return self.encode_many([instruction])[0]

    def encode_many(self, instructions: Sequence[str]) -> list[LanguageEmbedding]:
        """Encode several instructions; the misses go through the model in one batch."""
        for text in instructions:
            if not isinstance(text, str):
                raise ValueError(f'instruction {text!r}: expected a string')
        missing = [t for t in dict.fromkeys(instructions) if not self._lookup(t)]
        if missing:
            batch = self._embed(missing)
            self.model_calls += 1
            for i, text in enumerate(missing):
                embedding = LanguageEmbedding(tokens=batch.tokens[i].float(), mask=batch.mask[i],
                                              pooled=batch.pooled[i].float(),
                                              backend=self.backend, model=self.model_name)
                self._memory[text] = embedding
                if self._disk is not None:
                    self._disk.store(text, embedding.tokens, embedding.mask, embedding.pooled)
        return [self._memory[t] for t in instructions]

    def _lookup(self, text: str) -> bool:
        if text in self._memory:
            return True
        if self._disk is None:
            return False
        arrays = self._disk.load(text)
        if arrays is None:
            return False
        tokens, mask, pooled = (a.to(self.device) for a in arrays)
        self._memory[text] = LanguageEmbedding(tokens=tokens, mask=mask, pooled=pooled,
                                               backend=self.backend, model=self.model_name)
        return True

    def _load_tokenizer_and_model(self, model_class: type) -> None:
        """Set self.tokenizer and self.model (frozen, eval, on self.device) from self.source."""
        from transformers import AutoTokenizer
        config = self.config
        tokenizer_subfolder = (config.subfolder if config.tokenizer_subfolder is None
                               else config.tokenizer_subfolder)
        self.tokenizer = load_pretrained(AutoTokenizer.from_pretrained, self.source,
                                         subfolder=tokenizer_subfolder,
                                         local_files_only=config.local_files_only)
        model = load_pretrained(model_class.from_pretrained, self.source,
                                subfolder=config.subfolder,
                                local_files_only=config.local_files_only)
        self.model = model.to(self.device).eval().requires_grad_(False)

    def _tokenize(self, tokenizer: object, texts: list[str]) -> dict[str, torch.Tensor]:
        """Pad / truncate to exactly max_tokens (the tokenizer keeps the end token)."""
        batch = tokenizer(texts, padding='max_length', max_length=self.max_tokens,
                          truncation=True, return_tensors='pt')
        return {k: v.to(self.device) for k, v in batch.items()}


def language_identity(config: LanguageEncoderConfig) -> str:
    """Backend + model identity + settings of an encoder config (loads no model)."""
    return language_class(config.backend).identity_for(config)


# Token width -> the encoder that produces it: a model's perceiver.lang_dim picks its encoder
# (REFERENCE 1 and 5: MiniLM for the cpu config, CLIP for the paper's).
BACKEND_BY_WIDTH = {384: 'minilm', 512: 'clip'}


def language_backend_for_width(dim: int) -> str:
    """The language backend whose tokens are dim wide, or ValueError naming dim."""
    if dim not in BACKEND_BY_WIDTH:
        raise ValueError(f'perceiver.lang_dim={dim}: no language encoder gives that width '
                         f'(expected one of {sorted(BACKEND_BY_WIDTH)})')
    return BACKEND_BY_WIDTH[dim]


def build_language_encoder(config: LanguageEncoderConfig) -> LanguageEncoder:
    """The encoder for config.backend (loads its model; raises MissingModelError if absent)."""
    encoder = language_class(config.backend)(config)
    LOG.info('language encoder %s: %s (D=%d, T=%d)', config.backend, encoder.model_name,
             encoder.dim, encoder.max_tokens)
    return encoder
