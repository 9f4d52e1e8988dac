"""The face loop's measured delay: an online fit of its closed-loop response.

The preview feedforward reads the model-inverse face f* ahead by the face loop's lag, the time
the loop takes to bring the face to its reference (:func:`~.preview.face_loop_lag_s`, 242 s in
cooling for Table 8 on the identified model). That figure is the model's. On a chamber whose
face responds faster than its identified FOPDT the loop closes faster (on the physical
simulated chamber at a chilled operating point: a fitted lag of 34 s plus 20 s of dead time,
54 s), and a look-ahead of 242 s then leads the face by three minutes on every compressor
ripple (``docs/tracking.md``, "The face loop's measured response").

This estimator fits the loop as it runs. Its data are what the air loop has at every sample:
the face reference it sent, u, and the face it reads, y. Candidates are unity-gain first-order
lags with a dead time, G(s) = e^(-L s) / (tau s + 1), over a grid of tau and L (the loop's
integral action makes its static gain 1 while it is not saturated). Each is scored by its
H-step-ahead prediction of the face, started from the face measured H samples earlier::

    y^(k) = a^H y(k - H) + sum_{j=0}^{H-1} (1 - a) a^j u(k - 1 - L - j),   a = exp(-h / tau)

(the exact ZOH of G over H samples), the sum kept per tau as v(k) = a v(k-1) + (1 - a) u(k):
sum = v(k-1-L) - a^H v(k-1-L-H). Starting each prediction from a measurement makes the score
blind to slow offsets and to what happened more than H samples ago, and, unlike a one-step
(equation-error) fit, the sensor noise of y(k) does not bias it towards short lags. The score
is the squared error with an exponential memory over the usable samples where the input moved
enough for the candidates to differ (the input's part of their predictions, less a constant
input's, spread by at least ``min_spread_c``; it is frozen elsewhere: on a hold only the
sensor noise would be scored). The
caller leaves out samples where the face loop saturates, the face reference is at a limit, a
fault or a gap (a sample is usable once the whole window behind it, H + max L + 1 samples,
was).

The estimate is tau + L of the best candidate (the mean delay, the quantity the look-ahead
uses), once ``min_evidence_s`` of scored samples are in the memory, smoothed by a first-order
filter of ``smoothing_s``. Until then, and after :meth:`reset`, it is None: the caller keeps
the model's lag. With the model's lag given (``prior_s``) it comes earlier where the data
clearly disagree with the model: after ``early_evidence_s`` of scored samples, if the best
candidate is shorter than the prior and every candidate within 15 % of the prior scores at
more than ``early_contrast`` times the best (a likelihood ratio; the early fits are noisy, and
on the model itself the best is then within 1.1-1.2 of the prior's, docs/tracking.md, "The
measured look-ahead").

References
----------
L. Ljung, System Identification: Theory for the User, 2nd ed., Prentice Hall 1999, sec. 7.3
(prediction-error methods, k-step-ahead predictors); Garrido-Lopez et al., Sensors 2025,
25(21), 6689, Table 5 (the face models) and Table 8 (the inner tunings).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import require


@dataclass(frozen=True)
class FaceDelayParams:
    """The candidate grid and the memory of the fit (s)."""

    taus_s: tuple = (10.0, 20.0, 30.0, 45.0, 60.0, 90.0, 120.0, 160.0, 200.0, 250.0, 320.0,
                     400.0)
    delays_s: tuple = (0.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0)
    horizon_s: float = 120.0        # H: each prediction starts from the face H ago
    memory_s: float = 3 * 3600.0    # time constant of the exponential memory of the score
    min_evidence_s: float = 3600.0  # usable samples (weighted) before an estimate is given
    smoothing_s: float = 1800.0     # first-order filter on the best candidate's tau + L
    # a sample is scored only where the input's part of the candidates' predictions (less a
    # constant input's) differ by this much: on a hold the face reference does not move, the
    # candidates differ only by the noise of the face they start from, and the sample would
    # only add that noise to every score
    min_spread_c: float = 0.3
    # the early estimate (with a prior): evidence and the prior's score over the best's
    early_evidence_s: float = 1200.0
    early_contrast: float = 1.5
    dt_s: float = 1.0

    def __post_init__(self) -> None:
        o = 'FaceDelayParams'
        require(math.isfinite(self.dt_s) and self.dt_s > 0, o, 'dt_s', self.dt_s,
                'a finite number > 0 s')
        require(len(self.taus_s) > 0 and all(math.isfinite(t) and t > 0 for t in self.taus_s),
                o, 'taus_s', self.taus_s, 'finite numbers > 0 s')
        require(len(self.delays_s) > 0
                and all(math.isfinite(d) and d >= 0 for d in self.delays_s), o, 'delays_s',
                self.delays_s, 'finite numbers >= 0 s')
        for name in ('horizon_s', 'memory_s', 'min_evidence_s', 'smoothing_s',
                     'early_evidence_s'):
            v = getattr(self, name)
            require(math.isfinite(v) and v >= self.dt_s, o, name, v,
                    f'a finite number of at least one sample ({self.dt_s} s)')
        require(math.isfinite(self.min_spread_c) and self.min_spread_c >= 0, o,
                'min_spread_c', self.min_spread_c, 'a finite number >= 0 K')
        require(self.min_evidence_s < self.memory_s, o, 'min_evidence_s',
                self.min_evidence_s, f'below memory_s ({self.memory_s} s)')
        require(self.early_evidence_s <= self.min_evidence_s, o, 'early_evidence_s',
                self.early_evidence_s, f'at most min_evidence_s ({self.min_evidence_s} s)')
        require(math.isfinite(self.early_contrast) and self.early_contrast >= 1, o,
                'early_contrast', self.early_contrast, 'a finite number >= 1')


class FaceDelayEstimator:
    """Per sample: :meth:`step` with the face reference sent and the face read. ``prior_s``:
    the delay the caller keeps until there is an estimate (the model's lag), which allows the
    early estimate; None: none before ``min_evidence_s``."""

    def __init__(self, params: FaceDelayParams = FaceDelayParams(),
                 prior_s: float | None = None) -> None:
        self.params = p = params
        require(prior_s is None or (math.isfinite(prior_s) and prior_s > 0),
                'FaceDelayEstimator', 'prior_s', prior_s, 'None or a finite number > 0 s')
        h = p.dt_s
        self._a = np.exp(-h / np.asarray(p.taus_s, dtype=float))            # (T,)
        self._H = max(int(round(p.horizon_s / h)), 1)
        self._aH = self._a ** self._H
        self._L = np.array([int(round(d / h)) for d in p.delays_s])         # (D,)
        self._window = self._H + int(self._L.max()) + 1
        self._nbuf = self._window + 1
        # the dead times as the samples make them (rounded to whole samples)
        self._mean_delay = (np.asarray(p.taus_s, dtype=float)[None, :]
                            + (self._L * h).astype(float)[:, None])          # (D, T)
        self._forget = math.exp(-h / p.memory_s)
        self._min_weight = self._weight_of(p.min_evidence_s)
        self._early_weight = self._weight_of(p.early_evidence_s)
        self._prior = prior_s
        # the candidates within 15 % of the prior (none: no early estimate)
        self._near_prior = (np.zeros(self._mean_delay.shape, dtype=bool) if prior_s is None
                            else np.abs(self._mean_delay - prior_s) <= 0.15 * prior_s)
        self._smooth = 1.0 - math.exp(-h / p.smoothing_s)
        self.reset(keep_score=False)

    def reset(self, keep_score: bool = True) -> None:
        """Restart the data (a fault, a gap): the next predictions need a whole window of new
        samples. ``keep_score=False`` also forgets the fit and the estimate."""
        p = self.params
        self._v = None                                  # per tau, the filtered u
        self._vbuf = np.zeros((self._nbuf, len(p.taus_s)))
        self._ybuf = np.zeros(self._nbuf)
        self._k = 0                                     # samples since the restart
        self._run = 0                                   # consecutive usable samples
        if not keep_score:
            self._cost = np.zeros((len(p.delays_s), len(p.taus_s)))
            self._weight = 0.0
            self._estimate = None
            self._tau = None

    def _weight_of(self, evidence_s: float) -> float:
        """The score's weight after evidence_s of scored samples."""
        p = self.params
        return (1.0 - math.exp(-evidence_s / p.memory_s)) / (1.0 - self._forget)

    @property
    def estimate_s(self) -> float | None:
        """The face loop's mean delay, face reference -> face (s), or None (not enough data)."""
        return self._estimate

    @property
    def tau_s(self) -> float | None:
        """The time constant of the loop's fit (s), smoothed as :attr:`estimate_s` is, or None
        while there is no estimate: the best candidate's tau (its attenuation, |G(i w)| =
        1 / sqrt(1 + (w tau)^2), is what the feedforward's amplitude compensation inverts)."""
        return self._tau

    @property
    def evidence_s(self) -> float:
        """The usable samples in the memory, weighted as the score weights them (s)."""
        return self._weight * self.params.dt_s

    def step(self, face_ref_c: float, face_c: float, usable: bool) -> float | None:
        """Add this sample: the face reference sent at it and the face read at it. ``usable``
        False for a sample outside the linear loop (saturated, at a limit). A non-finite value
        restarts the data. Returns :attr:`estimate_s`."""
        if not (math.isfinite(face_ref_c) and math.isfinite(face_c)):
            self.reset()
            return self._estimate
        a = self._a
        if self._v is None:
            self._v = np.full(a.shape, face_ref_c)
        k, nb = self._k, self._nbuf
        self._ybuf[k % nb] = face_c
        self._run = self._run + 1 if usable else 0
        if self._run >= self._window and k >= self._window:
            H = self._H
            # v rows: v(k-1-L) and v(k-1-L-H) for every L (D, T)
            near = self._vbuf[(k - 1 - self._L) % nb]
            far = self._vbuf[(k - 1 - self._L - H) % nb]
            drive = near - self._aH * far
            # what the input did within the window, per candidate: its part of the prediction
            # less what a constant input (this sample's) would give; on a hold all are 0
            moved = drive - (1.0 - self._aH) * face_ref_c
            if float(moved.max() - moved.min()) >= self.params.min_spread_c:
                err = face_c - (self._aH * self._ybuf[(k - H) % nb] + drive)
                self._cost = self._forget * self._cost + err * err
                self._weight = self._forget * self._weight + 1.0
        # v(k) = a v(k-1) + (1 - a) u(k)
        self._v = a * self._v + (1.0 - a) * face_ref_c
        self._vbuf[k % nb] = self._v
        self._k = k + 1
        if self._weight >= self._early_weight:
            i = int(np.argmin(self._cost))
            best = float(self._mean_delay.flat[i])
            tau = float(self.params.taus_s[i % len(self.params.taus_s)])
            est = self._estimate
            if est is not None:
                self._estimate = est + self._smooth * (best - est)
                self._tau += self._smooth * (tau - self._tau)
            elif self._weight >= self._min_weight or self._early(i, best):
                self._estimate, self._tau = best, tau
        return self._estimate

    def _early(self, i: int, best: float) -> bool:
        """The early estimate's test: the best candidate shorter than the prior and outside
        its neighbourhood, which scores more than early_contrast times it."""
        near = self._near_prior
        if self._prior is None or best >= self._prior or near.flat[i] or not near.any():
            return False
        c = self._cost
        return bool(c[near].min() > self.params.early_contrast * c.flat[i])
