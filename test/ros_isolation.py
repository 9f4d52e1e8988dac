"""Isolation of ROS tests: a unique ROS_DOMAIN_ID per test process, localhost discovery only."""
import os

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def isolated_env(offset: int = 0) -> dict:
    """A copy of the environment with its own domain (1..100) and localhost-only discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(1 + (os.getpid() + offset) % 100)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env
