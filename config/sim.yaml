# The simulated xArm7 cell (gnfactor_ros.sim). Metres, seconds, radians; robot base frame.
# The arm's geometry is the URDF's; its TCP offset, home, limits, workspace box and planner
# settings are config/xarm7.yaml's (the motion core's file: one source for both); the cameras are
# config/cameras.yaml; the policy's voxel box is the `scene` of config/model_cpu.yaml.
#
# The arm stands upright on the table as on the paper's real cell: the MuJoCo world frame IS the
# robot base frame (the URDF root), the table top is the plane z = 0, gravity is -z.
physics:
  timestep_s: 0.002
  gravity: [0.0, 0.0, -9.81]
  impratio: 10.0           # stiffer friction cones: grasped blocks do not creep
table:
  top_z: 0.0
  centre_xy: [0.3, 0.0]
  half_size_xy: [0.7, 0.65]
  thickness: 0.04
gripper:
  finger_travel_m: 0.04    # per finger: pads 8 cm apart when open
  finger_force_n: 15.0
  finger_speed_m_s: 0.4
  pad_friction: 1.5
recording:
  camera_hz: 10.0
  joint_state_hz: 100.0
  arrival_rest_frames: 1
