"""alarm_node on a running simulated chamber (lockstep, isolated domain): the events it raises
are those of the core monitor replayed on the samples the graph published, and they reach the
``alarms`` topic, ``alarms.jsonl``, ``/diagnostics`` and the ``--on-alarm`` command."""
import json
import math
import sys
import time
from dataclasses import replace

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Temperature
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from peltier_chamber.core.alarms import AlarmEvent, AlarmMonitor, AlarmParams, read_alarms
from peltier_chamber.nodes.alarm_node import (ALARMS_QOS, AlarmNode, alarm_params_from,
                                              read_loop_state, read_temperature)
from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber
from peltier_chamber.nodes.trial import run_graph
from peltier_chamber.nodes.common import make_executor
from peltier_chamber.nodes.tap import tap_qos
from peltier_chamber.nodes.topics import DIAGNOSTICS_QOS, LATCHED_QOS, to_ns
from peltier_chamber_msgs.msg import LoopState
from std_msgs.msg import Bool
from test.nodes.graph_helpers import isolated_env, write_profile


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    for k, v in isolated_env().items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)


class Collector:
    """What the graph published, by stamp, with plain subscriptions (an independent copy; deep
    reliable queues, so a loaded machine does not make it miss samples)."""

    def __init__(self, ctx, ns='/chamber'):
        self.node = rclpy.create_node('collector', namespace=ns, context=ctx)
        self.samples = {}          # stamp ns -> {topic: value}
        self.n_air = 0
        self.duty = []
        self.alarms = []
        self.diag = []
        self.complete = False
        n = self.node
        q = tap_qos()
        for name in ('reference', 'air_temperature'):
            n.create_subscription(Temperature, name, self._temp(name), q)
        for name in ('air_loop/state', 'face_loop/state'):
            n.create_subscription(LoopState, name, self._state(name), q)
        n.create_subscription(Float64, 'duty', lambda m: self.duty.append(m.data), q)
        n.create_subscription(String, 'alarms', lambda m: self.alarms.append(m.data),
                              ALARMS_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._diag, DIAGNOSTICS_QOS)
        n.create_subscription(Bool, 'trial_complete',
                              lambda m: setattr(self, 'complete', self.complete or m.data),
                              LATCHED_QOS)
        self.start = n.create_client(Trigger, 'plant_sim/start')
        self.diag_pub = n.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)

    def _rec(self, stamp):
        return self.samples.setdefault(to_ns(stamp), {})

    # the first message of a topic for a stamp counts (a loop that timed out on a loaded machine
    # may publish a sample twice), as in the alarm node
    def _temp(self, name):
        def on(m):
            rec = self._rec(m.header.stamp)
            if name not in rec:
                self.n_air += name == 'air_temperature'
                rec[name] = m.temperature
        return on

    def _state(self, name):
        def on(m):
            self._rec(m.header.stamp).setdefault(name, (m.output, m.fault))
        return on

    def _diag(self, m):
        for s in m.status:
            self.diag.append((s.name, s.level, s.message))

    def count(self):
        return self.n_air


def run_chamber(spec, make_nodes, *, during=None, timeout_s=300.0, settle_s=0.5,
                caught_up=None):
    """Run ``spec`` in one executor with the nodes ``make_nodes(ctx)`` returns, to the end of
    its trial (plant started only once every node is discovered); ``during(collector, nodes,
    chamber_nodes)`` is called every executor turn; at the end the executor spins for
    ``settle_s`` and until ``caught_up(nodes)`` (the nodes under test have read everything).
    Returns (collector, nodes, spec) after destroying every node."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx)
    spec = replace(spec.resolved(), log_level='warn',
                   extra={**spec.extra, 'plant_sim': {**spec.extra.get('plant_sim', {}),
                                                      'autostart': False}})
    chamber = col = None
    nodes = []
    try:
        chamber = InProcessChamber(spec, ctx)
        col = Collector(ctx, spec.namespace)
        nodes = make_nodes(ctx)
        for n in chamber.nodes + [col.node] + nodes:
            ex.add_node(n)

        def spin(dt=0.02):
            ex.spin_once(timeout_sec=dt)
        deadline = time.monotonic() + 30
        while not (col.start.service_is_ready()
                   and all(getattr(n, 'matched', lambda: True)() for n in nodes)):
            assert time.monotonic() < deadline, 'graph not discovered'
            spin()
        time.sleep(0.2)     # discovery of the reverse direction (publishers to our readers)
        col.start.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout_s
        while not (col.complete and col.count() >= spec.samples):
            assert time.monotonic() < deadline, f'trial not done: {col.count()} samples'
            spin()
            if during is not None:
                during(col, nodes, chamber.nodes)
        end = time.monotonic() + settle_s
        deadline = time.monotonic() + 60
        while time.monotonic() < end or (caught_up is not None and not caught_up(nodes)):
            assert time.monotonic() < deadline, 'the nodes under test did not catch up'
            spin(0.01)
            if during is not None:
                during(col, nodes, chamber.nodes)
        return col, nodes, spec
    finally:
        for n in nodes:
            n.destroy_node()
        if col is not None:
            col.node.destroy_node()
        if chamber is not None:
            chamber.destroy()
        rclpy.try_shutdown(context=ctx)


def test_cdr_readers_equal_rclpy():
    for frame in ('', 'a', 'abc', 'chamber_air', 'x' * 13):
        m = Temperature(temperature=-3.25e-3, variance=0.5)
        m.header.stamp.sec, m.header.stamp.nanosec = 123, 456789
        m.header.frame_id = frame
        assert read_temperature(serialize_message(m)) == (123_000_456_789, -3.25e-3)
        for loop, branch, reason in (('C_T', 'heating', ''), ('C_Dc', 'cooling', 'nan air'),
                                     ('C_Dh', 'heat', 'stale: 5.1 s')):
            for fault in (False, True):
                s = LoopState(loop=loop, branch=branch, reference=1.0, measurement=2.0,
                              prediction=3.0, p_term=4.0, i_term=5.0, d_term=6.0,
                              output_unclipped=7.0, output=-0.625, saturated=True,
                              fault=fault, fault_reason=reason)
                s.header = m.header
                assert read_loop_state(serialize_message(s)) == (123_000_456_789, -0.625,
                                                                 fault)


def test_alarms_on_a_running_chamber(tmp_path):
    # 20 degC (the ambient: the air sits there) for 10 min, then a step to 26 degC: the air cannot
    # follow within a minute (dead time and a time constant of minutes), so the deviation
    # alarm is raised 60 s after the step whatever the controller does next; an air sensor
    # fault injected for ~100 samples, a link report from a hardware-like node. The paper's pure
    # cascade: the preview would start heating minutes ahead of the step (the reference ahead
    # is known), so the excursion would begin before it
    prof = write_profile(tmp_path / 'p.csv', [(0, 20.0), (600, 20.0), (601, 26.0),
                                              (1800, 26.0)])
    got = tmp_path / 'on_alarm.jsonl'
    writer = ('import json, os, sys; d = json.load(sys.stdin); '
              'open(sys.argv[1], "a").write(json.dumps([d, os.environ["ALARM_ID"]]) + "\\n")')
    params = {'deviation_c': 2.0, 'deviation_hold_s': 60.0, 'deviation_clear_band_c': 0.1,
              'clear_hold_s': 30.0, 'fault_hold_s': 3.0, 'saturation_hold_s': 30.0,
              'alarms_file': str(tmp_path / 'trial' / 'alarms.jsonl'),
              'on_alarm': f'{sys.executable} -c \'{writer}\' {got}',
              'on_alarm_min_interval_s': 0.0, 'stale_after_s': 30.0}
    # the injections are keyed on the samples seen so far, each lasting a number of samples
    # from when it began (an executor turn may cover several samples)
    state = {'fault_at': None, 'fault_done': False, 'lost_at': None, 'up': False}

    def make(ctx):
        return [AlarmNode(namespace='/chamber', context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])]

    def link_report(col, value):
        st = DiagnosticStatus(level=DiagnosticStatus.ERROR, name='/chamber/hw',
                              values=[KeyValue(key='link', value=value)])
        col.diag_pub.publish(DiagnosticArray(status=[st]))

    def during(col, nodes, chamber_nodes):
        n = col.count()
        plant = next(x for x in chamber_nodes if x.get_name() == 'plant_sim')
        if state['fault_at'] is None and n >= 1200:
            plant.set_parameters([Parameter('fault_air', value='nan')])
            state['fault_at'] = n
        elif state['fault_at'] is not None and not state['fault_done'] \
                and n >= state['fault_at'] + 100:
            plant.set_parameters([Parameter('fault_air', value='none')])
            state['fault_done'] = True
        # a hardware-style link report in the fault-free part
        # (once the alarm node's /diagnostics reader has matched the report's publisher)
        if state['lost_at'] is None and n >= 300 and col.diag_pub.get_subscription_count() >= 2:
            link_report(col, 'lost')
            state['lost_at'] = n
        elif state['lost_at'] is not None and not state['up'] and n >= state['lost_at'] + 50:
            link_report(col, 'up')
            state['up'] = True

    # caught up: the node has evaluated the last sample and its command worker has handled
    # every event (the command runs in a worker thread; on a loaded machine the last ones can
    # still be running when the trial ends)
    col, nodes, spec = run_chamber(
        # (the player's plan off: this test's replay has no infeasible_ahead input; that flag
        # is checked against the plan in test_recorder)
        ChamberSpec(profile=prof, preview=False, precondition=False,
                    extra={'reference_player': {'infeasible_ahead_s': 0.0}}), make, during=during,
        caught_up=lambda nodes: nodes[0].monitor.t_s == 1800.0 and nodes[0].sink.idle())
    node = nodes[0]
    assert col.count() == spec.samples == 1801
    # the air starts on its reference (20 degC, the ambient): the start blocking ends at once
    assert (node.monitor.armed_at_s, node.monitor.armed_in_band) == (0.0, True)
    assert all(len(r) == 4 for r in col.samples.values()) and len(col.duty) == 1801
    # 1. replay: the core monitor on the samples the graph published gives the same events
    #    (the link report is not in the samples: compare everything else)
    mon = AlarmMonitor(alarm_params_from(params), namespace='/chamber')
    expected = []
    for k in sorted(col.samples):
        r = col.samples[k]
        air_state, face_state = r.get('air_loop/state'), r.get('face_loop/state')
        faults = {}
        if air_state:
            faults['air_loop'] = air_state[1]
        if face_state:
            faults['face_loop'] = face_state[1]
        expected += mon.step(k / 1e9, r.get('reference'), r.get('air_temperature'),
                             face_state[0] if face_state else None, faults)
    events = node.events
    no_link = [e for e in events if e.kind.value != 'link_loss']
    assert no_link == expected
    kinds = [(e.alarm_id, e.action) for e in expected]
    assert ('deviation', 'raise') in kinds
    # the step at 601 s: the excursion begins at once and is raised 60 s later; none before
    dev = [e for e in expected if e.alarm_id == 'deviation']
    assert [(e.action, e.since_s, e.t_s) for e in dev[:1]] == [('raise', 601.0, 661.0)]
    dev = dev[0]
    # the fault: raised after its 3-s hold, cleared 30 s after the fault ended
    fault = [e for e in expected if e.alarm_id == 'sensor_fault/air_loop']
    assert [e.action for e in fault] == ['raise', 'clear']
    assert fault[0].t_s - fault[0].since_s == pytest.approx(3.0)
    assert fault[1].since_s == fault[0].t_s
    # the link report: raised at once, cleared after clear_hold_s of chamber time
    link = [e for e in events if e.kind.value == 'link_loss']
    assert [e.action for e in link] == ['raise', 'clear']
    assert link[1].t_s - link[0].t_s >= 30.0
    # no link loss at the end of the trial (its samples stop because it is complete)
    assert link[1].t_s < 1800.0
    # 2. the same events on the topic, in alarms.jsonl, and to the command
    assert [AlarmEvent.from_dict(json.loads(s)) for s in col.alarms] == events
    assert read_alarms(tmp_path / 'trial' / 'alarms.jsonl') == events
    lines = [json.loads(x) for x in got.read_text().splitlines()]
    assert [AlarmEvent.from_dict(d) for d, _ in lines] == events
    assert [i for _, i in lines] == [e.alarm_id for e in events]
    # 3. ERROR per active alarm on /diagnostics, OK when it cleared
    names = {(n, lvl) for n, lvl, _ in col.diag}
    assert ('/chamber/alarm_node/deviation', DiagnosticStatus.ERROR) in names
    assert ('/chamber/alarm_node/sensor_fault/air_loop', DiagnosticStatus.ERROR) in names
    assert ('/chamber/alarm_node/sensor_fault/air_loop', DiagnosticStatus.OK) in names
    assert math.isfinite(dev.value) and dev.value > 5.0   # ~6 degC just after the step


def test_a_pre_conditioned_start_raises_no_deviation_or_saturation_alarm(tmp_path):
    # a 4 degC trace recorded as `run` does (run_graph with a bag: its recorder and alarm node),
    # pre-conditioned (the default): the air starts on the first reference with the face at
    # ambient and drifts 3.4 degC off, at full duty, before it settles. The alarm node
    # (defaults: 1 degC for 10 min, saturation 20 min) blocks both alarms until the player's
    # profile_start, then arms at once (settled); the core monitor on the same samples without
    # the pre-conditioning flag raises both during the pull-down (as run did before). The
    # profile then asks for -5 degC, below the chamber's floor: the node raises the deviation
    # a hold (10 min) after that step (it evaluated the profile's samples)
    prof = write_profile(tmp_path / 'p.csv', [(0, 4.0), (600, 4.0), (601, -5.0), (1500, -5.0)])
    bag = tmp_path / 'trial'
    trial = run_graph([ChamberSpec(profile=prof, precondition=True)], bags=[bag],
                      timeout_s=300)[0]
    start = trial.metrics['precondition']['duration_s']
    assert start > 600.0
    events = read_alarms(bag / 'alarms.jsonl')
    assert not [e for e in events if e.alarm_id in ('deviation', 'saturation')
                and e.t_s < start], events
    dev = [e for e in events if e.alarm_id == 'deviation' and e.action == 'raise']
    assert dev and dev[0].t_s >= start + 601.0 + 600.0, events
    s = trial.series
    mon = AlarmMonitor(AlarmParams(start_block_s=0.0), namespace='/chamber')
    raised = []
    for t, ref, air, duty in zip(s['t_s'], s['reference'], s['air_temperature'], s['duty']):
        raised += [e.alarm_id for e in mon.step(float(t), float(ref), float(air), float(duty))
                   if e.action == 'raise' and e.t_s < start]
    assert raised == ['deviation', 'saturation'], raised


def test_alarms_left_open_by_an_earlier_node_are_closed_at_the_first_sample(tmp_path):
    """A resume (or a restarted alarm node) starts with no alarm active: the ones its
    alarms.jsonl still has open are closed at its first sample, with the reason, so run's line
    and the report's timeline do not show them active for ever; a cleared one is left alone."""
    from peltier_chamber.core.alarms import AlarmEvent, AlarmKind, AlarmSink, read_alarms
    path = tmp_path / 'alarms.jsonl'
    sink = AlarmSink(path)
    for kind, action, t, source in ((AlarmKind.DEVIATION, 'raise', 700.0, ''),
                                    (AlarmKind.SENSOR_FAULT, 'raise', 710.0, 'air_loop'),
                                    (AlarmKind.SENSOR_FAULT, 'clear', 800.0, 'air_loop')):
        sink.emit(AlarmEvent(kind=kind, action=action, t_s=t, since_s=t - 5, message='m',
                             source=source, namespace='/chamber'))
    sink.close()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = AlarmNode(namespace='/chamber', context=ctx, parameter_overrides=[
            Parameter('alarms_file', value=str(path))])

        def msg(topic, v, cls=Temperature, **kw):
            m = cls(**({'temperature': v} if cls is Temperature else kw))
            m.header.stamp.sec = 900
            return (f'/chamber/{topic}', serialize_message(m), {})
        node._read([msg('reference', 5.0), msg('air_temperature', 5.1),
                    msg('air_loop/state', 0, LoopState, output=1.0),
                    msg('face_loop/state', 0, LoopState, output=-0.2)])
        closed = [(e.alarm_id, e.action, e.t_s, e.since_s) for e in node.events]
        assert closed == [('deviation', 'clear', 900.0, 700.0)]
        assert node.events[0].message.startswith('deviation: closed at the (re)start')
        assert [e.action for e in read_alarms(path)][-1] == 'clear'
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_bad_alarm_parameter_is_refused():
    from rclpy.exceptions import InvalidParameterValueException
    from peltier_chamber.core.errors import ConfigError
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ConfigError, match='deviation_clear_band_c = 2.0'):
            AlarmNode(context=ctx, parameter_overrides=[
                Parameter('deviation_c', value=1.0),
                Parameter('deviation_clear_band_c', value=2.0)]).destroy_node()
        with pytest.raises(InvalidParameterValueException):
            AlarmNode(context=ctx, parameter_overrides=[Parameter('deviation_c', value=-1.0)])
        with pytest.raises(ConfigError, match='on_alarm'):
            AlarmNode(context=ctx, parameter_overrides=[Parameter('on_alarm', value='x "y')])
    finally:
        rclpy.try_shutdown(context=ctx)


def test_sample_alignment_of_the_node():
    """Batches fed straight into the node: a sample is evaluated once all four topics of its
    stamp are in, in time order; one still incomplete when a later sample is complete is
    evaluated with what it has; a message for a sample already evaluated is dropped."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = AlarmNode(namespace='/chamber', context=ctx, parameter_overrides=[
            Parameter('deviation_c', value=1.0), Parameter('deviation_hold_s', value=2.0),
            Parameter('fault_hold_s', value=0.0)])
        steps = []
        orig = node.monitor.step

        def spy(t_s, reference_c=None, air_c=None, duty=None, fault_flags=None, *rest, **kw):
            if reference_c is not None or air_c is not None or fault_flags:
                steps.append((t_s, reference_c, air_c, duty, dict(fault_flags or {})))
            return orig(t_s, reference_c, air_c, duty, fault_flags, *rest, **kw)
        node.monitor.step = spy

        def temp(topic, t, v):
            m = Temperature(temperature=v)
            m.header.stamp.sec = t
            return (f'/chamber/{topic}', serialize_message(m), {})

        def state(topic, t, out, fault=False):
            m = LoopState(loop='C_T', branch='heating', output=out, fault=fault)
            m.header.stamp.sec = t
            return (f'/chamber/{topic}', serialize_message(m), {})

        def sample(t, air, fault=False, skip=()):
            msgs = [temp('reference', t, 5.0), temp('air_temperature', t, air),
                    state('air_loop/state', t, 7.0, fault), state('face_loop/state', t, -0.5)]
            return [m for m in msgs if m[0].split('/chamber/')[1] not in skip]
        node._read(sample(0, 5.5) + sample(1, 6.5)[:3])          # 1 waits for face_loop/state
        assert [s[0] for s in steps] == [0.0]
        node._read(sample(1, 6.5)[3:] + sample(2, 6.6, skip=('face_loop/state',)))
        assert [s[0] for s in steps] == [0.0, 1.0]               # 2 still waits
        node._read(sample(3, 6.7, fault=True))                   # 3 complete: 2 goes as it is
        assert steps[2] == (2.0, 5.0, 6.6, None, {'air_loop': False})
        assert steps[3] == (3.0, 5.0, 6.7, -0.5, {'air_loop': True, 'face_loop': False})
        # deviation from t = 1 (1.5 degC), hold 2 s: raised at 3; the fault at once at 3
        assert [(e.alarm_id, e.t_s) for e in node.events] == [
            ('sensor_fault/air_loop', 3.0), ('deviation', 3.0)]
        # a second face_loop/state for t = 2 (a loop that timed out) is late: dropped
        node._read([state('face_loop/state', 2, -0.9)])
        assert node.late_messages == 1 and len(steps) == 4
        # a link lost and restored within one batch still raises, at the last chamber time
        def link(value):
            st = DiagnosticStatus(name='/chamber/hw', values=[KeyValue(key='link', value=value)])
            return ('/diagnostics', serialize_message(DiagnosticArray(status=[st])), {})
        node._read([link('lost'), link('up')])
        assert [(e.alarm_id, e.action, e.t_s) for e in node.events][-1] == (
            'link_loss', 'raise', 3.0)
        # the recorder's word (its own status only, not another chamber's), one alarm per
        # cause: raised with its message at once, at the last chamber time; cleared once fine
        def recorder(name, **causes):
            st = DiagnosticStatus(name=name, values=[
                KeyValue(key=f'recording_{k}', value=causes.get(k, ''))
                for k in ('write', 'loss', 'held', 'disk')])
            return ('/diagnostics', serialize_message(DiagnosticArray(status=[st])), {})
        n = len(node.events)
        full = 'the disk fills up in about 3.0 h at the rate the trial writes (900 MiB free)'
        node._read([recorder('/other/recorder', disk='not ours'), recorder('/chamber/recorder')])
        assert len(node.events) == n
        node._read([recorder('/chamber/recorder', disk=full)])
        node._read(sample(4, 5.2))
        node._read([recorder('/chamber/recorder')])
        assert [(e.alarm_id, e.action, e.t_s, e.message) for e in node.events[n:]] == [
            ('recording/disk', 'raise', 3.0, 'recording: ' + full),
            ('recording/disk', 'clear', 4.0, 'recording: disk is fine again')]
        # a recorder that falls silent for stale_after_s (10 s) of wall time, then speaks
        n = len(node.events)
        heard = node._recorder_wall
        node._check_recorder(heard + 5.0)
        node._step_link()
        assert len(node.events) == n
        node._check_recorder(heard + 12.0)
        node._step_link()
        node._read([recorder('/chamber/recorder')])
        assert [(e.alarm_id, e.action) for e in node.events[n:]] == [
            ('recording/silent', 'raise'), ('recording/silent', 'clear')]
        assert node.events[n].message == ('recording: no status from the recorder for 12 s of '
                                          'wall time (killed or hung?)')
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
