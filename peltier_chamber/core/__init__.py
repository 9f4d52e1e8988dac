"""Pure algorithms of peltier_chamber: no rclpy, pyserial or message imports here."""
