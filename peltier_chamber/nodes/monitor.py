"""``TrialMonitor``: the node of ``peltier-chamber run`` that collects a chamber's samples.

It subscribes what a recorder would (reference, measured air and face, face reference, duty,
``trial_complete``) and aligns the stamped topics by sample time, so the printed metrics are
computed from exactly what went over the graph.
"""
from __future__ import annotations

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from .common import LATCHED_QOS
from .tap import Tap, tap_qos

STAMPED = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')


class TrialMonitor(Node):
    """Reads its topics through a :class:`~peltier_chamber.nodes.tap.Tap` in batches: its own,
    or, when the run records, the recorder's (``tap=``), so each topic is subscribed once."""

    def __init__(self, *, tap: Tap | None = None, **kwargs) -> None:
        super().__init__('trial_monitor', **kwargs)
        self.series = {name: {} for name in STAMPED}
        self.duty: list[float] = []
        self.complete = False
        self.tap = tap or Tap(self, 'trial_monitor_tap', cli_args=kwargs.get('cli_args'))
        self._own_tap = tap is None
        ns = self.get_namespace().rstrip('/')
        self._handlers = {}
        self._subs = []
        for name in STAMPED:
            self._subscribe(f'{ns}/{name}', Temperature, tap_qos(), self._stamped(name))
        self._subscribe(f'{ns}/duty', Float64, tap_qos(),
                        lambda raw: self.duty.append(deserialize_message(raw, Float64).data))
        self._subscribe(f'{ns}/trial_complete', Bool, LATCHED_QOS, self._on_complete)
        self.tap.consume(self._read)
        self._start = self.create_client(Trigger, 'plant_sim/start')
        # a steady heartbeat: rclpy's EventsExecutor.spin_once(timeout) does not return on its
        # timeout when nothing happens, so the supervisor's loop always gets an event
        self.create_timer(0.02, lambda: None, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe(self, topic, msg_type, qos, handler) -> None:
        self._subs.append(self.tap.add(topic, msg_type, qos))
        self._handlers[topic] = handler

    def _read(self, batch) -> None:
        handlers = self._handlers
        for topic, raw, _ in batch:
            h = handlers.get(topic)
            if h is not None:
                h(raw)

    def _stamped(self, name):
        table = self.series[name]

        def handler(raw):
            msg = deserialize_message(raw, Temperature)
            table[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = \
                msg.temperature
        return handler

    def matched(self) -> bool:
        """Every topic of the chamber has a matched publisher and the plant can be started."""
        return (all(s.get_publisher_count() >= 1 for s in self._subs)
                and self._start.service_is_ready())

    def start_trial(self):
        """Ask plant_sim to start (a future)."""
        return self._start.call_async(Trigger.Request())

    def _on_complete(self, raw: bytes) -> None:
        self.complete = self.complete or deserialize_message(raw, Bool).data

    def drain(self) -> int:
        return self.tap.drain()

    def destroy_node(self) -> None:
        self.tap.release(self._read)
        if self._own_tap:
            self.tap.destroy()
        super().destroy_node()

    def count(self, name: str = 'air_temperature') -> int:
        return len(self.series[name])

    def arrays(self) -> dict[str, np.ndarray]:
        """Samples present on every stamped topic, in time order (t_s, one array per topic)."""
        keys = set(self.series['air_temperature'])
        for name in STAMPED[:1] + STAMPED[2:]:
            keys &= set(self.series[name])
        ks = sorted(keys)
        out = {'t_s': np.array(ks, dtype=float) / 1e9}
        for name in STAMPED:
            out[name] = np.array([self.series[name][k] for k in ks], dtype=float)
        out['duty'] = np.array(self.duty[:len(ks)], dtype=float)
        return out
