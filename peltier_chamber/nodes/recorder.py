"""``recorder``: every chamber topic into a rosbag2 bag (:mod:`peltier_chamber.recording.bag`).

Subscriptions are reliable with a deep queue (10,000 per topic), raw (the CDR bytes go to the bag
as they came), so nothing is dropped silently; the offered QoS of each topic's publishers is
stored. Every message is logged on the graph's clock (simulated, or the chamber's own on
hardware), so each part's metadata gives its true start and duration (``docs/recording.md``):

* a stamped sensor or loop-state message at its header stamp (the sample time);
* ``/clock`` at its own value;
* everything else (duty, power, ``setpoint``, ``profile_complete``, ``trial_complete``, and
  ``/diagnostics``, whose stamps come from each node's clock, which may be wall time) at the
  ``/clock`` value in force when it was received; a message received before the first
  ``/clock`` is held and logged at the first one. Only a graph without any ``/clock`` (none
  within ``clock_wait_s`` of wall time, 10 s by default, or 10,000 messages) logs these at
  their reception time. The chamber's own graphs (``chamber_bringup``, ``peltier-chamber run``)
  always have a ``/clock`` and set ``clock_wait_s`` to 0: wait for it however long the start
  takes, since a message logged at a wall-clock time would stretch its part's span over
  decades, and the report, which joins a sample cut across two parts within their spans, would
  miss the samples cut at that part's boundaries.

SIGINT / SIGTERM close the bag cleanly (even in the middle of a part's rotation); an unwritable
path stops the node before anything is recorded; a write error mid-trial (disk full) closes what
was written, reports ERROR and notes it in ``trial.json``.
"""
from __future__ import annotations

import time
from bisect import bisect_right
from struct import unpack_from

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.node import Node

from ..recording.bag import (DISK_RATE_AFTER_S, RecordingError, RotatingBagWriter,
                             disk_problem, free_bytes)
from .common import Diagnostics, Param, declare, spin_node
from .tap import Tap, tap_qos
from .topics import TOPICS

# the topics with a message every sample in every chamber (simulated or hardware), which the
# recorder's start handshake waits for
CYCLE_TOPICS = ('/clock', 'reference', 'air_temperature', 'cell_temperature', 'cell_reference',
                'duty', 'air_loop/state', 'face_loop/state')

LATCHED_RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                history=HistoryPolicy.KEEP_LAST, depth=10,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)

# messages received before the first /clock wait for it, at most this many (with
# clock_wait_s = 0 the oldest beyond are dropped, and said, instead of going clockless)
HOLD_MAX = 10000

# what can be wrong with the record, each its own alarm (recording/<cause>): a write failed
# (the bag is closed), messages lost before the bag, messages dropped before the first /clock,
# the disk filling up
CAUSES = ('write', 'loss', 'held', 'disk')

# recorded with a latched subscription: a value published before the recorder matched is kept
LATCHED_RECORDED = ('_complete', 'infeasible_ahead')

PARAMS = [
    Param('bag', '', 'bag directory to create (must not exist or be empty)', read_only=True),
    Param('storage', 'mcap', 'mcap or sqlite3', read_only=True),
    Param('append', False, 'continue the trial folder named by bag (a resumed trial): new '
          'parts after its highest one, none overwritten', read_only=True),
    Param('flush_interval_s', 60.0, 'wall time after which the open part is closed (complete '
          'on disk) and the next begins: the most a hard kill can lose', 1.0, 3600.0,
          read_only=True),
    Param('split_duration_s', 86400.0, 'graph time per bag part, s', 1.0, 1e8, read_only=True),
    Param('split_size_mb', 512.0, 'largest bag part, MiB', 1.0, 1e6, read_only=True),
    Param('queue_depth', 10000, 'messages each subscription queue holds between two '
          'drains (reliable, keep last)', 10, 1000000, read_only=True),
    Param('clock_wait_s', 10.0, 'wall time to wait for a first /clock before logging the '
          'unstamped messages at their reception time (a graph without /clock); 0: wait for '
          'it however long it takes (the graph has a /clock: chamber_bringup and run set 0)',
          0.0, 3600.0, read_only=True),
    Param('disk_warn_h', 24.0, 'ERROR on /diagnostics (and the recording/disk alarm) when '
          'the device would fill up within this many hours of wall time at the rate the trial '
          'writes, before the trial has recorded what it still will; under 256 MiB free '
          'always; checked every 30 s; 0: the floor only', 0.0, 1e4, read_only=True),
    Param('trial_duration_s', 0.0, 'graph time the trial records (what the disk forecast '
          'counts on; 0: unknown, the forecast alone decides): chamber_bringup and run set '
          'it', 0.0, 1e9, read_only=True),
    Param('drain_period_s', 0.05, 'steady time between two drains of the subscription queues, '
          's', 0.001, 1.0, read_only=True),
]


def _to_rosbags_qos(info):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
        QosReliability, QosTime
    q = info.qos_profile
    zero = QosTime(0, 0)
    return Qos(QosHistory(int(q.history)), int(q.depth), QosReliability(int(q.reliability)),
               QosDurability(int(q.durability)), zero, zero, QosLiveliness.AUTOMATIC, zero, False)


class Recorder(Node):
    """Records through a :class:`~peltier_chamber.nodes.tap.Tap` (no callback per message): each
    drained batch gets its graph times and is written. ``tap`` is this node's
    tap; the trial monitor of ``peltier-chamber run`` reads the same batches."""

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        v = declare(self, PARAMS)
        if not v['bag']:
            raise RecordingError('parameter bag: a bag directory is required')
        self.writer = RotatingBagWriter(v['bag'], storage=v['storage'],
                                        split_duration_s=v['split_duration_s'],
                                        split_size_mb=v['split_size_mb'],
                                        flush_interval_s=v['flush_interval_s'],
                                        append=v['append'])
        self.diag = Diagnostics(self)
        self.failed = ''
        self._clock_ns = None
        self._pending_qos = {}
        self._kind = {}
        self.tap = Tap(self, 'recorder_tap', cli_args=kwargs.get('cli_args'),
                       period_s=v['drain_period_s'], on_loss=self._report_loss)
        record_qos = tap_qos(v['queue_depth'])
        ns = self.get_namespace().rstrip('/')
        self._held = []               # (topic, raw, rx) received before the first /clock
        self._clockless = False
        self._clock_wait_s = v['clock_wait_s']
        self._held_dropped = 0
        self._started = time.monotonic()
        for rel, topic in TOPICS.items():
            if not topic.recorded:
                continue
            full = rel if rel.startswith('/') else f'{ns}/{rel}'
            self.writer.add_topic(full, topic.type_name)
            self._pending_qos[full] = topic.type_name
            clock = rel == '/clock'
            # a node's diagnostics are stamped on its own clock: log them on the graph's
            self._kind[full] = 'clock' if clock else \
                'stamped' if topic.stamped and rel != '/diagnostics' else 'received'
            # /clock first: a message that is not stamped takes the clock in force when it
            # was received. /diagnostics has a publisher per node: its sequence numbers
            # interleave.
            self.tap.add(full, topic.msg_class,
                         LATCHED_RECORD_QOS if rel.endswith(LATCHED_RECORDED) else record_qos,
                         first=clock, sequenced=rel != '/diagnostics')
        self.tap.consume(self._write)
        # the start handshake (nodes/ready.py): a chamber_bringup chamber's plant_sim waits for
        # this word, said once every per-sample topic's subscription has matched its
        # publisher, so the bag has the first samples of every topic (a reference publisher
        # discovered late left the first 565 references of a resume unrecorded)
        from .ready import ReadyAnnouncer
        cycle = [self.tap.add(f'{ns}/{rel}' if not rel.startswith('/') else rel,
                              TOPICS[rel].msg_class, None) for rel in CYCLE_TOPICS]
        ReadyAnnouncer(self, [], cycle)
        self._recording_to = f'recording to {v["bag"]} ({v["storage"]})'
        self._problems: dict[str, str] = {}   # what is wrong with the record, by cause
        self._disk_warn_h = v['disk_warn_h']
        self._trial_duration_s = v['trial_duration_s']
        self._first_write_wall: float | None = None
        self._free_first = None          # (wall, free, written) at the first disk check
        self._first_clock_ns: int | None = None
        self._show()
        self.create_timer(30.0, self.check_disk, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _problem(self, cause: str, text: str) -> None:
        """Set (``text``) or clear (``''``) one cause of a bad record, and show the status."""
        if text:
            self._problems[cause] = text
        else:
            self._problems.pop(cause, None)
        self._show()

    def _show(self) -> None:
        """OK while the record is whole and safe, else ERROR with every cause; one value per
        cause, ``recording_<cause>`` = its words or ``''`` (what alarm_node's
        ``recording/<cause>`` alarms read), and ``recording`` = ``ok`` / ``problem``."""
        causes = [self._problems[k] for k in CAUSES if k in self._problems]
        each = {f'recording_{k}': self._problems.get(k, '') for k in CAUSES}
        if causes:
            self.diag.set('ERROR', '; '.join(causes), recording='problem', **each)
        else:
            self.diag.set('OK', self._recording_to, recording='ok', **each)

    def check_disk(self, free: int | None = None) -> str:
        """The space left for the recording (:func:`~..recording.bag.disk_problem`; ``free``
        given by a test): ERROR while it is short, OK again once space was freed. Returns the
        problem (``''``: none)."""
        if self.failed or self._first_write_wall is None:
            return ''
        try:
            free = free_bytes(self.writer.root) if free is None else free
        except OSError as exc:
            text = f'cannot read the free space of {self.writer.root}: {exc.strerror or exc}'
        else:
            now = time.monotonic()
            written = self.writer.bytes_written()
            if self._free_first is None:           # the device's own rate, from here on
                self._free_first = (now, free, written)
            t0, free0, written0 = self._free_first
            fell = (free0 - free) - (written - written0)    # what others wrote meanwhile
            device = ((written - written0 + max(fell, 0)) / (now - t0)
                      if now - t0 >= DISK_RATE_AFTER_S else None)
            text = disk_problem(free, written, now - self._first_write_wall,
                                self._disk_warn_h, still_to_write=self._still_to_write(written),
                                active='disk' in self._problems, device_rate_b_per_s=device)
            self.diag.values['free_mib'] = round(free / 2**20)
        if text and 'disk' not in self._problems:     # once, not at each new forecast
            self.get_logger().error(text)
        elif not text and 'disk' in self._problems:
            self.get_logger().info(f'disk space for {self.writer.root} is enough again')
        self._problem('disk', text)
        return text

    def _still_to_write(self, written: int) -> int | None:
        """Bytes the rest of the trial will record, at the bytes per graph second written so
        far (None: the trial's length or the rate is not known yet)."""
        span_ns = self.writer.graph_span_ns()
        if self._trial_duration_s <= 0 or self._first_clock_ns is None or span_ns <= 0 or \
                self._clock_ns is None:
            return None
        done_s = (self._clock_ns - self._first_clock_ns) / 1e9
        return int(written / (span_ns / 1e9) * max(self._trial_duration_s - done_s, 0.0))

    @property
    def lost(self) -> dict[str, int]:
        return self.tap.lost

    def drain(self) -> int:
        return self.tap.drain()

    def _write(self, batch) -> None:
        """Graph time of each message, then the batch into the bag."""
        if self.failed:
            return
        kind = self._kind
        clock_rx, clock_ns = [], []
        timed = []
        held = self._held
        for topic, raw, info in batch:
            k = kind[topic]
            if k == 'received':
                rx = info['received_timestamp']
                i = bisect_right(clock_rx, rx) - 1
                t_ns = clock_ns[i] if i >= 0 else self._clock_ns
                if t_ns is None:
                    if self._clockless:   # a graph without /clock: the reception time
                        t_ns = rx
                    else:                 # no graph time yet: logged at the first /clock
                        held.append((topic, raw, rx))
                        continue
            else:
                # the stamp (builtin_interfaces/Time) is the first field: read it from the CDR
                # bytes (4-byte encapsulation header, then int32 sec, uint32 nanosec)
                sec, nsec = unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
                t_ns = sec * 1_000_000_000 + nsec
                if k == 'clock':
                    clock_rx.append(info['received_timestamp'])
                    clock_ns.append(t_ns)
            timed.append((t_ns, topic, raw))
        if clock_ns:
            self._clock_ns = clock_ns[-1]
            if self._first_clock_ns is None:
                self._first_clock_ns = clock_ns[0]
            if held:
                timed += [(clock_ns[0], topic, raw) for topic, raw, _ in held]
                held.clear()
        elif held and self._clock_ns is None:
            if self._clock_wait_s == 0.0:
                if len(held) > HOLD_MAX:     # keep memory flat while the graph starts
                    self._drop_held(len(held) - HOLD_MAX)
            elif len(held) > HOLD_MAX or time.monotonic() - self._started > self._clock_wait_s:
                self._clockless = True       # no /clock came: stop holding, keep memory flat
                timed += [(rx, topic, raw) for topic, raw, rx in held]
                held.clear()
        if self._pending_qos and not self.writer.parts:
            self._refresh_qos()   # the first part's connections carry the offered QoS
        try:
            self.writer.write_batch(timed)
            if timed and self._first_write_wall is None:
                self._first_write_wall = time.monotonic()
        except OSError as exc:
            self.failed = f'write failed: {exc}'
            self.get_logger().error(f'{self.failed}; closing the bag')
            self._problem('write', f'{self.failed}: the bag is closed, the trial runs '
                          'unrecorded')
            try:
                self.writer.close(failed=self.failed)
            except Exception:  # noqa: BLE001 - keep what is on disk
                pass

    def _drop_held(self, n: int) -> None:
        """Drop ``n`` held messages: the oldest ``/diagnostics`` first (they repeat every
        second), then the oldest of the rest (latched one-time values come first, so they go
        last); said once, then at each tenfold count."""
        held = self._held
        diag = [i for i, (topic, _, _) in enumerate(held) if topic == '/diagnostics'][:n]
        gone = set(diag)
        if len(gone) < n:
            gone.update([i for i in range(len(held)) if i not in gone][:n - len(gone)])
        held[:] = [m for i, m in enumerate(held) if i not in gone]
        before, self._held_dropped = self._held_dropped, self._held_dropped + n
        msg = (f'{self._held_dropped} message(s) received before the first /clock dropped '
               f'(at most {HOLD_MAX} are held while the graph starts; diagnostics first)')
        if before == 0 or len(str(self._held_dropped)) > len(str(before)):
            self.get_logger().error(msg)
        self._problem('held', msg)

    def _report_loss(self, topic: str, n: int) -> None:
        msg = f'messages lost before recording: {self.tap.lost}'
        self.get_logger().error(msg)
        self._problem('loss', msg)

    def _refresh_qos(self) -> None:
        for topic in list(self._pending_qos):
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self.writer.topics[topic].qos = (_to_rosbags_qos(infos[0]),)
                del self._pending_qos[topic]

    def destroy_node(self) -> None:
        try:
            self.tap.destroy()        # what is still queued goes into the bag
            if self._held and not self.failed and self._clock_wait_s == 0.0:
                # a chamber graph that never had a /clock (stopped while starting): no time
                # of its own to log them at, and a wall-clock time would not belong in the bag
                self.get_logger().warning(f'{len(self._held)} message(s) received before '
                                          'any /clock are not recorded')
                self._held.clear()
            elif self._held and not self.failed:   # never saw a /clock: reception time
                self.writer.write_batch([(rx, topic, raw) for topic, raw, rx in self._held])
                self._held.clear()
        finally:
            self.writer.close(failed=self.failed)   # idempotent, also after a failure
            super().destroy_node()


def main(args=None) -> int:
    return spin_node(Recorder, args)
