"""The start handshake of a lockstep graph: no sample is published before it can be delivered.

A DDS publisher delivers a message only to the subscriptions it has matched when it publishes;
the chamber's data topics are volatile, so a message published before a peer in another process
matched is lost for good, and a lockstep loop that waits for it waits until a timeout and then
computes with stale values (one trial in a few, under load: results that depend on how busy the
machine was). So the simulated chamber starts only when every link of the sample cycle has been
matched, as seen from the side that sends:

* each lockstep node (``reference_player``, ``air_loop``, ``face_loop``) says once, with its
  name, on ``lockstep_ready`` (std_msgs/String, latched) that both sides of its links are
  matched (:func:`unmatched_links`): each subscription the cycle needs (the loops' trigger and
  required inputs, the player's ``/clock``) has found its publisher, and each of its outputs
  has matched every subscription the graph knows on its topic, and at least the one the cycle
  needs;
* ``plant_sim`` checks its own links the same way (``/clock``, the sensor topics, ``duty``) and
  waits for the names of ``wait_ready_nodes`` (:class:`ReadyWaiter`).

A subscription that never matches (an incompatible QoS, e.g. a tool subscribing transient-local
to a volatile topic) would hold the start for ever: after ``give_up_s`` (30 s) of wall time a
node says it is ready anyway, and ``plant_sim`` starts anyway, each naming the topic in a WARN.
"""
from __future__ import annotations

from rclpy.clock import Clock, ClockType
from std_msgs.msg import String

from .topics import ALARMS_QOS, LATCHED_QOS

READY_TOPIC = 'lockstep_ready'
# each node's writer keeps its last word (LATCHED_QOS, depth 1); the reader keeps the words of
# many writers (keep-last 1 there would drop all but the newest of announcements that came
# together): reliable, transient local, keep-last 100, as the alarms' readers
_READER_QOS = ALARMS_QOS
# wall time after which a node stops waiting for a link that does not match (module docstring)
GIVE_UP_S = 30.0


def unmatched_links(node, outputs, inputs=()) -> list[str]:
    """What is not matched yet: the topics of ``outputs`` (``(publisher, at_least)`` pairs)
    whose publisher has not matched every subscription the graph knows on its topic, or fewer
    than ``at_least``, and those of ``inputs`` (subscriptions) that have matched no publisher.

    The two sides of a link are matched separately (each participant when it learns of the
    other's endpoint), so a node checks both: the subscriptions of the cycle it reads have found
    their publisher, and what it publishes reaches every subscription it knows of."""
    late = [f'{sub.topic_name} (no publisher matched)' for sub in inputs
            if sub.get_publisher_count() < 1]
    for pub, at_least in outputs:
        want = max(at_least, node.count_subscribers(pub.topic_name))
        if pub.get_subscription_count() < want:
            late.append(f'{pub.topic_name} ({pub.get_subscription_count()} of {want} '
                        'subscriptions matched)')
    return late


class ReadyAnnouncer:
    """Say once on ``lockstep_ready`` that ``outputs`` reach their subscribers (module
    docstring); checks every ``period_s`` of wall time until then."""

    def __init__(self, node, outputs, inputs=(), period_s: float = 0.02,
                 give_up_s: float = GIVE_UP_S, also=None) -> None:
        """``also``: ``(ready, what, limit_s)``, one more thing to wait for before the word
        (``ready()`` true), at most ``limit_s`` of wall time (then a WARN naming ``what``)."""
        self._node = node
        self._also = also
        self.outputs = list(outputs)
        self.inputs = list(inputs)
        self._pub = node.create_publisher(String, READY_TOPIC, LATCHED_QOS)
        self._clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._since = self._clock.now()
        self._give_up_s = give_up_s
        self._noted = False
        self._timer = node.create_timer(period_s, self._check, clock=self._clock)

    def _check(self) -> None:
        late = unmatched_links(self._node, self.outputs, self.inputs)
        waited_s = (self._clock.now() - self._since).nanoseconds / 1e9
        if late and waited_s < self._give_up_s:
            if waited_s > 5.0 and not self._noted:
                self._noted = True
                self._node.get_logger().info(f'waiting for outputs to match: {"; ".join(late)}')
            return
        if self._also is not None:
            ready, what, limit_s = self._also
            if not ready():
                if waited_s < limit_s:
                    if waited_s > 5.0 and not self._noted:
                        self._noted = True
                        self._node.get_logger().info(f'waiting for {what} before the start '
                                                     f'(at most {limit_s:g} s)')
                    return
                self._node.get_logger().warning(f'{what} not ready after {limit_s:g} s: '
                                                'saying lockstep_ready anyway')
            self._also = None
        if late:
            self._node.get_logger().warning(
                f'outputs not matched after {self._give_up_s:g} s: {"; ".join(late)} (no '
                'subscriber yet, or one with an incompatible QoS); saying lockstep_ready anyway')
        self._pub.publish(String(data=self._node.get_name()))
        self._timer.cancel()


class ReadyWaiter:
    """The names said on ``lockstep_ready`` in this namespace; :meth:`missing` lists those of
    ``names`` not said yet."""

    def __init__(self, node, names) -> None:
        self.names = tuple(names)
        self.said: set[str] = set()
        if self.names:
            node.create_subscription(String, READY_TOPIC, self._on_ready, _READER_QOS)

    def _on_ready(self, msg: String) -> None:
        self.said.add(msg.data)

    def missing(self) -> list[str]:
        return [n for n in self.names if n not in self.said]
