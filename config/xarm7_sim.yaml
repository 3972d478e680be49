# xarm7_sim: the simulated xArm7. scene '' = the kinematic stand-in (joint, gripper and TCP
# states at 100 Hz on the node clock, executes trajectories); scene 'cell' = the whole simulated
# cell live (MuJoCo objects and cameras): the episodes' world and judge (the executor's
# request_steps runs them, as on a real cell).
xarm7_sim:
  ros__parameters:
    scene: ''                     # '' | cell
    motion_config: xarm7          # limits and gripper of the executed trajectories
    state_hz: 100.0               # stand-in: state rate (the cell: sim.yaml recording rates)
    # When a trajectory may run (motion/trajectory_gate.py). 0.25 s = the executor's
    # stale_after_s: a start older than that may belong to a motion the executor has already
    # stopped; the same gap in this node's own ticks is a stall that halts the running one.
    trajectory_stale_s: 0.25
    max_start_ahead_s: 1.0        # the executor stamps 0.05 s ahead; more is a clock offset
    # -- scene: cell -----------------------------------------------------------------------------
    tasks: [push_button]
    variations: []                # [] = cycle each task's variations, [v] = all, or one per task
    episodes_per_task: 1
    seed: 0                       # episode i of a task uses seed + i
    variant: train
    cameras: true                 # front RGB-D + left/right RGB at the cell's camera rate
    orbit: false                  # the 19 orbit views at rest frames
    segmentation: false           # segmentation images at rest frames
    max_lag_s: 0.5                # physics further behind the clock skips ahead (counted)
    # Physics further behind the clock than this renders no camera frame (counted): the arm's
    # joint states keep their 100 Hz on a loaded machine, the cameras drop frames instead.
    max_camera_lag_s: 0.1
    results_path: ''              # YAML of every episode and the success rates, at the end
    # Readiness by signal: the first episode starts once each of these topics (published by
    # this node) has a subscriber; the sim profile names the executor's joint states and
    # camera_ingest's images (the executor then waits for the policy). Then start_delay_s.
    wait_for_subscribers: []
    ready_timeout_s: 120.0        # then start anyway, naming the topics nobody listens to
    start_delay_s: 0.0            # wait before the first episode (after the subscribers)
