import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

# A session started in the background of a script (`cmd &` without job control ignores SIGINT)
# would hand the ignored SIGINT on to every process a test starts, and the tests that stop a
# chamber with Ctrl-C would wait for nothing: Ctrl-C means Ctrl-C here.
import signal  # noqa: E402
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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
