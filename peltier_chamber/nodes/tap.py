"""``Tap``: raw subscriptions read in batches, without an executor callback per message.

The recorder and the trial monitor see every sample of every topic; at thousands of samples a
second a Python callback per message is most of what they cost. A tap keeps its subscriptions
on a companion node that no executor spins; a steady timer of the owning node takes everything
queued (``take_message``, raw CDR bytes) every ``period_s`` and hands the whole batch to its
consumers. Queues are reliable and deep (``depth`` per topic, far more than one period of any
trial), and a gap in a publisher's sequence numbers, a message lost before it reached the queue,
is counted in ``lost`` and reported through ``on_loss``: never silent.

Several consumers in one process share one tap, so each topic is subscribed once.
"""
from __future__ import annotations

from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy



def tap_qos(depth: int = 10000) -> QoSProfile:
    """Reliable, keep last ``depth``: a queue that holds many drain periods of samples (a
    shallow one stalls a reliable publisher between drains)."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=depth, durability=DurabilityPolicy.VOLATILE)


# one batch item: (topic, raw CDR bytes, message info dict from rmw)
Batch = list[tuple[str, bytes, dict]]


def _never_called(_msg) -> None:
    raise AssertionError('a tap node must not be spun')


class Tap:
    def __init__(self, owner: Node, name: str, *, cli_args=None, period_s: float = 0.05,
                 on_loss: Callable[[str, int], None] | None = None) -> None:
        self.node = Node(name, namespace=owner.get_namespace(), context=owner.context,
                         cli_args=cli_args, start_parameter_services=False)
        self.lost: dict[str, int] = {}
        self.on_loss = on_loss
        self._subs: dict[str, tuple] = {}      # topic -> (subscription, checks sequence)
        self._order: list[tuple] = []          # (topic, subscription, sequenced)
        self._last_seq: dict[str, int] = {}
        self._consumers: list[Callable[[Batch], None]] = []
        owner.create_timer(period_s, self.drain, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def add(self, topic: str, msg_type, qos, *, first: bool = False, sequenced: bool = True):
        """Subscribe ``topic`` (absolute name) once; ``first`` drains it before the others (the
        recorder's ``/clock``); ``sequenced=False`` for topics with many publishers (their
        sequence numbers interleave). Returns the subscription (publisher counts)."""
        if topic in self._subs:
            return self._subs[topic][0]
        sub = self.node.create_subscription(msg_type, topic, _never_called, qos, raw=True)
        self._subs[topic] = (sub, sequenced)
        entry = (topic, sub, sequenced)
        if first:
            self._order.insert(0, entry)
        else:
            self._order.append(entry)
        return sub

    def consume(self, consumer: Callable[[Batch], None]) -> None:
        self._consumers.append(consumer)

    def release(self, consumer: Callable[[Batch], None]) -> None:
        """A consumer that is going away (its node is destroyed) gets no more batches."""
        self._consumers.remove(consumer)

    def take(self) -> Batch:
        """Everything queued now, topic by topic (each topic in arrival order)."""
        batch = []
        append = batch.append
        last_seq = self._last_seq
        for topic, sub, sequenced in self._order:
            take, cls = sub.handle.take_message, sub.msg_type
            prev = last_seq.get(topic)
            while True:
                got = take(cls, True)
                if got is None:
                    break
                raw, info = got
                if sequenced:
                    seq = info['publication_sequence_number']
                    if prev is not None and seq > prev + 1:
                        self._lose(topic, seq - prev - 1)
                    prev = seq
                append((topic, raw, info))
            if sequenced and prev is not None:
                last_seq[topic] = prev
        return batch

    def drain(self) -> int:
        batch = self.take()
        if batch:
            for consumer in self._consumers:
                consumer(batch)
        return len(batch)

    def _lose(self, topic: str, n: int) -> None:
        self.lost[topic] = self.lost.get(topic, 0) + n
        if self.on_loss is not None:
            self.on_loss(topic, n)

    def destroy(self) -> None:
        self.drain()
        self.node.destroy_node()
