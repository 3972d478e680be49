"""CLIP's text tower as the language encoder (paper: 77 x 512 CLIP token features).

Loaded through transformers (CLIPTextModel + the folder's tokenizer) from a hub id or a local
folder written by save_pretrained; the default is ViT-B/32's text tower (512 wide). The official
GNFactor code uses CLIP RN50's text tower, also 512 wide; any CLIP text model in transformers
layout works, including a Stable Diffusion folder's text_encoder/ + tokenizer/ (768 wide).
"""

from __future__ import annotations

import torch

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.foundation.language import EncodedBatch, LanguageEncoder


class ClipTextEncoder(LanguageEncoder):
    """tokens = last_hidden_state (after CLIP's final layer norm); pooled = the end token's."""

    backend = 'clip'
    default_model = 'openai/clip-vit-base-patch32'

    def _load(self) -> None:
        from transformers import CLIPTextModel

        self._load_tokenizer_and_model(CLIPTextModel)
        positions = self.model.config.max_position_embeddings
        if self.max_tokens > positions:
            raise ConfigError(f'language.max_tokens={self.max_tokens}: the CLIP text model '
                              f'{self.model_name!r} has only {positions} positions')
        self.dim = int(self.model.config.hidden_size)

    @torch.no_grad()
    def _embed(self, texts: list[str]) -> EncodedBatch:
        batch = self._tokenize(self.tokenizer, texts)
        # No attention mask, as OpenAI CLIP (and PerAct's use of it): attention is causal, so the
        # words and the end token never see the padding; padded positions keep CLIP's features.
        out = self.model(input_ids=batch['input_ids'])
        return EncodedBatch(tokens=out.last_hidden_state,                 # (B, T, D)
                            mask=batch['attention_mask'].bool(),          # (B, T)
                            pooled=out.pooler_output)                     # (B, D)
