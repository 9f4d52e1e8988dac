"""``recorder``: every chamber topic into a rosbag2 bag (:mod:`peltier_chamber.recording.bag`).

Subscriptions are reliable with a deep queue (10,000 per topic), raw (the CDR bytes go to the bag
as they came), so nothing is dropped silently; the offered QoS of each topic's publishers is
stored. Timestamps are on the graph's clock: a message's header stamp where it has one, the
``/clock`` value for clock messages, else the ``/clock`` value in force when the message was
received (simulation) or its reception time (hardware: wall time).
SIGINT / SIGTERM close the bag cleanly; an unwritable path stops the node before anything is
recorded; a write error mid-trial (disk full) closes what was written and reports ERROR.
"""
from __future__ import annotations

import importlib
from bisect import bisect_right
from struct import unpack_from

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.node import Node

from ..recording.bag import CHAMBER_TOPICS, RecordingError, RotatingBagWriter
from .common import Diagnostics, Param, declare, spin_node
from .tap import Tap, tap_qos

LATCHED_RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                history=HistoryPolicy.KEEP_LAST, depth=10,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
STAMPED = {'sensor_msgs/msg/Temperature', 'sensor_msgs/msg/RelativeHumidity',
           'peltier_chamber_msgs/msg/LoopState', 'diagnostic_msgs/msg/DiagnosticArray'}

PARAMS = [
    Param('bag', '', 'bag directory to create (must not exist or be empty)', read_only=True),
    Param('storage', 'mcap', 'mcap or sqlite3', read_only=True),
    Param('flush_interval_s', 60.0, 'wall time after which the open part is closed (complete '
          'on disk) and the next begins: the most a hard kill can lose', 1.0, 3600.0,
          read_only=True),
    Param('split_duration_s', 86400.0, 'graph time per bag part, s', 1.0, 1e8, read_only=True),
    Param('split_size_mb', 512.0, 'largest bag part, MiB', 1.0, 1e6, read_only=True),
    Param('queue_depth', 10000, 'messages each subscription queue holds between two '
          'drains (reliable, keep last)', 10, 1000000, read_only=True),
    Param('drain_period_s', 0.05, 'steady time between two drains of the subscription queues, '
          's', 0.001, 1.0, read_only=True),
]


def _msg_class(msgtype: str):
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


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
                                        flush_interval_s=v['flush_interval_s'])
        self.diag = Diagnostics(self)
        self.failed = ''
        self._clock_ns = None
        self._pending_qos = {}
        self._kind = {}
        self.tap = Tap(self, 'recorder_tap', cli_args=kwargs.get('cli_args'),
                       period_s=v['drain_period_s'], on_loss=self._report_loss)
        record_qos = tap_qos(v['queue_depth'])
        ns = self.get_namespace().rstrip('/')
        for rel, msgtype in CHAMBER_TOPICS.items():
            full = rel if rel.startswith('/') else f'{ns}/{rel}'
            self.writer.add_topic(full, msgtype)
            self._pending_qos[full] = msgtype
            clock = msgtype == 'rosgraph_msgs/msg/Clock'
            self._kind[full] = 'clock' if clock else \
                'stamped' if msgtype in STAMPED else 'unstamped'
            # /clock first: an unstamped message takes the clock in force when it was received.
            # /diagnostics has a publisher per node, so its sequence numbers interleave.
            self.tap.add(full, _msg_class(msgtype),
                         LATCHED_RECORD_QOS if rel.endswith('_complete') else record_qos,
                         first=clock, sequenced=rel != '/diagnostics')
        self.tap.consume(self._write)
        self.diag.set('OK', f'recording to {v["bag"]} ({v["storage"]})')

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
        for topic, raw, info in batch:
            k = kind[topic]
            if k == 'unstamped':
                rx = info['received_timestamp']
                i = bisect_right(clock_rx, rx) - 1
                t_ns = clock_ns[i] if i >= 0 else self._clock_ns
                if t_ns is None:          # no /clock at all (hardware): the reception time
                    t_ns = rx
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
        if self._pending_qos and not self.writer.parts:
            self._refresh_qos()   # the first part's connections carry the offered QoS
        try:
            self.writer.write_batch(timed)
        except OSError as exc:
            self.failed = f'write failed: {exc}'
            self.get_logger().error(f'{self.failed}; closing the bag')
            self.diag.set('ERROR', self.failed)
            try:
                self.writer.close()
            except Exception:  # noqa: BLE001 - keep what is on disk
                pass

    def _report_loss(self, topic: str, n: int) -> None:
        msg = f'messages lost before recording: {self.tap.lost}'
        self.get_logger().error(msg)
        self.diag.set('ERROR', msg)

    def _refresh_qos(self) -> None:
        for topic in list(self._pending_qos):
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self.writer.topics[topic].qos = (_to_rosbags_qos(infos[0]),)
                del self._pending_qos[topic]

    def destroy_node(self) -> None:
        self.tap.destroy()            # what is still queued goes into the bag
        if not self.failed:
            self.writer.close()
        super().destroy_node()


def main(args=None) -> int:
    return spin_node(Recorder, args)
