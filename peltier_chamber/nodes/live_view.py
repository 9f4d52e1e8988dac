"""``live_view``: every chamber topic, live, to the Foxglove app through the Foxglove SDK.

A Foxglove WebSocket server (``foxglove.start_server``, default ``127.0.0.1:8765``) advertises
one channel per chamber topic under its ROS name (``/chamber/air_temperature``, ...,
``/diagnostics``, ``/clock``), plus ``<ns>/alarms`` (the alarm node's events) and
``<ns>/progress`` (JSON: chamber time, fraction of the trial, speed). Messages go out as the CDR
bytes the graph carried, with the ``ros2msg`` schema a bag embeds, so the Foxglove app decodes
them exactly as it decodes our MCAP bags and one layout (``config/foxglove/chamber_layout.json``)
serves both. Each message's log time is its graph time: the header stamp, or for an unstamped
message the ``/clock`` value in force when it was received; the server's time follows the
chamber's clock. User documentation: ``docs/live_view.md`` (no authentication: localhost only
unless a host is given).

Cost on the graph and decimation
--------------------------------
A ROS topic is subscribed only while a Foxglove client subscribes its channel. Data topics are
subscribed best effort, keep last 1, so the graph never waits for the view (no reliable
acknowledgements, no queue to fill) and the view takes, at each tick of ``max_rate_hz`` (wall
time, default 10 Hz), the newest sample of each topic: at most ``max_rate_hz`` messages a
second per topic, whatever the graph's speed (a real chamber at 1 sample/s is served whole, a
simulated one at 2,000 samples/s is sampled). ``/diagnostics`` and ``alarms`` are not
decimated (every status of every node, every event). A client slower than that still loses the
oldest data messages first (the SDK's per-client backlog, ``message_backlog``), never the
graph's time.
"""
from __future__ import annotations

import threading
import time
from bisect import bisect_right
from functools import lru_cache
from struct import unpack_from

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.errors import ConfigError
from .alarm_node import ALARMS_TOPIC
from .common import Diagnostics, Param, declare, spin_node
from .topics import NS_PER_S, TOPICS

PARAMS = [
    Param('host', '127.0.0.1', 'address the Foxglove WebSocket server listens on (no '
          'authentication: keep it on localhost and tunnel beyond)', read_only=True),
    Param('port', 8765, 'TCP port of the server (0: any free port)', 0, 65535, read_only=True),
    Param('max_rate_hz', 10.0, 'newest sample of each data topic forwarded this often (wall '
          'time)', 0.1, 1000.0, read_only=True),
    Param('message_backlog', 1024, 'data messages buffered per client; a slower client loses '
          'the oldest', 16, 1000000, read_only=True),
    Param('duration_s', 0.0, 'the trial\'s duration in chamber time, for the progress channel '
          '(0: unknown)', 0.0, 1e9, read_only=True),
    Param('namespaces', [''], 'chambers to serve (empty: this node\'s namespace); with several,'
          ' each has its own <ns>/clock', read_only=True),
]

# QoS of the view's own subscriptions
_SAMPLE_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST, depth=1,
                         durability=DurabilityPolicy.VOLATILE)
_CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                        history=HistoryPolicy.KEEP_LAST, depth=2000,
                        durability=DurabilityPolicy.VOLATILE)
_EVERY_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, depth=200,
                        durability=DurabilityPolicy.VOLATILE)

_CLOCK_KEEP = 256      # clocks of the previous tick kept for late arrivals

PROGRESS_SCHEMA = {
    'type': 'object',
    'properties': {
        'chamber_time_s': {'type': 'number'}, 'duration_s': {'type': 'number'},
        'fraction': {'type': 'number'}, 'speed': {'type': 'number',
                                                   'description': 'chamber s per wall s'},
        'profile_complete': {'type': 'boolean'}, 'trial_complete': {'type': 'boolean'},
        'active_alarms': {'type': 'array', 'items': {'type': 'string'}},
    },
}


@lru_cache(maxsize=1)
def _typestore():
    from ..recording.bag import make_typestore
    return make_typestore()


def _ros2msg_schema(type_name: str):
    """The ``ros2msg`` schema of a type, as a bag embeds it (rosbags' message definition)."""
    import foxglove
    text, _ = _typestore().generate_msgdef(type_name, ros_version=2)
    return foxglove.Schema(name=type_name, encoding='ros2msg', data=text.encode())


class _ClockState:
    """One chamber clock as the view sees it: the last value, the subscription (while needed),
    and the reception times and values of the clocks taken at the last tick (with the end of
    the tick before)."""

    __slots__ = ('last_ns', 'sub', 'rx', 'ns')

    def __init__(self) -> None:
        self.last_ns: int | None = None
        self.sub = None
        self.rx: list[int] = []
        self.ns: list[int] = []


class _Served:
    """One served ROS topic: its channel, its ROS subscription while a client wants it."""

    __slots__ = ('topic', 'type_name', 'msg_class', 'qos', 'stamped', 'every', 'channel',
                 'sub', 'clock', 'sent')

    def __init__(self, topic, type_name, msg_class, qos, stamped, every, channel, clock):
        self.topic, self.type_name, self.msg_class = topic, type_name, msg_class
        self.qos, self.stamped, self.every, self.channel = qos, stamped, every, channel
        self.sub = None
        self.clock: _ClockState = clock   # the clock of this topic's chamber
        self.sent = 0


class _Listener:
    """Called by the server's threads: only records who subscribes what (under a lock); the
    executor's timer creates and destroys the ROS subscriptions."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.wanted: dict[str, set[int]] = {}
        self.changed = threading.Event()

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.wanted.setdefault(channel.topic, set()).add(client.id)
        self.changed.set()

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.wanted.get(channel.topic, set()).discard(client.id)
        self.changed.set()

    def topics(self) -> set[str]:
        with self.lock:
            return {t for t, c in self.wanted.items() if c}


class LiveView(Node):
    """The Foxglove live server for one or several chambers (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('live_view', **kwargs)
        v = declare(self, PARAMS)
        try:
            import foxglove
            from foxglove.websocket import Capability
        except ImportError as exc:   # pragma: no cover - requirement missing
            raise ConfigError(f'live_view needs the foxglove-sdk package: {exc}') from None
        names = [n for n in v['namespaces'] if n] or [self.get_namespace()]
        names = ['/' + n.strip('/') if n.strip('/') else '' for n in names]
        self.namespaces = names
        self.duration_s = v['duration_s']
        self._fox = foxglove.Context()
        self._listener = _Listener()
        self._served: dict[str, _Served] = {}
        self._clocks: dict[str, _ClockState] = {}     # clock topic -> its state
        self._complete: dict[str, dict] = {}
        self._companion = Node('live_view_subs', namespace=self.get_namespace(),
                               context=self.context, start_parameter_services=False)
        for ns in names:
            clock = '/clock' if len(names) == 1 else f'{ns}/clock'
            state = self._clocks.setdefault(clock, _ClockState())
            for rel, t in TOPICS.items():
                if rel == '/clock':
                    if clock in self._served:
                        continue
                    full = clock
                elif rel.startswith('/'):
                    if rel in self._served:
                        continue
                    full = rel
                else:
                    full = f'{ns}/{rel}'
                latched = t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                every = rel == '/diagnostics' or latched
                qos = t.qos if latched else _EVERY_QOS if every else _SAMPLE_QOS
                self._add(full, t.type_name, t.msg_class, qos, t.stamped, every, state)
            self._complete[ns] = {'profile_complete': False, 'trial_complete': False,
                                  'alarms': set()}
        import json
        schema = foxglove.Schema(name='peltier_chamber/Progress', encoding='jsonschema',
                                 data=json.dumps(PROGRESS_SCHEMA).encode())
        self._progress = {ns: foxglove.Channel(f'{ns}/progress', schema=schema,
                                               message_encoding='json', context=self._fox)
                          for ns in names}
        self._progress_clock = {ns: '/clock' if len(names) == 1 else f'{ns}/clock'
                                for ns in names}
        try:
            self.server = foxglove.start_server(
                name='peltier_chamber', host=v['host'], port=v['port'], context=self._fox,
                server_listener=self._listener, capabilities=[Capability.Time],
                message_backlog_size=v['message_backlog'])
        except Exception as exc:   # the SDK raises its own error type (address in use, ...)
            self._companion.destroy_node()
            raise ConfigError(f'live_view: cannot serve on {v["host"]}:{v["port"]}: '
                              f'{exc}') from None
        self.host, self.port = v['host'], self.server.port
        self._reconcile()
        self._wall0 = time.monotonic()
        self._speed_ref = None
        self._period_s = 1.0 / v['max_rate_hz']
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self._period_s, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_progress, clock=steady)
        self.diag = Diagnostics(self)
        self.diag.set('OK', f'serving on ws://{self.host}:{self.port}', clients_topics=0)
        self.get_logger().info(f'Foxglove live view on ws://{self.host}:{self.port} '
                               f'(open it in the Foxglove app: Open connection > Foxglove '
                               f'WebSocket)')

    def _add(self, topic, type_name, msg_class, qos, stamped, every, clock_state) -> None:
        import foxglove
        ch = foxglove.Channel(topic, schema=_ros2msg_schema(type_name), message_encoding='cdr',
                              context=self._fox)
        self._served[topic] = _Served(topic, type_name, msg_class, qos, stamped, every, ch,
                                      clock_state)

    # --- subscriptions follow the clients ---------------------------------------------------
    def _reconcile(self) -> None:
        wanted = self._listener.topics()
        for topic, s in self._served.items():
            # events and end-of-trial flags are rare: always taken (the progress channel
            # reports them), forwarded to whoever listens
            want = topic in wanted or s.every and not topic.startswith('/diagnostics')
            if want and s.sub is None:
                s.sub = self._companion.create_subscription(s.msg_class, topic, _never,
                                                            s.qos, raw=True)
            elif not want and s.sub is not None:
                self._companion.destroy_subscription(s.sub)
                s.sub = None
        # a chamber's clock is subscribed while one of its unstamped topics is served, or
        # while anything of it is (the server's time and the progress channel follow it)
        progress = {self._progress_clock[ns] for ns in self._progress
                    if f'{ns}/progress' in wanted}
        for clock, state in self._clocks.items():
            used = clock in progress or any(s.sub is not None and s.clock is state
                                            and not s.every for s in self._served.values())
            if used and state.sub is None:
                from rosgraph_msgs.msg import Clock as ClockMsg
                state.sub = self._companion.create_subscription(ClockMsg, clock, _never,
                                                               _CLOCK_QOS, raw=True)
            elif not used and state.sub is not None:
                self._companion.destroy_subscription(state.sub)
                state.sub = None

    def _take_clocks(self) -> None:
        """Every clock message since the last tick, after the data of this tick was taken, so
        each unstamped message finds the clock in force when it arrived (the end of the previous
        tick's clocks is kept: a message may have arrived between its data and its clocks)."""
        for state in self._clocks.values():
            sub = state.sub
            rx, ns = state.rx[-_CLOCK_KEEP:], state.ns[-_CLOCK_KEEP:]
            if sub is not None:
                take, cls = sub.handle.take_message, sub.msg_type
                while True:
                    got = take(cls, True)
                    if got is None:
                        break
                    raw, info = got
                    sec, nsec = unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
                    rx.append(info['received_timestamp'])
                    ns.append(sec * NS_PER_S + nsec)
            state.rx, state.ns = rx, ns
            if ns:
                state.last_ns = ns[-1]

    def _tick(self) -> None:
        if self._listener.changed.is_set():
            self._listener.changed.clear()
            self._reconcile()
        taken = []
        for s in self._served.values():
            sub = s.sub
            if sub is None:
                continue
            take, cls = sub.handle.take_message, sub.msg_type
            while True:
                got = take(cls, True)
                if got is None:
                    break
                taken.append((s, got[0], got[1]))
        self._take_clocks()
        for s, raw, info in taken:
            self._forward(s, raw, info)
        latest = [st.last_ns for st in self._clocks.values() if st.last_ns is not None]
        if latest:
            self.server.broadcast_time(max(latest))

    def _forward(self, s: _Served, raw: bytes, info: dict) -> None:
        if s.stamped:
            sec, nsec = unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
            t_ns = sec * NS_PER_S + nsec
        else:
            rx, ns = s.clock.rx, s.clock.ns
            i = bisect_right(rx, info['received_timestamp']) - 1
            # before the first clock of this tick (or with no clock at all: hardware before
            # its first sample): the reception time
            t_ns = ns[i] if i >= 0 else info['received_timestamp']
        if s.every and s.topic != '/diagnostics':
            self._note(s.topic, raw, s.msg_class)
        s.channel.log(raw, log_time=int(t_ns))
        s.sent += 1

    def _note(self, topic: str, raw: bytes, msg_class) -> None:
        import json
        from rclpy.serialization import deserialize_message
        ns, _, name = topic.rpartition('/')
        st = self._complete.get(ns)
        if st is None:
            return
        msg = deserialize_message(raw, msg_class)
        if name == ALARMS_TOPIC:
            e = json.loads(msg.data)
            (st['alarms'].add if e['action'] == 'raise' else st['alarms'].discard)(e['alarm_id'])
        elif name in ('profile_complete', 'trial_complete'):
            st[name] = st[name] or bool(msg.data)

    def _publish_progress(self) -> None:
        now = time.monotonic()
        for ns, ch in self._progress.items():
            t_ns = self._clocks[self._progress_clock[ns]].last_ns
            if t_ns is None or not ch.has_sinks():
                continue
            t_s = t_ns / NS_PER_S
            ref = self._speed_ref
            speed = (t_s - ref[1]) / (now - ref[0]) if ref and now > ref[0] else 0.0
            self._speed_ref = (now, t_s)
            st = self._complete[ns]
            d = self.duration_s
            ch.log({'chamber_time_s': t_s, 'duration_s': d,
                    'fraction': min(t_s / d, 1.0) if d > 0 else 0.0, 'speed': speed,
                    'profile_complete': st['profile_complete'],
                    'trial_complete': st['trial_complete'],
                    'active_alarms': sorted(st['alarms'])}, log_time=int(t_ns))
        served = sum(1 for s in self._served.values() if s.sub is not None)
        self.diag.set('OK', f'serving on ws://{self.host}:{self.port}', topics_subscribed=served,
                      messages_sent=sum(s.sent for s in self._served.values()))

    @property
    def subscribed_topics(self) -> list[str]:
        return sorted(t for t, s in self._served.items() if s.sub is not None)

    def destroy_node(self) -> None:
        try:
            self.server.stop()
        finally:
            for s in self._served.values():
                s.channel.close()
            for ch in self._progress.values():
                ch.close()
            self._companion.destroy_node()
            super().destroy_node()


DEFAULT_HOST, DEFAULT_PORT = '127.0.0.1', 8765


def parse_host_port(text: str | None, option: str = '--foxglove') -> tuple[str, int]:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``[IPv6]:PORT`` -> (host, port); empty or None:
    the defaults (localhost only, 8765). A bad value is a :class:`ConfigError` naming
    ``option``.

    >>> parse_host_port('')
    ('127.0.0.1', 8765)
    >>> parse_host_port('0.0.0.0:9000')
    ('0.0.0.0', 9000)
    >>> parse_host_port('[::1]:9001')
    ('::1', 9001)
    """
    text = (text or '').strip()
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, port_s = text, ''
    if text.startswith('['):
        end = text.find(']')
        if end < 0 or (text[end + 1:] and not text[end + 1:].startswith(':')):
            raise ConfigError(f'{option} {text!r}: expected [IPV6]:PORT')
        host, port_s = text[1:end], text[end + 2:]
    elif text.count(':') == 1:
        host, port_s = text.split(':')
    elif ':' in text:
        raise ConfigError(f'{option} {text!r}: an IPv6 address goes in brackets: [ADDR]:PORT')
    host = host or DEFAULT_HOST
    if not port_s:
        return host, DEFAULT_PORT
    if not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise ConfigError(f'{option} {text!r}: the port must be an integer in 0..65535')
    return host, int(port_s)


# --- the Foxglove layout -----------------------------------------------------------------------

_ERROR_SCRIPT = """\
// Tracking error of the air loop (measured air - reference, degC), from the stamped
// air_loop/state (r and y of the same sample).
import { Input } from "./types.ts";

type Output = { error_c: number; abs_error_c: number };

export const inputs = ["NS/air_loop/state"];
export const output = "/foxglove_scriptNS/tracking_error";

export default function script(event: Input<"NS/air_loop/state">): Output {
  const m = event.message as { reference: number; measurement: number };
  const e = m.measurement - m.reference;
  return { error_c: e, abs_error_c: Math.abs(e) };
}
"""


def chamber_layout(namespace: str = '/chamber'):
    """The Foxglove layout of one chamber (``config/foxglove/chamber_layout.json`` is this for
    ``/chamber``), built with the SDK's ``foxglove.layouts``: air vs reference, faces, duty,
    errors (tracking error, faults, saturation, branch), progress, the reference ahead (the
    preview, live only: the bag does not record it), diagnostics, alarms. Every time series is
    plotted on its log time, which is graph time live and in our bags alike."""
    import foxglove.layouts as fl
    ns = namespace.rstrip('/')

    def plot(title, series, y_label=None):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=lab, timestamp_method='receiveTime')
                   for v, lab in series],
            show_legend=True, legend_display='top', is_synced=True, x_axis_val='timestamp'))

    def states(title, series):
        return fl.StateTransitionsPanel(title=title, config=fl.StateTransitionsConfig(
            paths=[fl.StateTransitionsSeries(value=v, label=lab, timestamp_method='receiveTime')
                   for v, lab in series], is_synced=True, show_legend=True))

    def item(content, proportion=1.0):
        return fl.SplitItem(proportion=proportion, content=content)

    left = fl.SplitContainer(direction='column', items=[
        item(plot('air vs reference (degC)', [
            (f'{ns}/reference.temperature', 'reference'),
            (f'{ns}/air_temperature.temperature', 'air')]), 1.4),
        item(plot('module faces (degC)', [
            (f'{ns}/cell_reference.temperature', 'face reference'),
            (f'{ns}/cell_temperature.temperature', 'face')])),
        item(plot('duty (+ heats)', [(f'{ns}/duty.data', 'duty'),
                                     (f'{ns}/face_loop/state.output_unclipped', 'unclipped')])),
        item(plot('errors (degC)', [
            (f'/foxglove_script{ns}/tracking_error.error_c', 'air - reference'),
            (f'{ns}/face_loop/state.reference', 'face reference'),
            (f'{ns}/face_loop/state.measurement', 'face measured')])),
        item(states('faults, saturation, branch', [
            (f'{ns}/air_loop/state.fault', 'air loop fault'),
            (f'{ns}/face_loop/state.fault', 'face loop fault'),
            (f'{ns}/face_loop/state.saturated', 'saturated'),
            (f'{ns}/face_loop/state.branch', 'branch')]), 0.7),
    ])
    # the reference the player will play from now on (the preview's newest message, its values
    # against their index: one index is the message's step_s, 10 s)
    ahead = fl.PlotPanel(title='reference ahead (degC; x: steps of 10 s)', config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f'{ns}/reference_preview.temperature_c[:]',
                             label='reference ahead', timestamp_method='receiveTime')],
        show_legend=False, x_axis_val='index', time_range='latest'))
    right = fl.SplitContainer(direction='column', items=[
        item(fl.GaugePanel(title='trial progress', config=fl.GaugeConfig(
            path=f'{ns}/progress.fraction', min_value=0.0, max_value=1.0, style='bar')), 0.4),
        item(ahead, 0.8),
        item(fl.DiagnosticsSummaryPanel(title='diagnostics', config=fl.DiagnosticsSummaryConfig(
            topic_to_render='/diagnostics', sort_by_level=True))),
        item(fl.DiagnosticsDetailPanel(title='diagnostic detail', config=fl.DiagnosticsDetailConfig(
            topic_to_render='/diagnostics'))),
        item(fl.RawMessagesPanel(title='alarms (latest event)', config=fl.RawMessagesConfig(
            topic_path=f'{ns}/alarms.data'))),
        item(fl.RawMessagesPanel(title='progress', config=fl.RawMessagesConfig(
            topic_path=f'{ns}/progress')), 0.6),
    ])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        item(left, 0.65), item(right, 0.35)]),
        user_scripts={'tracking_error': fl.UserScript(
            name='tracking error', source_code=_ERROR_SCRIPT.replace('NS', ns))})


def layout_json(namespace: str = '/chamber') -> str:
    """:func:`chamber_layout` as the JSON file the Foxglove app imports (indented)."""
    import json
    return json.dumps(json.loads(chamber_layout(namespace).to_json()), indent=2) + '\n'


def _never(_msg) -> None:
    raise AssertionError('the live view\'s subscription node must not be spun')


def main(args=None) -> int:
    return spin_node(LiveView, args)
