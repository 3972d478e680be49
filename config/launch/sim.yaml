# gnfactor launch sim: closed loop on the simulated cell. xarm7_sim runs the MuJoCo cell live
# (cameras, joint states) and the episodes; the executor plans and sends every keyframe to it;
# each episode is scored by the task's success check. Ends after the last episode.
description: closed loop on the simulated xArm7 cell, episodes scored by the task's check
until: xarm7_sim
nodes:
  suite_monitor: {mode: sim}
  camera_ingest: {}
  voxelizer: {}
  policy: {trigger: step_request}
  linear_motion_executor: {request_steps: false}
  xarm7_sim:
    scene: cell
    tasks: [push_button, open_drawer, slide_block, put_block_in_box, stack_blocks, turn_tap]
    episodes_per_task: 1
    max_steps: 10
    # Start once the policy (model loaded), the executor and camera_ingest listen.
    wait_for_subscribers: [/gnfactor/step_request, /xarm/joint_states, /front/color/image_raw]
