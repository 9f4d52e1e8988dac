import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


import pytest  # noqa: E402


@pytest.fixture
def ros_env(monkeypatch, request):
    """This test's own ROS domain (``test/ros_isolation.py``: one no other test of the session
    has used), localhost-only discovery, set in this process (monkeypatched back afterwards) and
    returned as an environment for the processes the test starts."""
    from test.ros_isolation import isolated_env
    env = isolated_env()
    for k, v in env.items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)
    return env
