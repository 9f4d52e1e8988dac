"""Alarms core: hand-made sample sequences in chamber time, the sink with real commands, the
timeline. Every expected time below is computed by hand from the rule in the module docstring."""
import json
import math
import subprocess
import sys
import time

import pytest

from peltier_chamber.core.alarms import (CLEAR, RAISE, AlarmEvent, AlarmKind, AlarmMonitor,
                                         AlarmParams, AlarmSink, OnAlarmCommand,
                                         alarm_intervals, plot_alarm_timeline, read_alarms)
from peltier_chamber.core.errors import ConfigError


def run(monitor, samples):
    """samples: (t_s, kwargs) -> [(t_s, alarm_id, action, value)]"""
    out = []
    for t, kw in samples:
        for e in monitor.step(t, **kw):
            out.append((e.t_s, e.alarm_id, e.action, e.value))
    return out


# --- deviation ----------------------------------------------------------------------------

P = AlarmParams(deviation_c=1.0, deviation_hold_s=600.0, deviation_clear_band_c=0.2,
                clear_hold_s=120.0, start_block_s=0.0)   # the rules alone (start blocking below)


def dev_samples(air_of_t, t_end, dt=1.0, ref=5.0):
    return [(k * dt, {'reference_c': ref, 'air_c': air_of_t(k * dt)})
            for k in range(int(t_end / dt) + 1)]


def test_defaults_are_cold_chain():
    p = AlarmParams()
    assert (p.deviation_c, p.deviation_hold_s) == (1.0, 600.0)


def test_deviation_raises_exactly_when_the_hold_elapses():
    # above 1.0 from t = 100 s on: the hold of 600 s elapses at t = 700 s, on the dot
    ev = run(AlarmMonitor(P), dev_samples(lambda t: 6.5 if t >= 100 else 5.0, 800))
    assert ev == [(700.0, 'deviation', RAISE, 1.5)]


def test_deviation_shorter_than_the_hold_does_not_raise():
    # 599 s above the threshold (t = 100..698), then back: never raised
    ev = run(AlarmMonitor(P), dev_samples(lambda t: 6.5 if 100 <= t < 699 else 5.0, 2000))
    assert ev == []


def test_a_dip_below_the_threshold_restarts_the_hold():
    # above from 0, one sample at exactly the threshold (not above) at 500, above again from 501:
    # the hold restarts at 501, raise at 1101
    ev = run(AlarmMonitor(P), dev_samples(lambda t: 5.0 + (1.0 if t == 500 else 1.3), 1200))
    assert ev == [(1101.0, 'deviation', RAISE, pytest.approx(1.3))]


def test_deviation_clears_with_hysteresis_band_and_hold():
    # 1.5 degC from 0 (raise at 600), 0.9 degC from 1000 (inside the threshold, outside the 0.8
    # clear band: no clear), 0.7 degC from 2000: clear after 120 s at 2120; worst 2.0 at 700
    def air(t):
        if t == 700:
            return 7.0
        if t < 1000:
            return 6.5
        return 5.9 if t < 2000 else 5.7
    m = AlarmMonitor(P)
    ev = run(m, dev_samples(air, 3000))
    assert ev == [(600.0, 'deviation', RAISE, 1.5), (2120.0, 'deviation', CLEAR, 2.0)]
    assert m.active_ids() == []


def test_a_relapse_during_the_clear_hold_restarts_it():
    # raise at 600; inside the clear band from 1000, one sample outside it at 1100, inside
    # from 1101 again: the clear hold restarts, clear at 1221
    def air(t):
        return 6.5 if t < 1000 else (6.0 if t == 1100 else 5.5)
    ev = run(AlarmMonitor(P), dev_samples(air, 1500))
    assert [(t, a) for t, _, a, _ in ev] == [(600.0, RAISE), (1221.0, CLEAR)]


def test_a_new_excursion_after_the_clear_raises_again():
    def air(t):
        return 6.5 if t < 700 or t >= 1000 else 5.0
    ev = run(AlarmMonitor(P), dev_samples(air, 1700))
    # raise at 600; in band from 700, clear at 820; above again from 1000: raise at 1600
    assert [(t, a) for t, _, a, _ in ev] == [(600.0, RAISE), (820.0, CLEAR), (1600.0, RAISE)]


def test_nan_air_is_no_evidence_for_the_deviation():
    # above from 0; NaN at 300..399 does not break the excursion: raise at 600 all the same
    ev = run(AlarmMonitor(P), dev_samples(lambda t: math.nan if 300 <= t < 400 else 6.5, 700))
    assert ev == [(600.0, 'deviation', RAISE, 1.5)]


def test_deviation_below_the_reference_counts_too():
    ev = run(AlarmMonitor(P), dev_samples(lambda t: 3.5, 650))
    assert ev == [(600.0, 'deviation', RAISE, 1.5)]


# --- start blocking ---------------------------------------------------------------------

def pull_down(t_end, reach_s, dt=60.0):
    """A start from rest: air 20 degC falling linearly to the 5 degC reference at ``reach_s``
    (then on it), full cooling duty until then; a saturated duty and a 2 degC excursion from
    t = 10020 s to the end. One sample a minute."""
    out = []
    for k in range(int(t_end / dt) + 1):
        t = k * dt
        air = 20.0 - 15.0 * t / reach_s if t < reach_s else 5.0
        duty = -1.0 if t < reach_s else -0.3
        if t >= 10020:
            air, duty = 7.0, -1.0
        out.append((t, {'reference_c': 5.0, 'air_c': air, 'duty': duty}))
    return out


def test_a_pull_down_from_rest_is_blocked_and_a_later_excursion_is_not():
    # defaults: deviation 1 degC / 10 min, saturation 20 min, band 0.8 degC, block 2 h. The air
    # falls 15 degC in 3000 s: within 0.8 degC of 5 degC once 20 - t/200 <= 5.8, t >= 2840 s;
    # the first sample there is 2880 s (5.6 degC; 2820 s gives 5.9). The excursion from
    # 10020 s raises the deviation at 10620 s and the saturation at 11220 s; nothing during
    # the pull-down
    m = AlarmMonitor()
    assert m.blocked()
    ev = run(m, pull_down(12000, 3000.0))
    assert (m.armed_at_s, m.armed_in_band) == (2880.0, True)
    assert ev == [(10620.0, 'deviation', RAISE, 2.0), (11220.0, 'saturation', RAISE, 1.0)]
    assert m.arming_note() == ('deviation and saturation alarms armed at t = 2880 s: the air is '
                               'within 0.8 degC of its reference')
    # without the blocking the same start raises both during the pull-down: deviation at
    # 600 s (off by 17 degC from 0), saturation at 1200 s
    ev0 = run(AlarmMonitor(AlarmParams(start_block_s=0.0)), pull_down(12000, 3000.0))
    assert [(t, a) for t, a, _, _ in ev0][:2] == [(600.0, 'deviation'), (1200.0, 'saturation')]


def test_pre_conditioning_blocks_the_deviation_and_saturation_alarms():
    # a start with the air on the first reference and the face at ambient: the air drifts
    # 3.4 degC off from 600 s to 2400 s at full duty, the profile starts at 3600 s settled, an
    # excursion from 10020 s. Pre-conditioning blocks both alarms even with start_block_s = 0
    # (a resume); they arm on the profile's first sample (in band) and the excursion raises
    # the deviation a hold later (10620 s) and the saturation at 10020 + 1200 = 11220 s
    def samples(flag):
        out = []
        for k in range(12000 // 60 + 1):
            t = k * 60.0
            air = 8.4 if 600 <= t < 2400 else 5.0
            duty = -1.0 if t < 2400 else -0.3
            if t >= 10020:
                air, duty = 7.0, -1.0
            out.append((t, {'reference_c': 5.0, 'air_c': air, 'duty': duty,
                            'preconditioning': flag and t < 3600}))
        return out
    for block in (7200.0, 0.0):
        m = AlarmMonitor(AlarmParams(start_block_s=block))
        ev = run(m, samples(True))
        assert (m.armed_at_s, m.armed_in_band) == (3600.0, True)
        assert ev == [(10620.0, 'deviation', RAISE, 2.0), (11220.0, 'saturation', RAISE, 1.0)]
    # the same samples unflagged, unblocked: the drift raises both (600 + 600 s; 0 + 1200 s)
    ev0 = run(AlarmMonitor(AlarmParams(start_block_s=0.0)), samples(False))
    assert [(t, a) for t, a, _, _ in ev0][:2] == [(1200.0, 'deviation'), (1200.0, 'saturation')]


def test_a_chamber_that_never_reaches_its_trace_is_an_alarm_after_the_block():
    # the air stays 3 degC off: armed by the limit at 1800 s (block 30 min), the deviation
    # raised a hold (600 s) later, at 2400 s; saturated from 0: raise at 1800 + 1200 = 3000 s
    m = AlarmMonitor(AlarmParams(start_block_s=1800.0))
    assert 'at most 30 min' in m.arming_note()
    samples = [(float(t), {'reference_c': 5.0, 'air_c': 8.0, 'duty': -1.0})
               for t in range(0, 4000, 10)]
    ev = run(m, samples)
    assert (m.armed_at_s, m.armed_in_band) == (1800.0, False)
    assert ev == [(2400.0, 'deviation', RAISE, 3.0), (3000.0, 'saturation', RAISE, 1.0)]
    assert m.arming_note().endswith('has not come within 0.8 degC of its reference in 30 min')


def test_the_blocking_keeps_the_other_alarms_and_needs_a_known_air():
    # a NaN air never arms by the band; the link and sensor faults are not blocked
    m = AlarmMonitor(AlarmParams(start_block_s=600.0, fault_hold_s=0.0))
    ev = run(m, [(0.0, {'reference_c': 5.0, 'air_c': math.nan, 'link_ok': False,
                        'fault_flags': {'air_loop': True}}),
                 (300.0, {'reference_c': 5.0, 'air_c': math.nan}),
                 (600.0, {'reference_c': 5.0, 'air_c': math.nan})])
    assert [a for _, a, _, _ in ev] == ['link_loss', 'sensor_fault/air_loop']
    assert (m.armed_at_s, m.armed_in_band) == (600.0, False)


# --- saturation, faults, link, plan -------------------------------------------------------

def test_saturation_after_its_hold_and_clear():
    p = AlarmParams(saturation_duty=0.98, saturation_hold_s=1200.0, saturation_clear_band=0.05,
                    clear_hold_s=120.0, start_block_s=0.0)

    def duty(t):
        if t < 100:
            return 0.5
        if t < 2000:
            return -1.0 if t < 1000 else -0.985   # both saturated (cooling)
        return -0.95 if t < 3000 else -0.9       # 0.95 > 0.93: not yet in the clear band
    samples = [(float(t), {'duty': duty(t)}) for t in range(0, 4000, 10)]
    ev = run(AlarmMonitor(p), samples)
    # saturated from 100: raise at 1300; in the clear band from 3000: clear at 3120
    assert ev == [(1300.0, 'saturation', RAISE, 1.0), (3120.0, 'saturation', CLEAR, 1.0)]


def test_a_shorter_saturation_does_not_raise():
    p = AlarmParams(saturation_hold_s=1200.0, start_block_s=0.0)
    samples = [(float(t), {'duty': 1.0 if t < 1190 else 0.2}) for t in range(0, 3000, 10)]
    assert run(AlarmMonitor(p), samples) == []


def test_sensor_fault_per_source():
    p = AlarmParams(fault_hold_s=5.0, clear_hold_s=10.0)
    m = AlarmMonitor(p)
    samples = [(float(t), {'fault_flags': {'air_loop': 20 <= t < 40, 'face_loop': t == 30}})
               for t in range(60)]
    ev = run(m, samples)
    # air fault from 20: raise at 25, clear from 40: clear at 50; the face's one-sample fault
    # (shorter than the 5 s hold) is not raised
    assert ev == [(25.0, 'sensor_fault/air_loop', RAISE, None),
                  (50.0, 'sensor_fault/air_loop', CLEAR, None)]


def test_fault_hold_zero_raises_on_the_first_faulty_sample():
    m = AlarmMonitor(AlarmParams(fault_hold_s=0.0))
    assert run(m, [(0.0, {'fault_flags': {'air_loop': False}}),
                   (1.0, {'fault_flags': {'air_loop': True}})]) == [
        (1.0, 'sensor_fault/air_loop', RAISE, None)]


def test_link_loss_raises_at_once_and_clears_after_the_hold():
    m = AlarmMonitor(AlarmParams(clear_hold_s=120.0))
    ev = run(m, [(10.0, {'link_ok': True}), (11.0, {'link_ok': False}),
                 (11.0, {'link_ok': False}),      # the chamber clock stands still meanwhile
                 (11.0, {'link_ok': True}), (100.0, {'link_ok': True}),
                 (131.0, {'link_ok': True})])
    assert ev == [(11.0, 'link_loss', RAISE, None), (131.0, 'link_loss', CLEAR, None)]


def test_infeasible_ahead_follows_the_flag():
    m = AlarmMonitor()
    ev = run(m, [(0.0, {'infeasible_ahead': False}), (5.0, {'infeasible_ahead': True}),
                 (6.0, {'infeasible_ahead': True}), (9.0, {'infeasible_ahead': False}),
                 (10.0, {'infeasible_ahead': None})])
    assert ev == [(5.0, 'infeasible_ahead', RAISE, None), (9.0, 'infeasible_ahead', CLEAR, None)]


def test_recording_follows_the_recorders_word_one_alarm_per_cause():
    """Each cause raised at once with the recorder's words, not raised again by a new message
    while active, cleared at once when the recorder says it is fine; a second cause while the
    first is active is an alarm of its own; None (no recorder) is no evidence."""
    m = AlarmMonitor()
    full = 'the disk fills up in about 18.2 h at the rate the trial writes (812 MiB free)'
    ev = m.step(0.0, recording_problems={'disk': '', 'write': ''})
    ev += m.step(3.0, recording_problems={'disk': full, 'write': ''})
    ev += m.step(4.0, recording_problems={'disk': 'the disk fills up in about 18.1 h', 'write': ''})
    ev += m.step(5.0, recording_problems=None)
    ev += m.step(6.0, recording_problems={'disk': full, 'write': 'write failed: No space left'})
    assert [(e.t_s, e.alarm_id, e.action, e.message) for e in ev] == [
        (3.0, 'recording/disk', RAISE, 'recording: ' + full),
        (6.0, 'recording/write', RAISE, 'recording: write failed: No space left')]
    assert m.active_ids() == ['recording/disk', 'recording/write']
    ev = m.step(9.0, recording_problems={'disk': '', 'write': 'write failed: No space left'})
    assert [(e.t_s, e.alarm_id, e.action, e.since_s, e.message) for e in ev] == [
        (9.0, 'recording/disk', CLEAR, 3.0, 'recording: disk is fine again')]


def test_several_alarms_at_once_in_a_fixed_order():
    p = AlarmParams(deviation_hold_s=0.0, saturation_hold_s=0.0, fault_hold_s=0.0,
                    start_block_s=0.0)
    m = AlarmMonitor(p, namespace='/chamber')
    ev = m.step(0.0, 5.0, 7.0, duty=1.0, fault_flags={'air_loop': True}, link_ok=False,
                infeasible_ahead=True, recording_problems={'loss': 'messages lost'})
    assert [e.alarm_id for e in ev] == ['link_loss', 'sensor_fault/air_loop', 'deviation',
                                        'saturation', 'infeasible_ahead', 'recording/loss']
    assert m.active_ids() == [e.alarm_id for e in ev]
    assert {e.namespace for e in ev} == {'/chamber'}


def test_time_must_not_go_back():
    m = AlarmMonitor()
    m.step(10.0, 5.0, 5.0)
    m.step(10.0, 5.0, 5.0)
    with pytest.raises(ConfigError, match='t_s = 9.0: time went back'):
        m.step(9.0, 5.0, 5.0)
    with pytest.raises(ConfigError, match='t_s = nan'):
        m.step(math.nan)


@pytest.mark.parametrize('field, value, allowed', [
    ('deviation_c', 0.0, '> 0'), ('deviation_c', math.inf, '> 0'),
    ('deviation_hold_s', -1.0, '>= 0'), ('clear_hold_s', math.nan, '>= 0'),
    ('deviation_clear_band_c', 1.0, 'in \\[0, deviation_c'),
    ('saturation_duty', 1.5, 'in \\(0, 1\\]'), ('saturation_clear_band', 0.99, 'in \\[0'),
    ('fault_hold_s', True, '>= 0'),
])
def test_bad_params_are_refused_naming_the_field(field, value, allowed):
    with pytest.raises(ConfigError, match=f'AlarmParams.{field} = .*must be .*{allowed}'):
        AlarmParams(**{field: value})


def test_params_from_minutes():
    p = AlarmParams.from_minutes(deviation_c=0.5, deviation_hold_min=15, saturation_hold_min=30)
    assert (p.deviation_c, p.deviation_hold_s, p.saturation_hold_s) == (0.5, 900.0, 1800.0)
    with pytest.raises(ConfigError, match='deviation_hold_min = -1'):
        AlarmParams.from_minutes(deviation_hold_min=-1)
    with pytest.raises(ConfigError, match='unexpected keyword'):
        AlarmParams.from_minutes(deviation=1)


def test_event_json_round_trip_and_env():
    e = AlarmEvent(AlarmKind.SENSOR_FAULT, RAISE, 25.0, 20.0, 'sensor fault', 'air_loop', None,
                   '/chamber')
    d = json.loads(e.to_json())
    assert d['alarm_id'] == 'sensor_fault/air_loop' and d['level'] == 'ERROR'
    assert AlarmEvent.from_dict(d) == e
    env = e.env()
    assert env['ALARM_KIND'] == 'sensor_fault' and env['ALARM_T_S'] == '25.0'
    assert json.loads(env['ALARM_JSON']) == d


# --- the sink -------------------------------------------------------------------------------

def ev(t, action=RAISE, kind=AlarmKind.DEVIATION):
    return AlarmEvent(kind, action, float(t), float(t) - 600.0, f'{kind.value} {action}',
                      value=1.5)


def wait_idle(sink, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not sink.idle():
        assert time.monotonic() < deadline, 'the on-alarm worker did not finish'
        time.sleep(0.01)


WRITER = ('import json, os, sys, time; d = json.load(sys.stdin); '
          'out = open(sys.argv[1], "a"); '
          'out.write(json.dumps({"stdin": d, "kind": os.environ["ALARM_KIND"], '
          '"action": os.environ["ALARM_ACTION"], "t": time.monotonic()}) + "\\n")')


def test_sink_appends_jsonl_and_runs_the_command(tmp_path):
    out = tmp_path / 'got.jsonl'
    logs = []
    sink = AlarmSink(tmp_path / 'trial' / 'alarms.jsonl',
                     OnAlarmCommand((sys.executable, '-c', WRITER, str(out)), timeout_s=20.0,
                                    min_interval_s=0.0), log=logs.append)
    events = [ev(600), ev(900, CLEAR), ev(1000, kind=AlarmKind.LINK_LOSS)]
    for e in events:
        sink.emit(e)
    # alarms.jsonl is written by emit itself, before any command ran
    assert read_alarms(tmp_path / 'trial' / 'alarms.jsonl') == events
    wait_idle(sink)
    sink.close()
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert [AlarmEvent.from_dict(g['stdin']) for g in got] == events
    assert [(g['kind'], g['action']) for g in got] == [('deviation', 'raise'),
                                                       ('deviation', 'clear'),
                                                       ('link_loss', 'raise')]
    assert logs == [] and [r['result'] for r in sink.runs] == [0, 0, 0]


def test_sink_rate_limit_spaces_the_runs_and_drops_nothing(tmp_path):
    out = tmp_path / 'got.jsonl'
    sink = AlarmSink(None, OnAlarmCommand((sys.executable, '-c', WRITER, str(out)),
                                          min_interval_s=0.5))
    for t in (1, 2, 3):
        sink.emit(ev(t))
    wait_idle(sink)
    sink.close()
    starts = [r['start_monotonic'] for r in sink.runs]
    assert len(starts) == 3
    assert min(b - a for a, b in zip(starts, starts[1:])) >= 0.5
    assert [json.loads(x)['stdin']['t_s'] for x in out.read_text().splitlines()] == [1, 2, 3]


def test_sink_failing_command_gives_one_clear_log_line(tmp_path):
    logs = []
    sink = AlarmSink(tmp_path / 'alarms.jsonl', OnAlarmCommand(
        (sys.executable, '-c', 'import sys; sys.stderr.write("webhook: 503\\n"); sys.exit(3)'),
        min_interval_s=0.0), log=logs.append)
    sink.emit(ev(600))
    wait_idle(sink)
    assert len(logs) == 1
    assert 'exited with 3 (deviation raise at t = 600 s): webhook: 503' in logs[0]
    missing = AlarmSink(None, OnAlarmCommand((str(tmp_path / 'no-such-program'),),
                                             min_interval_s=0.0), log=logs.append)
    missing.emit(ev(700))
    wait_idle(missing)
    assert 'cannot run' in logs[1] and 'no-such-program' in logs[1]
    sink.close()
    missing.close()
    assert len(read_alarms(tmp_path / 'alarms.jsonl')) == 1


def test_sink_hanging_command_is_killed_at_its_time_limit_and_emit_never_waits(tmp_path):
    logs = []
    sink = AlarmSink(tmp_path / 'alarms.jsonl', OnAlarmCommand(
        (sys.executable, '-c', 'import time; time.sleep(60)'), timeout_s=0.5,
        min_interval_s=0.0), log=logs.append)
    t0 = time.monotonic()
    for t in range(5):
        sink.emit(ev(t))
    emit_s = time.monotonic() - t0
    assert len(read_alarms(tmp_path / 'alarms.jsonl')) == 5
    assert emit_s < 0.5, 'emit waited for the command'    # each run takes >= 0.5 s
    wait_idle(sink)
    sink.close()
    assert [r['result'] for r in sink.runs] == ['timeout'] * 5
    assert len(logs) == 5 and 'killed after its 0.5 s time limit' in logs[0]
    # the killed command left no process behind
    assert subprocess.run(['pgrep', '-f', 'time.sleep\\(60\\)', '-P', str(__import__('os')
                          .getpid())], capture_output=True).stdout == b''


def test_sink_queue_overflow_is_logged(tmp_path):
    logs = []
    sink = AlarmSink(None, OnAlarmCommand((sys.executable, '-c', 'import time; time.sleep(60)'),
                                          timeout_s=5.0, min_interval_s=0.0, max_queued=2),
                     log=logs.append)
    for t in range(6):
        sink.emit(ev(t))
    # one run in progress (or about to be), at most 2 waiting: at least 3 dropped
    assert sink.dropped >= 3
    assert 'events already waiting' in logs[0]
    sink.close(timeout_s=0.2)


def test_on_alarm_command_is_validated():
    with pytest.raises(ConfigError, match='OnAlarmCommand.argv'):
        OnAlarmCommand(())
    with pytest.raises(ConfigError, match='OnAlarmCommand.timeout_s = 0'):
        OnAlarmCommand(('true',), timeout_s=0)


def test_read_alarms_skips_a_torn_last_line_only(tmp_path):
    p = tmp_path / 'alarms.jsonl'
    p.write_text(ev(1).to_json() + '\n' + ev(2, CLEAR).to_json() + '\n{"kind": "devi')
    assert [e.t_s for e in read_alarms(p)] == [1.0, 2.0]
    p.write_text('{"oops": 1}\n' + ev(1).to_json() + '\n')
    with pytest.raises(ConfigError, match='alarms.jsonl:1'):
        read_alarms(p)
    assert read_alarms(tmp_path / 'none.jsonl') == []


# --- the timeline ----------------------------------------------------------------------------

def test_alarm_intervals_pair_raises_and_clears():
    events = [ev(600), ev(1800, kind=AlarmKind.LINK_LOSS), ev(2400, CLEAR),
              ev(7200), ev(9000, CLEAR, AlarmKind.LINK_LOSS)]
    iv = alarm_intervals(events, end_s=10800.0)
    assert [(i.alarm_id, i.start_s, i.end_s, i.cleared) for i in iv] == [
        ('deviation', 600.0, 2400.0, True), ('link_loss', 1800.0, 9000.0, True),
        ('deviation', 7200.0, 10800.0, False)]


def test_plot_alarm_timeline_draws_one_bar_per_alarm(tmp_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    events = [ev(3600), ev(7200, CLEAR), ev(5400, kind=AlarmKind.SATURATION)]
    drawn = plot_alarm_timeline(ax, events, end_s=4 * 3600.0)
    bars = [c for c in ax.collections if c.get_paths()]
    extents = sorted((round(p.get_extents().x0, 6), round(p.get_extents().x1, 6),
                      round(p.get_extents().y0, 6))
                     for c in bars for p in c.get_paths())
    # deviation 1 h -> 2 h on row 0, saturation 1.5 h -> 4 h (still active) on row 1
    assert extents == [(1.0, 2.0, -0.35), (1.5, 4.0, 0.65)]
    assert [t.get_text() for t in ax.get_yticklabels()] == ['deviation', 'saturation']
    assert [i.cleared for i in drawn] == [True, False]
    fig.savefig(tmp_path / 'timeline.png')
    plt.close(fig)
    fig, ax = plt.subplots()
    assert plot_alarm_timeline(ax, []) == [] and ax.get_title() == 'alarms: none'
    plt.close(fig)


def test_a_deviation_where_the_plan_says_infeasible_says_so():
    # the same 1.5-degC excursion from 0 (start blocking off): raised at 600 s. The message
    # says the plan's word only when its flag was set when the excursion began (t = 0) and
    # still is: set once at 0 (latched: None after), set at 0 on every sample; not when it
    # came on only later (the excursion began on a part the plan had not flagged: it may be
    # the chamber's fault), nor when it was reset before the raise
    p = AlarmParams(start_block_s=0.0)
    note = ('(now 1.50 degC); the plan has flagged the trace infeasible since this began (a '
            "part no controller can follow, under way or due): likely the trace's limit")
    cases = {'never': lambda t: None, 'latched at 0': lambda t: True if t == 0 else None,
             'every sample': lambda t: True, 'from 400 s': lambda t: t >= 400,
             'reset at 300 s': lambda t: t < 300}
    said = {}
    for name, flag in cases.items():
        m = AlarmMonitor(p)
        ev = []
        for t in range(0, 601):
            ev += m.step(float(t), 5.0, 6.5, infeasible_ahead=flag(t))
        dev = [e for e in ev if e.alarm_id == 'deviation']
        assert [e.t_s for e in dev] == [600.0]
        said[name] = dev[0].message.endswith(note)
        if not said[name]:
            assert dev[0].message == '|air - reference| > 1 degC for 10 min (now 1.50 degC)'
    assert said == {'never': False, 'latched at 0': True, 'every sample': True,
                    'from 400 s': False, 'reset at 300 s': False}
