"""Recording a lockstep trial: zero loss, independent decoding, interruption, and the report."""
import json
import re
import signal
from contextlib import contextmanager
import time
from collections import Counter

import numpy as np
import pytest

from peltier_chamber.core.errors import DataError
from peltier_chamber.nodes.topics import to_stamp
from peltier_chamber.nodes.bringup import ChamberSpec
from peltier_chamber.nodes.trial import run_graph
from peltier_chamber.recording.bag import RotatingBagWriter, complete_parts, read_messages
from peltier_chamber.report import load_series, write_report
from test.nodes.graph_helpers import isolated_env, start, stop, wait_for, write_profile
from test.metric_checks import assert_streamed_metrics

STAMPED = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    for k, v in isolated_env().items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)


def test_a_long_lockstep_trial_loses_nothing_and_reports_the_same_metrics(tmp_path):
    # the first 8 h of the default trial (the bundled 24-h trace): 28,801 samples of every topic
    bag = tmp_path / 'bag'
    plan_file = write_default_plan(tmp_path / 'plan.json')
    trial = run_graph([ChamberSpec(duration_s=8 * 3600.0, precondition=False, extra={
        'reference_player': {'plan_file': str(plan_file)}})], bags=[bag], timeout_s=600)[0]
    n = trial.samples
    assert n == 8 * 3600 + 1
    counts = Counter(topic for topic, _, _ in read_messages(bag))
    for name in STAMPED + ('duty', 'humidity', 'air_loop/state', 'face_loop/state'):
        assert counts[f'/chamber/{name}'] == n, name
    assert counts['/clock'] == n and counts['/chamber/electrical_power'] == n
    # decoded values equal what the nodes published (the monitor's copy)
    s = load_series(bag)
    for name in STAMPED + ('duty',):
        np.testing.assert_array_equal(s[name], trial.series[name])
    # the report: the run's metrics to 1e-9, every figure a non-empty PNG
    out = tmp_path / 'report'
    m = write_report(bag, out)
    assert_streamed_metrics(m, trial.metrics, rel=0, abs_=1e-9)
    assert not m['partial'] and set(m['missing_samples'].values()) == {0}
    assert json.loads((out / 'metrics.json').read_text())['mae'] == m['mae']
    # electrical energy equals the plant's own integral (same trial offline, same samples)
    from peltier_chamber.core.chamber_sim import ChamberSim
    sim = ChamberSim('physical', initial_air_c=float(s['reference'][0]))
    energy_j = 0.0
    for d in s['duty']:                        # replay the recorded duty on the same plant
        sim.apply(float(d))
        energy_j += sim.plant.power_w * sim.dt_s
    assert m['electrical_energy_wh'] == pytest.approx(energy_j / 3600.0, rel=1e-9)
    assert m['cumulative_abs_duty_h'] == pytest.approx(np.sum(np.abs(s['duty'])) / 3600)
    for png in ('tracking', 'zoom', 'face_duty', 'scatter', 'residuals'):
        data = (out / f'{png}.png').read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, png
    # the face-vs-air line only when it explains the face (R2 >= 0.5), else the page says why
    face_fit = m['regression_face_on_air']
    assert (out / 'face_air.png').exists() == (face_fit['r2'] >= 0.5)
    if face_fit['r2'] < 0.5:
        assert 'No face-vs-air regression figure' in (out / 'index.html').read_text()
    assert 'metrics' in (out / 'index.html').read_text().lower()
    # the Foxglove decoding path: mcap + mcap-ros2-support, custom LoopState included
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    seen = Counter()
    for part in complete_parts(bag):
        for f in part.glob('*.mcap'):
            with open(f, 'rb') as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                for _, channel, _, msg in reader.iter_decoded_messages(
                        topics=['/chamber/face_loop/state', '/chamber/air_temperature']):
                    seen[channel.topic] += 1
                    if channel.topic == '/chamber/face_loop/state':
                        assert msg.loop in ('C_Dh', 'C_Dc')
    assert seen['/chamber/face_loop/state'] == n and seen['/chamber/air_temperature'] == n
    check_infeasible_ahead(bag, n)


def default_plan():
    from peltier_chamber.core.planning import plan_profile
    from peltier_chamber.core.profiles import load_profile
    from peltier_chamber.nodes.reference_player import default_profile_path
    return plan_profile(load_profile(default_profile_path()))


def write_default_plan(path):
    """The plan file of the default trace (``peltier-chamber plan --json FILE`` writes this)."""
    path.write_text(json.dumps(default_plan().to_dict(trajectories=False)))
    return path


def check_infeasible_ahead(bag, n):
    """The recorded ``infeasible_ahead`` with the player's plan file: the first sample's value,
    then every change of the plan's flag (30 min ahead, 20 degC) at the profile time of its
    sample, and nothing else: each message within 2 s of log time after its sample."""
    from peltier_chamber.core.planning import InfeasibleAhead
    msgs = [(t_ns / 1e9, m.data) for _, t_ns, m in
            read_messages(bag, topics=['/chamber/infeasible_ahead'])]
    (start,) = [m.data for _, _, m in read_messages(bag, topics=['/chamber/profile_start'])]
    plan = default_plan()
    ahead = InfeasibleAhead(plan.infeasible, 1800.0)
    t = np.arange(n, dtype=float)
    want = np.array([ahead(x - start) for x in t])
    changes = int(np.sum(want[1:] != want[:-1]))
    # 19 segments in the 24 h (those 30 min apart merge); the first 8 h hold 5 changes
    assert len(plan.infeasible) == 19 and changes == 5
    assert len(msgs) == changes + 1 and msgs[0][0] <= 2.0 and msgs[0][1] == bool(want[0])
    for i, (t_i, v) in enumerate(msgs):
        k = int(round(t_i))
        assert v in want[max(k - 2, 0):k + 1], (t_i, v)   # published at t_i or up to 2 s before
        end = int(round(msgs[i + 1][0])) - 2 if i + 1 < len(msgs) else n - 1
        assert (want[k + 1:end] == v).all(), (t_i, v)     # no change missed until the next
    assert msgs[-1][1] == bool(want[-1])


def long_run(tmp_path, env):
    prof = write_profile(tmp_path / 'p.csv', [(h * 3600, 5) for h in range(0, 7 * 24, 6)])
    bag = tmp_path / 'bag'
    p = start(['-m', 'peltier_chamber', 'run', '--profile', prof, '--bag', str(bag),
               '--flush-interval-s', '1', '--plant', 'fopdt', '--no-precondition'], env)
    wait_for(lambda: len(list(bag.glob('part_*/metadata.yaml'))) >= 2 or p.poll() is not None,
             90, what='two flushed bag parts')
    assert p.poll() is None, p.communicate()[1][-2000:]
    return p, bag


def contiguous_samples(bag):
    stamps = {}
    for topic, t_ns, msg in read_messages(bag):
        name = topic.rsplit('/', 1)[-1]
        if name in ('air_temperature', 'reference'):
            st = msg.header.stamp
            stamps.setdefault(name, []).append(st.sec + st.nanosec * 1e-9)
    air = np.array(stamps['air_temperature'])
    assert air[0] == 0.0 and np.all(np.diff(air) == 1.0)     # from t = 0, no gap, no duplicate
    return air.size, len(stamps['reference'])


# ``peltier-chamber run`` with SIGINT sent at the worst moment: by the bag writer itself, in
# its thread, after it closed a part and before it opened the next; the hook then waits until
# the main thread has taken the KeyboardInterrupt (or 60 s of wall time pass).
SIGINT_MID_ROTATION = """
import os, signal, sys
from peltier_chamber.recording.bag import RotatingBagWriter
hit = []
def on_rotate(writer, closed):
    hit.append(closed.name)
    if len(hit) == 2:
        os.kill(os.getpid(), signal.SIGINT)
        print('SIGINT after closing', closed.name, 'taken mid-rotation:',
              writer.interrupted.wait(2), file=sys.stderr, flush=True)
RotatingBagWriter.on_rotate = on_rotate
from peltier_chamber.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigint_mid_rotation_closes_a_complete_bag(tmp_path):
    env = isolated_env()
    prof = write_profile(tmp_path / 'p.csv', [(h * 3600, 5) for h in range(0, 7 * 24, 6)])
    bag = tmp_path / 'bag'
    p = start(['-c', SIGINT_MID_ROTATION, 'run', '--profile', prof, '--bag', str(bag),
               '--flush-interval-s', '1', '--plant', 'fopdt', '--no-precondition'], env)
    out, err = p.communicate(timeout=180)
    assert p.returncode == 130, err[-3000:]
    # the signal lands between closing part 1 and opening part 2; the run's Ctrl-C handler
    # takes it between callbacks (or, raised inside the rotation, the writer's thread finishes
    # the rosbags call first): either way every part is complete
    assert 'SIGINT after closing part_0001 taken mid-rotation:' in err, err[-3000:]
    assert 'Traceback' not in err and 'AssertionError' not in err, err[-3000:]
    parts = sorted(bag.glob('part_*'))
    assert len(parts) >= 3 and all((part / 'metadata.yaml').is_file() for part in parts)
    n_air, n_ref = contiguous_samples(bag)
    assert n_air > 100 and abs(n_air - n_ref) <= 1
    rec = json.loads((bag / 'trial.json').read_text())['recording']
    assert rec['closed'] and [r['part'] for r in rec['parts']] == [p.name for p in parts]
    assert all(r['closed_utc'] for r in rec['parts'])


def test_sigterm_stops_run_like_ctrl_c_and_closes_every_part(tmp_path):
    """kill, timeout and systemd send SIGTERM: run stops every node, closes the open part and
    trial.json, exits 130 and says how to continue (SIGTERM was a hard kill: the open part
    was left without its metadata.yaml)."""
    p, bag = long_run(tmp_path, isolated_env())
    _, err = stop(p, signal.SIGTERM, 60)
    assert p.returncode == 130, err[-3000:]
    assert 'Traceback' not in err
    last = err.strip().splitlines()[-1]
    # where it stood (the newest sample's time, the share of the trial), how to continue
    assert re.fullmatch(r'run: interrupted at t = \d\d:\d\d:\d\d \(\d+\.\d % of the trial\), '
                        r'every node stopped; continue it with: peltier-chamber run --resume '
                        + re.escape(str(bag)), last), last
    parts = sorted(bag.glob('part_*'))
    assert len(parts) >= 2 and all((part / 'metadata.yaml').is_file() for part in parts)
    assert json.loads((bag / 'trial.json').read_text())['recording']['closed']


def test_sigkill_keeps_everything_up_to_the_last_flush(tmp_path):
    env = isolated_env()
    p, bag = long_run(tmp_path, env)
    wait_for(lambda: len(list(bag.glob('part_*/metadata.yaml'))) >= 3 or p.poll() is not None,
             90, what='a third flushed part')          # the kill lands inside a later part
    p.kill()
    p.communicate(timeout=30)
    parts = sorted(bag.glob('part_*'))
    closed = complete_parts(bag)
    unclosed = [part for part in parts if part not in closed]     # the part being written
    assert len(closed) >= 3 and len(unclosed) <= 1
    counts = Counter(t for t, _, _ in read_messages(bag))
    n_air, _ = contiguous_samples(bag)     # everything of the closed parts, in order
    assert n_air == counts['/chamber/air_temperature'] > 100
    from peltier_chamber.report import write_report
    m = write_report(bag, tmp_path / 'report', csv=False)
    assert m['partial'] and m['unclosed_parts'] == [part.name for part in unclosed]
    assert m['partial_reasons'][-1].startswith('interrupted: ')     # no trial_complete
    if unclosed:
        assert m['partial_reasons'][0].startswith('killed: 1 part(s) never closed')


def test_a_bag_without_the_needed_topics_is_refused_with_their_names(tmp_path):
    w = RotatingBagWriter(tmp_path / 'bag')
    w.add_topic('/chamber/duty', 'std_msgs/msg/Float64')
    w.write('/chamber/duty', 0, w.typestore.serialize_cdr(
        w.typestore.types['std_msgs/msg/Float64'](data=0.5), 'std_msgs/msg/Float64'))
    w.close()
    with pytest.raises(DataError, match=r"\['reference', 'air_temperature'\]"):
        load_series(tmp_path / 'bag')


def test_a_message_lost_before_the_drain_is_counted_and_reported_not_silent(tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64
    from peltier_chamber.nodes.common import DATA_QOS
    from peltier_chamber.nodes.recorder import Recorder
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        rec = Recorder(namespace='c', context=ctx, parameter_overrides=[
            Parameter('bag', value=str(tmp_path / 'bag')), Parameter('queue_depth', value=10)])
        node = rclpy.create_node('pub', namespace='c', context=ctx)
        pub = node.create_publisher(Float64, 'duty', DATA_QOS)
        wait_for(lambda: pub.get_subscription_count() == 1, 10.0)
        from rclpy.duration import Duration
        for k in range(5):
            pub.publish(Float64(data=k / 10))
        # delivery is asynchronous (DDS, reliable): wait until the recorder's reader has it
        assert pub.wait_for_all_acked(Duration(seconds=10))
        assert rec.drain() == 5 and rec.lost == {}
        for k in range(5, 35):                 # 30 more into a 10-deep queue, no drain between
            pub.publish(Float64(data=k / 10))
        assert pub.wait_for_all_acked(Duration(seconds=10))
        assert rec.drain() == 10
        assert rec.lost == {'/c/duty': 20}
        assert rec.diag.level == 'ERROR'
        rec.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    got = [m.data for topic, _, m in read_messages(tmp_path / 'bag')]
    assert got == [k / 10 for k in range(5)] + [k / 10 for k in range(25, 35)]


@contextmanager
def recorder_with_publishers(tmp_path, **params):
    """A recorder on namespace /c (its bag tmp_path/bag, ``params`` its other parameters) and
    a node publishing its duty and /clock, matched: yields (recorder, duty(value), tick(t_s));
    the nodes and the context end with the block (the recorder's end closes the bag)."""
    import rclpy
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64
    from peltier_chamber.nodes import recorder as recorder_module
    from peltier_chamber.nodes.common import DATA_QOS
    from peltier_chamber.nodes.topics import CLOCK_QOS
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        rec = recorder_module.Recorder(namespace='c', context=ctx, parameter_overrides=[
            Parameter('bag', value=str(tmp_path / 'bag')),
            *[Parameter(k, value=v) for k, v in params.items()]])
        node = rclpy.create_node('pub', namespace='c', context=ctx)
        pub = node.create_publisher(Float64, 'duty', DATA_QOS)
        clock = node.create_publisher(Clock, '/clock', CLOCK_QOS)
        wait_for(lambda: pub.get_subscription_count() == 1 and
                 clock.get_subscription_count() == 1, 10.0)
        yield (rec, lambda v: pub.publish(Float64(data=float(v))),
               lambda t: clock.publish(Clock(clock=to_stamp(t))))
        rec.destroy_node()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def drained(rec, n: int) -> int:
    """Drain until ``n`` messages have come (DDS delivery, not physics); returns how many."""
    got = [0]
    wait_for(lambda: got.__setitem__(0, got[0] + rec.drain()) or got[0] >= n, 10.0,
             what=f'{n} message(s) drained')
    return got[0]


def test_a_write_error_mid_trial_closes_the_bag_with_an_error_and_keeps_what_was_written(
        tmp_path):
    import errno
    with recorder_with_publishers(tmp_path) as (rec, duty, tick):
        tick(100.0)                                   # the graph's time: the bag's time axis
        for k in range(5):
            duty(k / 10)
        assert drained(rec, 6) == 6

        def disk_full(*_):
            raise OSError(errno.ENOSPC, 'No space left on device')
        rec.writer._writer.write = disk_full          # the device fills up now
        for k in range(5, 10):
            duty(k / 10)
        wait_for(lambda: rec.drain() >= 0 and bool(rec.failed), 10.0, what='the failed write')
        assert 'No space left on device' in rec.failed
        assert rec.diag.level == 'ERROR' and rec.diag.values['recording_write']
    got = [(topic, t, getattr(m, 'data', None)) for topic, t, m in read_messages(tmp_path / 'bag')]
    assert got == [('/clock', 100 * 10**9, None)] + [('/c/duty', 100 * 10**9, k / 10)
                                                     for k in range(5)]
    rec = json.loads((tmp_path / 'bag' / 'trial.json').read_text())['recording']
    assert 'No space left on device' in rec['failed'] and rec['closed']


def test_every_part_is_on_the_graph_clock_and_the_parts_tile_the_trial(tmp_path):
    """Sensor topics, /diagnostics (stamped on each node's clock), profile_complete and
    trial_complete (latched, received before the first /clock): all logged on the graph's
    clock, so each part's metadata.yaml gives its real start and duration."""
    import yaml
    bag = tmp_path / 'bag'
    spec = ChamberSpec(plant='fopdt', duration_s=7200.0, precondition=False)
    trial = run_graph([spec], bags=[bag], flush_interval_s=1.0, timeout_s=300)[0]
    assert trial.samples == 7201
    parts = complete_parts(bag)
    assert len(parts) >= 2                    # several seconds of wall time, 1-s flushes
    spans = []
    for part in parts:
        meta = yaml.safe_load((part / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        start = meta['starting_time']['nanoseconds_since_epoch']
        spans.append((start, start + meta['duration']['nanoseconds']))
    assert spans[0][0] == 0 and spans[-1][1] == 7200 * 10**9      # the trial: 0 to 2 h
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))     # in order, no overlap
    # every part is about as long as its share of the trial; none spans decades
    assert sum(b - a for a, b in spans) <= 7200 * 10**9
    seen = Counter()
    for topic, t_ns, _ in read_messages(bag):
        seen[topic] += 1
        assert 0 <= t_ns <= 7200 * 10**9, (topic, t_ns)
    assert seen['/diagnostics'] >= 1
    assert seen['/chamber/profile_complete'] >= 1 and seen['/chamber/trial_complete'] >= 1
    rec = json.loads((bag / 'trial.json').read_text())['recording']
    assert rec['closed'] and len(rec['parts']) == len(parts)
    assert [(r['graph_start_ns'], r['graph_end_ns']) for r in rec['parts']] == spans


@pytest.mark.parametrize('clock_wait_s', [0.0, 10.0], ids=['graph-with-clock', 'default'])
def test_messages_before_the_first_clock_wait_for_it_as_long_as_the_graph_says(tmp_path,
                                                                              clock_wait_s):
    """Duties received before the first /clock, the recorder started long ago (3 h of wall
    time, set on the node, not waited): with clock_wait_s = 0 (chamber_bringup's and run's
    graphs) they are logged at the first /clock, 100 s, however long the start took; with the
    default 10 s the recorder has given up on a clock and logs them at their reception time
    (wall clock), as for a graph without /clock."""
    t_wall_ns = time.time_ns()
    with recorder_with_publishers(tmp_path, clock_wait_s=clock_wait_s) as (rec, duty, tick):
        rec._started -= 3 * 3600.0
        for k in range(5):
            duty(k / 10)
        assert drained(rec, 5) == 5
        tick(100.0)
        assert drained(rec, 1) == 1
        assert rec.diag.level == 'OK'
    got = [(topic, t) for topic, t, _ in read_messages(tmp_path / 'bag')]
    assert ('/clock', 100 * 10**9) in got
    duty_t = [t for topic, t in got if topic == '/c/duty']
    assert len(duty_t) == 5
    if clock_wait_s == 0.0:
        assert duty_t == [100 * 10**9] * 5
    else:
        assert all(t_wall_ns <= t <= time.time_ns() for t in duty_t)


def test_the_disk_filling_up_is_an_error_before_it_is_full_and_clears_when_space_is_freed(
        tmp_path):
    """check_disk with the free space given (no disk is filled): nothing before the first
    write. Two clocks 100 s apart, 2 GiB written in an hour of wall time (set, not waited):
    10 GiB free is 5.0 h of recording while the 1000-s trial still records 18 GiB (2 GiB per
    100 s of graph time, 900 s to go): ERROR, recording_disk = the forecast (the alarm node's
    recording/disk). The same disk with 50 s of the trial to go (1 GiB) fits: OK. Under 256 MiB
    free is an ERROR whatever is left."""
    with recorder_with_publishers(tmp_path, trial_duration_s=1000.0) as (rec, duty, tick):
        assert rec.check_disk(free=1) == '' and rec.diag.level == 'OK'    # nothing written
        for t in (100.0, 200.0):
            tick(t)
            duty(0.5)
            assert drained(rec, 2) == 2
        rec._first_write_wall -= 3600.0                 # as if it had written for an hour
        rec.writer.bytes_written = lambda: 2 * 2**30
        want = ('the disk fills up in about 5.0 h at the rate the trial writes (10240 MiB '
                'free; the trial still records about 18432 MiB)')
        assert rec.check_disk(free=10 * 2**30) == want
        assert (rec.diag.level, rec.diag.message, rec.diag.values['recording_disk'],
                rec.diag.values['recording']) == ('ERROR', want, want, 'problem')
        rec._trial_duration_s = 150.0                   # 50 s to go: 1 GiB, it fits
        assert rec.check_disk(free=10 * 2**30) == ''
        assert (rec.diag.level, rec.diag.values['recording_disk']) == ('OK', '')
        assert rec.check_disk(free=100 * 2**20) == 'only 100 MiB free on the device'
        assert rec.diag.level == 'ERROR'


def test_the_forecast_counts_the_other_writers_on_the_device(tmp_path):
    """Two chambers (or a log) on one disk: each recorder's own writes are only its share of
    how fast the device fills. The free space fell 10 GiB in the hour since the first check
    while this trial wrote 2 GiB: the device fills at 5 x the trial's rate, 10 GiB free is
    1.0 h; and the rest of the trial (1 GiB with 50 s to go) fits only with the others' share
    of it (5 GiB): it does with 10 GiB free, not with 3 GiB (the device then fell 17 GiB in
    the hour: 8.5 x, and the rest's share is 8.5 GiB)."""
    with recorder_with_publishers(tmp_path, trial_duration_s=1000.0) as (rec, duty, tick):
        for t in (100.0, 200.0):
            tick(t)
            duty(0.5)
            assert drained(rec, 2) == 2
        rec._first_write_wall -= 3600.0
        rec.writer.bytes_written = lambda: 0
        assert rec.check_disk(free=20 * 2**30) == ''          # the first check: the baseline
        wall0, free0, _ = rec._free_first
        rec._free_first = (wall0 - 3600.0, free0, 0)           # an hour ago
        rec.writer.bytes_written = lambda: 2 * 2**30
        assert rec.check_disk(free=10 * 2**30) == (
            'the disk fills up in about 1.0 h at the rate the device fills (5.0 x what the '
            'trial writes: other writers on it) (10240 MiB free; the trial still records '
            'about 18432 MiB)')
        rec._trial_duration_s = 150.0                           # 50 s to go: 1 GiB (x 5)
        assert rec.check_disk(free=10 * 2**30) == ''
        # 3 GiB free: 17 GiB fell in the hour (8.5 x), 0.18 h left, 8.5 GiB are the rest's
        assert rec.check_disk(free=3 * 2**30) == (
            'the disk fills up in about 0.2 h at the rate the device fills (8.5 x what the '
            'trial writes: other writers on it) (3072 MiB free; the trial still records '
            'about 1024 MiB)')


def test_messages_held_past_the_cap_drop_the_oldest_and_say_so(tmp_path, monkeypatch):
    """clock_wait_s 0 and at most 3 held messages: five duties before the first /clock keep
    the newest three (diagnostics would go first), which are logged at the first /clock; the
    drop is an ERROR naming the count (recording_held)."""
    from peltier_chamber.nodes import recorder as recorder_module
    monkeypatch.setattr(recorder_module, 'HOLD_MAX', 3)
    with recorder_with_publishers(tmp_path, clock_wait_s=0.0) as (rec, duty, tick):
        for k in range(5):
            duty(k / 10)
        wait_for(lambda: rec.drain() >= 0 and rec._held_dropped >= 2 and
                 sum(t == '/c/duty' for t, _, _ in rec._held) == 3, 10.0,
                 what='five duties held, two dropped')
        assert rec.diag.level == 'ERROR' and 'received before the first /clock dropped' in \
            rec.diag.values['recording_held']
        tick(100.0)
        wait_for(lambda: rec.drain() >= 0 and rec._clock_ns is not None, 10.0,
                 what='the first /clock')
    got = [(t, m.data) for topic, t, m in read_messages(tmp_path / 'bag') if topic == '/c/duty']
    assert got == [(100 * 10**9, 0.2), (100 * 10**9, 0.3), (100 * 10**9, 0.4)]


def test_a_trial_larger_than_the_free_space_is_told_at_the_start():
    from peltier_chamber.recording.bag import space_warning
    # 36 days at 1 s: 3,110,401 samples, 965 bytes each in MCAP: 2,862 MiB
    text = space_warning('/data/lot42', 3_110_401, 'mcap', free=1024 * 2**20)
    assert text == ('bag /data/lot42: the trial records about 2862 MiB (965 bytes a sample in '
                    'mcap), only 1024 MiB are free on the device: the recording stops at about '
                    '36 % of the trial (free space, or choose another path)')
    assert space_warning('/data/lot42', 3_110_401, 'mcap', free=3000 * 2**20) == ''
    assert space_warning('/data/lot42', 3_110_401, 'sqlite3', free=0) == ''   # no figure


def test_chambers_on_one_disk_are_told_together(tmp_path):
    """Two 1,000,000-sample trials in MCAP (921 MiB each) on one device with 1,500 MiB free:
    each alone fits, both do not: one warning naming both bags."""
    from peltier_chamber.recording.bag import space_warnings
    a, b = tmp_path / 'a', tmp_path / 'b'
    assert space_warnings([(a, 1_000_000, 'mcap')], free=1500 * 2**20) == []
    assert space_warnings([(a, 1_000_000, 'mcap'), (b, 1_000_000, 'mcap')],
                          free=1500 * 2**20) == [
        f'bags {a}, {b}: the 2 trials record about 1841 MiB together (965 bytes a sample in '
        'mcap), only 1500 MiB are free on their device: the recording stops at about 81 % of '
        'the trials (free space, or choose another path)']
    # the real device of tmp_path: both bags on it, grouped (nothing to warn here: 2 samples)
    assert space_warnings([(a, 1, 'mcap'), (b, 1, 'mcap')]) == []
