# voxelizer: /gnfactor/front/points -> /gnfactor/voxel_grid over the model config's scene box.
voxelizer:
  ros__parameters:
    model_config: cpu           # cpu | paper | a model YAML path: the policy's, same bounds
    device: cpu
    process_period_s: 0.5
