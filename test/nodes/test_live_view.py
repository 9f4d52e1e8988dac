"""The Foxglove live view on a running simulated chamber (lockstep, isolated domain): a WebSocket
client subscribes to the air temperature and the duty, decodes the messages with the schemas the
server advertised (mcap-ros2-support's decoder, the path the Foxglove app takes) and finds the
values the graph published at the same graph time; clients that vanish mid-message, stall or
send half a frame stop neither the server nor the graph."""
import base64
import json
import os
import socket
import struct
import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from peltier_chamber.nodes.bringup import ChamberSpec
from peltier_chamber.nodes.live_view import LiveView
from test.nodes.graph_helpers import isolated_env, write_profile
from test.nodes.test_alarm_node import run_chamber

SUBPROTOCOL = 'foxglove.sdk.v1'


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    for k, v in isolated_env().items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)


class Client(threading.Thread):
    """A Foxglove WebSocket client (the ``websockets`` package): subscribes ``topics`` once they
    are advertised and keeps every message as (topic, log time ns, decoded message)."""

    def __init__(self, port, topics):
        super().__init__(daemon=True)
        self.url = f'ws://127.0.0.1:{port}'
        self.topics = topics
        self.got = []
        self.channels = {}
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.error = None
        self.server_info = None
        self.closed = False

    def run(self):
        from mcap_ros2._dynamic import generate_dynamic
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect
        decoders, by_sub = {}, {}
        try:
            with connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=10,
                         max_size=None) as ws:
                while not self.stop.is_set():
                    try:
                        m = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    if isinstance(m, str):
                        d = json.loads(m)
                        if d['op'] == 'serverInfo':
                            self.server_info = d
                        if d['op'] == 'advertise':
                            for c in d['channels']:
                                self.channels[c['topic']] = c
                        if not self.subscribed.is_set() and all(
                                t in self.channels for t in self.topics):
                            subs = []
                            for i, t in enumerate(self.topics, 1):
                                c = self.channels[t]
                                by_sub[i] = t
                                if c['encoding'] == 'cdr':
                                    decoders[t] = generate_dynamic(c['schemaName'],
                                                                   c['schema'])[c['schemaName']]
                                else:
                                    decoders[t] = lambda b: json.loads(b)
                                subs.append({'id': i, 'channelId': c['id']})
                            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                            self.subscribed.set()
                    elif m[0] == 0x01:          # message data
                        sub, log_time = struct.unpack_from('<IQ', m, 1)
                        t = by_sub[sub]
                        self.got.append((t, log_time, decoders[t](m[13:])))
        except ConnectionClosed:      # the server stopped (end of the test)
            self.closed = True
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = exc

    def of(self, topic):
        return [(t, msg) for top, t, msg in self.got if top == topic]


def _frames(sock, want_op, timeout_s=10.0):
    """Read server frames (unmasked) until a text frame whose ``op`` is want_op."""
    sock.settimeout(timeout_s)
    buf = b''

    def need(n):
        nonlocal buf
        while len(buf) < n:
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError('closed by the server')
            buf += chunk
    while True:
        need(2)
        opcode, n, off = buf[0] & 0x0F, buf[1] & 0x7F, 2
        if n == 126:
            need(4)
            n, off = struct.unpack_from('>H', buf, 2)[0], 4
        elif n == 127:
            need(10)
            n, off = struct.unpack_from('>Q', buf, 2)[0], 10
        need(off + n)
        payload, buf = buf[off:off + n], buf[off + n:]
        if opcode == 0x1 and json.loads(payload).get('op') == want_op:
            return json.loads(payload)


def _masked(payload: bytes, opcode=0x1) -> bytes:
    mask = os.urandom(4)
    n = len(payload)
    head = bytes([0x80 | opcode])
    head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack('>H', n)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def raw_client(port, mode):
    """A badly behaved client on a plain socket: handshake, subscribe everything, then
    ``vanish`` (read a few bytes of a data frame, send half a frame, reset the connection),
    ``stall`` (never read again, then reset) or ``half-handshake`` (reset during the HTTP
    upgrade)."""
    s = socket.create_connection(('127.0.0.1', port), timeout=10)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))  # close = RST
    try:
        key = base64.b64encode(os.urandom(16)).decode()
        req = (f'GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n'
               f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n'
               f'Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n')
        if mode == 'half-handshake':
            s.sendall(req[:len(req) // 2].encode())
            return
        s.sendall(req.encode())
        head = b''
        while b'\r\n\r\n' not in head:
            head += s.recv(1)
        assert b' 101 ' in head.split(b'\r\n')[0], head
        adv = _frames(s, 'advertise')
        subs = [{'id': i, 'channelId': c['id']} for i, c in enumerate(adv['channels'], 1)]
        s.sendall(_masked(json.dumps({'op': 'subscribe', 'subscriptions': subs}).encode()))
        if mode == 'stall':
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            time.sleep(0.5)                   # the server's writes pile up, unread
            return
        s.recv(7)                             # the start of a data message, not the rest
        frame = _masked(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [1]}).encode())
        s.sendall(frame[:len(frame) // 2])    # half a frame
    finally:
        s.close()


def test_live_view_serves_the_graph_and_survives_bad_clients(tmp_path):
    # 1 h of a cold-chain-like trace: 3601 lockstep samples
    prof = write_profile(tmp_path / 'p.csv', [(0, 5.0), (900, 5.0), (1800, 8.0), (3600, 4.0)])
    ns = '/chamber'
    air, duty, progress = f'{ns}/air_temperature', f'{ns}/duty', f'{ns}/progress'
    preview = f'{ns}/reference_preview'
    state = {'clients': [], 'bad': [], 'next': 800}

    def make(ctx):
        lv = LiveView(namespace=ns, context=ctx, parameter_overrides=[
            Parameter('port', value=0), Parameter('max_rate_hz', value=50.0),
            Parameter('duration_s', value=3600.0)])
        good = Client(lv.port, [air, duty, progress, '/diagnostics', preview])
        good.start()
        state['clients'].append(good)
        state['lv'] = lv
        # the plant starts once the client's subscriptions reached the graph
        lv.matched = lambda: (good.subscribed.is_set()
                              and {air, duty} <= set(lv.subscribed_topics))
        return [lv]

    def during(col, nodes, chamber_nodes):
        # bad clients at samples 800, 1600, 2400 (each in its own thread: never in the
        # executor's way), while the good client keeps receiving
        n = col.count()
        if n >= state['next'] and len(state['bad']) < 3:
            mode = ('vanish', 'stall', 'half-handshake')[len(state['bad'])]
            th = threading.Thread(target=raw_client, args=(state['lv'].port, mode),
                                  daemon=True)
            th.start()
            state['bad'].append((n, th))
            state['next'] += 800
        if n >= 3000 and len(state['clients']) == 1:   # a new client after all that
            late = Client(state['lv'].port, [air])
            late.start()
            state['clients'].append(late)

    wall0 = time.monotonic()
    col, nodes, spec = run_chamber(ChamberSpec(profile=prof, precondition=False), make, during=during,
                                   settle_s=1.5)
    wall_s = time.monotonic() - wall0
    good, late = state['clients']
    for c in (good, late):
        c.stop.set()
        c.join(10)
    for _, th in state['bad']:
        th.join(10)
    assert good.error is None, good.error
    # the graph ran to its end while the bad clients came and went
    assert col.count() == spec.samples == 3601 and len(col.duty) == 3601
    assert len(state['bad']) == 3
    # every air temperature the client decoded is the graph's sample at that stamp, and its
    # log time is that stamp
    stamps = sorted(col.samples)
    index = {k: i for i, k in enumerate(stamps)}
    got_air = good.of(air)
    assert len(got_air) >= 10
    for t, msg in got_air:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert t == stamp
        assert msg.temperature == col.samples[stamp]['air_temperature']
    # the duty (unstamped) carries the clock in force when it was published: sample k's duty
    got_duty = good.of(duty)
    assert len(got_duty) >= 10
    for t, msg in got_duty:
        assert msg.data == col.duty[index[t]], t
    # decimated: at most one air message per tick (50 Hz) of the wall time the trial took
    # (25 % and 25 messages for the tick jitter), so a slow machine does not fail it, and
    # never more than the samples; but some arrive after each bad client
    assert len(got_air) <= min(50.0 * wall_s * 1.25 + 25, spec.samples)
    last_air_s = max(t for t, _ in got_air) / 1e9
    first_bad_s = stamps[state['bad'][0][0]] / 1e9
    assert last_air_s > first_bad_s
    assert last_air_s >= 3000.0
    # the progress channel: JSON, fraction of the 2-h trial at the clock
    prog = good.of(progress)
    assert prog and all(p['fraction'] == pytest.approx(p['chamber_time_s'] / 3600.0)
                        for _, p in prog)
    # the server still served a new client after all that
    assert late.error is None and late.server_info['capabilities'] == ['time']
    late_air = late.of(air)
    assert late_air and all(m.temperature == col.samples[t]['air_temperature']
                            for t, m in late_air)
    # reference_preview (live only, not recorded) decoded with its advertised schema (our
    # message type, a float64 array): the profile ahead of its stamp, 121 values 10 s apart
    from peltier_chamber.core.profiles import load_profile
    trace = load_profile(prof)
    got_preview = good.of(preview)
    assert len(got_preview) >= 10
    for t, msg in got_preview:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert t == stamp and stamp in col.samples and msg.step_s == 10.0
        ahead = np.minimum(stamp / 1e9 + 10.0 * np.arange(121), trace.duration_s)
        assert np.array_equal(np.asarray(msg.temperature_c), trace.at(ahead)), stamp
    # /diagnostics decoded with its advertised schema (nested arrays): every node reports
    names = {s.name for _, d in good.of('/diagnostics') for s in d.status}
    assert {f'{ns}/plant_sim', f'{ns}/air_loop', f'{ns}/live_view'} <= names


def test_port_in_use_is_a_clear_error():
    import rclpy
    from peltier_chamber.core.errors import ConfigError
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    s.listen(1)
    port = s.getsockname()[1]
    try:
        with pytest.raises(ConfigError, match=f'cannot serve on 127.0.0.1:{port}'):
            LiveView(context=ctx, parameter_overrides=[Parameter('port', value=port)])
    finally:
        s.close()
        rclpy.try_shutdown(context=ctx)


def test_layout_file_is_the_generated_layout_and_names_only_served_fields():
    """config/foxglove/chamber_layout.json is chamber_layout('/chamber') (regenerate it with
    ``python -c "from peltier_chamber.nodes.live_view import layout_json; print(layout_json(),
    end='')" > config/foxglove/chamber_layout.json``); every path it plots is a field of a
    topic the live view serves (and a bag records), or of the layout's own script."""
    from pathlib import Path
    from peltier_chamber.nodes.live_view import layout_json
    from peltier_chamber.nodes.topics import TOPICS
    path = Path(__file__).resolve().parents[2] / 'config' / 'foxglove' / 'chamber_layout.json'
    assert path.read_text() == layout_json('/chamber')
    layout = json.loads(path.read_text())
    paths = []

    def walk(x):
        if isinstance(x, dict):
            for k, v in x.items():
                if k in ('value', 'path', 'topicPath', 'topicToRender') and isinstance(v, str):
                    paths.append(v)
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
    walk(layout['content'])
    assert len(paths) >= 18
    types = {('/chamber/' + n if not n.startswith('/') else n): t.msg_class
             for n, t in TOPICS.items()}
    script = layout['userScripts']['tracking_error']['sourceCode']
    for p in paths:
        if p.startswith('/foxglove_script/'):
            topic, _, field = p.partition('.')
            assert f'export const output = "{topic}"' in script and field in script, p
            continue
        topic, _, field = p.partition('.')
        if topic == '/chamber/progress':
            from peltier_chamber.nodes.live_view import PROGRESS_SCHEMA
            assert not field or field in PROGRESS_SCHEMA['properties'], p
            continue
        if topic == '/chamber/alarms':
            assert field == 'data'
            continue
        assert topic in types, p
        if field:
            first = field.split('.')[0].split('[')[0]         # temperature_c[:]: the array
            assert first in types[topic].get_fields_and_field_types(), p
    # every input of the script is served too
    assert 'inputs = ["/chamber/air_loop/state"]' in script


def test_several_chambers_on_one_server():
    """namespaces ['/a', '/b']: every topic of each chamber, each with its own <ns>/clock, and
    the shared /diagnostics once."""
    import rclpy
    from websockets.sync.client import connect
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    lv = None
    try:
        lv = LiveView(context=ctx, parameter_overrides=[
            Parameter('port', value=0), Parameter('namespaces', value=['/a', 'b'])])
        with connect(f'ws://127.0.0.1:{lv.port}', subprotocols=[SUBPROTOCOL],
                     open_timeout=10) as ws:
            adv = {}
            while 'advertise' not in adv:
                d = json.loads(ws.recv(timeout=10))
                adv[d['op']] = d
        topics = sorted(c['topic'] for c in adv['advertise']['channels'])
        for ns in ('/a', '/b'):
            for rel in ('air_temperature', 'duty', 'face_loop/state', 'clock', 'alarms',
                        'progress', 'trial_complete'):
                assert f'{ns}/{rel}' in topics
        assert topics.count('/diagnostics') == 1 and '/clock' not in topics
        from peltier_chamber.nodes.topics import TOPICS
        per_chamber = sum(not n.startswith('/') for n in TOPICS) + 2   # + clock, progress
        assert len(topics) == 2 * per_chamber + 1                       # + /diagnostics
    finally:
        if lv is not None:
            lv.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('text, expected', [
    ('', ('127.0.0.1', 8765)), (None, ('127.0.0.1', 8765)), ('localhost', ('localhost', 8765)),
    (':9000', ('127.0.0.1', 9000)), ('0.0.0.0:0', ('0.0.0.0', 0)), ('[::1]', ('::1', 8765)),
    ('[::]:8766', ('::', 8766)),
])
def test_parse_host_port(text, expected):
    from peltier_chamber.nodes.live_view import parse_host_port
    assert parse_host_port(text) == expected


@pytest.mark.parametrize('text, why', [
    ('host:port', 'integer in 0..65535'), ('h:70000', 'integer in 0..65535'),
    ('::1:8765', 'in brackets'), ('[::1', 'IPV6'),
])
def test_parse_host_port_refuses_naming_the_option(text, why):
    from peltier_chamber.core.errors import ConfigError
    from peltier_chamber.nodes.live_view import parse_host_port
    with pytest.raises(ConfigError, match=f'--foxglove .*{why}'):
        parse_host_port(text)
