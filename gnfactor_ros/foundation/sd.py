"""Stable Diffusion teachers through diffusers: the VAE decoder feature and the UNet feature.

sd_vae_decoder is what the official GNFactor code actually distills (REFERENCE 5). It runs ODISE's
LdmFeatureExtractor(decoder_block_indices=(2, 5)) and keeps the LAST feature of its list: decoder
block index 5. ODISE flattens the LDM decoder's res-blocks from the deepest level up (3 per
level), taking a block's INPUT; index 5 is the input of up[2].block[2], i.e. the output of the
second res-block of the second up-block. In diffusers' names (its Decoder lists the same levels
deepest-first as up_blocks[0..3], each with resnets[0..2] then an upsampler):

    image 128x128 uint8 -> [0, 1] -> Resize(512, antialias) -> [-1, 1]
    latent = vae.encode(x).latent_dist.mean            # clean latent: posterior MEAN, no noise
    h = vae.post_quant_conv(latent); h = decoder.conv_in(h); h = decoder.mid_block(h)
    h = decoder.up_blocks[0](h)                        # 512 ch, 64x64 -> upsampled to 128x128
    h = decoder.up_blocks[1].resnets[0](h); h = decoder.up_blocks[1].resnets[1](h)
    features = h                                       # (512, 128, 128): stride 4 of the 512 input

so a 128x128 view gives 128x128x512 (stride 1 in the view's own pixels). Why this layer: it is
the official choice (the last of ODISE's list, already 128x128 for a 512 input, so the map needs
no resizing against the 128x128 rays), and the only 512-channel stage at the view's resolution:
up_blocks[0] runs at 64x64 (stride 2 of the view) and up_blocks[2] drops to 256 channels at
256x256. ODISE scales the latent by 0.18215 and divides it back before decoding: it cancels.
The caption never reaches the VAE: the feature is language-free although the official code
passes "a robot arm " + instruction to the extractor.

sd_unet is the paper's description: UNet features of the clean latent noised to unet_timestep
(0, ODISE's steps=(0,), fixed noise seeded 42 as ODISE's shared noise), conditioned on the caption
"a robot arm " + instruction through the folder's own CLIP text encoder. The feature is the output
of unet.up_blocks[unet_block] (after its upsampler): unet_block=1 is the semantic layer of
Tang et al.'s DIFT (SD v1: 1280 channels, stride 16 of the 512 input: 32x32 for a 128 view).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.foundation.config import LanguageEncoderConfig, TeacherConfig
from gnfactor_ros.foundation.loading import MissingModelError, load_pretrained, missing_message
from gnfactor_ros.foundation.teacher import Teacher, plan_resize, resize_image

NOISE_SEED = 42   # ODISE's shared noise seed


def scaled_linear_alpha_bar(steps: int = 1000, beta_start: float = 0.00085,
                            beta_end: float = 0.012) -> torch.Tensor:
    """Stable Diffusion v1's training schedule: cumulative prod of (1 - beta_t).  # (steps,)"""
    betas = torch.linspace(beta_start ** 0.5, beta_end ** 0.5, steps, dtype=torch.float64) ** 2
    return torch.cumprod(1.0 - betas, dim=0)


class _StableDiffusionTeacher(Teacher):
    """Shared: the VAE from <model>/vae and the clean latent of a resized image."""

    # Stable Diffusion v1.x share one VAE, so the decoder feature of v1.4 is the official v1.3's.
    default_model = 'CompVis/stable-diffusion-v1-4'
    default_image_size = 512

    def _load_vae(self) -> None:
        from diffusers import AutoencoderKL

        vae = load_pretrained(AutoencoderKL.from_pretrained, self.source, subfolder='vae',
                              local_files_only=self.config.local_files_only,
                              low_cpu_mem_usage=False)
        self.vae = vae.to(self.device, self.dtype).eval().requires_grad_(False)
        self.vae_factor = 2 ** (len(self.vae.config.block_out_channels) - 1)

    def _clean_latent(self, image: torch.Tensor) -> torch.Tensor:
        """Posterior mean of the VAE encoder (deterministic).  # (1, 4, H / f, W / f)"""
        x = (image * 2.0 - 1.0).to(self.dtype)                       # SD input range [-1, 1]
        return self.vae.encode(x).latent_dist.mean


class SdVaeDecoderTeacher(_StableDiffusionTeacher):
    """The official target: decoder.up_blocks[b].resnets[r] output, (1, 1) by default."""

    backend = 'sd_vae_decoder'

    def _load(self) -> None:
        self._load_vae()
        blocks = self.vae.decoder.up_blocks
        b, r = self.config.vae_decoder_block, self.config.vae_decoder_resnet
        if b >= len(blocks) or r >= len(blocks[b].resnets):
            raise ConfigError(f'teacher.vae_decoder_block={b}, vae_decoder_resnet={r}: the VAE '
                              f'{self.model_name!r} has {len(blocks)} up-blocks of '
                              f'{[len(x.resnets) for x in blocks]} resnets')
        self.channels = int(blocks[b].resnets[r].out_channels)
        # up_blocks[b]'s resnets run at 2^b x the latent resolution (one upsampler per block).
        self.native_stride = self.vae_factor // 2 ** b

    @classmethod
    def _params_for(cls, config: TeacherConfig) -> dict[str, object]:
        return {**super()._params_for(config),
                'tap': [config.vae_decoder_block, config.vae_decoder_resnet]}

    def _compute(self, image: torch.Tensor, segmentation: np.ndarray | None,
                 descriptions: Mapping[int, str] | None,
                 instruction: str) -> tuple[torch.Tensor, int]:
        plan = plan_resize(image.shape[2], image.shape[3], native_stride=self.native_stride,
                           multiple=self.vae_factor, short_side=self.image_size)
        latent = self._clean_latent(resize_image(image, plan))       # (1, 4, h', w')
        decoder = self.vae.decoder
        h = latent if self.vae.post_quant_conv is None else self.vae.post_quant_conv(latent)
        h = decoder.mid_block(decoder.conv_in(h), None)
        b, r = self.config.vae_decoder_block, self.config.vae_decoder_resnet
        for block in decoder.up_blocks[:b]:
            h = block(h, None)
        for resnet in decoder.up_blocks[b].resnets[:r + 1]:
            h = resnet(h, temb=None)                                 # (1, C, h, w)
        return h[0].permute(1, 2, 0), plan.stride                    # (h, w, C)


class SdUnetTeacher(_StableDiffusionTeacher):
    """UNet up-block feature with the caption prefix + instruction (the paper's description)."""

    backend = 'sd_unet'
    uses_instruction = True

    def _load(self) -> None:
        from diffusers import UNet2DConditionModel

        from gnfactor_ros.foundation.clip_text import ClipTextEncoder

        self._load_vae()
        unet = load_pretrained(UNet2DConditionModel.from_pretrained, self.source,
                               subfolder='unet', local_files_only=self.config.local_files_only,
                               low_cpu_mem_usage=False)
        self.unet = unet.to(self.device, self.dtype).eval().requires_grad_(False)
        levels = len(self.unet.config.block_out_channels)
        k = self.config.unet_block
        if k >= len(self.unet.up_blocks):
            raise ConfigError(f'teacher.unet_block={k}: the UNet {self.model_name!r} has '
                              f'{len(self.unet.up_blocks)} up-blocks')
        for sub in ('text_encoder', 'tokenizer'):
            if self.source.folder is not None and not (self.source.folder / sub).is_dir():
                raise MissingModelError(missing_message(
                    self.source, f'it has no {sub!r} subfolder (sd_unet encodes its caption '
                                 "with the folder's own CLIP text encoder)"))
        self.text = ClipTextEncoder(LanguageEncoderConfig(
            backend='clip', model=self.source.name, revision=self.config.revision,
            subfolder='text_encoder', tokenizer_subfolder='tokenizer',
            device=str(self.device), local_files_only=self.config.local_files_only))
        # Each up-block but the last ends with an upsampler: output at latent / 2^(L-2-k).
        self.native_stride = self.vae_factor * 2 ** max(levels - 2 - k, 0)
        self.multiple = self.vae_factor * 2 ** (levels - 1)
        self.channels = int(self.unet.config.block_out_channels[::-1][k])
        self.alpha_bar = scaled_linear_alpha_bar()

    @classmethod
    def _params_for(cls, config: TeacherConfig) -> dict[str, object]:
        # The text encoder lives in the same folder, so the folder digest covers it too.
        return {**super()._params_for(config), 'unet_block': config.unet_block,
                'timestep': config.unet_timestep, 'caption': config.caption_prefix}

    def _compute(self, image: torch.Tensor, segmentation: np.ndarray | None,
                 descriptions: Mapping[int, str] | None,
                 instruction: str) -> tuple[torch.Tensor, int]:
        plan = plan_resize(image.shape[2], image.shape[3], native_stride=self.native_stride,
                           multiple=self.multiple, short_side=self.image_size)
        latent = self._clean_latent(resize_image(image, plan)) * self.vae.config.scaling_factor
        t = self.config.unet_timestep
        generator = torch.Generator().manual_seed(NOISE_SEED)        # CPU: same on any device
        noise = torch.randn(latent.shape, generator=generator, dtype=torch.float32)
        a = float(self.alpha_bar[t])
        noisy = a ** 0.5 * latent + (1.0 - a) ** 0.5 * noise.to(latent.device, latent.dtype)
        caption = self.text.encode(self.config.caption_prefix + instruction)
        context = caption.tokens.to(self.device, self.dtype).unsqueeze(0)   # (1, 77, D_text)
        captured: list[torch.Tensor] = []
        hook = self.unet.up_blocks[self.config.unet_block].register_forward_hook(
            lambda module, inputs, output: captured.append(output))
        try:
            timestep = torch.tensor([t], device=self.device)
            self.unet(noisy, timestep, encoder_hidden_states=context)
        finally:
            hook.remove()
        return captured[0][0].permute(1, 2, 0), plan.stride          # (h, w, C)
