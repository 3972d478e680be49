"""The node suite's logic without ROS: one module per node, plus parameters, health, protocol.

Each node in gnfactor_ros/nodes/ is a thin rclpy shell over a class here: messages come in as
rosbags message objects (deserialized from the CDR bytes rclpy hands over), the class decides,
and what it returns is published. So every decision a node makes is testable without a ROS graph.
"""
