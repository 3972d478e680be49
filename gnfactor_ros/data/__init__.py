"""Demo data without rclpy: standard messages (rosbags typestore), the topic contract, the
calibration document, and rosbag2 bag writing and reading."""
