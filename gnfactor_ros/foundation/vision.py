"""ViT patch-token teachers for the paper's ablation: CLIP's image tower and DINO.

Both give one feature per patch: the last hidden state's patch tokens (the class token and any
register tokens dropped), reshaped to the patch grid. The image is resized so that the grid lands
on whole input pixels (teacher.plan_resize) and normalized with the model family's statistics;
position embeddings are interpolated when the input is not the model's pretraining size.
"""

from __future__ import annotations

import inspect
from typing import Callable, ClassVar, Mapping

import numpy as np
import torch

from gnfactor_ros.foundation.loading import load_pretrained
from gnfactor_ros.foundation.teacher import Teacher, plan_resize, resize_image

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)   # OpenAI CLIP preprocessing
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
IMAGENET_MEAN = (0.485, 0.456, 0.406)             # DINO / DINOv2 preprocessing
IMAGENET_STD = (0.229, 0.224, 0.225)


class _VitPatchTeacher(Teacher):
    """Shared: resize, normalize, run the ViT, reshape its patch tokens."""

    default_image_size = 224
    mean: ClassVar[tuple[float, float, float]] = IMAGENET_MEAN
    std: ClassVar[tuple[float, float, float]] = IMAGENET_STD

    def _model_loader(self) -> Callable[..., torch.nn.Module]:
        """The from_pretrained to load the model with."""
        raise NotImplementedError

    def _load(self) -> None:
        model = load_pretrained(self._model_loader(), self.source,
                                local_files_only=self.config.local_files_only)
        self.model = model.to(self.device, self.dtype).eval().requires_grad_(False)
        config = self.model.config
        self.patch = int(config.patch_size)
        self.channels = int(config.hidden_size)
        self.prefix_tokens = 1 + int(getattr(config, 'num_register_tokens', 0) or 0)
        # ViTModel / CLIPVisionModel interpolate position embeddings only when asked.
        self.forward_kwargs = ({'interpolate_pos_encoding': True}
                               if 'interpolate_pos_encoding'
                               in inspect.signature(self.model.forward).parameters else {})

    def _compute(self, image: torch.Tensor, segmentation: np.ndarray | None,
                 descriptions: Mapping[int, str] | None,
                 instruction: str) -> tuple[torch.Tensor, int]:
        plan = plan_resize(image.shape[2], image.shape[3], native_stride=self.patch,
                           multiple=self.patch, short_side=self.image_size)
        x = resize_image(image, plan)                                    # (1, 3, H', W')
        mean = torch.tensor(self.mean, device=x.device).view(1, 3, 1, 1)
        std = torch.tensor(self.std, device=x.device).view(1, 3, 1, 1)
        x = ((x - mean) / std).to(self.dtype)
        out = self.model(pixel_values=x, **self.forward_kwargs)
        grid_h, grid_w = plan.height // self.patch, plan.width // self.patch
        patches = out.last_hidden_state[0, self.prefix_tokens:]          # (gh * gw, C)
        if patches.shape[0] != grid_h * grid_w:
            raise ValueError(f'teacher {self.backend!r}: {patches.shape[0]} patch tokens for a '
                             f'{grid_h}x{grid_w} grid; expected one token per patch')
        return patches.reshape(grid_h, grid_w, -1), plan.stride          # (gh, gw, C)


class ClipVisionTeacher(_VitPatchTeacher):
    """CLIPVisionModel patch tokens (paper ablation 'Diffusion -> CLIP': 32.0%)."""

    backend = 'clip_vision'
    default_model = 'openai/clip-vit-base-patch32'
    mean = CLIP_MEAN
    std = CLIP_STD

    def _model_loader(self) -> Callable[..., torch.nn.Module]:
        from transformers import CLIPVisionModel
        return CLIPVisionModel.from_pretrained


class DinoTeacher(_VitPatchTeacher):
    """DINO patch tokens through AutoModel: Dinov2Model (default) or a DINO v1 ViTModel
    (facebook/dino-vitb16, the paper's 'Diffusion -> DINO' ablation: 30.4%)."""

    backend = 'dino'
    default_model = 'facebook/dinov2-base'

    def _model_loader(self) -> Callable[..., torch.nn.Module]:
        from transformers import AutoModel
        return AutoModel.from_pretrained
