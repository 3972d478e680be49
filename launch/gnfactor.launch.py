"""ros2 launch gnfactor_ros gnfactor.launch.py profile:=replay|sim|real [set:=node.param=value,...]

The same profiles as `gnfactor launch` (config/launch/<profile>.yaml), for a real ROS 2 Jazzy
install after `colcon build`: each node starts from install/gnfactor_ros/lib/gnfactor_ros/ with
its config/<node>.yaml and the profile's overrides; the profile's `until` node ends the launch.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gnfactor_ros.launch.profiles import load_profile


def _nodes(context):
    share = Path(get_package_share_directory('gnfactor_ros'))
    overrides = [s for s in LaunchConfiguration('set').perform(context).split(',') if s]
    profile = load_profile(LaunchConfiguration('profile').perform(context), overrides)
    actions = []
    for node, params in profile.nodes.items():
        action = Node(package='gnfactor_ros', executable=node, name=node, output='screen',
                      parameters=[str(share / 'config' / f'{node}.yaml'), params])
        actions.append(action)
        if node == profile.until:
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=action, on_exit=[EmitEvent(event=Shutdown(reason=node))])))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('profile', default_value='replay',
                              description='replay, sim or real (config/launch/<profile>.yaml)'),
        DeclareLaunchArgument('set', default_value='',
                              description='comma-separated node.param=value overrides'),
        OpaqueFunction(function=_nodes),
    ])
