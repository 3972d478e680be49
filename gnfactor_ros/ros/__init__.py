"""The only place (with nodes/) that imports rclpy and the message packages."""
