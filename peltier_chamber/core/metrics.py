"""Tracking metrics (eqs 27-33) and performance indices (eqs 23-26): one module, used everywhere.

e_k = measured - reference (the paper reads a negative bias as "the chamber ran colder than the
reference"). Indices integrate over the sample grid with the rectangle rule, time in the unit
given by ``time_unit_s`` (the paper's Table 7 uses minutes).

Two forms of the same formulas: the array functions (:func:`tracking_metrics`,
:func:`trial_metrics`, :func:`performance_indices`, :func:`regression`) for series held in
memory, and the streaming accumulators (:class:`StreamingMetrics`, :class:`StreamingRegression`,
:class:`AbsErrorHistogram`) and :class:`Decimator` that keep a fixed amount of memory for any
trial length (a 36-day trial is 3.1 million samples); ``docs/recording.md`` gives their errors
against the array forms.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import DataError

TRACKING_KEYS = ('mae', 'medae', 'mse', 'rmse', 'bias', 'sd', 'r2')
INDEX_KEYS = ('ise', 'iae', 'itae', 'tv')
MEDAE_BIN_C = 0.001       # the streamed median's bin: eq. (28) to within half of it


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


def regression(x, y) -> dict[str, float]:
    """Least-squares line ``y = slope * x + intercept`` over the samples where both are finite,
    with its coefficient of determination; NaN when fewer than 3 samples or ``x`` is constant.
    The paper's figures draw it for the chamber air on the reference and for the module face on
    the air (slopes 1.84 and 1.57).

    >>> fit = regression([0.0, 1.0, 2.0, 3.0], [1.0, 3.0, 5.0, 7.0])
    >>> round(fit['slope'], 12), round(fit['intercept'], 12), round(fit['r2'], 12)
    (2.0, 1.0, 1.0)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 3 or np.ptp(x) == 0:
        return {'slope': math.nan, 'intercept': math.nan, 'r2': math.nan, 'n': int(x.size)}
    mx, my = x.mean(), y.mean()
    sxx = float(np.sum((x - mx) ** 2))
    sxy = float(np.sum((x - mx) * (y - my)))
    syy = float(np.sum((y - my) ** 2))
    slope = sxy / sxx
    return {'slope': slope, 'intercept': float(my - slope * mx),
            'r2': sxy * sxy / (sxx * syy) if syy > 0 else math.nan, 'n': int(x.size)}


# --- streaming forms: constant memory for any trial length ------------------------------------

class _Neumaier:
    """A compensated running sum (Neumaier's improvement of Kahan summation): the error stays
    of the order of one rounding of the total, whatever the number of terms."""

    __slots__ = ('s', 'c')

    def __init__(self) -> None:
        self.s = 0.0
        self.c = 0.0

    def add(self, x: float) -> None:
        x = float(x)
        t = self.s + x
        if abs(self.s) >= abs(x):
            self.c += (self.s - t) + x
        else:
            self.c += (x - t) + self.s
        self.s = t

    def merge(self, other: '_Neumaier') -> None:
        self.add(other.s)
        self.add(other.c)

    @property
    def value(self) -> float:
        return self.s + self.c


def _as_chunk(*series) -> list[np.ndarray]:
    arrs = [np.atleast_1d(np.asarray(s, dtype=float)) for s in series]
    if any(a.ndim != 1 or a.shape != arrs[0].shape for a in arrs):
        raise DataError('streaming metrics: every series of a chunk must be a scalar or a 1-D '
                        f'array of one length (got shapes {[a.shape for a in arrs]})')
    return arrs


class StreamingRegression:
    """Running means and co-moments of two series (Welford's update, chunks and partial results
    combined with Chan et al.'s pairwise formulas), giving :func:`regression` in constant memory.

    A chunk's own moments are computed two-pass with numpy (pairwise sums about the chunk's
    mean), then merged: no sum of squares is ever formed about zero, so nothing cancels.
    """

    __slots__ = ('n', 'mx', 'my', 'sxx', 'syy', 'sxy')

    def __init__(self) -> None:
        self.n = 0
        self.mx = self.my = self.sxx = self.syy = self.sxy = 0.0

    def add(self, x, y) -> None:
        """Add samples (scalars or equal-length arrays); pairs with a non-finite value are
        skipped."""
        x, y = _as_chunk(x, y)
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.all():
            x, y = x[ok], y[ok]
        n = x.size
        if n == 0:
            return
        if n == 1:                                   # Welford's update
            self._combine(1, float(x[0]), float(y[0]), 0.0, 0.0, 0.0)
            return
        mx, my = float(x.mean()), float(y.mean())
        dx, dy = x - mx, y - my
        self._combine(n, mx, my, float(dx @ dx), float(dy @ dy), float(dx @ dy))

    def _combine(self, nb, mxb, myb, sxxb, syyb, sxyb) -> None:
        na = self.n
        n = na + nb
        dx, dy = mxb - self.mx, myb - self.my
        f = na * nb / n
        self.sxx += sxxb + dx * dx * f
        self.syy += syyb + dy * dy * f
        self.sxy += sxyb + dx * dy * f
        self.mx += dx * nb / n
        self.my += dy * nb / n
        self.n = n

    def merge(self, other: 'StreamingRegression') -> None:
        if other.n:
            self._combine(other.n, other.mx, other.my, other.sxx, other.syy, other.sxy)

    def result(self) -> dict[str, float]:
        """Slope, intercept and R² of ``y`` on ``x``, as :func:`regression`."""
        if self.n < 3 or self.sxx <= 0:
            return {'slope': math.nan, 'intercept': math.nan, 'r2': math.nan, 'n': self.n}
        slope = self.sxy / self.sxx
        return {'slope': slope, 'intercept': self.my - slope * self.mx,
                'r2': self.sxy * self.sxy / (self.sxx * self.syy) if self.syy > 0 else math.nan,
                'n': self.n}


class AbsErrorHistogram:
    """|e| counted in fixed bins of ``bin_c`` (default 0.001 °C) up to ``bound_c``, with one
    overflow bin: the median of eq. (28) to within half a bin (bin centres are returned).

    Memory is ``bound_c / bin_c`` counters (800 kB for the defaults), whatever the trial length.
    A median that falls in the overflow bin cannot be located and is NaN.
    """

    def __init__(self, bin_c: float = MEDAE_BIN_C, bound_c: float = 100.0) -> None:
        if not (bin_c > 0 and bound_c > bin_c and math.isfinite(bound_c)):
            raise DataError(f'AbsErrorHistogram: bin_c = {bin_c!r} and bound_c = {bound_c!r}: '
                            'need 0 < bin_c < bound_c (finite)')
        self.bin_c = float(bin_c)
        self.bound_c = float(bound_c)
        self.nbins = int(math.ceil(bound_c / bin_c))
        self.counts = np.zeros(self.nbins + 1, dtype=np.int64)     # last one: overflow

    def add(self, abs_e) -> None:
        a = np.atleast_1d(np.asarray(abs_e, dtype=float))
        idx = np.minimum((a / self.bin_c).astype(np.int64), self.nbins)
        self.counts += np.bincount(idx, minlength=self.nbins + 1)

    def merge(self, other: 'AbsErrorHistogram') -> None:
        if other.nbins != self.nbins or other.bin_c != self.bin_c:
            raise DataError('AbsErrorHistogram.merge: the two histograms have different bins')
        self.counts += other.counts

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def quantile_value(self, k: int) -> float:
        """The centre of the bin holding the ``k``-th smallest |e| (0-based)."""
        i = int(np.searchsorted(np.cumsum(self.counts), k + 1))
        if i >= self.nbins:
            return math.nan
        return (i + 0.5) * self.bin_c

    def median(self) -> float:
        n = self.n
        if n == 0:
            return math.nan
        lo, hi = (n - 1) // 2, n // 2
        return 0.5 * (self.quantile_value(lo) + self.quantile_value(hi))


class StreamingMetrics:
    """The tracking metrics of eqs (27)-(33) and, given times and the control signal, the indices
    of eqs (23)-(26), accumulated sample by sample or chunk by chunk in constant memory.

    ``add(reference, measured[, t_s, control])`` takes scalars or equal-length numpy chunks;
    pairs with a non-finite measurement or reference are left out and counted, as
    :func:`trial_metrics` does. ``merge`` combines an accumulator of the samples that follow.
    ``result()`` has the keys of :func:`trial_metrics` (and of :func:`performance_indices` when
    times were given) and agrees with them to rounding:

    * mean error (Bias, eq. 31), SD (eq. 32) and the reference's spread (the denominator of
      R², eq. 33), and the regression of the measurement on the reference: Welford / Chan
      running means and co-moments (:class:`StreamingRegression`);
    * Σ|e| (MAE, eq. 27), Σe² (MSE, RMSE, R², eqs 29, 30, 33) and the indices' integrals:
      per-chunk pairwise numpy sums added into Neumaier-compensated totals;
    * MedAE (eq. 28): :class:`AbsErrorHistogram`, exact to half its bin width (0.0005 °C).

    Indices follow :func:`performance_indices`: rectangle rule, each sample weighted by the
    time to the next one (the last one by the step before it), time from the first valid sample
    in units of ``time_unit_s``; TV over the control values of the valid samples.

    >>> sm = StreamingMetrics()
    >>> for r, y in [(1.0, 1.0), (2.0, 2.0), (3.0, 4.0)]:
    ...     sm.add(r, y)
    >>> m = sm.result()
    >>> round(m['mae'], 6), round(m['bias'], 6), round(m['r2'], 6), m['medae']
    (0.333333, 0.333333, 0.5, 0.0005)
    """

    def __init__(self, *, bin_c: float = 0.001, bound_c: float = 100.0,
                 time_unit_s: float = 60.0) -> None:
        self.time_unit_s = float(time_unit_s)
        self.samples = 0
        self.invalid = 0
        self.fit = StreamingRegression()            # measured on reference
        self.err = StreamingRegression()            # e on itself: mean and M2 of e
        self.sum_abs = _Neumaier()
        self.sum_sq = _Neumaier()
        self.hist = AbsErrorHistogram(bin_c, bound_c)
        # indices (only when times are given)
        self.timed = None
        self.ise, self.iae, self.itae, self.tv = (_Neumaier() for _ in range(4))
        self.t0_s = self.first_t_s = self.first_u = None
        self.last = None                 # (t_s, e, u) of the newest valid sample, not yet weighted
        self.last_dt_s = None

    def add(self, reference, measured, t_s=None, control=None) -> None:
        """Add samples in time order (see the class docstring)."""
        if type(reference) is float and type(measured) is float and self.timed is not True \
                and t_s is None:
            self._add_scalar(reference, measured)
            return
        timed = t_s is not None
        if self.timed is None:
            self.timed = timed
        elif self.timed != timed:
            raise DataError('StreamingMetrics.add: give t_s (and control) with every chunk or '
                            'with none')
        if timed:
            if control is None:
                raise DataError('StreamingMetrics.add: t_s given without control')
            r, y, t, u = _as_chunk(reference, measured, t_s, control)
            ok = np.isfinite(r) & np.isfinite(y) & np.isfinite(u)
        else:
            r, y = _as_chunk(reference, measured)
            ok = np.isfinite(r) & np.isfinite(y)
        self.samples += r.size
        if not ok.all():
            self.invalid += int(r.size - ok.sum())
            r, y = r[ok], y[ok]
            if timed:
                t, u = t[ok], u[ok]
        if r.size == 0:
            return
        e = y - r
        ae = np.abs(e)
        self.fit.add(r, y)
        self.err.add(e, e)
        self.sum_abs.add(ae.sum())
        self.sum_sq.add(e @ e)
        self.hist.add(ae)
        if timed:
            self._add_indices(t, e, u)

    def _add_scalar(self, r: float, y: float) -> None:
        """One untimed sample without numpy (a live monitor's path): the same updates."""
        self.timed = False
        self.samples += 1
        if not (math.isfinite(r) and math.isfinite(y)):
            self.invalid += 1
            return
        e = y - r
        ae = abs(e)
        self.fit._combine(1, r, y, 0.0, 0.0, 0.0)
        self.err._combine(1, e, e, 0.0, 0.0, 0.0)
        self.sum_abs.add(ae)
        self.sum_sq.add(e * e)
        h = self.hist
        h.counts[min(int(ae / h.bin_c), h.nbins)] += 1

    def _add_indices(self, t, e, u) -> None:
        if self.last is not None:
            t = np.concatenate(([self.last[0]], t))
            e = np.concatenate(([self.last[1]], e))
            uu = np.concatenate(([self.last[2]], u))
        else:
            self.t0_s = self.first_t_s = float(t[0])
            self.first_u = float(u[0])
            uu = u
        if t.size >= 2:
            dt = np.diff(t) / self.time_unit_s
            self.last_dt_s = float(t[-1] - t[-2])
            ew, aw = e[:-1], np.abs(e[:-1])
            tau = (t[:-1] - self.t0_s) / self.time_unit_s
            self.ise.add(np.sum(ew * ew * dt))
            self.iae.add(np.sum(aw * dt))
            self.itae.add(np.sum(tau * aw * dt))
            self.tv.add(np.sum(np.abs(np.diff(uu))))
        self.last = (float(t[-1]), float(e[-1]), float(uu[-1]))

    def merge(self, other: 'StreamingMetrics') -> None:
        """Add the samples of ``other``, which must come after this accumulator's in time (the
        indices join the two at the boundary) and use the same bins and time unit."""
        if other.samples == 0:
            return
        if self.timed is not None and other.timed is not None and self.timed != other.timed:
            raise DataError('StreamingMetrics.merge: one accumulator has times, the other not')
        if other.time_unit_s != self.time_unit_s:
            raise DataError('StreamingMetrics.merge: different time units')
        if self.timed is None:
            self.timed = other.timed
        self.samples += other.samples
        self.invalid += other.invalid
        self.fit.merge(other.fit)
        self.err.merge(other.err)
        self.sum_abs.merge(other.sum_abs)
        self.sum_sq.merge(other.sum_sq)
        self.hist.merge(other.hist)
        if not other.timed or other.last is None:
            return
        if self.last is None:
            for k in ('t0_s', 'first_t_s', 'first_u', 'last', 'last_dt_s'):
                setattr(self, k, getattr(other, k))
            for k in ('ise', 'iae', 'itae', 'tv'):
                setattr(self, k, getattr(other, k))
            return
        # the pending last sample of self is weighted by the step to other's first sample
        t_last, e_last, u_last = self.last
        dt = (other.first_t_s - t_last) / self.time_unit_s
        if dt < 0:
            raise DataError('StreamingMetrics.merge: the other accumulator starts before this '
                            'one ends')
        self.ise.add(e_last * e_last * dt)
        self.iae.add(abs(e_last) * dt)
        self.itae.add((t_last - self.t0_s) / self.time_unit_s * abs(e_last) * dt)
        self.tv.add(abs(other.first_u - u_last))
        shift = (other.t0_s - self.t0_s) / self.time_unit_s     # other's tau is from its t0
        self.ise.merge(other.ise)
        self.iae.merge(other.iae)
        self.itae.merge(other.itae)
        self.itae.add(shift * other.iae.value)
        self.tv.merge(other.tv)
        self.last_dt_s = other.last_dt_s if other.last_dt_s is not None else \
            other.first_t_s - t_last
        self.last = other.last

    def result(self) -> dict[str, float]:
        """The keys of :func:`trial_metrics` (plus those of :func:`performance_indices` when
        times were given); every metric NaN with fewer than 2 valid samples."""
        n = self.err.n
        out: dict[str, float] = {}
        if n >= 2:
            mse = self.sum_sq.value / n
            ss_ref = self.fit.sxx
            out = {'mae': self.sum_abs.value / n, 'medae': self.hist.median(), 'mse': mse,
                   'rmse': math.sqrt(mse), 'bias': self.err.mx,
                   'sd': math.sqrt(self.err.sxx / (n - 1)),
                   'r2': 1.0 - self.sum_sq.value / ss_ref if ss_ref > 0 else math.nan}
        else:
            out = dict.fromkeys(TRACKING_KEYS, math.nan)
        out['samples'] = self.samples
        out['invalid_samples'] = self.invalid
        if self.timed:
            out.update(self.indices())
        return out

    def indices(self) -> dict[str, float]:
        """ISE, IAE, ITAE and TV of eqs (23)-(26) (NaN with fewer than 2 valid samples)."""
        if self.last is None or self.last_dt_s is None:
            return dict.fromkeys(INDEX_KEYS, math.nan)
        t_last, e_last, _ = self.last
        dt = self.last_dt_s / self.time_unit_s      # the last sample: the step before it
        tau = (t_last - self.t0_s) / self.time_unit_s
        return {'ise': self.ise.value + e_last * e_last * dt,
                'iae': self.iae.value + abs(e_last) * dt,
                'itae': self.itae.value + tau * abs(e_last) * dt,
                'tv': self.tv.value}

    def regression(self) -> dict[str, float]:
        """The measurement on the reference, as :func:`regression`."""
        return self.fit.result()


class Decimator:
    """Min, max and mean of each channel per time bin, in fixed memory: a record of any length
    for plotting, with short excursions kept (a bin's min and max see every sample in it).

    Bins start ``bin_s`` wide from the first time added; when the record would need more than
    ``max_bins`` bins, neighbouring bins are merged in pairs (the width doubles), so a 36-day
    trial and a 1-hour one both end with between ``max_bins / 2`` and ``max_bins`` bins.
    Non-finite values are left out of their bin (a bin without a finite value is NaN).

    >>> d = Decimator(('air',), max_bins=4, bin_s=1.0)
    >>> d.add([0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0], {'air': [1.0, 3.0, 2.0, 5.0, 4.0, 0.0, 2.0]})
    >>> s = d.series()
    >>> d.bin_s, s['t_s'].tolist(), s['air_min'].tolist(), s['air_max'].tolist()
    (2.0, [1.0, 3.0, 5.0], [1.0, 4.0, 0.0], [3.0, 5.0, 2.0])
    >>> s['air_mean'].tolist()
    [2.0, 4.5, 1.0]
    """

    def __init__(self, names, *, max_bins: int = 4000, bin_s: float = 1.0,
                 t0_s: float | None = None) -> None:
        self.names = tuple(names)
        if not self.names or len(set(self.names)) != len(self.names):
            raise DataError(f'Decimator: channel names {names!r} must be distinct and not empty')
        if not (isinstance(max_bins, int) and max_bins >= 2 and max_bins % 2 == 0):
            raise DataError(f'Decimator: max_bins = {max_bins!r}: must be an even int >= 2')
        if not (bin_s > 0 and math.isfinite(bin_s)):
            raise DataError(f'Decimator: bin_s = {bin_s!r}: must be a finite number > 0')
        self.max_bins = max_bins
        self.bin_s = float(bin_s)
        self.t0_s = None if t0_s is None else float(t0_s)   # default: the first time added
        c = len(self.names)
        self.lo = np.full((c, max_bins), np.inf)
        self.hi = np.full((c, max_bins), -np.inf)
        self.sum = np.zeros((c, max_bins))
        self.count = np.zeros((c, max_bins), dtype=np.int64)
        self.used = 0                       # bins 0 .. used-1 have been reached

    def add(self, t_s, values) -> None:
        """Samples at times ``t_s`` (>= the first time added), ``values`` a mapping of channel
        name -> array (a channel left out gets nothing)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.size == 0:
            return
        if not np.all(np.isfinite(t)):
            raise DataError('Decimator.add: non-finite time')
        if self.t0_s is None:
            self.t0_s = float(t[0])
        rel = t - self.t0_s
        if rel.min() < 0:
            raise DataError(f'Decimator.add: time {t.min()} s is before the first one '
                            f'({self.t0_s} s)')
        while rel.max() / self.bin_s >= self.max_bins:
            self._coarsen()
        idx = (rel / self.bin_s).astype(np.int64)
        self.used = max(self.used, int(idx.max()) + 1)
        ordered = bool(np.all(np.diff(idx) >= 0))
        if ordered:
            starts = np.flatnonzero(np.diff(idx, prepend=-1))
            bins = idx[starts]
        for name, v in values.items():
            c = self.names.index(name)
            v = np.atleast_1d(np.asarray(v, dtype=float))
            if v.shape != t.shape:
                raise DataError(f'Decimator.add: channel {name!r} has shape {v.shape}, times '
                                f'{t.shape}')
            ok = np.isfinite(v)
            if ordered:
                vmin = np.where(ok, v, np.inf)
                vmax = np.where(ok, v, -np.inf)
                np.minimum.at(self.lo[c], bins, np.minimum.reduceat(vmin, starts))
                np.maximum.at(self.hi[c], bins, np.maximum.reduceat(vmax, starts))
                self.sum[c, bins] += np.add.reduceat(np.where(ok, v, 0.0), starts)
                self.count[c, bins] += np.add.reduceat(ok.astype(np.int64), starts)
            else:
                i, w = idx[ok], v[ok]
                np.minimum.at(self.lo[c], i, w)
                np.maximum.at(self.hi[c], i, w)
                np.add.at(self.sum[c], i, w)
                np.add.at(self.count[c], i, 1)

    def merge(self, other: 'Decimator') -> None:
        """Add the bins of ``other`` (same channels; same start and bin width, or one of the two
        empty), e.g. the record of another part of the same trial."""
        if other.t0_s is None or not other.used:
            return
        if self.names != other.names or self.max_bins != other.max_bins:
            raise DataError('Decimator.merge: different channels or bin counts')
        if self.t0_s is None:
            self.t0_s = other.t0_s
        while self.bin_s < other.bin_s:
            self._coarsen()
        if self.t0_s != other.t0_s or self.bin_s != other.bin_s:
            raise DataError(f'Decimator.merge: bins differ (start {self.t0_s} / {other.t0_s} s, '
                            f'width {self.bin_s} / {other.bin_s} s): give both the same t0_s '
                            'and a bin_s wide enough for the whole record')
        np.minimum(self.lo, other.lo, out=self.lo)
        np.maximum(self.hi, other.hi, out=self.hi)
        self.sum += other.sum
        self.count += other.count
        self.used = max(self.used, other.used)

    def _coarsen(self) -> None:
        h = self.max_bins // 2
        for arr, op, fill in ((self.lo, np.minimum, np.inf), (self.hi, np.maximum, -np.inf),
                              (self.sum, np.add, 0.0), (self.count, np.add, 0)):
            arr[:, :h] = op(arr[:, 0::2], arr[:, 1::2])
            arr[:, h:] = fill
        self.used = (self.used + 1) // 2
        self.bin_s *= 2.0

    def series(self) -> dict[str, np.ndarray]:
        """``t_s`` (bin centres, bins where some channel has a value) and, per channel,
        ``<name>_min``, ``<name>_max``, ``<name>_mean`` (NaN in a bin without its values)."""
        n = self.used
        keep = self.count[:, :n].sum(axis=0) > 0
        out = {'t_s': (self.t0_s or 0.0) + (np.arange(n)[keep] + 0.5) * self.bin_s}
        for c, name in enumerate(self.names):
            cnt = self.count[c, :n][keep]
            has = cnt > 0
            with np.errstate(invalid='ignore', divide='ignore'):
                out[f'{name}_mean'] = np.where(has, self.sum[c, :n][keep] / cnt, np.nan)
            out[f'{name}_min'] = np.where(has, self.lo[c, :n][keep], np.nan)
            out[f'{name}_max'] = np.where(has, self.hi[c, :n][keep], np.nan)
        return out
