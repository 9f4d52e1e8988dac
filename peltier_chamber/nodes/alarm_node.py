"""``alarm_node``: the chamber's alarms (:mod:`peltier_chamber.core.alarms`) on the live graph.

Reads, through a :class:`~peltier_chamber.nodes.tap.Tap` (batches, no callback per message; the
recorder's when given ``tap=``), the stamped samples of ``reference``, ``air_temperature``,
``air_loop/state`` and ``face_loop/state`` (whose ``output`` is the duty applied at that sample,
stamped, so no alignment of the unstamped ``duty`` is needed), ``/diagnostics`` (a status with a
``link`` value of ``lost`` / ``up``, as ``hardware_interface`` reports it) and the optional
``infeasible_ahead`` (std_msgs/Bool, from the reference player's plan), with ``precondition``
the player's latched ``profile_start`` (the samples before it are the pre-conditioning: no
deviation or saturation alarm) and the recorder's own
status on ``/diagnostics`` (a ``recording_<cause>`` value per cause: the recording alarms;
silence from it for ``stale_after_s`` is ``recording/silent``). Each sample, in
chamber time, goes through
one :class:`~peltier_chamber.core.alarms.AlarmMonitor`; when no sample has come for
``stale_after_s`` of wall time while the trial runs, the link counts as lost.

Each event is published on ``alarms`` (std_msgs/String, the event as JSON; reliable, transient
local, depth 100, so a late viewer still gets the recent events and the recorder bags them),
appended to ``alarms_file`` (``alarms.jsonl`` in the trial folder) and handed to the
``on_alarm`` command. ``/diagnostics`` carries one ERROR status per active alarm
(``<ns>/alarm_node/<alarm id>``), an OK status for an alarm when it clears, and the node's own
summary, at once on every event and once a second. User documentation: ``docs/live_view.md``.
"""
from __future__ import annotations

import shlex
import time
from struct import unpack_from

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Bool, Float64, String

from ..core.alarms import (CLEAR, RAISE, AlarmEvent, AlarmMonitor, AlarmParams, AlarmSink,
                           OnAlarmCommand)
from ..core.errors import ConfigError
from .common import Diagnostics, Param, declare, spin_node
from .tap import Tap, tap_qos
from .topics import ALARMS_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, NS_PER_S, TOPICS

# the event topic: topics.TOPICS['alarms']
ALARMS_TOPIC = 'alarms'
INFEASIBLE_TOPIC = 'infeasible_ahead'
_D = AlarmParams()

PARAMS = [
    Param('deviation_c', _D.deviation_c, 'alarm when |air - reference| exceeds this, degC',
          1e-3, 100.0, read_only=True),
    Param('deviation_hold_s', _D.deviation_hold_s, '... for this long (chamber time), s',
          0.0, 1e7, read_only=True),
    Param('deviation_clear_band_c', _D.deviation_clear_band_c, 'hysteresis of the clear, degC',
          0.0, 100.0, read_only=True),
    Param('saturation_duty', _D.saturation_duty, '|duty| counted as saturated', 1e-3, 1.0,
          read_only=True),
    Param('saturation_hold_s', _D.saturation_hold_s, 'saturation alarm after this long, s',
          0.0, 1e7, read_only=True),
    Param('saturation_clear_band', _D.saturation_clear_band, 'hysteresis on |duty|', 0.0, 1.0,
          read_only=True),
    Param('fault_hold_s', _D.fault_hold_s, 'sensor fault alarm after this long, s', 0.0, 1e7,
          read_only=True),
    Param('clear_hold_s', _D.clear_hold_s, 'an alarm clears after this long in its clear '
          'band, s', 0.0, 1e7, read_only=True),
    Param('start_block_s', _D.start_block_s, 'deviation and saturation alarms blocked at '
          'start until the air first reaches its reference, at most this long (chamber time), '
          's; 0: none', 0.0, 1e7, read_only=True),
    Param('precondition', False, 'the trial pre-conditions: deviation and saturation alarms '
          'blocked before its profile starts (the reference player\'s profile_start)',
          read_only=True),
    Param('stale_after_s', 10.0, 'wall time without a sample, while the trial runs, that '
          'counts as a link loss, s', 0.1, 3600.0, read_only=True),
    Param('alarms_file', '', 'append every event here as a JSON line (alarms.jsonl); empty: '
          'none', read_only=True),
    Param('on_alarm', '', 'command run for each event, split like a shell would but run '
          'without one; the event as JSON on stdin and ALARM_* variables', read_only=True),
    Param('on_alarm_timeout_s', 30.0, 'time limit of one run of on_alarm, s', 0.1, 3600.0,
          read_only=True),
    Param('on_alarm_min_interval_s', 60.0, 'at least this long between two runs of '
          'on_alarm (events wait), s', 0.0, 86400.0, read_only=True),
]
_ALARM_FIELDS = ('deviation_c', 'deviation_hold_s', 'deviation_clear_band_c', 'saturation_duty',
                 'saturation_hold_s', 'saturation_clear_band', 'fault_hold_s', 'clear_hold_s',
                 'start_block_s')
_MAX_PENDING = 200
_SAMPLE_TOPICS = ('reference', 'air_temperature', 'air_loop/state', 'face_loop/state')


# --- CDR readers: the few fields the alarms need, without building a message -----------------
# (rclpy's deserialize_message costs 8-11 us a message, four times a sample; checked against
# it in test_alarm_node.py)

def _align(pos: int, n: int) -> int:
    # CDR alignment is relative to the end of the 4-byte encapsulation header
    return pos + (-(pos - 4) % n)


def _skip_string(raw: bytes, pos: int, fmt: str) -> int:
    pos = _align(pos, 4)
    (n,) = unpack_from(fmt + 'I', raw, pos)
    return pos + 4 + n


def read_temperature(raw: bytes) -> tuple[int, float]:
    """(stamp ns, temperature) of a CDR sensor_msgs/Temperature."""
    e = '<' if raw[1] == 1 else '>'
    sec, nsec = unpack_from(e + 'iI', raw, 4)
    pos = _align(_skip_string(raw, 12, e), 8)
    (temp,) = unpack_from(e + 'd', raw, pos)
    return sec * NS_PER_S + nsec, temp


def read_loop_state(raw: bytes) -> tuple[int, float, bool]:
    """(stamp ns, output, fault) of a CDR peltier_chamber_msgs/LoopState."""
    e = '<' if raw[1] == 1 else '>'
    sec, nsec = unpack_from(e + 'iI', raw, 4)
    pos = _skip_string(raw, 12, e)         # header.frame_id
    pos = _skip_string(raw, pos, e)        # loop
    pos = _skip_string(raw, pos, e)        # branch
    pos = _align(pos, 8)
    (output,) = unpack_from(e + 'd', raw, pos + 7 * 8)   # the 8th float64
    fault = raw[pos + 8 * 8 + 1] != 0                    # after bool saturated
    return sec * NS_PER_S + nsec, output, fault


def alarm_params_from(values: dict) -> AlarmParams:
    """The :class:`AlarmParams` of a parameter dict (missing fields: the defaults)."""
    return AlarmParams(**{k: values[k] for k in _ALARM_FIELDS if k in values})


class AlarmNode(Node):
    """Thin adapter: samples in, :class:`AlarmMonitor` steps, events out (topic, diagnostics,
    :class:`AlarmSink`). ``sink=`` replaces the one built from the parameters (tests)."""

    def __init__(self, *, tap: Tap | None = None, sink: AlarmSink | None = None,
                 **kwargs) -> None:
        super().__init__('alarm_node', **kwargs)
        v = declare(self, PARAMS)
        params = alarm_params_from(v)
        command = None
        if v['on_alarm']:
            try:
                argv = tuple(shlex.split(v['on_alarm']))
            except ValueError as exc:     # unbalanced quotes
                raise ConfigError(f'alarm_node: on_alarm = {v["on_alarm"]!r}: {exc}') from None
            command = OnAlarmCommand(argv, timeout_s=v['on_alarm_timeout_s'],
                                     min_interval_s=v['on_alarm_min_interval_s'])
        ns = self.get_namespace().rstrip('/')
        self.ns = ns
        self.monitor = AlarmMonitor(params, namespace=ns or '/')
        log = self.get_logger()
        self.sink = sink or AlarmSink(v['alarms_file'] or None, command,
                                      log=lambda line: log.error(line))
        self.events: list[AlarmEvent] = []
        # alarms the file still has open (a resume, or this node restarted): this node starts
        # with none active, so it closes them at its first sample and evaluates them afresh
        # (one that still holds is raised again after its hold)
        self._left_open = self._open_in(v['alarms_file'])
        self._stale_after_s = v['stale_after_s']
        self._name = f'{ns}/{self.get_name()}'
        self._pub = self.create_publisher(String, ALARMS_TOPIC, ALARMS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._cleared: list[AlarmEvent] = []
        self._pending: dict[int, list] = {}   # stamp ns -> [ref, air, air fault, face out, fault]
        self._evaluated_ns: int | None = None  # stamp of the last sample evaluated
        self.late_messages = 0
        self._last_sample_wall = None
        self._link_reported = None            # last link state a diagnostics status gave
        self._infeasible = None
        self._recording: dict[str, str] = {}  # the recorder's word per cause ('' fine)
        self._recorder_name = f'{ns}/recorder'
        self._recorder_wall: float | None = None   # when its last status came
        self.complete = False
        self.tap = tap or Tap(self, 'alarm_node_tap', cli_args=kwargs.get('cli_args'))
        self._own_tap = tap is None
        q = tap_qos()
        self._handlers = {}
        self._subs = [self.tap.add(f'{ns}/{rel}', TOPICS[rel].msg_class, q)
                      for rel in _SAMPLE_TOPICS]
        self.tap.add('/diagnostics', DiagnosticArray, tap_qos(), sequenced=False)
        self.tap.add(f'{ns}/trial_complete', Bool, LATCHED_QOS)
        self.tap.add(f'{ns}/{INFEASIBLE_TOPIC}', Bool, LATCHED_QOS)
        # a pre-conditioned trial: the chamber time its profile started (None: not yet)
        self._precondition = bool(v['precondition'])
        self._profile_start_s: float | None = None
        self.tap.add(f'{ns}/profile_start', Float64, LATCHED_QOS)
        self._topics = {f'{ns}/reference': 0, f'{ns}/air_temperature': 1,
                        f'{ns}/air_loop/state': 2, f'{ns}/face_loop/state': 3}
        self._diag_topic = '/diagnostics'
        self._complete_topic = f'{ns}/trial_complete'
        self._infeasible_topic = f'{ns}/{INFEASIBLE_TOPIC}'
        self._start_topic = f'{ns}/profile_start'
        self.tap.consume(self._read)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._tick, clock=steady)
        self.diag = Diagnostics(self)
        self.diag.set('OK', 'no alarm', **{k: v[k] for k in _ALARM_FIELDS})
        self._blocked = params.start_block_s > 0
        if self._blocked:
            log.info(self.monitor.arming_note())

    @staticmethod
    def _open_in(path: str) -> list[AlarmEvent]:
        if not path:
            return []
        from ..core.alarms import open_alarms, read_alarms
        try:
            return open_alarms(read_alarms(path))
        except (OSError, ConfigError):
            return []

    def _close_left_open(self, t_s: float) -> None:
        left, self._left_open = self._left_open, []
        self._emit([AlarmEvent(kind=e.kind, action=CLEAR, t_s=max(t_s, e.t_s), since_s=e.t_s,
                               message=f'{e.alarm_id}: closed at the (re)start of the alarm '
                               'node (a resume); evaluated again from this sample',
                               source=e.source, namespace=e.namespace) for e in left])

    def matched(self) -> bool:
        """Every sample topic has a publisher (the chamber's nodes are discovered)."""
        return all(s.get_publisher_count() >= 1 for s in self._subs)

    # --- input ------------------------------------------------------------------------------
    def _read(self, batch) -> None:
        """Sort the batch's samples into ``pending`` by stamp (the first message of a topic for a
        stamp counts; one for a sample already evaluated is late and dropped, counted in
        ``late_messages``)."""
        topics = self._topics
        pending = self._pending
        done_ns = self._evaluated_ns
        for topic, raw, _ in batch:
            slot = topics.get(topic)
            if slot is not None:
                if slot < 2:
                    t_ns, value = read_temperature(raw)
                else:
                    t_ns, output, fault = read_loop_state(raw)
                if done_ns is not None and t_ns <= done_ns:
                    self.late_messages += 1
                    continue
                rec = pending.get(t_ns)
                if rec is None:
                    rec = pending[t_ns] = [None, None, None, None, None]
                if slot < 2:
                    if rec[slot] is None:
                        rec[slot] = value
                elif slot == 2:
                    if rec[2] is None:
                        rec[2] = fault
                elif rec[3] is None:
                    rec[3], rec[4] = output, fault
            elif topic == self._diag_topic:
                self._read_diagnostics(raw)
            elif topic == self._complete_topic:
                done = deserialize_message(raw, Bool).data
                if done and not self.complete and self._blocked and self.monitor.t_s is not None:
                    p = self.monitor.params
                    self.get_logger().warning(
                        f'the trial ended at t = {self.monitor.t_s:.0f} s with the deviation and '
                        'saturation alarms still blocked: the air never came within '
                        f'{p.deviation_c - p.deviation_clear_band_c:g} degC of its reference '
                        '(a trial shorter than start_block_s: see the report)')
                self.complete = self.complete or done
            elif topic == self._infeasible_topic:
                self._infeasible = deserialize_message(raw, Bool).data
            elif topic == self._start_topic and self._profile_start_s is None:
                # the first one counts, as for the trial's monitor (a player restarted without
                # its state pre-conditions again: the profile had started)
                self._profile_start_s = deserialize_message(raw, Float64).data
        self._evaluate()

    def _read_diagnostics(self, raw: bytes) -> None:
        for st in deserialize_message(raw, DiagnosticArray).status:
            if st.name.startswith(self._name):
                continue
            if st.name == self._recorder_name:
                said = {kv.key[len('recording_'):]: kv.value for kv in st.values
                        if kv.key.startswith('recording_')}
                if said:
                    self._recorder_wall = time.monotonic()
                    said['silent'] = ''
                    if said != self._recording:
                        self._recording = said
                        self._step_link()       # at once: a disk does not wait for samples
                continue
            for kv in st.values:
                if kv.key == 'link' and kv.value in ('lost', 'up'):
                    self._link_reported = kv.value == 'up'
                    if kv.value == 'lost':
                        # at once, at the last chamber time: a loss and its recovery may come
                        # in the same batch, and the clock stands still while the link is down
                        self._step_link()

    def _evaluate(self) -> None:
        """Step the monitor on every complete sample, in time order; a sample still missing a
        topic waits, unless a later sample is complete (then it never will be)."""
        pending = self._pending
        if not pending:
            self._step_link()
            return
        keys = sorted(pending)
        complete = [k for k in keys if None not in pending[k]]
        last = complete[-1] if complete else None
        if len(keys) > _MAX_PENDING:   # a topic that never comes (its node is not running)
            last = max(last if last is not None else keys[0], keys[-_MAX_PENDING // 10])
        if last is None:
            self._step_link()
            return
        self._last_sample_wall = time.monotonic()
        for k in keys:
            if k > last:
                break
            ref, air, air_fault, duty, face_fault = pending.pop(k)
            self._evaluated_ns = k
            faults = {}
            if air_fault is not None:
                faults['air_loop'] = air_fault
            if face_fault is not None:
                faults['face_loop'] = face_fault
            t_s = k / NS_PER_S
            if self._left_open:
                self._close_left_open(t_s)
            # before its profile starts a pre-conditioned trial is a pull-down: no deviation
            # or saturation alarm (until profile_start is seen, every sample counts as before)
            pre = self._precondition and (self._profile_start_s is None
                                          or t_s < self._profile_start_s)
            self._emit(self.monitor.step(t_s, ref, air, duty, faults, self._link_ok(),
                                         self._infeasible, self._recording or None,
                                         preconditioning=pre))
            if self._blocked and not self.monitor.blocked():
                self._blocked = False
                log = self.get_logger()
                (log.info if self.monitor.armed_in_band else log.warning)(
                    self.monitor.arming_note())

    def _link_ok(self) -> bool | None:
        if self._link_reported is False:
            return False
        stale = (self._last_sample_wall is not None and not self.complete
                 and time.monotonic() - self._last_sample_wall > self._stale_after_s)
        if stale:
            return False
        return True if self._link_reported or self._last_sample_wall is not None else None

    def _step_link(self) -> None:
        """Between samples (the chamber's clock may have stopped): link and plan flags at the
        last chamber time."""
        if self.monitor.t_s is None:
            return
        self._emit(self.monitor.step(self.monitor.t_s, link_ok=self._link_ok(),
                                     infeasible_ahead=self._infeasible,
                                     recording_problems=self._recording or None))

    def _check_recorder(self, now_wall: float) -> None:
        """A recorder heard from once that says nothing for ``stale_after_s`` of wall time
        while the trial runs (killed or hung: its statuses come every second) is the
        ``recording/silent`` alarm, until it speaks again."""
        if self._recorder_wall is None or self.complete:
            return
        quiet = now_wall - self._recorder_wall
        text = (f'no status from the recorder for {quiet:.0f} s of wall time (killed or hung?)'
                if quiet > self._stale_after_s else '')
        if bool(text) != bool(self._recording.get('silent')):
            self._recording = dict(self._recording, silent=text)

    # --- output -----------------------------------------------------------------------------
    def _emit(self, events: list[AlarmEvent]) -> None:
        if not events:
            return
        log = self.get_logger()
        for e in events:
            self.events.append(e)
            self._pub.publish(String(data=e.to_json()))
            self.sink.emit(e)
            if e.action == RAISE:
                # chamber time (run's progress lines count the profile's: a pre-conditioned
                # trial's differ by the pre-conditioning)
                log.error(f'ALARM {e.alarm_id} at chamber time t = {e.t_s:.0f} s: {e.message}')
            else:
                self._cleared.append(e)
                # at WARN, so that run (warnings and up) shows it: a raise seen without its
                # clear reads as a chamber still in alarm
                log.warning(f'alarm {e.alarm_id} cleared at chamber time t = {e.t_s:.0f} s: '
                            f'{e.message}')
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        statuses = []
        for e in self.monitor.active():
            statuses.append(self._status(e, DiagnosticStatus.ERROR))
        for e in self._cleared:
            statuses.append(self._status(e, DiagnosticStatus.OK))
        self._cleared = []
        active = self.monitor.active_ids()
        if active:
            self.diag.set('ERROR', f'{len(active)} alarm(s): {", ".join(active)}',
                          late_messages=self.late_messages)
        else:
            self.diag.set('OK', 'no alarm', late_messages=self.late_messages)
        if statuses:
            arr = DiagnosticArray(status=statuses)
            arr.header.stamp = self.get_clock().now().to_msg()
            self._diag_pub.publish(arr)
        self.diag.publish()

    def _status(self, e: AlarmEvent, level) -> DiagnosticStatus:
        name = f'{self._name}/{e.alarm_id}'
        st = DiagnosticStatus(level=level, name=name, hardware_id=self._name,
                              message=e.message if level == DiagnosticStatus.ERROR
                              else f'cleared: {e.message}')
        st.values = [KeyValue(key='t_s', value=f'{e.t_s:.3f}'),
                     KeyValue(key='since_s', value=f'{e.since_s:.3f}'),
                     KeyValue(key='value', value='' if e.value is None else f'{e.value:.6g}')]
        return st

    def _tick(self) -> None:
        """Once a second of wall time: the link- and recorder-staleness checks and the active
        alarms."""
        self._check_recorder(time.monotonic())
        self._step_link()
        if self.monitor.active():
            self._publish_diagnostics()

    def destroy_node(self) -> None:
        self.tap.release(self._read)
        if self._own_tap:
            self.tap.destroy()
        self.sink.close()
        super().destroy_node()


def main(args=None) -> int:
    return spin_node(AlarmNode, args)
