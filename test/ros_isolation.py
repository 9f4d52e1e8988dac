"""Isolation of ROS tests: a ROS_DOMAIN_ID no other test of this session has used, localhost
discovery only."""
import itertools
import os

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Domains 1..100 (their DDS ports are below Linux's ephemeral range, 32768-60999). One per call,
# in sequence from a start set by the process id: a participant of a test's SIGKILLed process
# stays in the DDS graph until its lease ends, and a later test on the same domain would see
# it (a second /clock, a busy namespace). A session uses about 30.
_NEXT = itertools.count()


def isolated_env() -> dict:
    """A copy of the environment with a domain of its own (1..100) and localhost discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(1 + (os.getpid() + next(_NEXT)) % 100)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env
