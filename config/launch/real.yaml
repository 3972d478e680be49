# gnfactor launch real: a real xArm7 cell. The RealSense driver publishes the camera topics and
# xarm_ros2 the joint states and the trajectory controller (msgs_doc/topics.md); the executor
# runs the steps. Runs until Ctrl-C. Set the calibration: --set camera_ingest.calibration_file=...
description: real cell (cameras and arm driver from outside), executor runs the steps
until: ''
nodes:
  suite_monitor: {mode: live}
  camera_ingest: {}
  voxelizer: {}
  policy: {trigger: step_request}
  linear_motion_executor: {request_steps: true}
