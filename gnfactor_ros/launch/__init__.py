"""Starting the node suite as processes without ros2 launch: commands, environment, profiles."""
