"""Robustness of the Table 8 cascade on the physical plant (figures, not a test).

Each main plant constant at -20 % and +20 % (the rest nominal, load 4 kg: the paper's validation
load), the nominal plant at load 0 / 4 / 8 kg, every one at ambient 5 / 15 / 20 / 25 degC, on
the bundled traces (the 24-h trace and the first ``--hours`` of the 36-day one) and on constant
holds at 2, 5 and 8 degC and at the ambient (where the paper saw ripple grow). One
``simulate_batch`` per plant variant (scenarios = traces and holds x ambients), seeded sensors.

Printed per variant: MAE of the measured air on the traces (mean, min, max over traces x
ambients) and the worst one, the share of trace samples at full cooling duty, and the two
detectors' verdicts.

Limit-cycle detector (on the holds, where a sustained oscillation can only come from the loop):
after 2 h of settling, the measured air's tracking error is smoothed by a 5-min moving average
(removes the sensor noise) and detrended; the hold has a limit cycle when its RMS exceeds
0.05 degC AND its normalised autocorrelation, after first falling below 0, comes back above 0.5
at a lag between 10 and 120 min (a periodic component; noise and a slow settling give neither).
Printed: holds with a limit cycle / holds run, and the largest peak-to-peak of the smoothed
air over all holds. Holds below the cooling floor + 0.5 degC (``core/plant/authority.py``) are
not run: that is an authority limit, not an instability.

Oscillation detector on the traces: the same test on 4-h half-overlapping windows of the error,
counted only in windows where the reference is nearly flat (its 5-min average moves less than
0.5 degC: a chamber lagging a rippling reference gives a periodic error that is no limit cycle)
and stays at least 1 degC above the floor (a chamber pinned at its floor follows none of it);
the bundled traces ripple by more than that in every 4-h window, so there the holds decide.
A scenario diverges when the error of its last 4 h exceeds 3 degC RMS while its reference there is
holdable.

Usage: python bench/bench_robustness.py [--hours 24] [--ambients 5,15,20,25] [--delta 0.2]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from peltier_chamber.core.config import config_dir
from peltier_chamber.core.engine import TrialConfig, simulate_batch
from peltier_chamber.core.plant.authority import chamber_authority
from peltier_chamber.core.plant.physical_plant import load_plant_params
from peltier_chamber.core.profiles import Profile, load_profile

CONSTANTS = ('r_theta_k_per_w', 'au_w_per_k', 'r_sink_k_per_w', 'c_air_j_per_k',
             'c_cell_j_per_k', 'c_sink_j_per_k', 'air_delay_s', 'face_delay_s')
H = 1.0


def moving_average(x, n):
    c = np.cumsum(np.r_[np.zeros((1,) + x.shape[1:]), x], axis=0)
    return (c[n:] - c[:-n]) / n


def periodic(seg, h=H, min_lag_s=600, max_lag_s=7200, rms_c=0.15) -> bool:
    """A detrended smoothed error segment with RMS above ``rms_c`` and an autocorrelation peak
    above 0.5 at a lag of ``min_lag_s`` .. ``max_lag_s``."""
    t = np.arange(seg.size)
    seg = seg - np.polyval(np.polyfit(t, seg, 1), t)
    if np.sqrt(np.mean(seg ** 2)) <= rms_c:
        return False
    f = np.fft.rfft(seg, 2 * seg.size)
    ac = np.fft.irfft(f * np.conj(f))[:seg.size]
    ac = ac / ac[0]
    # a periodic component: the autocorrelation first falls below 0 (half a period), then has
    # a peak above 0.5 inside the lag range; a smooth non-periodic residue (a slow settling
    # left after the detrend) stays high at short lags but never comes back after a trough
    neg = np.flatnonzero(ac < 0)
    if not neg.size:
        return False
    lo = max(int(min_lag_s / h), int(neg[0]))
    hi = min(int(max_lag_s / h), seg.size - 1)
    return bool(hi > lo and np.max(ac[lo:hi]) > 0.5)


def oscillating_windows(err, ref, floor_c, h=H, window_s=4 * 3600):
    """(windows counted, oscillating) for one trace scenario (module docstring)."""
    e = moving_average(err, int(300 / h))
    r = moving_average(ref, int(300 / h))
    w = int(window_s / h)
    total = bad = 0
    for a in range(0, e.size - w + 1, w // 2):
        if np.min(ref[a:a + w]) < floor_c + 1.0 or np.ptp(r[a:a + w]) > 0.5:
            continue
        total += 1
        bad += periodic(e[a:a + w])
    return total, bad


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--hours', type=float, default=24.0, help='hours of the 36-day trace')
    ap.add_argument('--ambients', default='5,15,20,25')
    ap.add_argument('--delta', type=float, default=0.2)
    ap.add_argument('--only', default='', help='run only the variants whose label contains this')
    args = ap.parse_args()
    ambients = [float(a) for a in args.ambients.split(',')]
    p24 = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    full = load_profile(config_dir() / 'profiles' / 'cold_chain_36d.csv')
    keep = full.t_s <= args.hours * 3600
    p36 = Profile(full.t_s[keep], full.temperature_c[keep], 'cold_chain_36d (first '
                  f'{args.hours:g} h)')
    duration = max(p24.duration_s, p36.duration_s)
    nominal = load_plant_params()
    floors = {amb: chamber_authority(nominal, amb, points=3).lowest_c for amb in ambients}
    scenarios = []                     # (kind, name, ambient, profile)
    for amb in ambients:
        for name, p in (('24h', p24), (f'36d[:{args.hours:g}h]', p36)):
            scenarios.append(('trace', name, amb, p))
        for hold in (2.0, 5.0, 8.0, amb):
            if hold >= floors[amb] + 0.5:
                scenarios.append(('hold', f'hold {hold:g}', amb,
                                  Profile(np.array([0.0, duration]), np.array([hold, hold]))))
    variants = [('nominal, 0 kg', {'load_mass_kg': 0.0}), ('nominal, 4 kg', {'load_mass_kg': 4.0}),
                ('nominal, 8 kg', {'load_mass_kg': 8.0})]
    for c in CONSTANTS:
        for sign in (-1, 1):
            v = getattr(nominal, c) * (1 + sign * args.delta)
            variants.append((f'{c} {sign * args.delta:+.0%}', {c: v, 'load_mass_kg': 4.0}))
    print(f'Table 8 cascade on the physical plant; traces 24h and 36d[:{args.hours:g}h], holds '
          f'at 2/5/8 degC and ambient; ambients {ambients} (floors '
          + ', '.join(f'{a:g}: {f:.2f}' for a, f in floors.items()) + ' degC); seed 0', flush=True)
    print(f'{"variant":24s} {"MAE mean":>8s} {"min":>6s} {"max":>6s}  {"worst trace":18s} '
          f'{"cool sat.":>9s}  {"limit cycles":>12s} {"hold p-p":>8s}  {"osc. windows":>12s}  '
          'diverged')
    t_all = time.perf_counter()
    worst_overall = (0.0, '')
    settle = int(2 * 3600 / H)
    for label, over in variants:
        if args.only not in label:
            continue
        cfgs = [TrialConfig(p, plant='physical', ambient_c=amb, seed=0, plant_overrides=over,
                            duration_s=duration, preview=False)    # a batch: the pure cascade
                for _, _, amb, p in scenarios]
        b = simulate_batch(cfgs)
        err = b.air_measured_c - b.reference_c
        maes, names, sat = [], [], []
        cycles = holds = osc_w = osc_b = 0
        cycling = []
        pp = 0.0
        diverged = []
        for j, (kind, name, amb, p) in enumerate(scenarios):
            n_end = int(p.duration_s / H) + 1
            e = err[:n_end, j]
            if kind == 'hold':
                holds += 1
                sm = moving_average(e[settle:], int(300 / H))
                if periodic(sm, rms_c=0.05):
                    cycles += 1
                    cycling.append(f'{name} @ {amb:g} °C (p-p {np.ptp(sm):.2f}, duty '
                                   f'{b.duty[settle:n_end, j].min():+.2f}..'
                                   f'{b.duty[settle:n_end, j].max():+.2f})')
                pp = max(pp, float(np.ptp(sm)))
                continue
            maes.append(float(np.mean(np.abs(e))))
            names.append(f'{name} @ {amb:g} °C')
            sat.append(float(np.mean(b.duty[:n_end, j] <= -0.999)))
            tot, bad = oscillating_windows(e, b.reference_c[:n_end, j], floors[amb])
            osc_w += tot
            osc_b += bad
            tail = slice(max(n_end - int(4 * 3600 / H), 0), n_end)
            if (np.sqrt(np.mean(e[tail] ** 2)) > 3.0
                    and np.min(b.reference_c[tail, j]) >= floors[amb] + 0.5):
                diverged.append(names[-1])
        maes = np.array(maes)
        k = int(np.argmax(maes))
        if maes[k] > worst_overall[0]:
            worst_overall = (float(maes[k]), f'{label}: {names[k]}')
        print(f'{label:24s} {maes.mean():8.3f} {maes.min():6.3f} {maes.max():6.3f}  '
              f'{names[k]:18s} {100 * np.mean(sat):8.1f} %  {cycles:5d} / {holds:<4d} '
              f'{pp:8.3f}  {f"{osc_b:5d} / {osc_w:<5d}" if osc_w else "  no window "}  '
              f'{", ".join(diverged) or "none"}', flush=True)
        for c in cycling:
            print(f'    limit cycle: {c}', flush=True)
    print(f'worst case: MAE {worst_overall[0]:.3f} °C ({worst_overall[1]}); '
          f'{time.perf_counter() - t_all:.0f} s wall')


if __name__ == '__main__':
    main()
