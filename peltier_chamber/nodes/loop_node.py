"""Common shape of ``air_loop`` and ``face_loop``: gated sampling, state, diagnostics.

A loop computes sample k when its trigger measurement (stamp t_k) and every other input of that
sample have arrived (:class:`~.sync.SampleGate`); inputs older than ``max_age_s`` of ROS time
reach the core as NaN, so the core's fault handling (zero output, fault flag, bumpless restart)
is the only one. ``sync_timeout_s`` of wall time bounds the wait when a peer is gone,
``stall_timeout_s`` when it is there but silent (``.sync``: a slow peer never changes a result).

Isolation: a loop is only right on its own chamber's clock. When its clock topic (``/clock``
remapped, e.g. ``/a/clock``) has more than one publisher (another chamber or simulation on this
ROS domain), or the ROS clock or the trigger's stamps go backwards, the loop's inputs are treated
as invalid: zero output (face_loop: duty 0; air_loop: no face reference), the fault flag with
the reason in ``~/state``, and ERROR on ``/diagnostics``, until the clock topic has one
publisher again and ``clock_hold_s`` of wall time passed without a backward step. The core then
restarts bumplessly, as after any fault.
"""
from __future__ import annotations

import dataclasses
import math

from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node

from peltier_chamber_msgs.msg import LoopState

from .common import DATA_QOS, Diagnostics, Param, from_stamp, to_stamp, wall_s
from .sync import SampleGate

GATE_PARAMS = [
    Param('lockstep', True, 'wait until every input of a sample has arrived (simulation); '
          'false: compute on each trigger with the latest inputs (hardware)', read_only=True),
    Param('sync_timeout_s', 1.0, 'wall-time wait for a late input whose topic has no '
          'publisher (its node is gone) before computing with the latest values (and a WARN)',
          0.001, 60.0),
    Param('stall_timeout_s', 30.0, 'wall-time wait for a late input whose node is still there '
          '(a slow node or machine only slows the graph) before computing with the latest '
          'values (and a WARN)', 0.001, 3600.0),
    Param('clock_hold_s', 2.0, 'after the clock went backwards, the output stays zero (fault) '
          'until this much wall time passed without another backward step, s', 0.0, 600.0),
]


class LoopNode(Node):
    """Base class: subclasses add inputs, then implement :meth:`compute`."""

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.gate = SampleGate()
        self._topics: dict[str, str] = {}          # input name -> resolved topic
        self.cycle_inputs = []                     # subscriptions every sample needs
        self._trigger: str | None = None
        self._last_t: float | None = None
        self._skip_t = -math.inf                   # the last sample not to compute (dropout)
        self.samples = 0
        self.late_samples = 0
        self.state_pub = self.create_publisher(LoopState, '~/state', DATA_QOS)
        self.diag = Diagnostics(self)
        self._last_input_wall = wall_s()
        # isolation (module docstring): the clock topic's publishers, backward steps
        self.clock_topic = self.resolve_topic_name('/clock')
        self.clock_fault = ''
        self.clock_backsteps = 0
        self._backstep_wall: float | None = None
        self._clock_hold_s = 2.0
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False), post_callback=self._on_clock_jump)

    def setup_gate(self, values: dict) -> None:
        self._lockstep = bool(values['lockstep'])
        self._timeout_s = float(values['sync_timeout_s'])
        self._stall_timeout_s = float(values['stall_timeout_s'])
        self._clock_hold_s = float(values.get('clock_hold_s', self._clock_hold_s))
        self.add_post_set_parameters_callback(self._on_gate_params)
        self.create_timer(min(self._timeout_s / 4, 0.25), self._on_watch,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_gate_params(self, params) -> None:
        """After a successful change: the gate's settable values take effect."""
        for p in params:
            if p.name == 'clock_hold_s':
                self._clock_hold_s = float(p.value)
            elif p.name == 'sync_timeout_s':
                self._timeout_s = float(p.value)
            elif p.name == 'stall_timeout_s':
                self._stall_timeout_s = float(p.value)

    # --- isolation ------------------------------------------------------------------------------
    def _on_clock_jump(self, jump) -> None:
        self._backstep(jump.delta.nanoseconds / 1e9, f'the clock ({self.clock_topic})')

    def _backstep(self, delta_s: float, what: str) -> None:
        self.clock_backsteps += 1
        self._backstep_wall = wall_s()
        self._set_clock_fault(f'{what} went backwards by {-delta_s:.6g} s '
                              f'({self.clock_backsteps} backward steps): another clock or '
                              'chamber on this ROS domain? output zeroed')

    def check_clock(self) -> str:
        """Re-evaluate the isolation fault (steady timer); returns the reason, '' when clear."""
        n = self.count_publishers(self.clock_topic)
        if n > 1:
            names = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                           for i in self.get_publishers_info_by_topic(self.clock_topic))
            self._set_clock_fault(f'{n} publishers on {self.clock_topic} ({", ".join(names)}): '
                                  'another chamber or simulation on this ROS domain; output '
                                  'zeroed until one is left')
        elif self._backstep_wall is not None and \
                wall_s() - self._backstep_wall < self._clock_hold_s:
            pass                                  # the backward-step fault holds
        elif self.clock_fault:
            self.get_logger().info(f'{self.clock_topic} is single again: output resumes '
                                   '(bumpless restart)')
            self.clock_fault = ''
            self.diag.set('OK', 'clock single again: running')
        return self.clock_fault

    def _set_clock_fault(self, reason: str) -> None:
        if reason != self.clock_fault:
            self.get_logger().error(reason)
        self.clock_fault = reason
        self.diag.set('ERROR', f'fault: {reason}', clock_backsteps=self.clock_backsteps)

    def add_input(self, msg_type, topic: str, name: str, *, trigger: bool = False,
                  lag_s: float = 0.0, required: bool = True, value=None) -> None:
        """Subscribe ``topic``; ``value(msg)`` extracts what the loop needs (default: the msg)."""
        self.gate.add_input(name, lag_s, required and not trigger)
        self._topics[name] = self.resolve_topic_name(topic)
        get = value or (lambda m: m)

        def callback(msg, name=name, get=get):
            self._last_input_wall = wall_s()
            stamp = from_stamp(msg.header.stamp)
            if trigger:
                last = self.gate.stamp(name)
                if stamp < last - self.gate.tolerance_s:
                    self._backstep(stamp - last, f'the {topic} stamp')
            self.gate.update(name, stamp, get(msg))
            if trigger or self.gate.pending is not None:
                self._try()
        if trigger:
            self._trigger = name
        sub = self.create_subscription(msg_type, topic, callback, DATA_QOS)
        if required or trigger:
            self.cycle_inputs.append(sub)     # the start handshake: matched before sample 0

    def _try(self, force: bool = False) -> None:
        t = self.gate.stamp(self._trigger)
        if not math.isfinite(t) or (self._last_t is not None and t <= self._last_t):
            return
        if t <= self._skip_t + self.gate.tolerance_s or (
                self._lockstep and self.gate.superseded(t)):
            # a sample it must not compute: announced (a dropped reading), or the graph went
            # on without one of its inputs (a later reading must not stand in for it)
            self.gate.done()
            self._last_t = t
            return
        ready = self.gate.offer(t, wall_s()) or not self._lockstep
        if not ready and not force:
            return
        if not ready:
            self.late_samples += 1
            text = (f'inputs late at t = {t:.1f} s: {self.gate.missing(t)}; computed with the '
                    f'latest values ({self.late_samples} late samples)')
            self.diag.set('WARN', text)
            if self.late_samples == 1 or self.late_samples % 1000 == 0:
                self.get_logger().warning(text)
        self.gate.done()
        self._last_t = t
        self.compute(t)
        self.samples += 1

    def _on_watch(self) -> None:
        self.check_clock()
        if self.gate.must_compute(wall_s(), self._timeout_s, self._stall_timeout_s,
                                  lambda name: self.count_publishers(self._topics[name]) > 0):
            self._try(force=True)
        if self.samples and wall_s() - self._last_input_wall > 5.0 and not self.clock_fault:
            self.diag.set('STALE', 'no input for more than 5 s of wall time')

    def excuse_dropouts(self, excused: dict, skip: tuple = ()) -> None:
        """Lockstep: ``plant_sim`` announces each reading it drops on purpose (a ``dropout``
        fault) on ``sensor_dropout`` (std_msgs/Header: the sample's stamp, the reading's topic
        in ``frame_id``). A loop without its trigger reading does not compute that sample, so
        what it would have published for it never comes: ``excused`` maps a dropped topic to
        this loop's inputs of that sample the gate then stops waiting for (taken at their
        latest value, as after a timeout, without the wall-time wait). A dropped topic in
        ``skip`` means this loop does not compute that sample at all (the air loop without
        the face reading: no duty can come of it), whatever the order its messages come in."""
        from std_msgs.msg import Header

        def callback(msg):
            t = from_stamp(msg.stamp)
            if msg.frame_id in skip and (self._last_t is None or t > self._last_t):
                self._skip_t = max(self._skip_t, t)
                if self.gate.pending is not None and self.gate.pending <= t:
                    self.gate.done()
            names = excused.get(msg.frame_id, ())
            for name in names:
                self.gate.excuse(name, t)
            if names and self.gate.pending is not None:
                self._try()
        sub = self.create_subscription(Header, 'sensor_dropout', callback, DATA_QOS)
        if self._lockstep:        # matched before sample 0 (only plant_sim publishes it)
            self.cycle_inputs.append(sub)

    def add_preview_input(self, samples: int, dt_s: float) -> None:
        """Await the player's ``reference_preview`` of each sample (the loops' feedforward):
        :meth:`ahead` then gives it at the sample time, ``samples`` values."""
        from peltier_chamber_msgs.msg import ReferencePreview
        self._ahead_n, self._ahead_dt = samples, dt_s
        self.add_input(ReferencePreview, 'reference_preview', 'preview',
                       value=lambda m: (m.step_s, m.temperature_c))

    def ahead(self, t_s: float, max_age_s: float):
        """This sample's reference ahead, resampled as the offline engine does; ``[nan]`` for
        a missing or stale preview, which the preview loops treat as a bad reference (fault,
        zero output)."""
        from ..core.playback import resample
        got = self.gate.value('preview')
        if got is None or t_s - self.gate.stamp('preview') > max_age_s or self.clock_fault:
            return [math.nan]
        step_s, values = got
        return resample(values, step_s, self._ahead_dt, self._ahead_n)

    def fresh(self, name: str, t_s: float, max_age_s: float) -> float:
        """The input's value at sample ``t_s``, NaN when missing or older than ``max_age_s``."""
        v = self.gate.value(name)
        if v is None or t_s - self.gate.stamp(name) > max_age_s or self.clock_fault:
            return math.nan          # a clock fault: the core's fault path zeroes the output
        return v

    def publish_state(self, t_s: float, snap) -> None:
        if self.clock_fault:
            snap = dataclasses.replace(snap, fault=True, fault_reason=self.clock_fault)
        m = LoopState(loop=snap.loop, branch=snap.branch, reference=snap.reference,
                      measurement=snap.measurement, prediction=snap.prediction,
                      p_term=snap.p_term, i_term=snap.i_term, d_term=snap.d_term,
                      output_unclipped=snap.output_unclipped, output=snap.output,
                      saturated=bool(snap.saturated), fault=bool(snap.fault),
                      fault_reason=snap.fault_reason)
        m.header.stamp = to_stamp(t_s)
        m.header.frame_id = snap.loop
        self.state_pub.publish(m)

    def report(self, t_s: float, snap, **values) -> None:
        if self.clock_fault:
            self.diag.set('ERROR', f'fault: {self.clock_fault}', **values)
        elif snap.fault:
            self.diag.set('ERROR', f'fault: {snap.fault_reason}', **values)
        elif snap.saturated:
            self.diag.set('WARN', f'output saturated at {snap.output:.4g}', **values)
        elif self.diag.level != 'WARN' or self.samples % 1000 == 0:
            self.diag.set('OK', f'running, t = {t_s:.0f} s', **values)
        self.diag.values.update(samples=self.samples, late_samples=self.late_samples)

    def compute(self, t_s: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
