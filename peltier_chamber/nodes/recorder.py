"""``recorder``: every chamber topic into a rosbag2 bag (:mod:`peltier_chamber.recording.bag`).

Subscriptions are reliable with a deep queue (10,000 per topic), raw (the CDR bytes go to the bag
as they came), so nothing is dropped silently; the offered QoS of each topic's publishers is
stored. Timestamps are on the graph's clock: a message's header stamp where it has one, the
``/clock`` value for clock messages, else the latest ``/clock`` value recorded (simulation) or
the node's time (hardware: wall time).
SIGINT / SIGTERM close the bag cleanly; an unwritable path stops the node before anything is
recorded; a write error mid-trial (disk full) closes what was written and reports ERROR.
"""
from __future__ import annotations

import importlib
from struct import unpack_from

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.node import Node

from ..recording.bag import CHAMBER_TOPICS, RecordingError, RotatingBagWriter
from .common import Diagnostics, Param, declare, spin_node

RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                        depth=10000, durability=DurabilityPolicy.VOLATILE)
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
        ns = self.get_namespace().rstrip('/')
        for rel, msgtype in CHAMBER_TOPICS.items():
            full = rel if rel.startswith('/') else f'{ns}/{rel}'
            self.writer.add_topic(full, msgtype)
            self._pending_qos[full] = msgtype
            cls = _msg_class(msgtype)
            latched = rel.endswith('_complete')
            self.create_subscription(cls, full, self._callback(full, msgtype, cls),
                                     LATCHED_RECORD_QOS if latched else RECORD_QOS, raw=True)
        self.diag.set('OK', f'recording to {v["bag"]} ({v["storage"]})')

    def _callback(self, topic: str, msgtype: str, cls):
        stamped = msgtype in STAMPED
        clock = msgtype == 'rosgraph_msgs/msg/Clock'

        def cb(raw: bytes) -> None:
            if self.failed:
                return
            if stamped or clock:
                # the stamp (builtin_interfaces/Time) is the first field: read it from the CDR
                # bytes (4-byte encapsulation header, then int32 sec, uint32 nanosec)
                sec, nsec = unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
                t_ns = sec * 1_000_000_000 + nsec
                if clock:
                    self._clock_ns = t_ns
            elif self._clock_ns is not None:
                t_ns = self._clock_ns          # simulation: the last /clock (no time source)
            else:
                t_ns = self.get_clock().now().nanoseconds
            if self._pending_qos and not self.writer.parts:
                self._refresh_qos()   # the first part's connections carry the offered QoS
            try:
                self.writer.write(topic, t_ns, raw)
            except OSError as exc:
                self.failed = f'write failed: {exc}'
                self.get_logger().error(f'{self.failed}; closing the bag')
                self.diag.set('ERROR', self.failed)
                try:
                    self.writer.close()
                except Exception:  # noqa: BLE001 - keep what is on disk
                    pass
        return cb

    def _refresh_qos(self) -> None:
        for topic in list(self._pending_qos):
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self.writer.topics[topic].qos = (_to_rosbags_qos(infos[0]),)
                del self._pending_qos[topic]

    def destroy_node(self) -> None:
        if not self.failed:
            self.writer.close()
        super().destroy_node()


def main(args=None) -> int:
    return spin_node(Recorder, args)
