# Cameras of the simulated xArm7 cell (gnfactor_ros.sim.cameras). Positions and look-at points are
# in the robot base frame (metres; the arm stands on the table, top at z = 0, x forward, y left).
# They are aimed at the policy's voxel box (config/model_cpu.yaml scene: x 0.05..0.85,
# y -0.4..0.4, z -0.05..0.75), where the tasks' objects lie.
#
# Every camera is an ideal pinhole with square pixels: fx = fy = (height / 2) / tan(fovy / 2) and
# a centred principal point in the OpenCV / ROS pixel convention (integer coordinates are pixel
# centres): cx = (width - 1) / 2, cy = (height - 1) / 2. Extrinsics are camera-to-base transforms
# of the OpenCV optical frame (z forward, x right, y down), image "up" along world_up.

resolution: {width: 128, height: 128}   # default for every camera; the cell API can override it
world_up: [0.0, 0.0, 1.0]               # image "up" of every camera, in the base frame
look_at: [0.40, 0.0, 0.10]              # default look-at point: the middle of the workspace

cameras:
  front:                                # RGB-D, the policy's only input (a RealSense D435 role)
    position: [1.15, 0.0, 0.62]         # in front of the arm, looking back at the table
    fovy_deg: 42.0
    depth: true
  left:                                 # RGB (the real cell's neural-field views), robot's left
    position: [0.45, 0.85, 0.5]
    fovy_deg: 45.0
  right:
    position: [0.45, -0.85, 0.5]
    fovy_deg: 45.0

# Extra RGB views for neural-field training (sim only): `count` views on a horizontal circle
# around the look-at point's vertical axis, at the start camera's height and distance; the i-th
# (i = 1..count) at azimuth start + span_rad * i / count, turning towards +y (the official
# GNFactor orbit: about 2 rad starting at the front camera).
orbit:
  count: 19
  span_rad: 2.0
  start: front
  fovy_deg: 42.0

depth:
  min_m: 0.05          # closer returns are reported as 0 (no return), as a RealSense does
  max_m: 3.0           # farther returns are 0 too
  noise:
    enabled: false     # default: exact depth (quantized to 1 mm on the wire)
    sigma_at_1m_m: 0.001   # axial noise grows with z^2 (stereo): sigma(z) = sigma_at_1m * z^2
    dropout: 0.0           # fraction of valid pixels randomly reported as 0
