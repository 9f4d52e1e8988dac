"""Thin rclpy adapters over :mod:`peltier_chamber.core`, one module per node executable.

``reference_player`` -> ``air_loop`` -> ``face_loop`` -> ``plant_sim`` (or ``hardware_interface``)
exchange standard messages (``docs/node_graph.md``); :mod:`.bringup` starts a whole chamber.
"""
