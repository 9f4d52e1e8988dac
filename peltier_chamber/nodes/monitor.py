"""``TrialMonitor``: the node of ``peltier-chamber run`` that follows a chamber's samples.

It subscribes what a recorder would (reference, measured air and face, face reference, duty,
``trial_complete``) and aligns the stamped topics by sample time, so the printed metrics are
computed from exactly what went over the graph.

Constant memory for any trial length (``docs/unattended.md``): a sample is held only until it is
*closed* (every stamped topic has published a stamp at or past it, or it has fallen more than
``window`` samples behind the newest one: a topic that dropped out); a closed sample present on
every stamped topic is *aligned*: it gets the next ``duty`` value (the duty is unstamped; the
loops publish one per sample, in sample order), goes into a
:class:`~peltier_chamber.core.metrics.StreamingMetrics` (air against reference, as
:func:`~peltier_chamber.core.metrics.trial_metrics` counts it) and a
:class:`~peltier_chamber.core.metrics.Decimator` (min / max / mean per time bin, for plots), and
is dropped. Only ``keep_series=True`` keeps every aligned sample (short trials, tests).
"""
from __future__ import annotations

from collections import deque

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Temperature
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from ..core.metrics import Decimator, StreamingMetrics
from .common import LATCHED_QOS
from .tap import Tap, tap_qos
from .topics import SAMPLE_TEMPERATURES as STAMPED
CHANNELS = STAMPED + ('duty',)


class SampleAligner:
    """The rclpy-free part of the monitor: stamped values in, aligned samples out, in bounded
    memory (see the module docstring).

    >>> a = SampleAligner(keep_series=True, window=4)
    >>> for k in range(3):
    ...     for name in STAMPED:
    ...         a.stamped(name, k * 10**9, 20.0 + k)
    ...     a.duty(0.1 * k)
    >>> a.poll(); a.aligned, a.pending
    (3, 0)
    >>> a.finish(); a.arrays()['duty'].tolist()
    [0.0, 0.1, 0.2]
    """

    def __init__(self, *, keep_series: bool = False, window: int = 4096,
                 max_bins: int = 4000, bin_s: float = 1.0) -> None:
        self.keep_series = keep_series
        self.window = int(window)
        self._pending: dict[int, list] = {}          # stamp ns -> values in STAMPED order
        self._newest = dict.fromkeys(STAMPED, None)    # newest stamp seen per topic
        self._duties: deque = deque()
        self.counts = dict.fromkeys(CHANNELS, 0)       # messages received per channel
        self.metrics = StreamingMetrics()
        self._waiting = False          # pre-conditioning: metrics wait for the profile start
        self.profile_start_ns: int | None = None
        self.precondition_samples = 0
        self._held = deque()
        self.record = Decimator(CHANNELS, max_bins=max_bins, bin_s=bin_s)
        self.aligned = 0           # samples present on every stamped topic
        self.incomplete = 0        # closed samples missing a stamped topic (dropout)
        self.late = 0              # values that arrived after their sample was closed
        self.unmatched_duties = 0  # duty values dropped: more duties than aligned samples
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self._closed_ns = -1       # every stamp <= this has been closed
        self._chunk: list[tuple] = []
        self._kept: list[tuple] = []

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def mae_c(self) -> float:
        """Running MAE of the aligned samples (NaN before the first valid one)."""
        n = self.metrics.err.n
        return self.metrics.sum_abs.value / n if n else float('nan')

    def stamped(self, name: str, t_ns: int, value: float) -> None:
        self.counts[name] += 1
        if t_ns <= self._closed_ns:
            self.late += 1
            return
        row = self._pending.get(t_ns)
        if row is None:
            row = self._pending[t_ns] = [None, None, None, None]
        row[STAMPED.index(name)] = value
        newest = self._newest[name]
        if newest is None or t_ns > newest:
            self._newest[name] = t_ns

    def duty(self, value: float) -> None:
        self.counts['duty'] += 1
        self._duties.append(value)

    def poll(self) -> None:
        """Close what can be closed (call after each batch)."""
        if not self._pending:
            return
        newest = self._newest.values()
        if None in newest:
            horizon = -1
        else:
            horizon = min(newest)
        keys = sorted(self._pending)
        excess = len(keys) - self.window
        pending, duties = self._pending, self._duties
        for i, k in enumerate(keys):
            if i >= excess:
                # not forced out by the window: wait for every stamped topic and, for a
                # complete sample, for its duty (published after its face reference)
                if k > horizon or (not duties and None not in pending[k]):
                    break
            self._close(k)
        self._flush_chunk(force=False)

    def finish(self) -> None:
        """The trial is over: close every sample still held."""
        for k in sorted(self._pending):
            self._close(k)
        self._flush_chunk(force=True)

    def _close(self, k: int) -> None:
        row = self._pending.pop(k)
        self._closed_ns = max(self._closed_ns, k)
        duties = self._duties
        # a duty queue longer than the window: duties of samples that never aligned
        while len(duties) > self.window:
            duties.popleft()
            self.unmatched_duties += 1
        if None in row:
            self.incomplete += 1
            return
        d = duties.popleft() if duties else float('nan')
        ref, air, face, face_ref = row
        self.aligned += 1
        if self.first_ns is None:
            self.first_ns = k
        self.last_ns = k
        self._metric(k, float(ref), float(air))
        item = (k, ref, air, face, face_ref, d)
        self._chunk.append(item)
        if self.keep_series:
            self._kept.append(item)

    def wait_for_profile_start(self) -> None:
        """Pre-conditioning: the metrics cover the profile part only; samples are held until
        the player's ``profile_start`` says where it begins (:meth:`set_profile_start`)."""
        self._waiting = True

    def set_profile_start(self, t_ns: int) -> None:
        if self.profile_start_ns is not None:
            return
        self.profile_start_ns = int(t_ns)
        held, self._held = self._held, deque()
        for k, ref, air in held:
            self._metric(k, ref, air)

    def _metric(self, k: int, ref: float, air: float) -> None:
        if self._waiting:
            if self.profile_start_ns is None:
                self._held.append((k, ref, air))
                if len(self._held) > self.window:    # long before the start: pre-conditioning
                    self._held.popleft()
                    self.precondition_samples += 1
                return
            if k < self.profile_start_ns:
                self.precondition_samples += 1
                return
        self.metrics.add(ref, air)

    def _flush_chunk(self, force: bool) -> None:
        if not self._chunk or (len(self._chunk) < 512 and not force):
            return
        a = np.array(self._chunk, dtype=float)
        self._chunk = []
        self.record.add(a[:, 0] / 1e9, {name: a[:, i + 1] for i, name in enumerate(CHANNELS)})

    def arrays(self) -> dict[str, np.ndarray]:
        """Every aligned sample in time order (``keep_series=True`` only): ``t_s`` and one array
        per topic."""
        if not self.keep_series:
            raise RuntimeError('SampleAligner.arrays: the series were not kept '
                               '(keep_series=False): use metrics and record')
        a = np.array(self._kept, dtype=float).reshape(-1, 6)
        out = {'t_s': a[:, 0] / 1e9}
        for i, name in enumerate(CHANNELS):
            out[name] = a[:, i + 1].copy()
        return out

    def decimated(self) -> dict[str, np.ndarray]:
        return self.record.series()


class TrialMonitor(Node):
    """Reads its topics through a :class:`~peltier_chamber.nodes.tap.Tap` in batches: its own,
    or, when the run records, the recorder's (``tap=``), so each topic is subscribed once; the
    samples go through a :class:`SampleAligner`."""

    def __init__(self, *, tap: Tap | None = None, keep_series: bool = False,
                 precondition: bool = False, **kwargs) -> None:
        super().__init__('trial_monitor', **kwargs)
        self.aligner = SampleAligner(keep_series=keep_series)
        self.complete = False
        self.tap = tap or Tap(self, 'trial_monitor_tap', cli_args=kwargs.get('cli_args'))
        self._own_tap = tap is None
        ns = self.get_namespace().rstrip('/')
        self._handlers = {}
        self._subs = []
        for name in STAMPED:
            self._subscribe(f'{ns}/{name}', Temperature, tap_qos(), self._stamped(name))
        duty = self.aligner.duty
        self._subscribe(f'{ns}/duty', Float64, tap_qos(),
                        lambda raw: duty(deserialize_message(raw, Float64).data))
        self._subscribe(f'{ns}/trial_complete', Bool, LATCHED_QOS, self._on_complete)
        if precondition:
            self.aligner.wait_for_profile_start()
            self._subscribe(f'{ns}/profile_start', Float64, LATCHED_QOS, lambda raw: (
                self.aligner.set_profile_start(round(
                    deserialize_message(raw, Float64).data * 1e9))))
        self.tap.consume(self._read)
        self._start = self.create_client(Trigger, 'plant_sim/start')
        # a steady heartbeat: rclpy's EventsExecutor.spin_once(timeout) does not return on its
        # timeout when nothing happens, and spin_until_future_complete(timeout) does not return
        # on its timeout while events keep coming (a lockstep trial ran 21 s in one call): the
        # heartbeat completes the supervisor's wake-up future (:meth:`wake_future`)
        self._wake: list = []
        self.create_timer(0.02, self._on_heartbeat,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def wake_future(self):
        """A future that the next heartbeat (at most 20 ms of steady time) completes: spin
        the supervisor's executor until it is done."""
        from rclpy.task import Future
        f = Future()
        self._wake.append(f)
        return f

    def _on_heartbeat(self) -> None:
        if self._wake:
            wake, self._wake = self._wake, []
            for f in wake:
                if not f.done():
                    f.set_result(True)

    def _subscribe(self, topic, msg_type, qos, handler) -> None:
        self._subs.append(self.tap.add(topic, msg_type, qos))
        self._handlers[topic] = handler

    def _read(self, batch) -> None:
        handlers = self._handlers
        for topic, raw, _ in batch:
            h = handlers.get(topic)
            if h is not None:
                h(raw)
        self.aligner.poll()

    def _stamped(self, name):
        add = self.aligner.stamped

        def handler(raw):
            msg = deserialize_message(raw, Temperature)
            add(name, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                msg.temperature)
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

    def finish(self) -> None:
        """Take what is still queued and close every held sample."""
        self.drain()
        self.aligner.finish()

    def destroy_node(self) -> None:
        self.tap.release(self._read)
        if self._own_tap:
            self.tap.destroy()
        super().destroy_node()

    def count(self, name: str = 'air_temperature') -> int:
        """Messages received on a channel (``duty`` or a stamped topic)."""
        return self.aligner.counts[name]

    def arrays(self) -> dict[str, np.ndarray]:
        """Aligned samples in time order (``keep_series=True`` only)."""
        return self.aligner.arrays()
