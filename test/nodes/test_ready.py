"""The start handshake's check (nodes/ready.py), on stand-ins for a node and its publishers."""
from types import SimpleNamespace

from peltier_chamber.nodes.ready import unmatched_links


class FakeNode:
    def __init__(self, known):
        self.known = known                     # topic -> subscriptions the graph knows

    def count_subscribers(self, topic):
        return self.known.get(topic, 0)


def pub(topic, matched):
    return SimpleNamespace(topic_name=topic, get_subscription_count=lambda: matched)


def test_a_publisher_is_ready_when_it_matched_every_known_subscription_and_the_minimum():
    node = FakeNode({'/chamber/duty': 2, '/chamber/face_loop/state': 1})
    assert unmatched_links(node, [(pub('/chamber/duty', 2), 1),
                            (pub('/chamber/face_loop/state', 1), 0)]) == []
    # the graph knows 2 subscriptions of duty, the publisher matched 1: the plant's may be the
    # one missing, and a duty published now would not reach it
    assert unmatched_links(node, [(pub('/chamber/duty', 1), 1)]) == [
        '/chamber/duty (1 of 2 subscriptions matched)']
    # nobody known yet: the minimum holds the word (the cycle needs its consumer)
    assert unmatched_links(FakeNode({}), [(pub('/chamber/duty', 0), 1)]) == [
        '/chamber/duty (0 of 1 subscriptions matched)']
    # a topic nobody needs for the cycle (minimum 0) with no subscription is ready
    assert unmatched_links(FakeNode({}), [(pub('/chamber/face_loop/state', 0), 0)]) == []
