"""Eqs (23)-(33) against hand calculations."""
import math

import pytest

from peltier_chamber.core.errors import DataError
from peltier_chamber.core.metrics import performance_indices, tracking_metrics


def test_tracking_metrics_by_hand():
    # e = measured - reference = [0, -1, 2, -1]
    m = tracking_metrics([1.0, 1.0, 5.0, 3.0], [1.0, 2.0, 3.0, 4.0])
    assert m['mae'] == pytest.approx(1.0)
    assert m['medae'] == pytest.approx(1.0)
    assert m['mse'] == pytest.approx(1.5)
    assert m['rmse'] == pytest.approx(math.sqrt(1.5))
    assert m['bias'] == pytest.approx(0.0)
    assert m['sd'] == pytest.approx(math.sqrt(6.0 / 3.0))
    assert m['r2'] == pytest.approx(1.0 - 6.0 / 5.0)


def test_indices_by_hand():
    # t in s, time unit 60 s: dt = 1 min; e = [2, 1, 0]; u = [0, 1, 0.5]
    idx = performance_indices([0, 60, 120], [2.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.5])
    assert idx == pytest.approx({'ise': 5.0, 'iae': 3.0, 'itae': 1.0, 'tv': 1.5})


def test_refuses_mismatched_or_non_finite():
    with pytest.raises(DataError):
        tracking_metrics([1.0, 2.0], [1.0])
    with pytest.raises(DataError):
        tracking_metrics([1.0, float('nan')], [1.0, 2.0])


def test_trial_metrics_leave_out_and_count_invalid_samples():
    from peltier_chamber.core.metrics import trial_metrics
    m = trial_metrics([1.0, float('nan'), 2.0, 4.0], [1.0, 5.0, 2.0, 3.0])
    assert m['invalid_samples'] == 1 and m['samples'] == 4
    assert m['mae'] == pytest.approx(1 / 3, abs=1e-15)
    dead = trial_metrics([float('nan')] * 3, [1.0, 2.0, 3.0])
    assert dead["invalid_samples"] == 3 and math.isnan(dead["mae"])


# --- streaming forms ---------------------------------------------------------------------------
import numpy as np  # noqa: E402

from peltier_chamber.core.metrics import (INDEX_KEYS, TRACKING_KEYS, AbsErrorHistogram,  # noqa: E402
                                          Decimator, StreamingMetrics, StreamingRegression,
                                          regression, trial_metrics)


def synthetic_trial(n, seed=1, offset_c=5.0):
    """A cold-chain-like reference (holds, ramps, steps) and a measurement that lags and is
    noisy, with a few invalid samples; 1 s sampling."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    ref = offset_c + 3.0 * np.sin(t / 5000.0) + np.where((t // 20000) % 7 == 3, 8.0, 0.0)
    meas = ref - 0.1 + rng.normal(0.0, 0.2, n) + 0.5 * np.sin(t / 37.0)
    duty = np.clip(rng.normal(0.0, 0.3, n), -1, 1)
    meas[rng.integers(0, n, 25)] = np.nan
    return t, ref, meas, duty


def chunks_of(n, rng):
    i = 0
    while i < n:
        k = int(rng.integers(1, 50_000))
        yield slice(i, min(n, i + k))
        i += k


def test_streaming_equals_the_array_formulas_on_a_long_series_in_random_chunks():
    n = 1_000_000
    t, ref, meas, duty = synthetic_trial(n)
    sm = StreamingMetrics()
    for sl in chunks_of(n, np.random.default_rng(7)):
        sm.add(ref[sl], meas[sl], t[sl], duty[sl])
    got = sm.result()
    want = trial_metrics(meas, ref)
    ok = np.isfinite(meas)
    from peltier_chamber.core.metrics import performance_indices
    want.update(performance_indices(t[ok], meas[ok], ref[ok], duty[ok]))
    assert got['samples'] == n and got['invalid_samples'] == want['invalid_samples'] == 25
    for k in TRACKING_KEYS + INDEX_KEYS:
        if k == 'medae':
            continue
        assert abs(got[k] - want[k]) <= 1e-9 * abs(want[k]), (k, got[k], want[k])
    assert abs(got['medae'] - want['medae']) <= 0.0005 + 1e-12     # half a 0.001 degC bin
    fit, want_fit = sm.regression(), regression(ref, meas)
    for k in ('slope', 'intercept', 'r2'):
        assert abs(fit[k] - want_fit[k]) <= 1e-9 * abs(want_fit[k]), k


def test_scalar_chunked_and_merged_inputs_give_the_same_result():
    n = 3000
    t, ref, meas, duty = synthetic_trial(n, seed=3)
    one = StreamingMetrics()
    for k in range(n):
        one.add(ref[k], meas[k], t[k], duty[k])
    chunked = StreamingMetrics()
    chunked.add(ref, meas, t, duty)
    parts = [StreamingMetrics() for _ in range(3)]
    for acc, sl in zip(parts, (slice(0, 1), slice(1, 1700), slice(1700, n))):
        acc.add(ref[sl], meas[sl], t[sl], duty[sl])
    merged = parts[0]
    merged.merge(parts[1])
    merged.merge(parts[2])
    a, b, c = one.result(), chunked.result(), merged.result()
    for k in TRACKING_KEYS + INDEX_KEYS:
        assert a[k] == pytest.approx(b[k], rel=1e-12, abs=1e-15), k
        assert c[k] == pytest.approx(b[k], rel=1e-12, abs=1e-15), k
    assert a['medae'] == b['medae'] == c['medae']
    fast = StreamingMetrics()                  # python floats, no times: the numpy-free path
    for k in range(n):
        fast.add(float(ref[k]), float(meas[k]))
    untimed = StreamingMetrics()
    untimed.add(ref, meas)
    f, u = fast.result(), untimed.result()
    assert f['invalid_samples'] == u['invalid_samples'] > 0
    for k in TRACKING_KEYS:
        assert f[k] == pytest.approx(u[k], rel=1e-12, abs=1e-15), k


def test_running_moments_do_not_cancel_on_a_large_offset():
    # spread 1e-3 about 1e4: sum(x^2) - n*mean^2 keeps ~3 digits in double, Welford/Chan all
    rng = np.random.default_rng(0)
    x = 1e4 + rng.normal(0, 1e-3, 200_000)
    y = 2.0 * x + rng.normal(0, 1e-4, x.size)
    sr = StreamingRegression()
    for sl in chunks_of(x.size, rng):
        sr.add(x[sl], y[sl])
    d = x - x.mean()
    assert sr.sxx == pytest.approx(float(d @ d), rel=1e-9)
    assert sr.result()['slope'] == pytest.approx(regression(x, y)['slope'], rel=1e-9)


def test_histogram_median_by_hand():
    h = AbsErrorHistogram(bin_c=0.001, bound_c=1.0)
    h.add([0.0012, 0.0031, 0.5])
    assert h.median() == pytest.approx(0.0035)          # bin [0.003, 0.004), its centre
    h.add([0.0049])                                     # even count: mean of the middle two
    assert h.median() == pytest.approx(0.5 * (0.0035 + 0.0045))
    h.add([7.0, 8.0, 9.0, 10.0])                        # median now in the overflow bin
    assert math.isnan(h.median())


def test_fewer_than_two_valid_samples_give_nan_and_count():
    sm = StreamingMetrics()
    sm.add([1.0, 2.0], [float('nan'), 2.5])
    m = sm.result()
    assert m['samples'] == 2 and m['invalid_samples'] == 1 and math.isnan(m['mae'])
    with pytest.raises(DataError):
        sm.add([1.0, 2.0], [1.0])
    with pytest.raises(DataError):
        sm.add(1.0, 1.0, 5.0, 0.0)          # times on one chunk, not on the others


def test_decimator_keeps_a_one_sample_excursion_in_fixed_memory():
    n = 3_110_400                                       # 36 days at 1 s
    t = np.arange(n, dtype=float)
    v = np.full(n, 4.0)
    v[2_000_001] = 25.0                                 # a 1-s spike
    v[1_000_000] = -3.0
    d = Decimator(('air',), max_bins=1000, bin_s=1.0)
    for k in range(0, n, 100_000):
        d.add(t[k:k + 100_000], {'air': v[k:k + 100_000]})
    s = d.series()
    assert 500 <= s['t_s'].size <= 1000 and d.lo.shape == (1, 1000)
    assert d.bin_s == 4096.0                            # 1 s doubled until 36 d fit in 1000
    assert s['air_max'].max() == 25.0 and s['air_min'].min() == -3.0
    k = int(2_000_001 // d.bin_s)
    assert s['air_mean'][k] == pytest.approx(4.0 + 21.0 / 4096)
    assert s['air_max'][k + 1] == 4.0
