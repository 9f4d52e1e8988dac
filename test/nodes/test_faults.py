"""The fault catalogue (``docs/unattended.md``): faults injected into a running simulated trial
and the graph's answer to each: zero duty and a fault flag where it applies, ERROR / WARN on
``/diagnostics``, and what resumes.

One lockstep trial in one process carries the sensor faults, the backward clock jump, the
out-of-range parameters and the malformed profiles, one phase after the other (module fixture);
one trial with one process per node carries the node kills. Each test asserts one row of the
table. Behaviour found wrong gets an ``xfail(strict=True)`` test stating what is right (it
fails loudly once fixed, so the table is updated); none is open today.

The measurement checks run with the loops' defaults (``core/control/cascade.py``
``AIR_PLAUSIBILITY``): the air is stuck after 300 s of bit-identical readings and a reading
more than 2 degC per second from the last valid one is rejected.
"""
import math
import os
import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Temperature

from peltier_chamber_msgs.msg import LoopState
from peltier_chamber_msgs.srv import LoadProfile

from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber, ProcessChamber
from peltier_chamber.nodes.common import CLOCK_QOS, DATA_QOS, Diagnostics, make_executor
from peltier_chamber.nodes.topics import from_stamp
from test.nodes.graph_helpers import isolated_env, write_profile

LEVEL = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
MAX_AGE_S = 5.0                # the loops' default max_age_s
AIR_STUCK_AFTER_S = 300.0      # air_loop's default stuck_after_s (1-s samples)
PACED = 12.0                   # 20 samples of a fault last 1.7 s: longer than a diagnostics period


class Observer(Node):
    """What an operator's tools see: loop states, sensor samples and duties by sample time,
    every diagnostic status; a 20-ms steady heartbeat ends each spin turn."""

    def __init__(self, ns: str, context) -> None:
        super().__init__('fault_observer', namespace=ns, context=context)
        self.prefix = ns.rstrip('/') + '/'
        self.clock_topic = self.prefix + 'clock'
        self.state = {'air_loop': {}, 'face_loop': {}}
        self.sensor = {'air_temperature': {}, 'cell_temperature': {}, 'reference': {}}
        self.air_seq = []             # air stamps in arrival order
        self.diags = []               # (wall, node, level, message)
        for loop in self.state:
            self.create_subscription(LoopState, f'{loop}/state',
                                     lambda m, loop=loop: self._on_state(loop, m), DATA_QOS)
        for name in self.sensor:
            self.create_subscription(Temperature, name,
                                     lambda m, name=name: self._on_sensor(name, m), DATA_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.loader = self.create_client(LoadProfile, 'reference_player/load_profile')
        self._wake = []
        self.create_timer(0.02, self._beat, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _beat(self):
        wake, self._wake = self._wake, []
        for f in wake:
            if not f.done():
                f.set_result(True)

    def wake(self):
        f = Future()
        self._wake.append(f)
        return f

    def _on_state(self, loop, m):
        self.state[loop][from_stamp(m.header.stamp)] = (m.fault, m.output, m.fault_reason)

    def _on_sensor(self, name, m):
        t = from_stamp(m.header.stamp)
        self.sensor[name][t] = m.temperature
        if name == 'air_temperature':
            self.air_seq.append(t)

    def _on_diag(self, m):
        for st in m.status:
            if not st.name.startswith(self.prefix):
                continue                  # another chamber's (a test elsewhere on the domain)
            self.diags.append((time.monotonic(), st.name[len(self.prefix):],
                               LEVEL[st.level[0] if isinstance(st.level, bytes) else st.level],
                               st.message))

    def last_t(self) -> float:
        """The newest sample either loop computed."""
        return max([max(s) for s in self.state.values() if s] or [-1.0])

    def last_air_t(self) -> float:
        """The newest air reading plant_sim published."""
        return self.air_seq[-1] if self.air_seq else -1.0

    def diag_since(self, wall, node, level):
        return [msg for w, n, lv, msg in self.diags if w >= wall and n == node and lv == level]


class InProcessGraph:
    def __init__(self, spec: ChamberSpec) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.ex = make_executor(self.ctx)
        self.chamber = InProcessChamber(spec.resolved(), self.ctx)
        self.nodes = {n.get_name(): n for n in self.chamber.nodes}
        self.obs = Observer(spec.namespace, self.ctx)
        for n in self.chamber.nodes + [self.obs]:
            self.ex.add_node(n)

    def spin(self, timeout_s=0.05):
        self.ex.spin_until_future_complete(self.obs.wake(), timeout_sec=timeout_s)

    def until(self, pred, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
            self.spin()

    def samples(self, n, timeout_s=60.0, by_sensor=False):
        """Spin until the loops have computed ``n`` more samples (``by_sensor``: plant_sim has
        published ``n`` more air readings: while no loop computes); returns their first time."""
        last = self.obs.last_air_t if by_sensor else self.obs.last_t
        t0 = last()
        self.until(lambda: last() >= t0 + n, timeout_s, f'{n} samples')
        return t0

    def set(self, node, **values):
        return self.nodes[node].set_parameters([Parameter(k, value=v) for k, v in values.items()])

    def close(self):
        self.chamber.destroy()
        self.obs.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def spikes(series):
    """Samples more than 5 degC above both neighbours."""
    ts = sorted(series)
    return [b for a, b, c in zip(ts, ts[1:], ts[2:])
            if series[b] - series[a] > 5.0 and series[b] - series[c] > 5.0]


def window(d, t0, t1):
    return {t: v for t, v in d.items() if t0 <= t < t1}


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    env = isolated_env()
    saved = {k: v for k, v in os.environ.items() if k.startswith('ROS_')}
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    tmp = tmp_path_factory.mktemp('faults')
    prof = write_profile(tmp / 'p.csv', [(0, 15), (600, 15), (601, 10)]
                         + [(h * 3600, 10) for h in range(1, 25)])
    # its own namespace and clock topic: a chamber of another test on the same domain is
    # neither seen nor disturbed
    # the profile starts at once: its clock is the graph's (pre-conditioning would start it
    # when the chamber settles, which the faults injected before a test move)
    spec = ChamberSpec(profile=prof, precondition=False, namespace='/fault_chamber',
                       clock_topic='/fault_chamber/clock', extra={
        # short waits for a silent peer, so that a fault's degraded samples come quickly
        'plant_sim': {'duty_timeout_s': 0.3, 'stall_timeout_s': 0.5},
        'air_loop': {'sync_timeout_s': 0.05, 'stall_timeout_s': 0.1, 'clock_hold_s': 0.3},
        'face_loop': {'sync_timeout_s': 0.05, 'stall_timeout_s': 0.1, 'clock_hold_s': 0.3}})
    g = InProcessGraph(spec)
    g.tmp = tmp
    try:
        g.until(lambda: g.obs.last_t() >= 0, 30, 'the trial to start')
        g.samples(300)                             # settle in the first hold
        yield g
    finally:
        g.close()
        for k in list(os.environ):
            if k.startswith('ROS_'):
                del os.environ[k]
        os.environ.update(saved)


def inject(g, fault, sensor, n=20, after=40, paced=PACED, by_sensor=False):
    """fault_<sensor> = fault for about n samples, then none; returns (t_on, t_off, t_end,
    wall). ``paced``: real-time factor during the fault, so that it lasts longer than the 1-s
    diagnostics period (0: as fast as the graph goes). ``by_sensor``: count the fault's
    samples by plant_sim's air readings (no loop computes during a face dropout)."""
    wall = time.monotonic()
    key = f'fault_{sensor}'
    assert g.set('plant_sim', real_time_factor=float(paced))[0].successful
    assert g.set('plant_sim', **{key: fault})[0].successful
    t_on = g.obs.last_t()
    try:
        g.samples(n, by_sensor=by_sensor)
        t_off = g.obs.last_air_t() if by_sensor else g.obs.last_t()
    finally:
        assert g.set('plant_sim', **{key: 'none'})[0].successful
        assert g.set('plant_sim', real_time_factor=0.0)[0].successful
    g.samples(after)
    return t_on, t_off, g.obs.last_t(), wall


@pytest.mark.parametrize('sensor,loop', [('air', 'air_loop'), ('face', 'face_loop')])
def test_a_nan_sensor_gives_zero_duty_a_fault_flag_and_an_error_then_resumes(graph, sensor,
                                                                               loop):
    g = graph
    t_on, t_off, t_end, wall = inject(g, 'nan', sensor)
    topic = 'air_temperature' if sensor == 'air' else 'cell_temperature'
    bad = [t for t, v in window(g.obs.sensor[topic], t_on, t_off + 5).items() if math.isnan(v)]
    assert len(bad) >= 15
    states = g.obs.state
    for t in bad:
        fault, _, reason = states[loop][t]
        assert fault and reason, (t, reason)
        assert states['face_loop'][t][1] == 0.0            # the modules get zero
    assert g.obs.diag_since(wall, loop, 'ERROR')
    # resumes: no fault after the fault's last sample, the duty moving again within 150
    # samples, |duty| <= 1. The restart picks the branch of the face reference at that sample;
    # when the reference crosses the neutral face just then (the preview turning from a
    # pre-cooling to a hold, say), the branch follows once the switching signal (30-s filter)
    # is past the 0.5-degC band, about a minute of zero duty
    face = states['face_loop']
    g.until(lambda: any(v[1] != 0.0 for t, v in face.items() if t > max(bad)), 60,
            'the duty to move again')
    t_move = min(t for t, v in face.items() if t > max(bad) and v[1] != 0.0)
    assert t_move <= max(bad) + 150, (max(bad), t_move)
    g.samples(20)
    tail = sorted(window(face, max(bad) + 5, g.obs.last_t() + 1).items())
    assert len(tail) >= 20 and not any(v[0] for _, v in tail), [x for x in tail if x[1][0]][:3]
    assert all(abs(v[1]) <= 1.0 for _, v in tail)
    # bumpless: the first duty after the fault starts from zero, no jump to a limit
    first = [states['face_loop'][t][1] for t in sorted(states['face_loop'])
             if t > max(bad)][:3]
    assert all(abs(d) < 0.5 for d in first), first


def test_a_fault_shorter_than_a_diagnostics_period_is_still_reported(graph):
    g = graph
    t_on, t_off, t_end, wall = inject(g, 'nan', 'air', n=20, after=20, paced=0.0)

    def reported():
        """The air loop's publications since the fault: an ERROR, then the current OK."""
        seen = [(lv, msg) for w, n, lv, msg in g.obs.diags if w >= wall and n == 'air_loop']
        errors = [i for i, (lv, _) in enumerate(seen) if lv == 'ERROR']
        return errors and any(lv == 'OK' for lv, _ in seen[errors[0] + 1:])
    g.until(reported, 10, 'an ERROR from air_loop, then its OK again')
    errors = g.obs.diag_since(wall, 'air_loop', 'ERROR')
    assert 'air temperature is not finite' in errors[0], errors[0]


def test_diagnostics_publish_the_worst_status_since_the_last_publication(graph):
    """The Diagnostics helper itself, on a node of its own that nothing spins (its timer never
    fires: each publication is the call below)."""
    node = Node('diag_probe', namespace='/fault_chamber', context=graph.ctx)
    try:
        d = Diagnostics(node)
        sent = []
        d._pub = type('Capture', (), {'publish': lambda self, arr: sent.extend(
            (LEVEL[s.level[0] if isinstance(s.level, bytes) else s.level], s.message)
            for s in arr.status)})()
        d.set('OK', 'running')
        d.publish()
        d.set('WARN', 'inputs late')
        d.set('ERROR', 'fault: air temperature is not finite (nan)')
        d.set('ERROR', 'fault: air temperature is not finite (nan), again')
        d.set('OK', 'running')
        d.publish()                    # the worst since the last publication, its first message
        d.publish()                    # then the current status
        d.set('WARN', 'output saturated')
        d.set('STALE', 'no input for more than 5 s of wall time')
        d.publish()                    # a WARN is an event; STALE, like OK, a state
        d.publish()
        d.set('ERROR', 'fault: clock')
        d.publish()                    # the current status is the worst: as it is
        assert sent == [('OK', 'running'),
                        ('ERROR', 'fault: air temperature is not finite (nan)'),
                        ('OK', 'running'),
                        ('WARN', 'output saturated'),
                        ('STALE', 'no input for more than 5 s of wall time'),
                        ('ERROR', 'fault: clock')]
        assert (d.level, d.message) == ('ERROR', 'fault: clock')
    finally:
        node.destroy_node()


@pytest.mark.parametrize('sensor', ['air', 'face'])
def test_a_dropped_out_sensor_gives_zero_duty_and_a_fault_then_resumes(graph, sensor):
    g = graph
    topic = 'air_temperature' if sensor == 'air' else 'cell_temperature'
    # plant_sim announces each reading it drops (sensor_dropout), so nothing waits for what
    # the missing reading stops: with every stall timeout at an hour and the plant's duty
    # timeout at its 10-min maximum for the fault,
    # a wait would hang the graph (g.samples' 60-s limit), and none is counted
    late = {n: g.nodes[n].late_samples for n in ('air_loop', 'face_loop')}
    timeouts = g.nodes['plant_sim'].duty_timeouts
    for node in ('air_loop', 'face_loop', 'plant_sim'):
        assert g.set(node, stall_timeout_s=3600.0)[0].successful
    assert g.set('plant_sim', duty_timeout_s=600.0)[0].successful
    try:
        t_on, t_off, t_end, wall = inject(g, 'dropout', sensor,
                                          n=30 if sensor == 'air' else 12, after=40,
                                          by_sensor=sensor == 'face')
    finally:
        for node, stall in (('air_loop', 0.1), ('face_loop', 0.1), ('plant_sim', 0.5)):
            assert g.set(node, stall_timeout_s=stall)[0].successful
        assert g.set('plant_sim', duty_timeout_s=0.3)[0].successful
    assert {n: g.nodes[n].late_samples for n in late} == late
    got = window(g.obs.sensor[topic], t_on, t_end)
    missing = [t for t in np.arange(t_on + 1, t_end) if t not in got]
    assert len(missing) >= 5                                   # nothing was published
    face = g.obs.state['face_loop']
    dropped = g.nodes['plant_sim'].duty_timeouts - timeouts
    if sensor == 'face':
        # the face loop's trigger is the face sample: no computation, no duty; plant_sim
        # applies 0 at once for each (a duty timeout each, counted) and warns; the air loop
        # computes none of those samples either (whatever order its messages came in)
        assert not [t for t in missing if t in face]
        assert not [t for t in missing if t in g.obs.state['air_loop']]
        assert dropped >= len(missing)
        assert g.obs.diag_since(wall, 'plant_sim', 'WARN')
    else:
        # the outer loop has no trigger: the face loop holds the last face reference until it
        # is older than max_age_s (5 s), then faults with zero duty
        stale = [t for t in missing if t in face and t > missing[0] + MAX_AGE_S]
        assert stale and all(face[t][0] and face[t][1] == 0.0 for t in stale)
        assert g.obs.diag_since(wall, 'face_loop', 'ERROR')
        assert dropped == 0                # every dropped air sample still got its duty
    tail = sorted(window(face, t_end - 20, t_end + 1).items())
    assert tail and not any(v[0] for _, v in tail)


@pytest.mark.parametrize('sensor', ['air', 'face'])
def test_a_stuck_sensor_repeats_its_value_and_the_duty_stays_bounded(graph, sensor):
    g = graph
    topic = 'air_temperature' if sensor == 'air' else 'cell_temperature'
    t_on, t_off, t_end, wall = inject(g, 'stuck', sensor, n=30)
    vals = [v for _, v in sorted(window(g.obs.sensor[topic], t_on + 2, t_off - 2).items())]
    assert len(vals) >= 20 and len(set(vals)) == 1              # the same reading each sample
    face = g.obs.state['face_loop']
    assert all(abs(v[1]) <= 1.0 and math.isfinite(v[1]) for v in face.values())
    g.stuck = (sensor, t_on, t_off, wall)


def test_a_stuck_sensor_is_flagged(graph):
    g = graph
    t_on, t_off, t_end, wall = inject(g, 'stuck', 'air', n=int(AIR_STUCK_AFTER_S) + 30,
                                      after=40, paced=0.0)
    air = g.obs.sensor['air_temperature']
    state, face = g.obs.state['air_loop'], g.obs.state['face_loop']
    flagged = sorted(t for t, v in window(state, t_on - 5, t_end + 1).items() if v[0])
    assert flagged, 'no stuck fault'
    first, value = flagged[0], air[flagged[0]]
    start = first                  # the first reading of the run (the last one before the fault)
    while air.get(start - 1) == value:
        start -= 1
    assert all(air[t] == value for t in np.arange(start, first + 1))
    # held 301 s > 300 s: the 302nd identical reading is the first fault
    assert first == start + AIR_STUCK_AFTER_S + 1, (start, first)
    assert 'air temperature stuck' in state[first][2], state[first]
    # every later stuck reading is a fault with zero duty, up to the first changed reading
    changed = min(t for t in air if t > first and air[t] != value)
    assert flagged[-1] == changed - 1 and len(flagged) == changed - first
    assert all(face[t][0] and face[t][1] == 0.0 for t in flagged)
    # ... which is valid again: control resumes from zero duty (bumpless, no fault after)
    assert not state[changed][0]
    after = sorted(window(face, changed, t_end + 1).items())
    assert after and not any(v[0] for _, v in after)
    assert all(abs(v[1]) < 0.5 for _, v in after[:3]), after[:3]


def test_an_air_spike_is_one_sample_and_the_loop_recovers(graph):
    g = graph
    t_on, t_off, t_end, wall = inject(g, 'spike', 'air', n=5, after=120)
    air = window(g.obs.sensor['air_temperature'], t_on - 1, t_end)
    high = spikes(air)
    assert len(high) == 1                                       # one reading, 10 degC high
    face = g.obs.state['face_loop']
    assert all(abs(v[1]) <= 1.0 for v in window(face, t_on, t_end).values())
    late = [air[t] for t in air if t > high[0] + 60]
    assert late and not spikes(window(air, high[0] + 1, t_end))   # no second spike
    assert all(v[0] is False for v in window(face, high[0] + 5, t_end).values())


def test_an_air_spike_is_rejected_as_a_fault_sample(graph):
    g = graph
    t_on, t_off, t_end, wall = inject(g, 'spike', 'air', n=5, after=20)
    air = window(g.obs.sensor['air_temperature'], t_on - 1, t_end)
    t = spikes(air)[0]
    state, face = g.obs.state['air_loop'], g.obs.state['face_loop']
    fault, _, reason = state[t]
    assert fault and 'air temperature implausible' in reason, reason    # flagged, not acted on
    # one bad sample: that sample's duty is zero, the loop carries on from the next one
    faulted = [s for s, v in window(state, t_on - 1, t_end).items() if v[0]]
    assert faulted == [t]
    assert face[t][0] and face[t][1] == 0.0
    nxt = sorted(s for s in face if s > t)[:3]
    assert not any(face[s][0] for s in nxt) and all(abs(face[s][1]) < 0.5 for s in nxt)


def test_a_clock_jump_backwards_zeroes_the_output_with_an_error_then_resumes(graph):
    g = graph
    wall = time.monotonic()
    assert g.set('plant_sim', real_time_factor=PACED)[0].successful
    t0 = g.obs.last_t()
    pub = g.obs.create_publisher(ClockMsg, g.obs.clock_topic, CLOCK_QOS)
    msg = ClockMsg()
    msg.clock.sec = int(max(t0 - 300, 1))
    g.until(lambda: pub.get_subscription_count() >= 2, 10, 'clock subscribers')
    pub.publish(msg)
    g.samples(25)                    # the second publisher stays about 2 s
    g.obs.destroy_publisher(pub)
    g.samples(30)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and g.nodes['air_loop'].clock_fault:
        g.spin()
    g.samples(30)
    assert g.set('plant_sim', real_time_factor=0.0)[0].successful
    t_end = g.obs.last_t()
    face = g.obs.state['face_loop']
    hit = {t: v for t, v in window(face, t0, t_end).items() if v[0]}
    assert hit and all(v[1] == 0.0 for v in hit.values())
    assert any('backwards' in v[2] or 'publishers' in v[2] for v in hit.values())
    errors = (g.obs.diag_since(wall, 'air_loop', 'ERROR')
              + g.obs.diag_since(wall, 'face_loop', 'ERROR'))
    assert any('backwards' in m or 'publishers' in m for m in errors), errors
    tail = sorted(window(face, t_end - 20, t_end + 1).items())
    assert tail and not any(v[0] for _, v in tail)              # resumed
    # the reference player publishes each sample once: nothing for the jump
    ref = g.obs.sensor['reference']
    assert all(t > t0 - 300 + 1 or t < t0 - 300 - 1 for t in window(ref, t0, t_end))


def out_of_range_values(desc):
    """Values outside a parameter's descriptor range, and NaN."""
    out = [math.nan, math.inf]
    for r in list(desc.floating_point_range) + list(desc.integer_range):
        span = max(abs(r.to_value - r.from_value), 1.0)
        out += [r.from_value - 0.5 * span - 1.0, r.to_value + 0.5 * span + 1.0]
    return out


@pytest.mark.parametrize('loop', ['air_loop', 'face_loop'])
def test_every_loop_parameter_out_of_range_is_refused_with_a_reason(graph, loop):
    g = graph
    node = g.nodes[loop]
    names = sorted(n for n in node._parameters if n not in ('use_sim_time', 'controller_set'))
    checked = 0
    for name in names:
        desc = node.describe_parameter(name)
        before = node.get_parameter(name).value
        if not isinstance(before, float):
            continue
        values = out_of_range_values(desc) if not desc.read_only else [before * 1.5 + 1.0]
        for v in values:
            res = node.set_parameters([Parameter(name, value=float(v))])[0]
            assert not res.successful and res.reason, (name, v)
            after = node.get_parameter(name).value
            assert after == before or (math.isnan(after) and math.isnan(before)), (name, v)
            checked += 1
    assert checked >= (40 if loop == 'face_loop' else 20)
    # an unknown controller set is refused too
    res = node.set_parameters([Parameter('controller_set', value='no-such-set')])[0]
    assert not res.successful and 'no-such-set' in res.reason
    # and the loop still runs, unfaulted
    g.samples(20)
    t_end = g.obs.last_t()
    tail = sorted(window(g.obs.state[loop], t_end - 20, t_end + 1).items())
    assert tail and not any(v[0] for _, v in tail)


def call(g, req, timeout_s=10.0):
    fut = g.obs.loader.call_async(req)
    g.until(fut.done, timeout_s, 'load_profile response')
    return fut.result()


def test_a_malformed_profile_is_refused_and_the_trial_plays_on(graph):
    g = graph
    tmp = g.tmp
    cases = {}
    (tmp / 'text.csv').write_text('time_s,temperature_c\n0,5\n60,abc\n')
    cases['text.csv:3'] = str(tmp / 'text.csv')
    (tmp / 'hot.csv').write_text('time_s,temperature_c\n0,5\n60,250\n')
    cases['hot.csv:3'] = str(tmp / 'hot.csv')
    (tmp / 'back.csv').write_text('time_s,temperature_c\n0,5\n60,6\n30,7\n')
    cases['back.csv'] = str(tmp / 'back.csv')
    cases['missing.csv'] = str(tmp / 'missing.csv')
    (tmp / 'empty.csv').write_text('')
    cases['empty.csv'] = str(tmp / 'empty.csv')
    player = g.nodes['reference_player']
    source = player.playback.profile.source
    t0 = g.obs.last_t()
    for needle, path in cases.items():
        res = call(g, LoadProfile.Request(path=path, interpolation='', start_now=True))
        assert not res.success and needle in res.message, (needle, res.message)
        assert player.playback.profile.source == source
    res = call(g, LoadProfile.Request(path=cases['hot.csv:3'], interpolation='cubic',
                                      start_now=True))
    assert not res.success
    g.samples(20)
    ref = window(g.obs.sensor['reference'], t0, g.obs.last_t())
    assert len(ref) >= 20                                          # the trace plays on
    assert ref == {t: 15.0 if t <= 600 else 10.0 for t in ref}


# --- node kills, one process per node ------------------------------------------------------------
class ProcessGraph:
    """A chamber with one process per node (recorder included) and an observer here."""

    def __init__(self, spec):
        self.chamber = ProcessChamber(spec.resolved())
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.ex = make_executor(self.ctx)
        self.obs = Observer(spec.namespace, self.ctx)
        self.ex.add_node(self.obs)
        self.restarts = 0

    spin = InProcessGraph.spin
    samples = InProcessGraph.samples

    def until(self, pred, timeout_s, what):
        try:
            InProcessGraph.until(self, pred, timeout_s, what)
        except AssertionError as e:          # say what the graph looked like
            raise AssertionError(f'{e}; {self.describe()}') from None

    def describe(self) -> str:
        procs = ', '.join(f'{p.args[3]}: ' + ('running' if p.poll() is None else
                                              f'exited {p.returncode}')
                          for p in self.chamber.procs)
        seen = sorted(f'{ns.rstrip("/")}/{n}'
                      for n, ns in self.obs.get_node_names_and_namespaces())
        pubs = {t: self.obs.count_publishers(t) for t in
                ('cell_reference', 'air_loop/state', 'reference_preview')}
        logs = ''.join(f'\n--- {f.name}:\n' + f.read_text()[-2000:]
                       for f in sorted(self.tmp.glob('restart-*.log')))
        return f'processes: {procs}; nodes seen: {seen}; publishers: {pubs}{logs}'

    def proc(self, name):
        return next(p for p in self.chamber.procs if p.args[3] == name)

    def kill(self, name):
        p = self.proc(name)
        p.send_signal(signal.SIGKILL)
        p.wait(10)

    def restart(self, name, *extra):
        i = next(i for i, p in enumerate(self.chamber.procs) if p.args[3] == name)
        old = self.chamber.procs[i]
        self.restarts += 1
        log = self.tmp / f'restart-{self.restarts}-{name}.log'     # what it said, on failure
        with open(log, 'w') as out:                                 # same env
            self.chamber.procs[i] = subprocess.Popen(list(old.args) + list(extra), stdout=out,
                                                     stderr=subprocess.STDOUT)

    def close(self):
        self.chamber.stop()
        self.obs.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def procs(tmp_path_factory):
    env = isolated_env()
    saved = {k: v for k, v in os.environ.items() if k.startswith('ROS_')}
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    tmp = tmp_path_factory.mktemp('kills')
    prof = write_profile(tmp / 'p.csv', [(h * 3600, 12) for h in range(25)])
    spec = ChamberSpec(profile=prof, precondition=False, bag=str(tmp / 'bag'),
                       log_level='warn', namespace='/kill_chamber',
                       clock_topic='/kill_chamber/clock', extra={
        # a SIGKILLed node's publisher stays discovered for a while (its lease): short waits
        # for a silent peer, so that the degraded samples come before the lease ends
        'plant_sim': {'duty_timeout_s': 0.5, 'stall_timeout_s': 1.0, 'real_time_factor': 100.0},
        'air_loop': {'sync_timeout_s': 0.1, 'stall_timeout_s': 0.3},
        'face_loop': {'sync_timeout_s': 0.1, 'stall_timeout_s': 0.3}})
    g = ProcessGraph(spec)
    g.tmp = tmp
    try:
        # every series the tests read, not only the newest loop state: the observer's
        # subscription to one process's topic can match seconds after the others (DDS
        # discovery), and a kill test then finds nothing of the node it killed
        series = (*g.obs.state.values(), *g.obs.sensor.values())
        g.until(lambda: all(s and max(s) >= 60 for s in series), 120,
                'the trial to run, every loop state and sensor seen past 60 s')
        yield g
    finally:
        g.close()
        for k in list(os.environ):
            if k.startswith('ROS_'):
                del os.environ[k]
        os.environ.update(saved)


def catch_up(g, s=0.5):
    """The graph runs on between tests: take what is queued so last_t() is current."""
    end = time.monotonic() + s
    g.until(lambda: time.monotonic() > end, s + 5, 'the observer to catch up')


def kill_and_restart(g, name, gone, what, timeout_s=120.0):
    """Kill ``name``, spin until ``gone(t_kill, wall)`` holds (a condition on what the observer
    has seen, so the wait is counted in samples, not in wall time: a slow machine only waits
    longer), restart it. Returns (wall, t_kill, t_back): the observer's newest sample at the kill and
    at the restart."""
    catch_up(g)
    wall = time.monotonic()
    t_kill = g.obs.last_t()
    g.kill(name)
    g.until(lambda: gone(t_kill, wall), timeout_s, what)
    t_back = g.obs.last_t()
    g.restart(name)
    return wall, t_kill, t_back


def faulted_after(series, t0):
    return [t for t, v in series.items() if t > t0 and v[0]]


# the topic each outer node publishes every sample: its last stamp is when it died
LAST_OUTPUT = {'reference_player': lambda obs: obs.sensor['reference'],
               'air_loop': lambda obs: obs.state['air_loop']}


@pytest.mark.parametrize('name,loop', [('air_loop', 'face_loop'), ('reference_player',
                                                                    'air_loop')])
def test_a_killed_outer_node_zeroes_the_duty_and_the_graph_resumes_on_restart(procs, name,
                                                                                loop):
    g = procs
    face = g.obs.state['face_loop']
    flagged = g.obs.state[loop]            # the loop that lost its input flags the fault
    wall, t_kill, t_back = kill_and_restart(
        g, name, lambda t0, w: (len(faulted_after(face, t0)) >= 15
                                and g.obs.diag_since(w, loop, 'ERROR')),
        f'15 faulted face-loop samples and an ERROR after killing {name}')
    t_dead = max(t for t in LAST_OUTPUT[name](g.obs) if t <= t_back)
    first = min(faulted_after(flagged, t_kill), default=math.inf)
    # held while younger than max_age_s, then flagged; the observer may have lost the last few
    # samples the killed process published (a reliable writer that dies cannot resend to a
    # reader that lags), so its t_dead is a lower bound of the true one
    assert t_dead + MAX_AGE_S <= first <= t_dead + MAX_AGE_S + 20, (t_dead, first)
    assert 'not finite' in flagged[first][2] or 'stale' in flagged[first][2], flagged[first]
    gone = window(face, first + 1, t_back)
    assert len(gone) >= 5                            # the face loop kept computing
    assert all(v[1] == 0.0 for v in gone.values()), sorted(gone.items())[:3]    # zero duty
    assert all(flagged[t][0] for t in gone if t in flagged)
    assert g.obs.diag_since(wall, loop, 'ERROR')
    g.until(lambda: any(not v[0] for t, v in face.items() if t > t_back + 5), 60,
            f'control to resume after {name} restarted')
    t_ok = min(t for t, v in face.items() if t > t_back and not v[0])
    g.samples(20)
    tail = window(face, t_ok, g.obs.last_t())
    assert not any(v[0] for v in tail.values())
    first = [face[t][1] for t in sorted(tail)][:3]
    assert all(abs(d) < 0.5 for d in first), first              # from zero, no bump


def test_a_killed_face_loop_gives_zero_duty_by_the_plant_timeout_then_resumes(procs):
    g = procs
    wall, t_kill, t_back = kill_and_restart(
        g, 'face_loop', lambda t0, w: g.obs.diag_since(w, 'plant_sim', 'WARN'),
        'the duty-timeout warning of plant_sim')          # duty timeout: 0 applied
    face = g.obs.state['face_loop']
    g.until(lambda: any(t > t_back + 5 for t in face), 60, 'face_loop back')
    g.samples(60)              # its first samples can still see the outer loop's fault
    tail = window(face, g.obs.last_t() - 15, g.obs.last_t() + 1)
    assert tail and not any(v[0] for v in tail.values())


def test_a_killed_recorder_does_not_disturb_control(procs):
    g = procs
    catch_up(g)
    t0 = g.obs.last_t()
    g.kill('recorder')
    g.samples(60)
    face = window(g.obs.state['face_loop'], t0, g.obs.last_t())
    assert len(face) >= 55 and not any(v[0] for v in face.values()), \
        (t0, sorted((t, v) for t, v in face.items() if v[0])[:5])
    parts = sorted((g.tmp / 'bag').glob('part_*'))
    assert parts                                                # what was closed stays


def test_a_recorder_restarted_with_append_adds_parts_to_the_folder(procs):
    g = procs
    bag = g.tmp / 'bag'
    before = {p.name for p in bag.glob('part_*')}
    if g.proc('recorder').poll() is None:
        g.kill('recorder')
    # the same command again refuses the non-empty folder (and changes nothing) ...
    g.restart('recorder')
    g.until(lambda: g.proc('recorder').poll() is not None, 60, 'the refusal')
    assert g.proc('recorder').returncode != 0
    assert {p.name for p in bag.glob('part_*')} == before
    # ... with append:=true it continues the folder after its last part
    g.restart('recorder', '-p', 'append:=true')

    def new_parts():
        return sorted({p.name for p in bag.glob('part_*')} - before)
    g.until(lambda: new_parts() or g.proc('recorder').poll() is not None, 60, 'a new part')
    assert g.proc('recorder').poll() is None
    assert new_parts()[0] > max(before)
