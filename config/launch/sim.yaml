# gnfactor launch sim: closed loop on the simulated cell. xarm7_sim runs the MuJoCo cell live
# (cameras, joint states) and is the episodes' world and judge; the executor plans and sends
# every keyframe to it and runs the episodes with the same runner as on a real cell
# (request_steps), waiting after each step for the cell's verdict (the task's success check).
# Ends after the last episode.
description: closed loop on the simulated xArm7 cell, episodes scored by the task's check
until: xarm7_sim
nodes:
  suite_monitor: {mode: sim}
  camera_ingest: {}
  voxelizer: {}
  policy: {trigger: step_request}
  linear_motion_executor: {request_steps: true, judge_timeout_s: 30.0, max_steps: 10}
  xarm7_sim:
    scene: cell
    tasks: [push_button, open_drawer, slide_block, put_block_in_box, stack_blocks, turn_tap]
    episodes_per_task: 1
    # Start once the executor and camera_ingest listen (the executor waits for the policy).
    wait_for_subscribers: [/xarm/joint_states, /front/color/image_raw]
