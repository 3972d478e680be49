# linear_motion_executor: /gnfactor/keyframe -> a straight-line JointTrajectory + gripper command,
# monitored until done (suite/executor.py has the state machine; msgs_doc/protocol.md the steps).
linear_motion_executor:
  ros__parameters:
    motion_config: xarm7          # config/xarm7.yaml: limits, TCP, IK, path, timing, gripper
    # The policy's model config, the scene's one home: keyframes outside where that policy can
    # put them (its scene bounds cut by its keyframe box) are rejected before planning. The
    # arm's own limits are motion_config's (workspace box, collision margins), stated once.
    # Give the voxelizer, the policy and this node the same one (gnfactor launch checks).
    model_config: cpu
    stale_after_s: 0.25           # joint states arrive at 100 Hz: 25 missed ones are stale
    # Trajectories are stamped to start this far ahead: a few DDS latencies under load (13 ms
    # measured unloaded), so the arm receives one before its start and begins exactly then
    # (never part-way), at ~2 % of a typical 2 s move.
    trajectory_lead_s: 0.05
    monitor_hz: 50.0
    arrival_timeout_s: 2.0
    goal_tolerance_rad: 0.005
    rest_velocity_rad_s: 0.01
    gripper_settle_s: 0.15
    gripper_still_rad: 0.005
    gripper_timeout_s: 3.0
    # The episode runner (suite/episodes.py EpisodeRunner), the same on a real and the sim cell:
    # an episode per /instruction, once joint states arrived and a policy listens.
    request_steps: false          # true: this node runs the episodes (the sim and real profiles)
    max_steps: 25                 # the paper's evaluation episode length
    step_timeout_s: 30.0          # a step with no word this long fails; the episode moves on
    # After each step, wait this long for a verdict on /gnfactor/step_judgement (the sim cell's
    # task check; an operator's tool on a real cell); 0 = no judge, the next step at once.
    judge_timeout_s: 0.0
