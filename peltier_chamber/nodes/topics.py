"""The chamber's topics in one table: names, message types, QoS, stamped-message builders.

Every node, the recorder, the trial monitor and the report take their topic names from here.
Names are relative (a chamber's namespace applies) except ``/diagnostics`` and ``/clock``
(``/clock`` is remapped per chamber when several run in one graph). The topics and their meaning
are documented in ``docs/node_graph.md``.

>>> TOPICS['air_temperature'].type_name
'sensor_msgs/msg/Temperature'
>>> to_ns(to_stamp(1.25)) == 1_250_000_000
True
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Chamber data and commands: reliable, so the lockstep graph never loses a sample; the depth
# covers a burst when a subscriber is slow for a moment.
DATA_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=50, durability=DurabilityPolicy.VOLATILE)
# Announcements a late joiner must still see (end of profile, trial state).
LATCHED_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock: reliable from the plant. rclpy's own time source subscribes best effort, which matches
# a reliable publisher; the reference player subscribes reliably, because a lost clock message
# would stall a lockstep sample until its timeout. Keep-last 50: on hardware the device's clock
# does not wait for the graph, and with depth 1 a late player callback lost the clock messages
# that newer ones overwrote (reference was missing for 3-5 % of the samples at 60x).
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=50)
DIAGNOSTICS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST, depth=10)

# Alarm events: every raise and clear, kept for late joiners (a live view opened later).
ALARMS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                        depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Topic:
    """One chamber topic: its name, its message type (``pkg/msg/Name``), its QoS, whether its
    messages carry a header stamp, who publishes it, and whether a trial's bag records it
    (the live view serves every topic)."""

    name: str
    type_name: str
    qos: QoSProfile
    stamped: bool
    source: str
    recorded: bool = True

    @property
    def msg_class(self):
        """The rclpy message class (imported on first use)."""
        import importlib
        pkg, _, cls = self.type_name.split('/')
        return getattr(importlib.import_module(f'{pkg}.msg'), cls)


_T = 'sensor_msgs/msg/Temperature'
_F = 'std_msgs/msg/Float64'
_B = 'std_msgs/msg/Bool'
_LS = 'peltier_chamber_msgs/msg/LoopState'

TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic('reference', _T, DATA_QOS, True, 'reference_player'),
    Topic('air_temperature', _T, DATA_QOS, True, 'plant_sim / hardware_interface'),
    Topic('cell_temperature', _T, DATA_QOS, True, 'plant_sim / hardware_interface'),
    Topic('humidity', 'sensor_msgs/msg/RelativeHumidity', DATA_QOS, True,
          'plant_sim / hardware_interface'),
    Topic('cell_reference', _T, DATA_QOS, True, 'air_loop'),
    Topic('duty', _F, DATA_QOS, False, 'face_loop'),
    Topic('electrical_power', _F, DATA_QOS, False, 'plant_sim'),
    Topic('setpoint', _F, DATA_QOS, False, 'any ROS tool'),
    Topic('air_loop/state', _LS, DATA_QOS, True, 'air_loop'),
    Topic('face_loop/state', _LS, DATA_QOS, True, 'face_loop'),
    Topic('profile_complete', _B, LATCHED_QOS, False, 'reference_player'),
    Topic('profile_start', _F, LATCHED_QOS, False, 'reference_player'),
    # the reference ahead (121 values each sample): watched live, not recorded (it is the
    # profile itself, replayable from trial.json; in the bag it would be 1 kB per sample)
    Topic('reference_preview', 'peltier_chamber_msgs/msg/ReferencePreview', DATA_QOS, True,
          'reference_player (with preview)', recorded=False),
    Topic('infeasible_ahead', _B, LATCHED_QOS, False, 'reference_player (the plan)'),
    Topic('trial_complete', _B, LATCHED_QOS, False, 'plant_sim'),
    Topic('alarms', 'std_msgs/msg/String', ALARMS_QOS, False, 'alarm_node (JSON events)'),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DIAGNOSTICS_QOS, True,
          'every node'),
    Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK_QOS, False, 'plant_sim / hardware_interface'),
)}

# the stamped sensor_msgs/Temperature topics, and the frame id each one's messages carry
FRAME_IDS = {'reference': 'reference', 'air_temperature': 'chamber_air',
             'cell_temperature': 'module_face', 'cell_reference': 'module_face',
             'humidity': 'chamber_air'}
TEMPERATURE_TOPICS = tuple(n for n, t in TOPICS.items() if t.type_name == _T)
# one sample's stamped temperatures in the order a sample row holds them (the report's columns,
# the run monitor's aligner, a resume's scan of the bag): the reference and the air, which
# every row needs, then the face and its reference
SAMPLE_TEMPERATURES = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')
assert set(SAMPLE_TEMPERATURES) <= set(TEMPERATURE_TOPICS)


def to_stamp(t_s: float):
    """A ``builtin_interfaces/Time`` for ``t_s`` seconds (rounded to the nanosecond)."""
    from builtin_interfaces.msg import Time
    ns = round(t_s * NS_PER_S)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def to_ns(stamp) -> int:
    """Nanoseconds of a ``Time`` (an rclpy message or a rosbags-decoded one)."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def from_stamp(stamp) -> float:
    """Seconds of a ``Time``."""
    return to_ns(stamp) / NS_PER_S


def temperature_msg(topic: str, value_c: float, t_s: float | None = None, stamp=None):
    """The stamped ``sensor_msgs/Temperature`` of ``topic`` (°C, variance 0 = unknown, REP-103),
    stamped with ``stamp`` or ``t_s``."""
    from sensor_msgs.msg import Temperature
    m = Temperature(temperature=float(value_c), variance=0.0)
    m.header.stamp = stamp if stamp is not None else to_stamp(t_s)
    m.header.frame_id = FRAME_IDS[topic]
    return m


def humidity_msg(fraction: float, t_s: float | None = None, stamp=None):
    """The stamped ``sensor_msgs/RelativeHumidity`` (a fraction 0-1, REP-103)."""
    from sensor_msgs.msg import RelativeHumidity
    m = RelativeHumidity(relative_humidity=float(fraction), variance=0.0)
    m.header.stamp = stamp if stamp is not None else to_stamp(t_s)
    m.header.frame_id = FRAME_IDS['humidity']
    return m
