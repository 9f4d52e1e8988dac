"""``peltier-chamber report BAG --out DIR``: metrics and the paper's figures from a trial bag.

Reads the bag with ``rosbags`` only (no ROS runtime), aligns the stamped chamber topics by sample
time (as ``peltier-chamber run`` does, so the metrics are the same to rounding), and writes:
``metrics.json`` (eqs 27-33, eqs 23-26 over the trial, cumulative |duty| as the energy proxy and,
in simulation, the modules' electrical energy, the face-vs-air regression slope), ``series.csv`` (the aligned samples), PNG figures in the manner of
the paper's Figures 10-19 and an ``index.html`` that shows them with the metrics.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from .core.errors import DataError
from .core.metrics import performance_indices, trial_metrics
from .recording.bag import complete_parts, held_at, read_messages

NEEDED = ('reference', 'air_temperature')
OPTIONAL = ('cell_temperature', 'cell_reference')


def load_series(bag: str | Path, namespace: str | None = None) -> dict[str, np.ndarray]:
    """Aligned samples of one chamber: t_s and one array per topic (NaN where absent)."""
    tables: dict[str, dict[int, float]] = {}
    duty: list[tuple[int, float]] = []
    power: list[float] = []
    for topic, t_ns, msg in read_messages(bag):
        ns, _, name = topic.rpartition('/')
        if namespace is not None and ns != namespace.rstrip('/'):
            continue
        if name in NEEDED + OPTIONAL:
            st = msg.header.stamp
            tables.setdefault(name, {})[st.sec * 1_000_000_000 + st.nanosec] = msg.temperature
        elif name == 'duty':
            duty.append((t_ns, msg.data))
        elif name == 'electrical_power':
            power.append(msg.data)
    missing = [n for n in NEEDED if n not in tables]
    if missing:
        raise DataError(f'bag {bag}: no messages on the topic(s) {missing} (needed: '
                        f'{list(NEEDED)}; found: {sorted(tables) + (["duty"] if duty else [])})')
    keys = sorted(set(tables['reference']) & set(tables['air_temperature']))
    if len(keys) < 2:
        raise DataError(f'bag {bag}: fewer than 2 samples with both reference and air')
    out = {'t_s': np.array(keys, dtype=float) / 1e9}
    for name in NEEDED + OPTIONAL:
        tab = tables.get(name, {})
        out[name] = np.array([tab.get(k, np.nan) for k in keys], dtype=float)
    d = np.array([v for _, v in duty], dtype=float)
    if d.size >= len(keys):                       # lockstep: one duty per sample, in order
        out['duty'] = d[:len(keys)]
    elif d.size:
        out['duty'] = held_at(out['t_s'], np.array([t for t, _ in duty]) / 1e9, d)
    else:
        out['duty'] = np.full(len(keys), np.nan)
    out['electrical_power_w'] = np.array(power, dtype=float)
    return out


def _regression(x, y) -> dict[str, float]:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0:
        return {'slope': float('nan'), 'intercept': float('nan'), 'r2': float('nan')}
    slope, intercept = np.polyfit(x[ok], y[ok], 1)
    fit = slope * x[ok] + intercept
    ss = np.sum((y[ok] - y[ok].mean()) ** 2)
    return {'slope': float(slope), 'intercept': float(intercept),
            'r2': float(1 - np.sum((y[ok] - fit) ** 2) / ss) if ss > 0 else float('nan')}


def report_metrics(s: dict[str, np.ndarray]) -> dict:
    m = trial_metrics(s['air_temperature'], s['reference'])
    t, air, ref, duty = s['t_s'], s['air_temperature'], s['reference'], s['duty']
    ok = np.isfinite(air) & np.isfinite(ref) & np.isfinite(duty)
    if ok.sum() >= 2:
        m.update(performance_indices(t[ok], air[ok], ref[ok], 100.0 * duty[ok]))
    h = np.median(np.diff(t)) if t.size > 1 else 0.0
    m['cumulative_abs_duty_h'] = float(np.nansum(np.abs(duty)) * h / 3600.0)
    m['duration_h'] = float((t[-1] - t[0]) / 3600.0)
    p_w = s.get('electrical_power_w', np.empty(0))
    if p_w.size:                                  # simulation: the plant's electrical power
        m['electrical_energy_wh'] = float(np.sum(p_w) * h / 3600.0)
    m['regression_air_on_reference'] = _regression(ref, air)
    m['regression_face_on_air'] = _regression(air, s['cell_temperature'])
    return m


def _largest_transients(t, ref, n=3, half_window_s=3600.0):
    """Centres of the ``n`` largest reference changes, at least two windows apart."""
    step = np.abs(np.diff(ref, prepend=ref[0]))
    order = np.argsort(step)[::-1]
    centres = []
    for i in order:
        if step[i] <= 0 or len(centres) == n:
            break
        if all(abs(t[i] - c) > 2 * half_window_s for c in centres):
            centres.append(t[i])
    return sorted(centres)


def write_report(bag: str | Path, out: str | Path, title: str = '') -> dict:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = load_series(bag)
    m = report_metrics(s)
    (out / 'metrics.json').write_text(json.dumps(m, indent=2) + '\n')
    cols = ['t_s', 'reference', 'air_temperature', 'cell_temperature', 'cell_reference', 'duty']
    np.savetxt(out / 'series.csv', np.column_stack([s[c] for c in cols]), delimiter=',',
               header='time_s,reference_c,air_c,face_c,face_reference_c,duty', comments='',
               fmt='%.6g')
    info = {}
    sidecar = Path(bag) / 'trial.json'
    if sidecar.is_file():
        info = json.loads(sidecar.read_text())
    title = title or (f'{Path(info.get("profile", str(bag))).name}: controller '
                      f'{info.get("controller_set", "?")}, plant {info.get("plant", "?")}, '
                      f'ambient {info.get("ambient_c", "?")} degC')
    t_h = s['t_s'] / 3600.0
    step = max(1, t_h.size // 20000)             # plotting resolution of whole-trial views
    sl = slice(None, None, step)
    figs = []

    def save(fig, name, caption):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figs.append((name, caption))

    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(t_h[sl], s['reference'][sl], label='reference', color='k', lw=1.0)
    ax.plot(t_h[sl], s['air_temperature'][sl], label='chamber air (measured)', color='tab:blue',
            lw=0.8)
    ax.set(xlabel='time (h)', ylabel='temperature (°C)', title=f'Reference vs chamber air — {title}')
    ax.legend(loc='best')
    ax.grid(alpha=0.3)
    save(fig, 'tracking.png', 'Reference and chamber air over the whole trial')

    centres = _largest_transients(s['t_s'], s['reference'])
    if centres:
        fig, axes = plt.subplots(1, len(centres), figsize=(4 * len(centres), 3.6), squeeze=False)
        for ax, c in zip(axes[0], centres):
            w = (s['t_s'] >= c - 3600) & (s['t_s'] <= c + 3600)
            ax.plot(t_h[w], s['reference'][w], color='k', lw=1.0, label='reference')
            ax.plot(t_h[w], s['air_temperature'][w], color='tab:blue', lw=0.8, label='air')
            ax.set(xlabel='time (h)', ylabel='temperature (°C)', title=f'transient at {c / 3600:.2f} h')
            ax.grid(alpha=0.3)
        axes[0][0].legend(loc='best')
        save(fig, 'zoom.png', 'The largest reference transients, ±1 h, full resolution')

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    a1.plot(t_h[sl], s['cell_reference'][sl], color='tab:orange', lw=0.8, label='face reference')
    a1.plot(t_h[sl], s['cell_temperature'][sl], color='tab:red', lw=0.6, label='face (measured)')
    a1.set(ylabel='face temperature (°C)', title='Module face and duty')
    a1.legend(loc='best')
    a1.grid(alpha=0.3)
    a2.plot(t_h[sl], 100 * s['duty'][sl], color='tab:green', lw=0.6)
    a2.set(xlabel='time (h)', ylabel='duty (%), + heats')
    a2.grid(alpha=0.3)
    save(fig, 'face_duty.png', 'Face temperature, its reference from the air loop, and the duty')

    reg = m['regression_air_on_reference']
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(s['reference'][sl], s['air_temperature'][sl], '.', ms=2, alpha=0.4,
            label='samples')
    lo = np.nanmin([s['reference'].min(), np.nanmin(s['air_temperature'])])
    hi = np.nanmax([s['reference'].max(), np.nanmax(s['air_temperature'])])
    ax.plot([lo, hi], [lo, hi], 'k--', lw=1, label='identity')
    ax.plot([lo, hi], [reg['slope'] * lo + reg['intercept'], reg['slope'] * hi + reg['intercept']],
            'r-', lw=1, label=f'fit: slope {reg["slope"]:.3f}, intercept {reg["intercept"]:.3f}, '
            f'R² (eq. 33) {m["r2"]:.4f}')
    ax.set(xlabel='reference (°C)', ylabel='chamber air (°C)', title='Chamber vs reference')
    ax.legend(loc='upper left', fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, 'scatter.png', 'Chamber air against the reference, identity and regression')

    e = s['air_temperature'] - s['reference']
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={'width_ratios': [4, 1]})
    a1.plot(t_h[sl], e[sl], color='tab:purple', lw=0.6)
    a1.axhline(0, color='k', lw=0.8)
    a1.set(xlabel='time (h)', ylabel='residual air − reference (°C)',
           title=f'Residuals: MAE {m["mae"]:.3f} °C, bias {m["bias"]:+.3f} °C')
    a1.grid(alpha=0.3)
    a2.boxplot(e[np.isfinite(e)], showfliers=False)
    a2.set(ylabel='residual (°C)', xticks=[])
    save(fig, 'residuals.png', 'Residual time series and its distribution')

    reg_f = m['regression_face_on_air']
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(s['air_temperature'][sl], s['cell_temperature'][sl], '.', ms=2, alpha=0.4)
    xs = np.array([np.nanmin(s['air_temperature']), np.nanmax(s['air_temperature'])])
    ax.plot(xs, reg_f['slope'] * xs + reg_f['intercept'], 'r-',
            label=f'slope {reg_f["slope"]:.2f} (paper: 1.57–1.84)')
    ax.set(xlabel='chamber air (°C)', ylabel='module face (°C)', title='Face vs air')
    ax.legend(loc='upper left')
    ax.grid(alpha=0.3)
    save(fig, 'face_air.png', 'Face temperature against chamber air with the regression slope')

    rows = ''.join(f'<tr><td>{html.escape(k)}</td><td>{v:.6g}</td></tr>'
                   for k, v in m.items() if isinstance(v, (int, float)))
    imgs = ''.join(f'<figure><img src="{n}" alt="{html.escape(c)}"><figcaption>'
                   f'{html.escape(c)}</figcaption></figure>' for n, c in figs)
    parts = len(complete_parts(bag))
    (out / 'index.html').write_text(
        f'<!doctype html><html><head><meta charset="utf-8"><title>Trial report</title>'
        f'<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}}img{{max-width:100%}}'
        f'td{{padding:2px 12px}}</style></head><body><h1>Trial report</h1>'
        f'<p>{html.escape(title)}<br>bag: {html.escape(str(bag))} ({parts} part(s)), '
        f'{s["t_s"].size} samples over {m["duration_h"]:.2f} h</p>'
        f'<h2>Metrics</h2><table>{rows}</table><p><a href="series.csv">aligned series (CSV)</a>'
        f'</p><h2>Figures</h2>{imgs}</body></html>\n')
    return m
