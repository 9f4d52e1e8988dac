"""The report's PNG figures, in the manner of the paper's Figures 10-19.

Whole-trial figures are drawn from the decimated record (:class:`~peltier_chamber.core.metrics.
Decimator`): each bin's mean as a line and its min-max as a band, so a one-sample excursion
stays visible on a 36-day trial. The zooms are full rate. Every temperature is in °C.
"""
from __future__ import annotations

import math

import numpy as np

# a fit is drawn only when it says something about the data
MEANINGFUL_R2 = 0.5
MEANINGFUL_RANGE_C = 1.0


def fit_is_meaningful(fit: dict, x_range_c: float) -> tuple[bool, str]:
    """Whether a regression line is worth a figure, and if not, the sentence that says why."""
    if not math.isfinite(fit.get('slope', math.nan)):
        return False, f'fewer than 3 samples or a constant abscissa ({fit.get("n", 0)} samples)'
    if not x_range_c >= MEANINGFUL_RANGE_C:
        return False, (f'the abscissa spans only {x_range_c:.2f} °C (a fit needs at least '
                       f'{MEANINGFUL_RANGE_C:.0f} °C of range to mean anything)')
    if not fit['r2'] >= MEANINGFUL_R2:
        return False, (f'the line explains R² = {fit["r2"]:.3f} of the variance (below '
                       f'{MEANINGFUL_R2}): the two temperatures are not linearly related here')
    return True, ''


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _band(ax, t_h, s, name, color, label, lw=0.8):
    lo, hi, mean = s[f'{name}_min'], s[f'{name}_max'], s[f'{name}_mean']
    ax.fill_between(t_h, lo, hi, color=color, alpha=0.25, lw=0, step='mid')
    ax.plot(t_h, mean, color=color, lw=lw, label=label)


def describe_transient(c, window: dict | None = None) -> str:
    """A zoom's title: what the reference does there. ``c``: (|step|, t_s, before, after) of
    the steepest sample; ``window``: the zoom's full-rate ``t_s`` / ``reference``, from which
    the whole monotone change through that sample is measured (start and end value, duration,
    steepest rate)."""
    step, t_s, before, after = c
    kind = 'rise' if after > before else 'drop'
    if window is None or window['t_s'].size < 2:
        return f'reference {kind} {before:.2f} → {after:.2f} °C in one sample, at ' \
               f'{t_s / 3600:.2f} h'
    t, r = window['t_s'], window['reference']
    sign = 1.0 if after > before else -1.0
    i = int(np.clip(np.searchsorted(t, t_s), 0, t.size - 1))
    lo = i
    while lo > 0 and sign * (r[lo] - r[lo - 1]) > 0:
        lo -= 1
    hi = i
    while hi + 1 < t.size and sign * (r[hi + 1] - r[hi]) > 0:
        hi += 1
    dur_s = t[hi] - t[lo]
    dt = np.median(np.diff(t)) if t.size > 1 else 1.0
    rate = sign * step / dt * 60.0
    dur = f'{dur_s / 60:.0f} min' if dur_s >= 60 else f'{dur_s:.0f} s'
    return (f'reference {kind} {r[lo]:.2f} → {r[hi]:.2f} °C over {dur} (steepest '
            f'{rate:+.2f} °C/min), at {t_s / 3600:.2f} h')


def draw_all(out, rec: dict, zooms: list, transients: list, m: dict, title: str,
             bin_s: float, abs_error_counts: np.ndarray, abs_error_bin_c: float
             ) -> tuple[list, list]:
    """Writes the figures into ``out``; returns ``(figures, notes)``: (file, caption) pairs and
    sentences for the figures left out. ``abs_error_counts``: the |error| histogram (last bin:
    overflow)."""
    plt = _plt()
    figs, notes = [], []
    per_bin = (f'each line the mean of a {bin_s / 60:.3g}-min bin, the band its min-max'
               if bin_s > 1.0 else 'full rate')

    def save(fig, name, caption):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figs.append((name, caption))

    t_h = rec['t_s'] / 3600.0
    fig, ax = plt.subplots(figsize=(11, 4))
    _band(ax, t_h, rec, 'reference', 'k', 'reference', 1.0)
    _band(ax, t_h, rec, 'air', 'tab:blue', 'chamber air (measured)')
    pc = m.get('precondition') or {}
    # a pre-conditioned trial: the metrics are the profile's (chamber time: a device's clock
    # need not start at 0)
    start_h = pc['profile_start_s'] / 3600.0 if pc.get('duration_s', 0) > 0 else 0.0

    def mark_pre(ax, label=True):
        """The pre-conditioning shaded grey up to the profile's start (dotted)."""
        if start_h > 0 and t_h.size:
            ax.axvspan(float(t_h[0]), start_h, color='0.85', lw=0,
                       label='pre-conditioning (not in the metrics)' if label else None)
            ax.axvline(start_h, color='k', ls=':', lw=0.8)
    mark_pre(ax)
    ax.set(xlabel='chamber time (h)', ylabel='temperature (°C)',
           title=f'Reference and chamber air: {title}')
    ax.legend(loc='best')
    ax.grid(alpha=0.3)
    where = (f'; the profile starts at {start_h:.2f} h of chamber time, after '
             f'{pc["duration_s"] / 3600:.2f} h of pre-conditioning (grey)' if start_h > 0
             else '')
    save(fig, 'tracking.png', f'Reference and chamber air over the whole trial ({per_bin}'
         f'{where})')

    if zooms:
        fig, axes = plt.subplots(1, len(zooms), figsize=(4.4 * len(zooms), 3.8), squeeze=False)
        for ax, z, c in zip(axes[0], zooms, transients):
            ax.plot(z['t_s'] / 3600, z['reference'], color='k', lw=1.0, label='reference')
            ax.plot(z['t_s'] / 3600, z['air'], color='tab:blue', lw=0.8, label='air')
            err = np.nanmax(np.abs(z['air'] - z['reference'])) if z['t_s'].size else math.nan
            ax.set(xlabel='chamber time (h)', ylabel='temperature (°C)')
            ax.set_title(f'{describe_transient(c, z)}\nlargest |air − reference| {err:.2f} °C',
                         fontsize=8)
            ax.grid(alpha=0.3)
        axes[0][0].legend(loc='best')
        save(fig, 'zoom.png', 'The largest reference changes, ±1 h around each, full rate')

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    _band(a1, t_h, rec, 'face_reference', 'tab:orange', 'face reference')
    _band(a1, t_h, rec, 'face', 'tab:red', 'face (measured)', 0.6)
    a1.set(ylabel='face temperature (°C)', title='Module face and duty')
    mark_pre(a1)
    mark_pre(a2, label=False)
    a1.legend(loc='best')
    a1.grid(alpha=0.3)
    a2.fill_between(t_h, 100 * rec['duty_min'], 100 * rec['duty_max'], color='tab:green',
                    alpha=0.3, lw=0, step='mid')
    a2.plot(t_h, 100 * rec['duty_mean'], color='tab:green', lw=0.6)
    a2.set(xlabel='chamber time (h)', ylabel='duty (%), + heats')
    a2.grid(alpha=0.3)
    save(fig, 'face_duty.png', f'Face temperature, its reference from the air loop, and the '
         f'duty ({per_bin})')

    reg = m['regression_air_on_reference']
    ref, air = rec['reference_mean'], rec['air_mean']
    x_range = float(np.nanmax(rec['reference_max']) - np.nanmin(rec['reference_min']))
    ok, why = fit_is_meaningful(reg, x_range)
    if ok:
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        ax.plot(ref, air, '.', ms=3, alpha=0.5, label='bin means')
        lo, hi = np.nanmin([ref, air]), np.nanmax([ref, air])
        ax.plot([lo, hi], [lo, hi], 'k--', lw=1, label='identity')
        ax.plot([lo, hi], [reg['slope'] * lo + reg['intercept'],
                           reg['slope'] * hi + reg['intercept']], 'r-', lw=1,
                label=f'fit: slope {reg["slope"]:.3f}, intercept {reg["intercept"]:.3f} °C')
        ax.set(xlabel='reference (°C)', ylabel='chamber air (°C)',
               title=f'Chamber air on the reference (R², eq. 33: {m["r2"]:.4f})')
        ax.legend(loc='upper left', fontsize=8)
        ax.grid(alpha=0.3)
        save(fig, 'scatter.png', 'Chamber air against the reference, identity and the '
             'least-squares line over every sample')
    else:
        notes.append(f'No chamber-vs-reference regression figure: {why}.')

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={'width_ratios': [3, 2]})
    _band(a1, t_h, rec, 'error', 'tab:purple', 'air − reference', 0.6)
    a1.axhline(0, color='k', lw=0.8)
    mark_pre(a1)
    a1.set(xlabel='chamber time (h)', ylabel='air − reference (°C)',
           title=f'Residuals: MAE {m["mae"]:.3f} °C, bias {m["bias"]:+.3f} °C'
           + (' (the profile part)' if start_h > 0 else ''))
    if start_h > 0:
        a1.legend(loc='best', fontsize=8)
    a1.grid(alpha=0.3)
    counts, width = abs_error_counts, abs_error_bin_c
    if counts.sum():
        cdf = np.cumsum(counts[:-1]) / counts.sum()
        edges = (np.arange(cdf.size) + 1) * width
        top = edges[min(cdf.size - 1, int(np.searchsorted(cdf, 0.999)))]
        keep = edges <= max(top, 5 * width)
        a2.plot(edges[keep], 100 * cdf[keep], color='tab:purple')
        for v, lab, ls in ((m['medae'], 'MedAE', '--'), (m['mae'], 'MAE', ':')):
            a2.axvline(v, color='k', ls=ls, lw=0.8, label=f'{lab} {v:.3f} °C')
        a2.set(xlabel='|air − reference| (°C)', ylabel='samples within (%)',
               title='Distribution of |error|')
        a2.legend(loc='lower right', fontsize=8)
        a2.grid(alpha=0.3)
    save(fig, 'residuals.png', f'Residual over time ({per_bin}) and the share of samples within '
         'each |error|')

    reg_f = m['regression_face_on_air']
    x_range = float(np.nanmax(rec['air_max']) - np.nanmin(rec['air_min'])) \
        if np.isfinite(rec['air_max']).any() else 0.0
    ok, why = fit_is_meaningful(reg_f, x_range)
    if ok:
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        ax.plot(rec['air_mean'], rec['face_mean'], '.', ms=3, alpha=0.5, label='bin means')
        xs = np.array([np.nanmin(rec['air_min']), np.nanmax(rec['air_max'])])
        ax.plot(xs, reg_f['slope'] * xs + reg_f['intercept'], 'r-',
                label=f'slope {reg_f["slope"]:.2f} (paper: 1.57–1.84), R² {reg_f["r2"]:.3f}')
        ax.set(xlabel='chamber air (°C)', ylabel='module face (°C)', title='Face on air')
        ax.legend(loc='upper left', fontsize=8)
        ax.grid(alpha=0.3)
        save(fig, 'face_air.png', 'Face temperature against chamber air with the least-squares '
             'line over every sample')
    else:
        notes.append(f'No face-vs-air regression figure: {why}.')
    return figs, notes
