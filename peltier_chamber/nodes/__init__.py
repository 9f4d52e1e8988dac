"""Thin rclpy adapters over :mod:`peltier_chamber.core`, one module per node executable.

``reference_player`` -> ``air_loop`` -> ``face_loop`` -> ``plant_sim`` (or ``hardware_interface``)
exchange the standard messages of DESIGN.md; :mod:`.bringup` starts a whole chamber.
"""
