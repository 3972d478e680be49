# GNFactor exactly as in the paper (Ze et al., CoRL 2023, appendix + hyperparameter table).
# Official-code deviations are reachable by the keys noted in the comments.
name: paper
use_neural_field: true          # false = the PerAct baseline (same code, no neural field)
episode_keyframes: 25           # proprio time channel; one value for train and eval
scene:
  voxel_size: 100               # 100^3 voxels, 1 cm over the official sim bounds
  bounds_min: [-0.3, -0.5, 0.6]
  bounds_max: [0.7, 0.5, 1.6]
  channel_order: peract         # gnfactor = official [rgb, xyz, idx, occ]
encoder:
  channels: [8, 16, 32, 64]     # 100 -> 50 -> 25 -> 13
  out_channels: 128
  leaky_relu_slope: 0.02
  out_kernel_size: 1            # 1x1 conv_out: 0.294M parameters, the paper's 0.3M
field:
  pe_frequencies: 6             # 36-d positional encoding
  pe_freq_factor: 1.0           # official: 1.5
  hidden_dim: 512
  num_blocks: 5
  feature_dim: 512              # Stable Diffusion feature channels
  use_view_dirs: true
  density_activation: relu
  language_dim: 0               # official: perceiver token_dim (language fed to the MLP)
render:
  rays_per_step: 512
  num_coarse: 64
  num_fine_depth: 32
  num_fine_extra: 32
  fine_extra: uniform           # official: importance (with 16 + 16 samples)
  depth_guide: coarse           # official: coarse (sensor depth loaded, never used)
  depth_std: 0.001
  near: 0.1
  far: 4.0
  perturb: true
perceiver:
  patch_size: 5                 # 20^3 = 8000 voxel tokens (+ 77 language = 8077)
  patch_channels: 128
  num_latents: 2048
  latent_dim: 512
  depth: 6
  self_heads: 8
  self_dim_head: 64
  cross_heads: 1
  cross_dim_head: 64
  ff_mult: 4
  lang_tokens: 77
  lang_dim: 512                 # CLIP token features
  proprio_dim: 4
  out_channels: 128
  dropout: 0.1
heads:
  rotation_bins: 72
  fuse_channels: 0              # official code: 128 (a 1.8 TFLOP conv at 100^3)             # 5 degree bins
  mlp_hidden: 256
loss:
  action_weight: 1.0            # real cell: 0.1
  lambda_recon: 0.01            # real cell: 1.0
  lambda_feat: 0.01
optim:
  lr: 0.0005
  weight_decay: 1.0e-6
  betas: [0.9, 0.999]
  eps: 1.0e-6
  bias_correction: true         # official code: false (pytorch-lamb copy)
  max_weight_norm: null         # official code: 10.0
  batch_size: 2
  iterations: 100000
