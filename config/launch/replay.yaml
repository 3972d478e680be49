# gnfactor launch replay: the shipped demo bags drive the suite open loop. suite_monitor asks the
# policy for every demo step at the demo's own step frames and scores the predicted keyframes
# against the demo's keyframes; the run ends by itself after the last bag.
description: shipped demo bags drive ingest -> voxelizer -> policy open loop; keyframes scored
until: suite_monitor
nodes:
  suite_monitor: {mode: replay, bag: bags}
  camera_ingest: {}
  voxelizer: {}
  policy: {trigger: step_request}
  bag_play:
    bag: bags
    restamp: true                  # stamps are 'now': latencies measured, staleness checked
    # Readiness by signal: the policy subscribes /instruction and the gripper states once its
    # model and language encoder are loaded, camera_ingest the colour images when it is up,
    # suite_monitor bag_play's status once it has read every demo's keyframes (seconds for 18
    # bags: without it the first bag's steps went by unasked).
    wait_for_subscribers: [/instruction, /xarm/gripper_states, /front/color/image_raw,
                           /bag_play/status]
    start_delay_s: 0.5             # after that: the latched topics' late joiners match too
    pause_between_bags_s: 1.0
    topics: [/front/color/image_raw, /front/color/camera_info,
             /front/aligned_depth_to_color/image_raw, /front/aligned_depth_to_color/camera_info,
             /instruction, /calibration, /xarm/joint_states, /xarm/gripper_states,
             /xarm/tcp_pose]
