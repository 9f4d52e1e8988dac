"""``TrialMonitor``: the node of ``peltier-chamber run`` that collects a chamber's samples.

It subscribes what a recorder would (reference, measured air and face, face reference, duty,
``trial_complete``) and aligns the stamped topics by sample time, so the printed metrics are
computed from exactly what went over the graph.
"""
from __future__ import annotations

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from .common import DATA_QOS, LATCHED_QOS

STAMPED = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')


class TrialMonitor(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('trial_monitor', **kwargs)
        self.series = {name: {} for name in STAMPED}
        self.duty: list[float] = []
        self.complete = False
        self._subs = [self.create_subscription(Temperature, name, self._store(name), DATA_QOS)
                      for name in STAMPED]
        self._subs.append(self.create_subscription(
            Float64, 'duty', lambda m: self.duty.append(m.data), DATA_QOS))
        self._subs.append(self.create_subscription(Bool, 'trial_complete', self._on_complete,
                                                   LATCHED_QOS))
        self._start = self.create_client(Trigger, 'plant_sim/start')
        # a steady heartbeat: rclpy's EventsExecutor.spin_once(timeout) does not return on its
        # timeout when nothing happens, so the supervisor's loop always gets an event
        self.create_timer(0.02, lambda: None, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _store(self, name):
        table = self.series[name]

        def callback(msg):
            table[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = \
                msg.temperature
        return callback

    def matched(self) -> bool:
        """Every topic of the chamber has a matched publisher and the plant can be started."""
        return (all(s.get_publisher_count() >= 1 for s in self._subs)
                and self._start.service_is_ready())

    def start_trial(self):
        """Ask plant_sim to start (a future)."""
        return self._start.call_async(Trigger.Request())

    def _on_complete(self, msg: Bool) -> None:
        self.complete = self.complete or msg.data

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
