"""Configuration of the GNFactor network: one frozen dataclass per component.

Every number of the paper configuration lives in config/model_paper.yaml; config/model_cpu.yaml is
the same architecture scaled to train on a 2-core CPU. The dataclass defaults are the paper's
values, so a partial file is still exact, and `load_config` (core/config_loader.py) rejects
unknown keys by name so that a typo never silently falls back to a default, and a value of the
wrong type naming it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from gnfactor_ros.core.config_loader import build_dataclass
from gnfactor_ros.core.scene import ConfigError, SceneConfig, require as _require
from gnfactor_ros.paths import config_dir


@dataclass(frozen=True)
class EncoderConfig:
    """The light 3D UNet voxel encoder (paper appendix): three stride-2 stages and skips."""

    channels: tuple[int, int, int, int] = (8, 16, 32, 64)
    out_channels: int = 128
    leaky_relu_slope: float = 0.02
    out_kernel_size: int = 1         # conv_out: 1 matches the paper's 0.3M; 3 = +55 GFLOP
    # > 0: that many instruction-chosen filters of the grid join its channels before the UNet
    # (model/language_query.py); 0 = the paper's language-blind encoder.
    language_query_channels: int = 0

    def __post_init__(self) -> None:
        _require(len(self.channels) == 4 and all(c > 0 for c in self.channels),
                 f'encoder.channels={self.channels}: expected 4 positive widths')
        _require(self.out_channels > 0, f'encoder.out_channels={self.out_channels}: expected > 0')
        _require(self.out_kernel_size in (1, 3),
                 f'encoder.out_kernel_size={self.out_kernel_size}: expected 1 or 3')
        _require(self.language_query_channels >= 0,
                 f'encoder.language_query_channels={self.language_query_channels}: expected >= 0')


@dataclass(frozen=True)
class FieldConfig:
    """The generalizable neural feature field MLP (paper appendix, NeRF-like)."""

    pe_frequencies: int = 6          # L: sin/cos(2^k pi p), k < L, per axis -> 6 L dims
    pe_freq_factor: float = 1.0      # official code: 1.5 (multiplies pi)
    hidden_dim: int = 512
    num_blocks: int = 5              # ResnetFC blocks
    feature_dim: int = 512           # teacher feature channels (Stable Diffusion: 512)
    use_view_dirs: bool = True
    density_activation: str = 'relu'  # or 'softplus'
    # 0 = paper (no language in the field). The official code also feeds language to the MLP:
    # > 0 concatenates the instruction's pooled, projected tokens (width perceiver.token_dim).
    language_dim: int = 0

    def __post_init__(self) -> None:
        _require(self.pe_frequencies >= 0, f'field.pe_frequencies={self.pe_frequencies}: >= 0')
        _require(self.hidden_dim > 0 and self.num_blocks >= 0 and self.feature_dim > 0,
                 f'field sizes hidden_dim={self.hidden_dim}, num_blocks={self.num_blocks}, '
                 f'feature_dim={self.feature_dim}: expected positive')
        _require(self.density_activation in ('relu', 'softplus'),
                 f"field.density_activation={self.density_activation!r}: 'relu' or 'softplus'")
        _require(self.language_dim >= 0, f'field.language_dim={self.language_dim}: >= 0')


@dataclass(frozen=True)
class RenderConfig:
    """Ray sampling and volume rendering of the field (NeRF quadrature, coarse-to-fine)."""

    rays_per_step: int = 512         # b_ray, from one random target view
    num_coarse: int = 64             # uniform samples
    num_fine_depth: int = 32         # depth-guided samples around the guide depth
    num_fine_extra: int = 32         # extra fine samples, see fine_extra
    fine_extra: str = 'uniform'      # 'uniform' (paper) or 'importance' (official code)
    depth_guide: str = 'coarse'      # 'coarse': coarse pass's rendered depth (official);
    #                                  'sensor': ground-truth depth of the target view when given
    depth_std: float = 0.001         # metres, std of the depth-guided Gaussian (official)
    near: float = 0.1
    far: float = 4.0
    perturb: bool = True             # stratified jitter of uniform samples in training
    # True: every ray's samples lie where it crosses the scene box (the only place the volume
    # has features); False (paper, official): [near, far] for every ray, where about 80% of a
    # 0.1-4.0 m interval lies outside a tabletop box and feeds the field nothing.
    clip_to_scene: bool = False

    def __post_init__(self) -> None:
        _require(self.rays_per_step > 0 and self.num_coarse > 0,
                 f'render.rays_per_step={self.rays_per_step}, num_coarse={self.num_coarse}: > 0')
        _require(self.num_fine_depth >= 0 and self.num_fine_extra >= 0,
                 f'render fine samples {self.num_fine_depth}+{self.num_fine_extra}: expected >= 0')
        _require(self.fine_extra in ('uniform', 'importance'),
                 f"render.fine_extra={self.fine_extra!r}: expected 'uniform' or 'importance'")
        _require(self.depth_guide in ('coarse', 'sensor'),
                 f"render.depth_guide={self.depth_guide!r}: expected 'coarse' or 'sensor'")
        _require(0.0 <= self.near < self.far, f'render near={self.near}, far={self.far}: '
                                              'expected 0 <= near < far')
        _require(self.depth_std > 0, f'render.depth_std={self.depth_std}: expected > 0')

    @property
    def num_fine(self) -> int:
        return self.num_fine_depth + self.num_fine_extra


@dataclass(frozen=True)
class PerceiverConfig:
    """PerAct's Perceiver IO over voxel patches + proprioception + language tokens."""

    patch_size: int = 5              # Conv3d kernel = stride: 100^3 -> 20^3 tokens
    patch_channels: int = 128        # voxel token width; proprio projected to the same width
    num_latents: int = 2048
    latent_dim: int = 512
    depth: int = 6                   # latent self-attention blocks
    self_heads: int = 8
    self_dim_head: int = 64
    cross_heads: int = 1
    cross_dim_head: int = 64
    ff_mult: int = 4                 # GEGLU feed-forward width multiplier
    lang_tokens: int = 77
    lang_dim: int = 512              # CLIP token features
    proprio_dim: int = 4             # gripper open, two fingers, time
    out_channels: int = 128          # v_PT channels after the trilinear upsample + projection
    dropout: float = 0.1

    def __post_init__(self) -> None:
        for name in ('patch_size', 'patch_channels', 'num_latents', 'latent_dim', 'depth',
                     'self_heads', 'self_dim_head', 'cross_heads', 'cross_dim_head', 'ff_mult',
                     'lang_tokens', 'lang_dim', 'proprio_dim', 'out_channels'):
            value = getattr(self, name)
            _require(isinstance(value, int) and value > 0,
                     f'perceiver.{name}={value!r}: expected a positive integer')
        _require(0.0 <= self.dropout < 1.0, f'perceiver.dropout={self.dropout}: in [0, 1)')

    @property
    def token_dim(self) -> int:
        """Width of every input token: voxel patch features concatenated with proprioception."""
        return 2 * self.patch_channels


@dataclass(frozen=True)
class HeadsConfig:
    """Q heads: translation over the grid; rotation, gripper and collision from an MLP.

    action_features 'global' (paper): the MLP reads global max pooling + spatial softmax of the
    volume only. 'local': it also reads the volume's features at the translation voxel (the
    label's voxel in training, the argmax at inference) and the proprioception (gripper, fingers,
    step), so two keyframes of one scene at different places can have different rotations.
    """

    rotation_bins: int = 72          # 360 / 5 degrees per axis
    mlp_hidden: int = 256
    fuse_channels: int = 0           # 0 = paper (one conv); official code: 128 (PerAct `final`)
    # The fuse block's kernel: 3 is PerAct's `final`; 1 is a per-voxel layer (27x cheaper) that
    # still lets the language-conditioned v_PT gate the local features v non-linearly (without
    # a fuse, Q_trans is a linear sum of the two).
    fuse_kernel_size: int = 3
    action_features: str = 'global'  # 'global' (paper) | 'local' (module docstring)
    # True: the instruction scales and shifts every channel of the heads' volume (FiLM from the
    # masked mean of the language tokens) before Q_trans and the read-out. False (paper): the
    # language reaches Q_trans only through v_PT, linearly and at the Perceiver's patch scale.
    language_film: bool = False
    # What the FiLM reads: 'pooled', the instruction's mean token; 'whitened', that and its
    # copy whitened over the training instructions (LanguageFiLM.set_instruction_statistics).
    film_input: str = 'pooled'

    def __post_init__(self) -> None:
        _require(self.film_input in ('pooled', 'whitened'),
                 f"heads.film_input={self.film_input!r}: expected 'pooled' or 'whitened'")
        _require(self.film_input == 'pooled' or self.language_film,
                 f'heads.film_input={self.film_input!r} needs heads.language_film true')
        _require(self.action_features in ('global', 'local'),
                 f"heads.action_features={self.action_features!r}: expected 'global' or 'local'")
        _require(self.rotation_bins > 0 and 360 % self.rotation_bins == 0,
                 f'heads.rotation_bins={self.rotation_bins}: expected a divisor of 360')
        _require(self.mlp_hidden > 0, f'heads.mlp_hidden={self.mlp_hidden}: expected > 0')
        _require(self.fuse_channels >= 0, f'heads.fuse_channels={self.fuse_channels}: >= 0')
        _require(self.fuse_kernel_size in (1, 3),
                 f'heads.fuse_kernel_size={self.fuse_kernel_size}: expected 1 or 3')

    @property
    def rotation_resolution_deg(self) -> float:
        return 360.0 / self.rotation_bins


@dataclass(frozen=True)
class LossConfig:
    """L = w_action * L_action + lambda_recon * (MSE_rgb + lambda_feat * MSE_feat)."""

    action_weight: float = 1.0       # real cell: 0.1
    lambda_recon: float = 0.01       # real cell: 1.0
    lambda_feat: float = 0.01
    # True: the teacher features are standardized per channel (mean/std of the training set,
    # stored in the checkpoint) before the MSE. Unit-norm teacher vectors have a per-channel std
    # of about 0.05, so their raw MSE gives the encoder almost no gradient.
    standardize_features: bool = False
    # > 0: Gaussian label distributions of this width (voxels / rotation bins) instead of
    # one-hot labels; 0 is PerAct's cross-entropy.
    translation_label_sigma: float = 0.0
    rotation_label_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ('action_weight', 'lambda_recon', 'lambda_feat', 'translation_label_sigma',
                     'rotation_label_sigma'):
            _require(getattr(self, name) >= 0, f'loss.{name}={getattr(self, name)}: >= 0')


@dataclass(frozen=True)
class OptimConfig:
    """The optimizer and its schedule. Default: LAMB, constant learning rate (the paper).

    'adamw' with a linear warmup and a cosine decay to final_lr_ratio * lr is the cpu config's:
    LAMB moves every tensor by about lr * ||w|| per step, which at the few thousand steps a CPU
    affords leaves the rotation and collision heads at their label-frequency floor.
    """

    optimizer: str = 'lamb'          # 'lamb' (paper, official) | 'adamw'
    schedule: str = 'constant'       # 'constant' (paper) | 'cosine' (after warmup)
    warmup_steps: int = 0            # linear ramp from 0 to lr over these steps
    final_lr_ratio: float = 0.0      # cosine: the lr at the last step, as a fraction of lr
    grad_clip_norm: float | None = None  # clip the global gradient norm (None: never)
    lr: float = 5e-4
    weight_decay: float = 1e-6
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-6
    # Paper LAMB (Algorithm 2) by default; the official code's pytorch-lamb copy has no bias
    # correction and clamps ||w|| to 10: bias_correction=False, max_weight_norm=10.0.
    bias_correction: bool = True
    max_weight_norm: float | None = None
    batch_size: int = 2
    iterations: int = 100_000

    def __post_init__(self) -> None:
        _require(self.optimizer in ('lamb', 'adamw'),
                 f"optim.optimizer={self.optimizer!r}: expected 'lamb' or 'adamw'")
        _require(self.schedule in ('constant', 'cosine'),
                 f"optim.schedule={self.schedule!r}: expected 'constant' or 'cosine'")
        _require(isinstance(self.warmup_steps, int) and self.warmup_steps >= 0,
                 f'optim.warmup_steps={self.warmup_steps!r}: expected an integer >= 0')
        _require(0.0 <= self.final_lr_ratio <= 1.0,
                 f'optim.final_lr_ratio={self.final_lr_ratio}: expected in [0, 1]')
        _require(self.grad_clip_norm is None or self.grad_clip_norm > 0,
                 f'optim.grad_clip_norm={self.grad_clip_norm}: expected null or > 0')
        _require(self.lr > 0, f'optim.lr={self.lr}: expected > 0')
        _require(self.max_weight_norm is None or self.max_weight_norm > 0,
                 f'optim.max_weight_norm={self.max_weight_norm}: expected null or > 0')
        _require(all(0.0 <= b < 1.0 for b in self.betas), f'optim.betas={self.betas}: in [0, 1)')
        _require(self.batch_size > 0 and self.iterations > 0,
                 f'optim batch_size={self.batch_size}, iterations={self.iterations}: > 0')


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the training augmentation (training/augment.py), per cell.

    Default: PerAct's / the official code's (REFERENCE 4), for a 1 m RLBench box. A cell whose
    layouts vary by a few cm and degrees wants ranges of that size: +-12.5 cm and +-45 deg on a
    small demo set teach the policy scenes it will never see and not the ones it will.
    """

    translation_m: float = 0.125    # shift drawn from U(-t, t) on each of x, y, z
    yaw_deg: float = 45.0           # rotation about base +z drawn from U(-yaw, yaw)
    max_tries: int = 10             # draws until the keyframe stays in bounds (official: 10)
    # A uniform scale of the whole world drawn log-uniformly from [1/scale, scale] (1 = none,
    # the official recipe): objects of other sizes, at the heights such objects have. It keeps
    # the table plane z = scale_pivot_z fixed, so the table stays where it is.
    scale: float = 1.0
    scale_pivot_z: float = 0.0      # base frame height of the table top

    def __post_init__(self) -> None:
        _require(isinstance(self.translation_m, (int, float)) and math.isfinite(self.translation_m)
                 and self.translation_m >= 0,
                 f'augment.translation_m={self.translation_m!r}: expected a finite number >= 0')
        _require(isinstance(self.yaw_deg, (int, float)) and math.isfinite(self.yaw_deg)
                 and 0 <= self.yaw_deg <= 180,
                 f'augment.yaw_deg={self.yaw_deg!r}: expected a number in [0, 180]')
        _require(isinstance(self.max_tries, int) and not isinstance(self.max_tries, bool)
                 and self.max_tries >= 1,
                 f'augment.max_tries={self.max_tries!r}: expected an integer >= 1')
        _require(isinstance(self.scale, (int, float)) and math.isfinite(self.scale)
                 and 1.0 <= self.scale <= 2.0,
                 f'augment.scale={self.scale!r}: expected a number in [1, 2] (1 = no scale)')
        _require(isinstance(self.scale_pivot_z, (int, float))
                 and math.isfinite(self.scale_pivot_z),
                 f'augment.scale_pivot_z={self.scale_pivot_z!r}: expected a finite number')


@dataclass(frozen=True)
class GNFactorConfig:
    """The whole network. `use_neural_field=False` is the PerAct baseline from the same code."""

    name: str = 'paper'
    use_neural_field: bool = True
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    encoder: EncoderConfig = dataclasses.field(default_factory=EncoderConfig)
    field: FieldConfig = dataclasses.field(default_factory=FieldConfig)
    render: RenderConfig = dataclasses.field(default_factory=RenderConfig)
    perceiver: PerceiverConfig = dataclasses.field(default_factory=PerceiverConfig)
    heads: HeadsConfig = dataclasses.field(default_factory=HeadsConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    optim: OptimConfig = dataclasses.field(default_factory=OptimConfig)
    augment: AugmentConfig = dataclasses.field(default_factory=AugmentConfig)
    # Episode length in keyframes for the proprioception time channel; ONE value for training and
    # evaluation (the official code uses 15 and 25: a bug).
    episode_keyframes: int = 25

    def __post_init__(self) -> None:
        n, p = self.scene.voxel_size, self.perceiver.patch_size
        _require(n % p == 0, f'scene.voxel_size={n} is not divisible by perceiver.patch_size={p}')
        _require(self.episode_keyframes >= 2,
                 f'episode_keyframes={self.episode_keyframes}: expected >= 2')
        language = self.field.language_dim
        _require(language in (0, self.perceiver.token_dim),
                 f'field.language_dim={language}: expected 0 (paper) or perceiver.token_dim='
                 f'{self.perceiver.token_dim} (the pooled projected instruction tokens)')

    @property
    def patch_grid(self) -> int:
        """Tokens per axis after patchifying the volume (paper: 100 / 5 = 20)."""
        return self.scene.voxel_size // self.perceiver.patch_size

    @property
    def num_tokens(self) -> int:
        """Perceiver input sequence length: voxel patches + language tokens (paper: 8077)."""
        return self.patch_grid ** 3 + self.perceiver.lang_tokens

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def config_from_dict(values: Mapping[str, Any]) -> GNFactorConfig:
    """Build a config from a nested mapping (YAML or a checkpoint's `to_dict()`): values are
    coerced by annotation and unknown keys refused by name (core/config_loader.py)."""
    return build_dataclass(GNFactorConfig, values)


def load_config(name_or_path: str | Path) -> GNFactorConfig:
    """Load `paper` or `cpu` (config/model_<name>.yaml) or a path to a YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = config_dir() / f'model_{name_or_path}.yaml'
    if not path.is_file():
        available = sorted(p.stem[len('model_'):] for p in config_dir().glob('model_*.yaml'))
        raise ConfigError(f'model config {str(name_or_path)!r} not found at {path}; '
                          f'expected a YAML path or one of {available}')
    values = yaml.safe_load(path.read_text()) or {}
    return build_dataclass(GNFactorConfig, values, source=str(path))
