"""The serial link to the chamber's ESP32 (pure Python, no rclpy): protocol codec and transport."""
