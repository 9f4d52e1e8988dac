"""The report streams a bag: same numbers as the array formulas, rows cut across parts counted
once, partial trials and missing samples told, bad paths refused in one line."""
import json
import shutil

import numpy as np
import pytest

from peltier_chamber.core.errors import ConfigError, DataError
from peltier_chamber.core.metrics import (INDEX_KEYS, TRACKING_KEYS, performance_indices,
                                          regression, trial_metrics)
from peltier_chamber.recording.bag import RotatingBagWriter
from peltier_chamber.report import load_series, write_report
from test.metric_checks import assert_streamed_metrics

NS = '/chamber'
TEMPS = ('reference', 'air_temperature', 'cell_temperature', 'cell_reference')


class Trial:
    """A synthetic trial written with the recorder's writer: 1-s samples, a reference with a
    4 -> 12 degC step at t = 5000 s, a lagging noisy air, the face a line of the air."""

    def __init__(self, n=8_000, seed=0, face_on_air=True):
        rng = np.random.default_rng(seed)
        t = np.arange(n, dtype=float)
        self.t = t
        self.ref = np.where(t < 5000, 4.0, 12.0) + 0.5 * np.sin(t / 900.0)
        self.air = self.ref - 0.1 + rng.normal(0, 0.15, n)
        rise = 4.0 + 8.0 * (1 - np.exp(-np.arange(300) / 60.0))
        self.air[5000:5300] = rise[:max(0, min(300, n - 5000))]
        self.face = (2.0 * self.air - 4.0 if face_on_air
                     else 20.0 + rng.normal(0, 1.0, n))
        self.fref = self.face + 0.3
        self.duty = np.clip(rng.normal(0, 0.4, n), -1, 1)
        self.power = np.abs(self.duty) * 50.0

    def write(self, root, *, flush_every=None, skip=None, end=True, storage='mcap'):
        """Batches of 100 samples, topic by topic (as a drain gives them); ``flush_every``
        batches a wall-clock rotation, with the sample at the batch edge cut in two;
        ``skip``: {topic: indices} left out."""
        wall = [0.0]
        w = RotatingBagWriter(root, storage=storage, split_duration_s=1e7, flush_interval_s=1.0,
                              wall_clock=lambda: wall[0])
        store = w.typestore
        T = store.types
        for name in TEMPS:
            w.add_topic(f'{NS}/{name}', 'sensor_msgs/msg/Temperature')
        for name in ('duty', 'electrical_power'):
            w.add_topic(f'{NS}/{name}', 'std_msgs/msg/Float64')
        w.add_topic(f'{NS}/trial_complete', 'std_msgs/msg/Bool')
        skip = skip or {}
        vals = {'reference': self.ref, 'air_temperature': self.air,
                'cell_temperature': self.face, 'cell_reference': self.fref}

        def temp(k, v):
            return store.serialize_cdr(T['sensor_msgs/msg/Temperature'](
                header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                    sec=k, nanosec=0), frame_id='x'), temperature=float(v), variance=0.0),
                'sensor_msgs/msg/Temperature')

        def f64(v):
            return store.serialize_cdr(T['std_msgs/msg/Float64'](data=float(v)),
                                       'std_msgs/msg/Float64')
        n = self.t.size
        pending = []        # the cut sample's late topics go into the next part
        for b, k0 in enumerate(range(0, n, 100)):
            ks = range(k0, min(n, k0 + 100))
            batch = list(pending)
            pending = []
            cut = flush_every and (b + 1) % flush_every == 0
            for name in TEMPS:
                for k in ks:
                    if k in skip.get(name, ()):
                        continue
                    item = (k * 10**9, f'{NS}/{name}', temp(k, vals[name][k]))
                    if cut and k == ks[-1] and name in ('air_temperature', 'cell_reference'):
                        pending.append(item)
                    else:
                        batch.append(item)
            for k in ks:
                if k not in skip.get('duty', ()):
                    batch.append((k * 10**9, f'{NS}/duty', f64(self.duty[k])))
                batch.append((k * 10**9, f'{NS}/electrical_power', f64(self.power[k])))
            w.write_batch(batch)
            if cut:
                wall[0] += 2.0                    # the next batch opens the next part
        if pending:
            w.write_batch(pending)
        if end:
            w.write(f'{NS}/trial_complete', (n - 1) * 10**9, store.serialize_cdr(
                T['std_msgs/msg/Bool'](data=True), 'std_msgs/msg/Bool'))
        w.close()
        (root / 'trial.json').write_text(json.dumps({'duration_s': float(n - 1),
                                                     'profile': 'p.csv', 'plant': 'fopdt'}))
        return w

    def expected(self):
        m = trial_metrics(self.air, self.ref)
        m.update(performance_indices(self.t, self.air, self.ref, 100 * self.duty))
        return m


@pytest.mark.parametrize('flush_every,parts', [(13, 7), (1, 81)], ids=['1300-s', '100-s'])
def test_metrics_equal_the_array_formulas_and_rows_cut_across_parts_count_once(tmp_path,
                                                                             flush_every, parts):
    """Parts of 1300 s and of 100 s (shorter than the report's 600-s edge: a part closed every
    60 s of wall time at real-time speed): every sample a cut split counts once."""
    tr = Trial()
    w = tr.write(tmp_path / 'bag', flush_every=flush_every)
    assert len(w.parts) == parts                      # 80 batches, a new part every flush_every
    m = write_report(tmp_path / 'bag', tmp_path / 'r', jobs=1)
    want = tr.expected()
    assert m['samples'] == tr.t.size and m['incomplete_sample_times'] == 0
    assert_streamed_metrics(m, want)
    for k in INDEX_KEYS:
        assert m[k] == pytest.approx(want[k], rel=1e-9), k
    for key, (x, y) in (('regression_air_on_reference', (tr.ref, tr.air)),
                        ('regression_face_on_air', (tr.air, tr.face))):
        for f in ('slope', 'intercept'):
            assert m[key][f] == pytest.approx(regression(x, y)[f], rel=1e-9, abs=1e-12)
    assert m['cumulative_abs_duty_h'] == pytest.approx(np.abs(tr.duty).sum() / 3600, rel=1e-12)
    assert m['electrical_energy_wh'] == pytest.approx(tr.power.sum() / 3600, rel=1e-12)
    assert not m['partial'] and set(m['missing_samples'].values()) == {0}
    # two processes give the same numbers; the CSV holds every sample once, in order
    from peltier_chamber.report import compute, scan_bag
    m2 = compute(scan_bag(tmp_path / 'bag'), jobs=2)[2]
    for k in TRACKING_KEYS + INDEX_KEYS:
        assert m2[k] == pytest.approx(m[k], rel=1e-12), k
    rows = np.loadtxt(tmp_path / 'r' / 'series.csv', delimiter=',', skiprows=1)
    np.testing.assert_array_equal(rows[:, 0], tr.t)
    np.testing.assert_allclose(rows[:, 2], tr.air, rtol=1e-8)
    np.testing.assert_allclose(rows[:, 5], tr.duty, rtol=1e-8)      # the duty held across cuts
    s = load_series(tmp_path / 'bag')
    np.testing.assert_array_equal(s['cell_reference'], tr.fref)
    np.testing.assert_array_equal(s['duty'], tr.duty)


def test_figures_units_and_zoom_titles(tmp_path):
    Trial(face_on_air=False).write(tmp_path / 'bag')
    m = write_report(tmp_path / 'bag', tmp_path / 'r')
    page = (tmp_path / 'r' / 'index.html').read_text()
    assert 'degC' not in page and '<td>°C²</td>' in page and '<td>°C·min</td>' in page
    # the face is noise around 20 degC: no face-vs-air figure, and the page says why
    assert m['regression_face_on_air']['r2'] < 0.01
    assert not (tmp_path / 'r' / 'face_air.png').exists()
    assert 'No face-vs-air regression figure: the line explains R²' in page
    for png in ('tracking', 'zoom', 'face_duty', 'scatter', 'residuals'):
        data = (tmp_path / 'r' / f'{png}.png').read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, png
    from peltier_chamber.report.figures import describe_transient
    from peltier_chamber.report.load import scan_bag
    from peltier_chamber.report.summary import Plan, summarise_bag
    scan = scan_bag(tmp_path / 'bag')
    acc = summarise_bag(scan, Plan(0.0, 1.0))[0]
    step = acc.transients.centres(1)[0]
    # the step at 5000 s: 4 + 0.5 sin(4999/900) -> 12 + 0.5 sin(5000/900)
    assert step[1] == 5000.0
    assert describe_transient(step) == ('reference rise 3.67 → 11.67 °C in one sample, at '
                                        '1.39 h')
    # on a ramp: the whole monotone change through the steepest sample, from the zoom's rows
    t = np.arange(0.0, 7200.0)
    # 6 degC down in 30 min, the middle 10 min at 4 degC / 10 min (0.4 degC/min)
    ramp = np.interp(t, [0, 3000, 3600, 4200, 4800, 7200], [8.0, 8.0, 7.0, 3.0, 2.0, 2.0])
    c = (abs(ramp[3900] - ramp[3899]), 3900.0, ramp[3899], ramp[3900])
    assert describe_transient(c, {'t_s': t, 'reference': ramp}) == (
        'reference drop 8.00 → 2.00 °C over 30 min (steepest -0.40 °C/min), at 1.08 h')


def test_a_partial_trial_is_told_and_missing_samples_counted(tmp_path):
    tr = Trial(n=6000)
    tr.write(tmp_path / 'bag', flush_every=20, end=False,
             skip={'cell_reference': range(100, 105), 'duty': [7]})
    # a part the recorder never closed (killed): its data file without metadata
    parts = sorted((tmp_path / 'bag').glob('part_*'))
    shutil.copytree(parts[-1], tmp_path / 'bag' / 'part_9999')
    (tmp_path / 'bag' / 'part_9999' / 'metadata.yaml').unlink()
    m = write_report(tmp_path / 'bag', tmp_path / 'r')
    assert m['partial']
    assert any(r.startswith('killed: 1 part(s) never closed (part_9999') for r in
               m['partial_reasons'])
    assert any(r.startswith('interrupted: 1.67 h of the planned 1.67 h') for r in
               m['partial_reasons'])
    assert m['missing_samples'] == {'reference': 0, 'air_temperature': 0,
                                    'cell_temperature': 0, 'cell_reference': 5, 'duty': 1}
    page = (tmp_path / 'r' / 'index.html').read_text()
    assert 'Partial trial.' in page and 'cell_reference 5' in page
    assert json.loads((tmp_path / 'r' / 'metrics.json').read_text())['unclosed_parts'] == \
        ['part_9999']


def test_bad_paths_are_refused_in_one_line(tmp_path, capsys):
    from peltier_chamber.cli import main
    with pytest.raises(DataError, match='no such directory'):
        write_report(tmp_path / 'nope', tmp_path / 'r')
    (tmp_path / 'file').write_text('x')
    with pytest.raises(DataError, match='not a directory'):
        write_report(tmp_path / 'file', tmp_path / 'r')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(DataError, match='no complete rosbag2 bag'):
        write_report(tmp_path / 'empty', tmp_path / 'r')
    Trial(n=100).write(tmp_path / 'bag')
    with pytest.raises(ConfigError, match='--out /proc/report: cannot write there'):
        write_report(tmp_path / 'bag', '/proc/report')
    assert main(['report', str(tmp_path / 'nope'), '--out', str(tmp_path / 'r')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'no such directory' in err and 'Traceback' not in err
    assert main(['report', str(tmp_path / 'bag'), '--out', '/proc/report']) == 2
    assert '--out /proc/report' in capsys.readouterr().err


def test_the_alarms_of_the_trial_on_a_timeline(tmp_path):
    from peltier_chamber.core.alarms import AlarmMonitor, AlarmParams, AlarmSink
    Trial(n=3000).write(tmp_path / 'bag')
    m = write_report(tmp_path / 'bag', tmp_path / 'r0')
    assert m['alarms'] == {'raised': 0, 'open_at_end': 0}
    assert 'without the alarm node' in (tmp_path / 'r0' / 'index.html').read_text()
    # a 2 degC excursion from 600 to 1800 s: raised after the 10-min hold, cleared after it
    mon = AlarmMonitor(AlarmParams())
    sink = AlarmSink(tmp_path / 'bag' / 'alarms.jsonl')
    for t in range(0, 3000):
        air = 6.0 if 600 <= t < 1800 else 4.0
        for e in mon.step(float(t), 4.0, air, 0.1):
            sink.emit(e)
    sink.close()
    m = write_report(tmp_path / 'bag', tmp_path / 'r1')
    assert m['alarms'] == {'raised': 1, 'open_at_end': 0}
    png = (tmp_path / 'r1' / 'alarms.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and 'alarms.png' in (
        tmp_path / 'r1' / 'index.html').read_text()
    assert json.loads((tmp_path / 'r1' / 'metrics.json').read_text())['alarms']['raised'] == 1


@pytest.mark.parametrize('seed', range(6))
def test_each_topic_cut_at_its_own_sample_counts_every_sample_once(tmp_path, seed):
    """Parts cut where each topic's drain happened to be (a topic's cut up to 3 samples from
    another's), parts as short as one sample, a few messages missing: the report and
    load_series both find exactly the samples that have a reference and an air (load_series
    read the parts one after the other and lost the samples whose topics were cut apart)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(40, 120))
    wall = [0.0]
    w = RotatingBagWriter(tmp_path / 'bag', storage='mcap', split_duration_s=1e7,
                          flush_interval_s=1.0, wall_clock=lambda: wall[0])
    T = w.typestore.types
    for name in TEMPS:
        w.add_topic(f'{NS}/{name}', 'sensor_msgs/msg/Temperature')
    w.add_topic(f'{NS}/duty', 'std_msgs/msg/Float64')

    def temp(k):
        return w.typestore.serialize_cdr(T['sensor_msgs/msg/Temperature'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                sec=k, nanosec=0), frame_id='x'), temperature=float(k % 7), variance=0.0),
            'sensor_msgs/msg/Temperature')
    duty = w.typestore.serialize_cdr(T['std_msgs/msg/Float64'](data=0.25),
                                     'std_msgs/msg/Float64')
    topics = [f'{NS}/{t}' for t in TEMPS] + [f'{NS}/duty']
    bases = np.sort(rng.choice(np.arange(2, n - 2), size=int(rng.integers(3, 9)), replace=False))
    parts = [[] for _ in range(bases.size + 1)]
    missing = {}
    for topic in topics:
        cuts = np.maximum.accumulate(np.clip(bases + rng.integers(-3, 4, bases.size), 0, n))
        missing[topic] = set(rng.choice(n, size=2, replace=False).tolist())
        for k in range(n):
            if k not in missing[topic]:
                raw = duty if topic.endswith('duty') else temp(k)
                parts[int(np.searchsorted(cuts, k, side='right'))].append((k * 10**9, topic,
                                                                           raw))
    for batch in parts:
        if batch:
            w.write_batch(sorted(batch, key=lambda e: e[0]))
        wall[0] += 2.0                               # the next batch opens the next part
    w.close()
    (tmp_path / 'bag' / 'trial.json').write_text(json.dumps({'duration_s': float(n - 1)}))
    want = [k for k in range(n) if k not in missing[topics[0]] | missing[topics[1]]]
    assert len(w.parts) >= 3
    m = write_report(tmp_path / 'bag', tmp_path / 'r', jobs=1, csv=False)
    assert m['samples'] == len(want)
    np.testing.assert_array_equal(load_series(tmp_path / 'bag')['t_s'], want)
