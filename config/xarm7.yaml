# xArm7 linear-motion executor (gnfactor_ros.motion): limits, TCP, IK, path, timing, gripper.
# The arm's geometry is NOT here: it is example-robot-data's xarm7.urdf (the same file the
# simulated cell loads). Limits below may only tighten the URDF's; XArm7Model checks it.
#
# Limits (REFERENCE 7):
#   position  the URDF's / UFACTORY description's ranges.
#   velocity  2.14 rad/s, the xArm MoveIt config's cap (the description allows 3.14): keyframe
#             moves run near objects and cameras, and the cap leaves headroom to the hardware.
#   acceleration  10 rad/s^2, the MoveIt config's cap.
#   jerk      50 rad/s^3 (no published value; chosen): acceleration ramps 0 -> 10 rad/s^2 in 0.2 s,
#             smooth enough not to shake the wrist camera or a grasped object, while a typical
#             30 cm keyframe move still takes about 2 s. The planner verifies all three numerically.
robot:
  joint_names: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
  flange_frame: link_eef
  tcp_offset_xyz: [0.0, 0.0, 0.172]   # xArm gripper: TCP 0.172 m along the flange's z
  tcp_offset_rpy: [0.0, 0.0, 0.0]
  home: [0.0, 0.0, 0.0, 1.5708, 0.0, 1.5708, 0.0]   # TCP (0.471, 0, 0.369) m, pointing down
limits:
  position_lower: [-6.283185307179586, -2.059, -6.283185307179586, -0.19198,
                   -6.283185307179586, -1.69297, -6.283185307179586]
  position_upper: [6.283185307179586, 2.0944, 6.283185307179586, 3.927,
                   6.283185307179586, 3.141592653589793, 6.283185307179586]
  velocity: [2.14, 2.14, 2.14, 2.14, 2.14, 2.14, 2.14]
  acceleration: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  jerk: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
# Where keyframe TARGETS may lie: metres in the robot base frame (the URDF root, the base on the
# table top at z = 0). Its own setting: the voxel scene bounds of config/model_*.yaml are
# RLBench's (z 0.6..1.6, table-mounted base) and are not a motion limit. z >= 0.02 keeps the TCP
# above the table; x >= 0.15 keeps it off the base.
workspace:
  box_min: [0.15, -0.45, 0.02]
  box_max: [0.70, 0.45, 0.70]
# What the WHOLE arm stays out of at every path sample (motion/collision.py): the table top
# (z = table_z, base frame) and the cell's fixed obstacles (axis-aligned boxes, base frame;
# none in the simulated cell). Links use their URDF collision meshes (exact against the
# plane); the gripper, absent from the URDF, is two boxes in the flange frame that contain
# the simulated gripper's geoms (test_motion_collision checks): its body (adaptor and palm,
# flange to 4.2 cm before the TCP) and the envelope of both fingers at any opening (to 1.8 cm
# beyond the TCP).
#   margin_m 0.01: links and gripper body keep 1 cm, which also covers the motion between two
#     checked samples (<= 5 mm of TCP travel); the scripted experts come no closer than 2.8 cm.
#   finger_margin_m 0.0: the fingers may touch the table but not enter it: the experts'
#     fingertips come down to 4 mm above it (slide_block; grasps of blocks lying on the
#     table: 9 mm), and a TCP at the workspace floor z = 0.02 pointing down leaves 2 mm.
collision:
  table_z: 0.0
  margin_m: 0.01
  finger_margin_m: 0.0
  exempt_links: [link_base]         # stands on the table, never moves
  obstacles: []                     # e.g. - {name: camera_post, box_min: [..], box_max: [..]}
  gripper:
    - {name: gripper_body, box_min: [-0.04, -0.058, 0.0], box_max: [0.04, 0.058, 0.13]}
    - {name: fingers, box_min: [-0.011, -0.052, 0.13], box_max: [0.011, 0.052, 0.19]}
  fingers: fingers
ik:
  position_tolerance_m: 1.0e-5        # far below the 1 mm required: keeps path samples smooth
  orientation_tolerance_rad: 1.0e-4
  damping: 1.0e-3
  max_iterations: 60
  max_step_rad: 0.5
  restarts: 24                        # seeded starts when the warm start fails ...
  warm_accept_rad: 1.0                # ... or its solution is farther (L2 norm) than this
  solutions_to_compare: 3
  seed: 0
path:
  max_step_m: 0.01
  max_step_rad: 0.0349
  line_tolerance_m: 0.002
  refine_fraction: 0.5
  max_joint_step_rad: 0.2
  min_singular_value: 0.005
  max_samples: 600
  rest_tolerance_m: 5.0e-4            # closer targets are rest points (one-point plans)
  rest_tolerance_rad: 2.0e-3
timing:
  max_tcp_speed_m_s: 0.5
  max_tcp_angular_speed_rad_s: 2.0
  sample_period_s: 0.01               # trajectory points (the xArm controller runs at 150 Hz)
  check_period_s: 0.001               # the executed (interpolated) motion is checked on it
  max_slowdowns: 4
gripper:
  joint_name: drive_joint
  open_position: 0.0
  closed_position: 0.85
  speed_rad_s: 1.7
