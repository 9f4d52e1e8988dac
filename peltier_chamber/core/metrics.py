"""Tracking metrics (eqs 27-33) and performance indices (eqs 23-26): one module, used everywhere.

e_k = measured - reference (SPEC.md section 6: a negative bias means the chamber ran colder than
the reference). Indices integrate over the sample grid with the rectangle rule, time in the unit
given by ``time_unit_s`` (the paper's Table 7 uses minutes).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DataError

TRACKING_KEYS = ('mae', 'medae', 'mse', 'rmse', 'bias', 'sd', 'r2')
INDEX_KEYS = ('ise', 'iae', 'itae', 'tv')


def tracking_metrics(measured, reference) -> dict[str, float]:
    """MAE, MedAE, MSE, RMSE, Bias, SD (N - 1) and R^2 of eqs (27)-(33), in degC / degC^2.

    >>> m = tracking_metrics([1.0, 2.0, 4.0], [1.0, 2.0, 3.0])
    >>> round(m['mae'], 6), round(m['bias'], 6), round(m['r2'], 6)
    (0.333333, 0.333333, 0.5)
    """
    y = np.asarray(measured, dtype=float)
    r = np.asarray(reference, dtype=float)
    if y.shape != r.shape or y.ndim != 1:
        raise DataError(f'tracking_metrics: measured {y.shape} and reference {r.shape} must be '
                        'equal-length 1-D series')
    if y.size < 2:
        raise DataError('tracking_metrics: need at least 2 samples')
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(r))):
        raise DataError('tracking_metrics: series contain non-finite values')
    e = y - r
    mse = float(np.mean(e * e))
    bias = float(np.mean(e))
    ss_ref = float(np.sum((r - r.mean()) ** 2))
    return {
        'mae': float(np.mean(np.abs(e))),                              # eq. (27)
        'medae': float(np.median(np.abs(e))),                          # eq. (28)
        'mse': mse,                                                    # eq. (29)
        'rmse': math.sqrt(mse),                                        # eq. (30)
        'bias': bias,                                                  # eq. (31)
        'sd': float(np.sqrt(np.sum((e - bias) ** 2) / (e.size - 1))),  # eq. (32)
        'r2': 1.0 - float(np.sum(e * e)) / ss_ref if ss_ref > 0 else math.nan,  # eq. (33)
    }


def trial_metrics(measured, reference) -> dict[str, float]:
    """Tracking metrics of a recorded trial: samples whose measurement or reference is not
    finite (a sensor fault, a missing sample) are left out and counted in ``invalid_samples``;
    with fewer than 2 valid samples every metric is NaN."""
    y = np.asarray(measured, dtype=float)
    r = np.asarray(reference, dtype=float)
    if y.shape != r.shape or y.ndim != 1:
        raise DataError(f'trial_metrics: measured {y.shape} and reference {r.shape} must be '
                        'equal-length 1-D series')
    ok = np.isfinite(y) & np.isfinite(r)
    n_ok = int(ok.sum())
    m = tracking_metrics(y[ok], r[ok]) if n_ok >= 2 else dict.fromkeys(TRACKING_KEYS, math.nan)
    m['samples'] = int(y.size)
    m['invalid_samples'] = int(y.size - n_ok)
    return m


def performance_indices(t_s, measured, reference, control, *, time_unit_s: float = 60.0,
                        t0_s: float | None = None) -> dict[str, float]:
    """ISE, IAE, ITAE (eqs 23-25) and TV = sum |delta u| (eq. 26).

    Time is measured from ``t0_s`` (default: the first sample) in units of ``time_unit_s``.
    """
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(measured, dtype=float) - np.asarray(reference, dtype=float)
    u = np.asarray(control, dtype=float)
    if not (t.shape == e.shape == u.shape) or t.size < 2:
        raise DataError('performance_indices: t, measured, reference and control must be '
                        'equal-length series of at least 2 samples')
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2])) / time_unit_s
    tau = (t - (t[0] if t0_s is None else t0_s)) / time_unit_s
    ae = np.abs(e)
    return {'ise': float(np.sum(e * e * dt)), 'iae': float(np.sum(ae * dt)),
            'itae': float(np.sum(tau * ae * dt)), 'tv': float(np.sum(np.abs(np.diff(u))))}
