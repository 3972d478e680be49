"""The simulated xArm7 cell (MuJoCo): scene, tasks, scripted experts, rendering, demo bags.

Import order matters for rendering: every module here imports mujoco through
gnfactor_ros.sim.gl, which picks the offscreen GL backend (EGL, else OSMesa) first.
The step API is gnfactor_ros.sim.cell.SimCell; demos are gnfactor_ros.sim.demos.
"""
