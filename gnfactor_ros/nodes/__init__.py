"""The suite's ROS 2 nodes: one thin rclpy shell per executable over gnfactor_ros.suite.

Run one with `python -P -m gnfactor_ros.nodes.<node> --ros-args -p key:=value` (or `ros2 run
gnfactor_ros <node>` on a colcon install); defaults are in config/<node>.yaml. -P keeps a
gnfactor_ros/ folder in the current directory from shadowing the installed package.
"""
