"""Trial recording (rosbag2 via ``rosbags``, no rclpy): the bag layout, writer and reader."""
