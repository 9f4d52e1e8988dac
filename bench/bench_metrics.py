"""Streaming metrics against the array formulas on a 36-day (3,110,400-sample) synthetic trial.

Prints, for every metric of eqs (23)-(33) and the regression of the figures, the array value,
the streaming value (the samples fed in chunks of 3,600 as the report does, and one by one for
the first day), their relative difference, and the time and memory of each form.

    python bench/bench_metrics.py [--samples N] [--chunk N]
"""
from __future__ import annotations

import argparse
import math
import time
import tracemalloc

import numpy as np

from peltier_chamber.core.metrics import (INDEX_KEYS, TRACKING_KEYS, StreamingMetrics,
                                          performance_indices, regression, trial_metrics)


def synthetic(n: int, seed: int = 0):
    """A 36-day cold-chain-like trace: holds at 2-8 degC, defrost steps, door excursions; the
    chamber lags it with noise and a small bias; duty noisy."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    ref = 5.0 + 2.0 * np.sin(2 * np.pi * t / 86400.0) + np.where((t % 28800) < 1800, 6.0, 0.0)
    air = ref - 0.15 + rng.normal(0.0, 0.12, n) + 0.3 * np.sin(t / 53.0)
    duty = np.clip(rng.normal(0.0, 0.4, n), -1.0, 1.0)
    air[rng.integers(0, n, 40)] = np.nan              # sensor faults, left out and counted
    return t, ref, air, duty


def main() -> None:
    ap = argparse.ArgumentParser(allow_abbrev=False)
    ap.add_argument('--samples', type=int, default=3_110_400)
    ap.add_argument('--chunk', type=int, default=3600)
    a = ap.parse_args()
    t, ref, air, duty = synthetic(a.samples)

    tracemalloc.start()
    t0 = time.perf_counter()
    want = trial_metrics(air, ref)
    ok = np.isfinite(air)
    want.update(performance_indices(t[ok], air[ok], ref[ok], duty[ok]))
    want_fit = regression(ref, air)
    wall_arr = time.perf_counter() - t0
    peak_arr = tracemalloc.get_traced_memory()[1]
    tracemalloc.reset_peak()

    t0 = time.perf_counter()
    sm = StreamingMetrics()
    for i in range(0, a.samples, a.chunk):
        sl = slice(i, i + a.chunk)
        sm.add(ref[sl], air[sl], t[sl], duty[sl])
    got = sm.result()
    fit = sm.regression()
    wall_str = time.perf_counter() - t0
    peak_str = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()

    day = min(a.samples, 86400)
    t0 = time.perf_counter()
    one = StreamingMetrics()
    for k in range(day):
        one.add(ref[k], air[k], t[k], duty[k])
    wall_one = time.perf_counter() - t0
    day_chunked = StreamingMetrics()
    day_chunked.add(ref[:day], air[:day], t[:day], duty[:day])
    one_r, day_r = one.result(), day_chunked.result()

    print(f'{a.samples:,} samples ({a.samples / 86400:.1f} days at 1 s), '
          f'{got["invalid_samples"]} invalid; streaming in chunks of {a.chunk}')
    print(f'{"metric":<16}{"array":>22}{"streaming":>22}{"rel. diff":>12}')
    rows = [(k, want[k], got[k]) for k in TRACKING_KEYS + INDEX_KEYS]
    rows += [(f'fit {k}', want_fit[k], fit[k]) for k in ('slope', 'intercept', 'r2')]
    for k, w, g in rows:
        rel = abs(g - w) / abs(w) if w else abs(g - w)
        print(f'{k:<16}{w:>22.15g}{g:>22.15g}{rel:>12.1e}')
    print(f'medae: |streaming - array| = {abs(got["medae"] - want["medae"]):.2e} degC '
          '(bound: half a 0.001 degC bin)')
    worst = max(abs(one_r[k] - day_r[k]) / abs(day_r[k]) for k in TRACKING_KEYS + INDEX_KEYS
                if day_r[k] and math.isfinite(day_r[k]))
    print(f'one sample at a time vs one chunk (first {day:,} samples): worst rel. diff '
          f'{worst:.1e}; {day / wall_one:,.0f} samples/s one by one')
    print(f'array form:     {wall_arr:6.2f} s, peak {peak_arr / 2**20:7.1f} MiB traced')
    print(f'streaming form: {wall_str:6.2f} s, peak {peak_str / 2**20:7.1f} MiB traced '
          f'({a.samples / wall_str:,.0f} samples/s; the accumulator itself '
          f'{sm.hist.counts.nbytes / 2**20:.2f} MiB)')


if __name__ == '__main__':
    main()
