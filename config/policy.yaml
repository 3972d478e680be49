# policy: voxel grid + gripper state + instruction -> /gnfactor/keyframe (+ pose, Q-map markers).
policy:
  ros__parameters:
    checkpoint: 'package://gnfactor_ros/models/cpu/gnfactor.pt'   # shipped (models/README.md); '' = UNTRAINED random weights (warned loudly)
    model_config: cpu           # must match the checkpoint's grid and the voxelizer's
    device: cpu                 # or cuda when available
    precision: fp32             # fp32 | bf16 (the voxel encoder's first conv; bench/RESULTS.md)
    translation_decode: local_mean     # local_mean | voxel_centre (PerAct's; bench/RESULTS.md)
    gripper_clearance: false    # true: send the best keyframe near the argmax whose gripper
                                # clears the table (more solved, more contacts; bench/RESULTS.md)
    motion_config: xarm7        # the executor's: gripper boxes, TCP offset, table height
    trigger: step_request       # step_request | every_frame
    top_k: 20
    torch_threads: 0            # 0 = torch default; with other work on the cores, 1 can be the
                                # faster (cpu forward 0.18 vs 0.61 s at 2 on a loaded 2-core VM)
    language_model: ''          # '' = the backend's default (MiniLM for cpu, CLIP for paper)
    seed: 0
    process_period_s: 0.5
    accept_unknown_instructions: false   # a checkpoint lists its training instructions
