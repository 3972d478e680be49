# The paper's architecture scaled to train on a 2-core CPU (tests, CI, the shipped checkpoint).
# The modules of model_paper.yaml, with smaller widths, counts and resolutions:
#   40^3 voxels (1.5-1.6 cm over the simulated cell's task region), patch 5 -> 8^3 = 512 voxel
#   tokens + 77 language, 128 x 128 latents, 2 self-attention blocks, field 128 wide with 2
#   blocks, 64 rays of 32+16+16 inside the scene box. Additions the paper does not have, each
#   explained where it is set: the instruction's voxel filters before the UNet, the 'local'
#   action heads and the FiLM on them.
# The feature width matches the offline MiniLM teacher/language encoder (384).
name: cpu
use_neural_field: true
episode_keyframes: 25
scene:
  # The simulated cell's task region (robot base frame: the arm stands on the table, top at
  # z = 0); the paper config keeps the official RLBench bounds. Bounds are per cell. Demo
  # keyframes lie in about x 0.28-0.52, y +-0.26 (+-0.28 for new_position), z 0.02-0.24; the
  # box gives 1.6 x 1.6 x 1.5 cm voxels, and its z layers start 4 below the executor's
  # 0.02 m floor so that the floor is a voxel face (no voxel straddles it).
  voxel_size: 40
  bounds_min: [0.12, -0.32, -0.04]
  bounds_max: [0.76, 0.32, 0.56]
  # The keyframe box of config/xarm7.yaml's workspace: the policy only picks voxels inside.
  keyframe_min: [0.15, -0.45, 0.02]
  keyframe_max: [0.70, 0.45, 0.70]
  channel_order: peract
encoder:
  channels: [8, 16, 16, 32]
  out_channels: 32
  leaky_relu_slope: 0.02
  out_kernel_size: 1            # 1x1 conv_out: 0.294M parameters, the paper's 0.3M
  # 6 instruction-chosen filters of the grid join its 10 channels before the UNet
  # (model/language_query.py): "red" picks the red voxels, so the language-blind UNet only has
  # to carry "the named thing is here" up to the keyframe above it. Same recipe, same 450
  # episodes: PerAct 42.4 -> 51.6%, GNFactor 43.6 -> 58.2%; the named button's first
  # keyframe 24 -> 70 of 72 (PerAct), the named block 20 -> 41 of 48 (bench/RESULTS.md).
  language_query_channels: 6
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
  rays_per_step: 64
  num_coarse: 32
  num_fine_depth: 16
  num_fine_extra: 16
  fine_extra: uniform
  depth_guide: coarse
  depth_std: 0.001
  near: 0.1
  far: 4.0
  perturb: true
  clip_to_scene: true           # samples only where each ray crosses the scene box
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
  mlp_hidden: 128
  action_features: local        # rotation/gripper/collision also read the target voxel + proprio
  # true: the instruction also scales and shifts the heads' channels (FiLM, zero-initialized).
  # 5000 steps, 80 demos/task, 450 episodes, two trainings each: PerAct 26.7% -> 29.1 / 32.7%,
  # GNFactor 24.0% -> 31.3 / 25.8% (bench/learning_film/, models/README.md); the shipped pair.
  language_film: true
  # whitened: the FiLM also reads the instruction whitened over the training instructions
  # (statistics in the checkpoint). One task's instructions have mean-token cosines of
  # 0.93-0.98, so the raw mean barely told 'top' from 'bottom' drawer. With the instruction
  # alternatives on, 450 episodes: PerAct 27.6% (pooled) -> 42.4%, first keyframes on the
  # named drawer 8/18 -> 18/18, tap 6/12 -> 12/12 (bench/RESULTS.md); the shipped pair.
  film_input: whitened
loss:
  action_weight: 1.0
  # The field's share of the gradient into the volume (train_log.csv field_grad_share): 49%
  # median over the shipped 5000-step run, 23-73% (10th-90th percentile); 0.7% at 0.1.
  lambda_recon: 3.0
  lambda_feat: 1.0
  standardize_features: true    # teacher features standardized per channel (checkpoint stats)
  # Gaussian labels (1 voxel, 1.5 rotation bins) instead of one-hot: a neighbour of the label is
  # less wrong than a voxel across the scene. At step 500 (PerAct, 1 seed, 24 episodes) one-hot
  # scored 0/24 closed loop, these 4/24.
  translation_label_sigma: 1.0
  rotation_label_sigma: 1.5
optim:
  # AdamW, warmup + cosine: LAMB's lr * ||w|| steps leave the heads at their label floor in the
  # few thousand steps a CPU affords (the paper config keeps LAMB).
  optimizer: adamw
  schedule: cosine
  warmup_steps: 200
  final_lr_ratio: 0.05
  grad_clip_norm: 10.0
  lr: 0.001
  weight_decay: 1.0e-4
  betas: [0.9, 0.999]
  eps: 1.0e-8
  bias_correction: true         # LAMB only
  max_weight_norm: null         # LAMB only
  batch_size: 2
  # models/cpu: these 5000 steps, then resumed to 8000 and to 12000, each on its own cosine
  # (warm restarts; models/README.md): 450 episodes PerAct 51.6 -> 58.7 -> 62.4%, GNFactor
  # 58.2 -> 71.3 -> 75.6%.
  iterations: 5000
augment:
  # Off: the cell's demos already cover its layouts (a few cm, about +-15 deg), and on a CPU
  # budget the augmentation costs more fit than it buys. Measured (PerAct, 1500 steps, 20
  # demos/task): +-5 cm / +-15 deg fits 13% of its own training keyframes to the voxel and 15%
  # of held-out ones (under-fit); without it 46% and 16% (over-fit, so more demos, not
  # augmentation). PerAct's +-12.5 cm / +-45 deg measured 29% translation / 0% rotation fit.
  # At the shipped scale (80 demos/task, 8000 steps, the models/cpu recipe otherwise), +-5 cm /
  # +-15 deg: 450 episodes PerAct 58.7 -> 38.0%, GNFactor 71.3 -> 41.6%; training-batch
  # exact-voxel fit 0.50 -> 0.24 and 0.61 -> 0.25 (bench/RESULTS.md, 2026-12-24).
  translation_m: 0.0
  yaw_deg: 0.0
  max_tries: 10
  # The whole world scaled about the table plane (objects of other sizes, AugmentConfig.scale):
  # 1.0 = off, as models/cpu was trained. 1.2, same recipe, 8000 / 10000 steps: GNFactor
  # slide_block 18.7 -> 37.3 / 50.7%, `larger` 46.7 -> 83.3 / 76.7%, all tasks 71.3 -> 70.4 /
  # 74.2%, but new_position 56.7 -> 40 / 30% and PerAct then generalizes better (64.2 vs 60.0%
  # at 10000): not shipped (bench/learning_scale/results.md).
  scale: 1.0
  scale_pivot_z: 0.0            # the table top (the arm's base stands on it)
