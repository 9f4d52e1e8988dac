"""The constant-memory trial monitor (SampleAligner / TrialMonitor) and run's progress."""
import io
import math
import time

import numpy as np
import pytest

from peltier_chamber.core.metrics import trial_metrics
from peltier_chamber.nodes.bringup import ChamberSpec
from peltier_chamber.nodes.monitor import STAMPED, SampleAligner
from peltier_chamber.nodes.trial import Progress, format_duration, run_graph
from test.nodes.graph_helpers import isolated_env, write_profile
from test.metric_checks import assert_streamed_metrics

NS = 1_000_000_000


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    for k, v in isolated_env().items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)


def synthetic(n, seed=0):
    rng = np.random.default_rng(seed)
    ref = 4.0 + 3.0 * np.sin(np.arange(n) / 5000.0)
    return {'reference': ref, 'air_temperature': ref + rng.normal(0.05, 0.2, n),
            'cell_temperature': ref - 3.0 + rng.normal(0, 0.1, n),
            'cell_reference': ref - 3.0, 'duty': rng.uniform(-1, 1, n)}


def feed(al, data, n, batch=300, drop=None, seed=1):
    """Topic-grouped batches as the tap delivers them (each topic in order, the duty of a
    batch's samples in the same batch or the next), checking the held samples stay bounded."""
    rng = np.random.default_rng(seed)
    worst = 0
    k = 0
    carry = []
    while k < n:
        m = int(rng.integers(1, batch))
        ks = range(k, min(k + m, n))
        for name in rng.permutation(STAMPED):
            for i in ks:
                if drop is not None and name == 'air_temperature' and drop[0] <= i < drop[1]:
                    continue
                al.stamped(name, i * NS, float(data[name][i]))
        for i in carry:
            al.duty(float(data['duty'][i]))
        split = len(ks) - int(rng.integers(0, 3))      # a few duties arrive in the next batch
        for i in list(ks)[:split]:
            al.duty(float(data['duty'][i]))
        carry = list(ks)[split:]
        al.poll()
        worst = max(worst, al.pending)
        k += m
    for i in carry:
        al.duty(float(data['duty'][i]))
    al.finish()
    return worst


def test_aligned_samples_and_metrics_equal_the_array_forms():
    n = 200_000
    data = synthetic(n)
    al = SampleAligner(keep_series=True, window=4096)
    worst = feed(al, data, n)
    assert worst <= 4096 + 300
    a = al.arrays()
    assert al.aligned == n and al.incomplete == 0 and al.late == 0
    np.testing.assert_array_equal(a['t_s'], np.arange(n, dtype=float))
    for name in STAMPED + ('duty',):
        np.testing.assert_array_equal(a[name], data[name])        # the duty by sample order
    exact = trial_metrics(a['air_temperature'], a['reference'])
    got = al.metrics.result()
    assert_streamed_metrics(got, exact)
    assert got['samples'] == n
    # the decimated record: every bin's min / max / mean are those of its samples
    rec = al.decimated()
    width = al.record.bin_s
    assert 2000 <= rec['t_s'].size <= 4000
    for name in ('air_temperature', 'duty'):
        v = data[name]
        bins = (np.arange(n) // width).astype(int)
        for b in (0, 777, rec['t_s'].size - 1):
            sel = v[bins == b]
            assert rec[f'{name}_min'][b] == sel.min() and rec[f'{name}_max'][b] == sel.max()
            assert rec[f'{name}_mean'][b] == pytest.approx(sel.mean(), rel=1e-12)


def test_memory_is_bounded_when_a_topic_drops_out_and_nothing_is_kept():
    n = 120_000
    data = synthetic(n, seed=2)
    al = SampleAligner(keep_series=False, window=2048)
    worst = feed(al, data, n, drop=(10_000, 90_000))    # the air sensor drops out for 80,000
    assert worst <= 2048 + 300                            # held samples bounded by the window
    assert len(al._duties) <= 2048 + 1 and al._kept == []
    assert al.incomplete == 80_000 and al.aligned == n - 80_000
    with pytest.raises(RuntimeError, match='keep_series=False'):
        al.arrays()
    assert al.metrics.result()['samples'] == n - 80_000


def test_progress_lines_on_a_terminal_and_off_it():
    now = [0.0]
    out = io.StringIO()
    p = Progress('tty', total=3600, dt_s=1.0, stream=out, clock=lambda: now[0])
    for k in range(0, 3601, 10):            # 10 samples per 0.25 s of wall time: 40 steps/s
        now[0] += 0.25
        p.update(k, 0.1234)
    p.close(3600, 0.1234)
    lines = out.getvalue().split('\r')[1:]
    assert len(lines) >= now[0] / 1.0                      # at least one per second
    assert '40 steps/s' in lines[-2] and 'MAE 0.1234 °C' in lines[-2]     # 3,590 in 90 s
    assert lines[-1].startswith('run: 100.0 %') and lines[-1].endswith('\n')
    now[0] = 0.0
    out = io.StringIO()
    p = Progress('lines', total=1000, dt_s=60.0, stream=out, clock=lambda: now[0])
    for k in range(1001):
        now[0] += 0.01
        p.update(k, math.nan)
    p.close(1000, math.nan)
    lines = out.getvalue().splitlines()
    assert [ln.split('%')[0].split()[-1] for ln in lines] == [
        f'{10.0 * i:.1f}' for i in range(1, 11)]            # one line per 10 %
    assert 't = 08:19:00' in lines[4]       # 500 samples of 60 s: the newest at 499 x 60 s
    assert format_duration(2 * 86400 + 3723) == '2 d 01:02:03'
    assert 'ETA 00:00:05' in lines[4] and 'MAE -' in lines[4]


def test_progress_of_a_pre_conditioned_trial_counts_the_profile():
    """While pre-conditioning the 10-% lines wait, and a line with the chamber time says so
    (once an hour of chamber time in a log, at 0, 1 and 2 h of 2.5 h; on a terminal at every
    refresh); from the profile's first sample the lines count the profile (never past 100 %)
    and the rate counts from there: 1,000 profile samples in 10 s after 30 s of
    pre-conditioning, 100 steps/s."""
    now = [0.0]
    out = io.StringIO()
    p = Progress('lines', total=1000, dt_s=1.0, stream=out, clock=lambda: now[0])
    for k in range(300):                    # 30 s of wall time, 9000 s of chamber time
        now[0] += 0.1
        p.update(0, math.nan, preconditioning=True, chamber_samples=30 * k + 1)
    pre = out.getvalue().splitlines()
    assert [x.split(' of chamber')[0] for x in pre] == [
        f'run: pre-conditioning, t = 0{h}:00:00' for h in (0, 1, 2)]
    assert pre[1].endswith('then for the announced lead), 00:00:12 of wall time')
    p.restart_at(0)
    for k in range(1, 1001):
        now[0] += 0.01
        p.update(k, 0.2)
    p.close(1000, 0.2)
    lines = out.getvalue().splitlines()[3:]
    assert len(lines) == 10 and lines[-1].startswith('run: 100.0 %  t = 00:16:39  100 steps/s')
    tty = io.StringIO()
    p = Progress('tty', total=1000, dt_s=1.0, stream=tty, clock=lambda: now[0])
    now[0] += 1.0
    p.update(0, math.nan, preconditioning=True, chamber_samples=1501)
    assert 'run: pre-conditioning, t = 00:25:00 of chamber time (the first reference held' \
        in tty.getvalue()


class Tracker:
    def __init__(self):
        self.times, self.done = [], []

    def update(self, done, mae_c):
        self.times.append(time.perf_counter())
        self.done.append(done)

    def close(self, done, mae_c):
        self.update(done, mae_c)


def test_run_metrics_equal_the_array_metrics_and_progress_is_live(tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 15), (600, 15), (601, 8), (3600, 8)])
    spec = ChamberSpec(profile=prof, precondition=False)
    tracker = Tracker()
    kept = run_graph([spec], keep_series=True, timeout_s=240, progress=tracker)[0]
    s = kept.series
    assert kept.samples == 3601
    exact = trial_metrics(s['air_temperature'], s['reference'])
    assert kept.metrics == exact                             # the exact array form when kept
    assert_streamed_metrics(kept.stream_metrics, exact)
    # the record bounds every sample
    rec = kept.record
    assert np.nanmin(rec['air_temperature_min']) == s['air_temperature'].min()
    assert np.nanmax(rec['duty_max']) == s['duty'].max()
    # progress: updates at least once a second of wall time, done grows to every sample
    gaps = np.diff(tracker.times)
    assert len(tracker.times) >= 5 and gaps.max() < 1.0, gaps.max()
    assert tracker.done[-1] == 3601 and np.all(np.diff(tracker.done) >= 0)
    # nothing kept: the same streaming metrics, no arrays
    lean = run_graph([spec], keep_series=False, timeout_s=240)[0]
    assert lean.series is None
    assert lean.metrics == kept.stream_metrics
