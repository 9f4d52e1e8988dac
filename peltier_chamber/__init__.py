"""peltier_chamber: cascade control of a Peltier climate chamber replaying cold-chain traces."""
__version__ = "0.1.0"
