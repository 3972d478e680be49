# The paper's architecture scaled to train on a 2-core CPU (tests, CI, the shipped checkpoint).
# Same modules and wiring as model_paper.yaml; only widths, counts and resolutions shrink:
#   40^3 voxels (2 cm over the simulated cell's 0.8 m cube), patch 5 -> 8^3 = 512 voxel tokens + 77 language,
#   128 x 128 latents, 2 self-attention blocks, field 128 wide with 2 blocks, 128 rays of 32+16+16.
# The feature width matches the offline MiniLM teacher/language encoder (384).
name: cpu
use_neural_field: true
episode_keyframes: 25
scene:
  # The simulated cell's voxel box (robot base frame: the arm stands on the table, top at z = 0);
  # the paper config keeps the official RLBench bounds. Bounds are per cell.
  voxel_size: 40
  bounds_min: [0.05, -0.40, -0.05]
  bounds_max: [0.85, 0.40, 0.75]
  channel_order: peract
encoder:
  channels: [8, 16, 16, 32]
  out_channels: 32
  leaky_relu_slope: 0.02
  out_kernel_size: 1            # 1x1 conv_out: 0.294M parameters, the paper's 0.3M
field:
  pe_frequencies: 6
  pe_freq_factor: 1.0
  hidden_dim: 128
  num_blocks: 2
  feature_dim: 384
  use_view_dirs: true
  density_activation: relu
  language_dim: 0               # official: perceiver token_dim (language fed to the MLP)
render:
  rays_per_step: 128
  num_coarse: 32
  num_fine_depth: 16
  num_fine_extra: 16
  fine_extra: uniform
  depth_guide: coarse
  depth_std: 0.001
  near: 0.1
  far: 4.0
  perturb: true
perceiver:
  patch_size: 5
  patch_channels: 32
  num_latents: 128
  latent_dim: 128
  depth: 2
  self_heads: 4
  self_dim_head: 32
  cross_heads: 1
  cross_dim_head: 32
  ff_mult: 2
  lang_tokens: 77
  lang_dim: 384                 # MiniLM token features (offline default)
  proprio_dim: 4
  out_channels: 32
  dropout: 0.0
heads:
  rotation_bins: 72
  fuse_channels: 0
  mlp_hidden: 64
loss:
  action_weight: 1.0
  lambda_recon: 0.01
  lambda_feat: 0.01
optim:
  lr: 0.0005
  weight_decay: 1.0e-6
  betas: [0.9, 0.999]
  eps: 1.0e-6
  bias_correction: true         # official code: false (pytorch-lamb copy)
  max_weight_norm: null         # official code: 10.0
  batch_size: 2
  iterations: 2000
