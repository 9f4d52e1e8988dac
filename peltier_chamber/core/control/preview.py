"""Preview feedforward: the known future of the reference turned into a face reference.

The cascade only reacts to the error; a replayed trace is known in advance. The feedforward
inverts the identified model (Table 5, eq. 19) along the reference *ahead*::

    f*(t) = T_amb + ( rbar(t + L_T) + tau_T * rdot(t + L_T) - T_amb ) / Gamma

(the face trajectory that makes the air of G_T follow r exactly), with ``rbar`` / ``rdot`` the
reference and its mean slope over a centred window of ``smoothing_s`` (exact on ramps; a logger
step becomes a finite pulse instead of an impulse), clamped to the face the chamber can reach
(the face limits and T_amb - Omega_c ... T_amb + Omega_h at full duty). The face loop reaches
its reference with a lag, so the face reference sent now is f* looked ahead by that lag: the
mean delay of the inner closed loop (:func:`face_loop_lag_s`).

With ``measured_lookahead`` (the default trial) that look-ahead is scheduled: the model's lag
near swings of the reference ahead (warm events, defrosts), and on quiet parts the lag scaled
by the face loop's *measured* mean delay over the model's
(:class:`~.face_delay.FaceDelayEstimator`, fed by :class:`PreviewAirLoop`), which on a chamber
whose face is faster than its model stops the feedforward leading every compressor ripple.

Feedback around the nominal trajectory
--------------------------------------
Added to the outer loop's output as it is, the feedforward would be a disturbance to C_T's
Smith predictor and integral. Instead the air loop runs unchanged (the same :class:`AirLoop`,
gains, filters, Smith predictor, anti-windup and fault policy) in coordinates relative to the
nominal trajectory: the air the model predicts from the nominal face (``air_nominal``, the
exact ZOH discretisation of G_T with its dead time)::

    u         = AirLoop(r - air_nominal, air - air_nominal, face - face_nominal)
    face_ref  = clip(u + f*(t + lag), face limits)

With an exact model the air loop sees zero error and ``u`` stays at 0; with model error it
corrects the difference between the chamber and the model, as it corrects any disturbance. Its
error, ``(r - air_nominal) - (air - air_nominal) = r - air``, is the true tracking error.
Without preview (:class:`PreviewAirLoop` built with ``preview=None``) it is the bare air loop,
bit for bit.

A non-finite value in the reference ahead is a bad reference: the sample faults as the air loop
faults (zero duty downstream) and the nominal trajectory restarts from the measurements when
valid data returns; so does a gap of more than two samples.

References
----------
Garrido-Lopez et al., Sensors 2025, 25(21), 6689, eq. (19), eq. (21), Tables 5 and 8;
K. J. Astrom, T. Hagglund, Advanced PID Control, ISA 2006, sec. 5.4 (feedforward, 2-DOF).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import isotonic_regression

from ..errors import require
from ..fopdt import FopdtModel, zoh_coefficients
from .cascade import AirLoop, CascadeParams, DutyFeedforward, FaceLoop, LoopTuning
from .face_delay import FaceDelayEstimator, FaceDelayParams


def face_loop_lag_s(tuning: LoopTuning, model: FopdtModel) -> float:
    """Mean delay of the face loop from face reference to face (s), model exact.

    With the Smith predictor exact, face = e^(-L s) T(s) face_ref, T = G C_r / (1 + G C_y),
    C_r, C_y the reference and measurement paths of eq. (21), G = Omega/(tau s + 1). The mean
    delay -T'(0)/T(0) of that loop, by a first-order expansion at s = 0::

        lag = L + T_i (1/(Omega K_p) + 1 - lambda)

    (the derivative terms start at s^2 and do not enter). For Table 8: heating
    49.8 + 408.6 (1/7.2465 + 0.27) = 216.6 s, cooling 60 + 433.2 (1/9.0142 + 0.31) = 242.4 s.
    """
    kk = model.gain * tuning.kp
    return model.dead_time_s + tuning.ti_s * (1.0 / kk + 1.0 - tuning.lam)


# with both feedforwards, the heating branch looks ahead this many times the face loop's lag
# (Table 8: 1.386 x 216.5 s = 300 s; the cooling branch looks ahead by its lag)
HEATING_LOOKAHEAD = 300.0 / 216.5


@dataclass(frozen=True)
class PreviewParams:
    """Models, limits and shaping of the feedforward (SI units, degC)."""

    air_model: FopdtModel           # G_T, face -> air
    heating_model: FopdtModel       # G_Dh
    cooling_model: FopdtModel       # G_Dc
    heating_lag_s: float            # face loop's lag, heating branch (face_loop_lag_s)
    cooling_lag_s: float
    dt_s: float = 1.0
    face_min_c: float = -15.0
    face_max_c: float = 165.0
    duty_max: float = 1.0
    smoothing_s: float = 120.0      # window of the reference slope (rdot)
    anticipation: float = 1.0       # scale of the dynamic part (f* - static inverse of r now)
    duty_feedforward: bool = False  # the face loop adds the inverse of G_D (PreviewFaceLoop)
    duty_smoothing_s: float = 300.0  # window of the face trajectory's slope in that inverse
    duty_reference_smoothing_s: float = 600.0  # window of the reference slope in that f*
    # after a (re)start of the face loop (the first sample, a fault, a gap: a lost link) the
    # duty feedforward is ramped in from zero over this time, so the duty restarts from the
    # zero the modules had, in steps of at most duty_max / feedforward_ramp_s (0: at once)
    feedforward_ramp_s: float = 60.0
    # the look-ahead of the face reference scheduled by the reference's swing and the face
    # loop's measured delay (docs/tracking.md, "The measured look-ahead"): the lags above
    # while the reference ahead swings by more than swing_k and for swing_hold_s after (then
    # a ramp of swing_ramp_s), elsewhere the lags scaled by the measured delay of the face
    # loop over the model's (FaceDelayEstimator, never above 1, never below the face dead
    # times); False: the lags always
    measured_lookahead: bool = False
    swing_k: float = 2.0
    swing_hold_s: float = 900.0
    swing_ramp_s: float = 300.0
    # after a saturation or a limit the face loop is left out of the fit this long (its
    # integrator recovers from the anti-windup: not the linear loop)
    delay_settle_s: float = 600.0
    face_delay: FaceDelayParams = FaceDelayParams()
    # both loops follow the *recoverable* reference ahead (PreviewFeedforward.recoverable):
    # the reference lowered where full cooling could not bring the air back down to it in
    # time (a warm event at the chamber's cooling floor); elsewhere the reference as it is
    recoverable: bool = False
    # with recoverable: the *balanced* recoverable reference (docs/tracking.md, "The balanced
    # recoverable reference"): where the fall cannot be followed, the least-squares reference
    # the pull-down allows (an isotonic regression), which follows part of the rise and lags
    # the fall, instead of the reference lowered before the fall alone. The lowered form
    # stays where following the trace would need the face above its neutral temperature
    # (heating, or a trace above the ambient: the pull-down after it is slower than the
    # model's), judged on the trace over the pooled stretch and its last
    # recoverable_heat_lookback_s, with the slope over recoverable_rise_slope_window_s. The
    # pull-down's time constant is tau_T times recoverable_pulldown_scale (a reference at the
    # exact fastest pull-down asks for the face at its limit, outside the loops' linear
    # range). The reference of the last recoverable_past_s is kept, to see a rise already
    # behind.
    recoverable_balanced: bool = False
    recoverable_pulldown_scale: float = 1.1
    recoverable_past_s: float = 1200.0
    recoverable_heat_lookback_s: float = 600.0
    recoverable_rise_slope_window_s: float = 120.0
    # with measured_lookahead (without it there is no measured loop, and it does nothing), on
    # the quiet parts of the heating branch the face reference's feedforward also inverts
    # the face loop's measured attenuation (zero phase, from the preview):
    # f*(t + lag) - (tau^2 / 2) f*''(t + lag), tau the fitted loop's time constant
    # (FaceDelayEstimator.tau_s), f*'' the second difference at +-curvature_spacing_s of f*
    # (less where the lag is shorter, or where the reference ahead would end first) with its
    # reference slope over curvature_smoothing_s, weighted as the far look-ahead is
    # (docs/tracking.md, "The measured amplitude")
    amplitude_compensation: bool = False
    curvature_spacing_s: float = 300.0
    curvature_smoothing_s: float = 600.0

    def __post_init__(self) -> None:
        o = 'PreviewParams'
        require(isinstance(self.anticipation, (int, float)) and 0 <= self.anticipation <= 1,
                o, 'anticipation', self.anticipation, 'in [0, 1]')
        require(isinstance(self.duty_feedforward, bool), o, 'duty_feedforward',
                self.duty_feedforward, 'true or false')
        require(isinstance(self.measured_lookahead, bool), o, 'measured_lookahead',
                self.measured_lookahead, 'true or false')
        require(isinstance(self.recoverable, bool), o, 'recoverable', self.recoverable,
                'true or false')
        require(isinstance(self.recoverable_balanced, bool), o, 'recoverable_balanced',
                self.recoverable_balanced, 'true or false')
        require(isinstance(self.recoverable_pulldown_scale, (int, float))
                and not isinstance(self.recoverable_pulldown_scale, bool)
                and math.isfinite(self.recoverable_pulldown_scale)
                and self.recoverable_pulldown_scale >= 1.0, o, 'recoverable_pulldown_scale',
                self.recoverable_pulldown_scale, 'a finite number >= 1 (never faster than G_T)')
        require(isinstance(self.amplitude_compensation, bool), o, 'amplitude_compensation',
                self.amplitude_compensation, 'true or false')
        require(isinstance(self.face_delay, FaceDelayParams), o, 'face_delay',
                self.face_delay, 'a FaceDelayParams')
        if self.measured_lookahead:
            require(self.face_delay.dt_s == self.dt_s, o, 'face_delay.dt_s',
                    self.face_delay.dt_s, f'the preview\'s sample time ({self.dt_s} s)')
            require(self.cooling_lag_s > 0, o, 'cooling_lag_s', self.cooling_lag_s,
                    '> 0 s with measured_lookahead (the measured delay is scaled by it)')
        require(isinstance(self.swing_k, (int, float)) and math.isfinite(self.swing_k)
                and self.swing_k > 0, o, 'swing_k', self.swing_k, 'a finite number > 0 K')
        for name in ('heating_lag_s', 'cooling_lag_s', 'smoothing_s', 'duty_smoothing_s',
                     'duty_reference_smoothing_s', 'feedforward_ramp_s', 'swing_hold_s',
                     'swing_ramp_s', 'delay_settle_s', 'curvature_spacing_s',
                     'curvature_smoothing_s', 'recoverable_past_s',
                     'recoverable_heat_lookback_s', 'recoverable_rise_slope_window_s'):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, o, name, v,
                    'a finite number >= 0 s')
        require(math.isfinite(self.dt_s) and self.dt_s > 0, o, 'dt_s', self.dt_s,
                'a finite number > 0 s')
        for name in ('smoothing_s', 'duty_smoothing_s', 'duty_reference_smoothing_s',
                     'curvature_spacing_s', 'curvature_smoothing_s',
                     'recoverable_rise_slope_window_s'):
            require(getattr(self, name) >= self.dt_s, o, name, getattr(self, name),
                    f'at least one sample ({self.dt_s} s)')
        require(math.isfinite(self.face_min_c) and math.isfinite(self.face_max_c)
                and self.face_min_c < self.face_max_c, o, 'face_min_c',
                (self.face_min_c, self.face_max_c), 'finite and below face_max_c')
        require(math.isfinite(self.duty_max) and 0 < self.duty_max <= 1, o, 'duty_max',
                self.duty_max, 'in (0, 1]')
        require(self.air_model.gain > 0, o, 'air_model.gain', self.air_model.gain, '> 0')

    @classmethod
    def from_cascade(cls, cascade: CascadeParams, **overrides) -> 'PreviewParams':
        """From the cascade's own models, limits and inner tunings; the look-ahead of the face
        reference is the face loop's mean delay (:func:`face_loop_lag_s`), with or without the
        duty feedforward (with it, the face would follow one dead time L_D late on the model;
        the longer look-ahead anticipates the transients the chamber cannot follow, measured
        in ``docs/tracking.md``)."""
        a, f = cascade.air, cascade.face
        kw = dict(air_model=a.model, heating_model=f.heating_model,
                  cooling_model=f.cooling_model,
                  heating_lag_s=face_loop_lag_s(f.heating, f.heating_model),
                  cooling_lag_s=face_loop_lag_s(f.cooling, f.cooling_model), dt_s=a.dt_s,
                  face_min_c=a.face_min_c, face_max_c=a.face_max_c, duty_max=f.duty_max,
                  face_delay=FaceDelayParams(dt_s=a.dt_s))
        if overrides.get('duty_feedforward'):
            # both feedforwards (the default preview): the windows and the heating look-ahead
            # tuned on the physical plant (docs/tracking.md, "Tuned windows"): a heat pulse
            # that comes earlier, lower and longer, because the cooling that must follow it
            # is weak and slow and a branch is kept at least min_dwell_s
            kw.update(smoothing_s=300.0, duty_reference_smoothing_s=900.0,
                      duty_smoothing_s=150.0, heating_lag_s=HEATING_LOOKAHEAD * kw['heating_lag_s'])
        kw.update(overrides)
        return cls(**kw)

    @classmethod
    def default_trial(cls, cascade: CascadeParams) -> 'PreviewParams':
        """The preview of the default trial (``--preview``, on by default): both feedforwards,
        the tuned windows (:meth:`from_cascade` with ``duty_feedforward=True``), the
        measured look-ahead (``measured_lookahead``) with the measured amplitude
        (``amplitude_compensation``) and the balanced recoverable reference
        (``recoverable``, ``recoverable_balanced``); the offline engine and both loop nodes
        build it here, so they run the same one."""
        return cls.from_cascade(cascade, duty_feedforward=True, measured_lookahead=True,
                                recoverable=True, recoverable_balanced=True,
                                amplitude_compensation=True)

    @property
    def horizon_s(self) -> float:
        """How far ahead the reference is read: the end of the furthest slope window, centred
        on t + lag + L_T (+ half the duty inverse's window) unless it would start before now,
        then [0, window]."""
        smoothing, extra = self.smoothing_s, 0.0
        if self.duty_feedforward:
            smoothing = max(smoothing, self.duty_reference_smoothing_s)
            extra = 0.5 * self.duty_smoothing_s
        centre = max(self.heating_lag_s, self.cooling_lag_s) + self.air_model.dead_time_s + extra
        return max(centre + 0.5 * smoothing, smoothing)

    @property
    def horizon_samples(self) -> int:
        """The reference ahead must hold samples 0 .. horizon_samples (r(t) first)."""
        return int(math.ceil(self.horizon_s / self.dt_s - 1e-9))


@dataclass(frozen=True)
class PreviewSample:
    face_ff_c: float        # face reference the feedforward asks for now
    face_nominal_c: float   # the face the nominal trajectory has now
    air_nominal_c: float    # the air the model predicts from the nominal face


class PreviewFeedforward:
    """Per sample: the reference ahead -> feedforward face reference and nominal trajectory."""

    def __init__(self, params: PreviewParams, ambient_c: float = 20.0) -> None:
        self.params = params
        p = params
        g = p.air_model
        # G_T with its dead time L_T = (n + f) h, exact ZOH (modified z-transform, the Smith
        # predictor's): x[k+1] = a x[k] + g0 u[k-n] + g1 u[k-n-1]
        self._a, n, self._g0, self._g1 = zoh_coefficients(g.gain, g.tau_s, g.dead_time_s,
                                                          p.dt_s)
        self._n = n
        self._line = [0.0] * (n + 2)    # nominal face - ambient, newest last
        self._x = 0.0                               # nominal air - ambient
        self._t = None
        self._need_init = True
        # the measured look-ahead (PreviewParams.measured_lookahead): the last sample whose
        # reference ahead swung by more than swing_k, and the scale of the far look-ahead
        self._swing_t = -math.inf
        self.schedule_weight = 1.0      # 1: the lags, 0: the far look-ahead
        self.far_scale = 1.0            # set by the air loop from the measured delay
        self.far_tau_s = 0.0            # the measured loop's tau (amplitude_compensation)
        self._growth: dict = {}         # e^(t / tau) over the reference (recoverable)
        # the reference of the last recoverable_past_s (recoverable_balanced), and its time
        # (a ring written twice over, so the last n samples are one slice)
        self._past_max = int(round(p.recoverable_past_s / p.dt_s))
        self._ring = np.empty(2 * self._past_max)
        self._ring_i = 0                # where the next sample goes (0 .. _past_max - 1)
        self._past_n = 0                # how many are kept
        self._past_t: float | None = None
        self._gated_until_s = -math.inf     # the end of the last event given the lowered form
        self.set_ambient(ambient_c)

    def set_ambient(self, ambient_c: float) -> None:
        """The zero-duty face (the cascade's neutral face); the reachable face follows it."""
        if math.isfinite(ambient_c):
            p = self.params
            self._amb = ambient_c
            self._lo = max(p.face_min_c, ambient_c - p.cooling_model.gain * p.duty_max)
            self._hi = min(p.face_max_c, ambient_c + p.heating_model.gain * p.duty_max)

    def reset(self) -> None:
        """Restart the nominal trajectory from the next sample's measurements."""
        self._need_init = True

    @property
    def air_range_c(self) -> tuple[float, float]:
        """(floor, ceiling): the air that holds at the coldest and at the hottest reachable
        face, T_amb + Gamma (face - T_amb) (G_T's static gain)."""
        amb, g = self._amb, self.params.air_model.gain
        return amb + g * (self._lo - amb), amb + g * (self._hi - amb)

    def recoverable(self, ahead: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """The reference ahead as the chamber can follow it where it falls faster than full
        cooling can bring the air down (``recoverable``; the same array where nothing changes,
        and where it is not finite: the loops fault on it as before).

        The *lowered* form: backwards from the end, ``E[i] = min(r[i], A + (max(E[i+1], A) -
        A) e^(h / tau_T))``, with A the air that holds at the coldest reachable face, A = T_amb
        + Gamma (face_lo - T_amb), and G_T's time constant. That is the fastest pull-down the
        model allows (no dead time, the face at its limit at once), so the reference is lowered
        only where no controller on the model could come back in time. A reference at or
        below A is left as it is (nothing reaches it), but what comes before it within the
        reference ahead is lowered to A: the air approaches A only asymptotically, so the best
        the chamber can do for such a sample is full cooling before it. (Leaving those samples
        out of the recursion instead would make E jump where the reference crosses A; measured
        in a 25 degC lab, where A is 6.14 degC, it gained 5 % on a 3 degC trace.) With z =
        (max(r, A) - A) e^(t / tau_T) the recursion is a reverse running minimum.

        The *balanced* form (``recoverable_balanced``): in the same z the pull-down is "z
        non-decreasing", so the reference nearest to r in least squares that the pull-down can
        follow is the isotonic regression of z with weights e^(-2 t / tau) (scipy's, O(n));
        it follows part of a rise and lags the fall where the lowered form gives up the whole
        rise. It is kept only where following the trace stays in cooling: an event (a maximal
        run where either form differs from r) where the trace (over the event and the last
        ``recoverable_heat_lookback_s`` before it) would need the face above neutral, r +
        tau_T rdot > T_amb (G_T's inverse), is the lowered form, and stays so until it ends
        (after heating, or from above the ambient, the face must first cool back: slower than
        the model's pull-down).
        ``t_s`` (the loops give it) keeps the reference of the last ``recoverable_past_s``,
        so a rise already behind is still seen; without it only the reference ahead. With
        ``t_s`` the feedforward remembers: call it once per sample, with increasing times (a
        repeated or earlier time, or a gap of more than two samples, forgets the past)."""
        p = self.params
        if not p.recoverable or ahead.size < 2 or not np.all(np.isfinite(ahead)):
            return ahead
        floor = self.air_range_c[0]
        if not p.recoverable_balanced:
            out = self._lowered(ahead, floor)
            return ahead if out is None else out
        past = self._remember(t_s, float(ahead[0]))
        r = np.concatenate((past, ahead)) if past.size else ahead
        lowered = self._lowered(r, floor)
        t_first = None if t_s is None else t_s - past.size * p.dt_s
        out = self._balanced(r, floor, lowered, t_first)
        out = out[past.size:]
        return ahead if np.array_equal(out, ahead) else out

    def _growth_and_weights(self, n: int, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """e^(t / tau) and its inverse square (the isotonic fit's weights) over n samples
        (computed once per tau and sliced: the same values at every call)."""
        gw = self._growth.get(tau_s)
        if gw is None or gw[0].size < n:
            size = max(n, self._past_max + self.params.horizon_samples + 1)
            g = np.exp((self.params.dt_s / tau_s) * np.arange(size))
            gw = self._growth[tau_s] = (g, g ** -2.0)
        return gw[0][:n], gw[1][:n]

    def _lowered(self, r: np.ndarray, floor: float) -> np.ndarray | None:
        """The lowered recoverable reference of r (None where nothing is lowered)."""
        growth = self._growth_and_weights(r.size, self.params.air_model.tau_s)[0]
        w = (np.maximum(r, floor) - floor) * growth
        z = np.minimum.accumulate(w[::-1])[::-1]
        low = z < w
        if not low.any():
            return None
        return np.where(low, floor + z / growth, r)

    def _balanced(self, r: np.ndarray, floor: float, lowered: np.ndarray | None,
                  t_first_s: float | None) -> np.ndarray:
        """The balanced recoverable reference of r (the lowered one where it needs heating);
        ``t_first_s``: the time of r[0] (None: no memory of earlier decisions)."""
        p = self.params
        h = p.dt_s
        growth, weight = self._growth_and_weights(
            r.size, p.air_model.tau_s * p.recoverable_pulldown_scale)
        w = (r - floor) * growth        # below A too: lower is better there, A the best
        if np.all(w[1:] >= w[:-1]):
            return r if lowered is None else lowered
        fit = isotonic_regression(w, weights=weight)
        size = np.diff(fit.blocks)
        pooled = np.repeat(size > 1, size)
        pooled &= r >= floor
        out = np.where(pooled, np.maximum(floor + fit.x / growth, floor), r)
        # where following the reference needs the face above neutral (the G_T inverse,
        # static and dynamic, of the reference as it is)
        k = max(1, int(round(0.5 * p.recoverable_rise_slope_window_s / h)))
        slope = np.zeros_like(r)
        if r.size > 2 * k:
            slope[k:-k] = (r[2 * k:] - r[:-2 * k]) / (2 * k * h)
            slope[:k], slope[-k:] = slope[k], slope[-k - 1]
        heat = r + p.air_model.tau_s * slope > self._amb
        base = r if lowered is None else lowered
        # the choice is made per event: a maximal run where either form differs from the
        # reference, so both forms are the reference itself where one event ends and the next
        # begins (no step in the reference ahead between them)
        changed = out != r
        if lowered is not None:
            changed |= lowered != r
        changed = np.concatenate(([False], changed, [False]))
        edge = np.flatnonzero(changed[1:] != changed[:-1])
        starts, ends = edge[0::2], edge[1::2]
        count = np.concatenate(([0], np.cumsum(heat)))
        a0 = np.maximum(starts - int(round(p.recoverable_heat_lookback_s / h)), 0)
        gated = count[ends] - count[a0] > 0
        if t_first_s is not None:
            # an event once judged to need heating keeps the lowered form until it ends,
            # also when its rise has left the past kept (a long warm event)
            start_s = t_first_s + starts * h
            gated |= start_s <= self._gated_until_s
            if gated.any():
                end_s = t_first_s + (ends[gated] - 1) * h
                self._gated_until_s = max(self._gated_until_s, float(end_s.max()))
        for a, b in zip(starts[gated].tolist(), ends[gated].tolist()):
            out[a:b] = base[a:b]        # out is this call's own array
        return out

    def _remember(self, t_s: float | None, r_now: float) -> np.ndarray:
        """The reference of the last ``recoverable_past_s`` before this sample (oldest first);
        a gap (more than two samples) or no time forgets it."""
        p = self.params
        if t_s is None:
            return np.empty(0)
        if self._past_t is not None and not (0.0 < t_s - self._past_t <= 2.0 * p.dt_s):
            self._past_n = 0
            self._gated_until_s = -math.inf
        m, i, n = self._past_max, self._ring_i, self._past_n
        past = self._ring[i + m - n:i + m].copy()
        if m:
            self._ring[i] = self._ring[i + m] = r_now
            self._ring_i = (i + 1) % m
            self._past_n = min(n + 1, m)
        self._past_t = t_s
        return past

    def _face(self, ahead: np.ndarray, offset_s: float, smoothing_s: float | None = None) -> float:
        """f*(t + offset_s): the model-inverse face, clamped to the reachable face, with the
        reference slope over ``smoothing_s`` (default the params')."""
        p = self.params
        g = p.air_model
        h = p.dt_s
        w = p.smoothing_s if smoothing_s is None else smoothing_s
        c = offset_s + g.dead_time_s
        a = max(c - 0.5 * w, 0.0)
        b = a + w
        last = ahead.size - 1
        ra, rb, rc = _at(ahead, a / h, last), _at(ahead, b / h, last), _at(ahead, c / h, last)
        f = self._amb + (rc + g.tau_s * (rb - ra) / (b - a) - self._amb) / g.gain
        return min(max(f, self._lo), self._hi)

    def lookahead_s(self, t_s: float, ahead: np.ndarray) -> tuple[float, float]:
        """(heating, cooling) look-ahead of the face reference for this sample: the lags, or
        with ``measured_lookahead`` the schedule (see :class:`PreviewParams`): weight w = 1
        from a swing of the reference ahead above ``swing_k`` until ``swing_hold_s`` after
        it, then down to 0 over ``swing_ramp_s``; lag_b = w lag_b + (1 - w) far_b, far_b =
        max(far_scale lag_b, L_Db)."""
        p = self.params
        if not p.measured_lookahead:
            return p.heating_lag_s, p.cooling_lag_s
        if float(ahead.max() - ahead.min()) > p.swing_k:
            self._swing_t = t_s
        since = t_s - self._swing_t - p.swing_hold_s
        if since <= 0.0:
            w = 1.0
        elif p.swing_ramp_s > 0.0:
            w = min(max(1.0 - since / p.swing_ramp_s, 0.0), 1.0)
        else:
            w = 0.0
        self.schedule_weight = w
        scale = self.far_scale
        if w == 1.0 or scale >= 1.0:
            return p.heating_lag_s, p.cooling_lag_s
        far_h = max(scale * p.heating_lag_s, p.heating_model.dead_time_s)
        far_c = max(scale * p.cooling_lag_s, p.cooling_model.dead_time_s)
        return (w * p.heating_lag_s + (1.0 - w) * far_h,
                w * p.cooling_lag_s + (1.0 - w) * far_c)

    def step(self, t_s: float, reference_ahead, air_c: float = math.nan,
             face_c: float = math.nan) -> PreviewSample:
        """This sample's feedforward. ``reference_ahead[i]`` is r(t_s + i dt_s), i = 0 ..
        :attr:`PreviewParams.horizon_samples` (a shorter array is held at its last value, as
        a profile holds after its end). ``air_c``, ``face_c`` (measured) seed the nominal
        trajectory at the first sample and after a fault or gap. NaN outputs: a bad preview."""
        p = self.params
        ahead = np.asarray(reference_ahead, dtype=float).ravel()
        if self._t is not None and t_s - self._t > 2.0 * p.dt_s:
            self._need_init = True
        self._t = t_s
        if ahead.size == 0 or not np.all(np.isfinite(ahead)):
            self._need_init = True
            return PreviewSample(math.nan, math.nan, math.nan)
        need = p.horizon_samples + 1
        if ahead.size < need:
            ahead = np.concatenate((ahead, np.full(need - ahead.size, ahead[-1])))
        amb = self._amb
        face_nom = self._face(ahead, 0.0)
        lag_h, lag_c = self.lookahead_s(t_s, ahead)
        ff = self._face(ahead, lag_h)
        heating = ff >= amb
        if not heating:
            ff = self._face(ahead, lag_c)
        tau = self.far_tau_s
        quiet = 1.0 - self.schedule_weight
        if (heating and p.amplitude_compensation and p.measured_lookahead and tau > 0.0
                and quiet > 0.0):
            # the measured loop's attenuation, inverted without phase (the look-ahead has
            # it): 1 + (w tau)^2 / 2 on a sine of f*, from its second difference ahead, blended
            # in as the far look-ahead is; in the heating branch only (in cooling it cost the
            # model up to 2 %, docs). The spacing shrinks where the lag is short, or where the
            # +d point's slope window would end past the reference ahead.
            w = p.curvature_smoothing_s
            room = p.horizon_s - lag_h - p.air_model.dead_time_s - 0.5 * w
            d = min(p.curvature_spacing_s, lag_h, room)
            if d >= p.dt_s:
                curv = (self._face(ahead, lag_h + d, w) - 2.0 * self._face(ahead, lag_h, w)
                        + self._face(ahead, lag_h - d, w)) / (d * d)
                ff = min(max(ff - quiet * 0.5 * tau * tau * curv, self._lo), self._hi)
        if p.anticipation != 1.0:
            static = min(max(amb + (ahead[0] - amb) / p.air_model.gain, self._lo), self._hi)
            ff = static + p.anticipation * (ff - static)
            face_nom = static + p.anticipation * (face_nom - static)
        if self._need_init:
            f0 = face_c if math.isfinite(face_c) else face_nom
            a0 = air_c if math.isfinite(air_c) else amb + p.air_model.gain * (face_nom - amb)
            self._line = [f0 - amb] * len(self._line)
            self._x = a0 - amb
            self._need_init = False
        air_nom = amb + self._x
        line = self._line
        line.append(face_nom - amb)
        del line[0]
        # x[k+1] = phi x[k] + g0 u[k - n] + g1 u[k - n - 1]  (line[-1] is u[k])
        self._x = self._a * self._x + self._g0 * line[-1 - self._n] + self._g1 * line[-2 - self._n]
        return PreviewSample(ff, face_nom, air_nom)


class PreviewAirLoop:
    """The outer loop with preview: an :class:`AirLoop` run around the nominal trajectory.

    ``preview=None`` is the bare air loop: :meth:`step` then calls ``AirLoop.step`` with
    ``reference_ahead[0]`` and returns its output unchanged (bit for bit)."""

    def __init__(self, air_loop: AirLoop, preview: PreviewFeedforward | None) -> None:
        self.air = air_loop
        self.preview = preview
        self._output = math.nan
        self._fault = ''
        self.last: PreviewSample | None = None
        # how far the recoverable reference lowered this sample's reference (K; 0: not;
        # negative: the balanced form raised it, lagging a fall)
        self.lowered_c = 0.0
        # this sample's recoverable reference ahead (None without recoverable or on a bad
        # preview): the face loop of the same cascade reuses it (PreviewFaceLoop.step)
        self.recovered: np.ndarray | None = None
        # the face loop's measured delay (PreviewParams.measured_lookahead)
        self.delay: FaceDelayEstimator | None = None
        if preview is not None and preview.params.measured_lookahead:
            # the model's lag it scales (far_scale) is the prior of its early estimate
            self.delay = FaceDelayEstimator(preview.params.face_delay,
                                            prior_s=preview.params.cooling_lag_s)
            self._settle_until = -math.inf
            self._delay_t = None

    @property
    def output(self) -> float:
        return self._output if self.preview is not None else self.air.output

    @property
    def fault(self) -> str:
        return self._fault or self.air.fault

    def set_ambient(self, ambient_c: float) -> None:
        if self.preview is not None:
            self.preview.set_ambient(ambient_c)

    def step(self, t_s: float, reference_ahead, air_c: float, *, face_c: float = math.nan,
             inner_saturated=False, air_stamp_s: float | None = None,
             reference_c: float | None = None) -> float:
        """Face reference for this sample (NaN with :attr:`fault` on a bad sample).

        ``reference_ahead[i]``: the trajectory to invert at t_s + i dt_s (the reference as the
        player will play it, or the plan's air); ``reference_c``: what the feedback tracks
        (default ``reference_ahead[0]``)."""
        r = float(reference_ahead[0]) if reference_c is None else reference_c
        if self.preview is None:
            return self.air.step(t_s, r, air_c, face_c=face_c,
                                 inner_saturated=inner_saturated, air_stamp_s=air_stamp_s)
        self.recovered = None
        self.lowered_c = 0.0
        pp = self.preview.params
        padded = _padded(reference_ahead, pp.horizon_samples + 1) if pp.recoverable else None
        if padded is not None:          # (None: a bad preview, which faults below)
            # the feedback tracks the recoverable reference too (lowered, or with the
            # balanced form raised, by as much); of the padded reference ahead, as the face
            # loop's, so that the face loop can reuse it
            reference_ahead = self.recovered = self.preview.recoverable(padded, t_s)
            self.lowered_c = float(padded[0] - reference_ahead[0])
            r -= self.lowered_c
        pv = self.preview.step(t_s, reference_ahead, air_c, face_c)
        self.last = pv
        if not math.isfinite(pv.face_ff_c):
            self._fault = 'reference preview is not finite'
            self.air.step(t_s, math.nan, air_c, face_c=face_c, air_stamp_s=air_stamp_s)
            self._output = math.nan
            self._measure_delay(t_s, math.nan, face_c, True, pv)
            return math.nan
        self._fault = ''
        y0 = pv.air_nominal_c
        u = self.air.step(t_s, r - y0, air_c - y0,
                          face_c=face_c - pv.face_nominal_c, inner_saturated=inner_saturated,
                          air_stamp_s=air_stamp_s, measured_c=air_c)
        if not math.isfinite(u):
            self.preview.reset()
            self._output = math.nan
            self._measure_delay(t_s, math.nan, face_c, True, pv)
            return math.nan
        p = self.air.params
        out = min(max(u + pv.face_ff_c, p.face_min_c), p.face_max_c)
        self._output = out
        self._measure_delay(t_s, out, face_c, bool(inner_saturated), pv)
        return out

    @property
    def measured_delay_s(self) -> float | None:
        """The face loop's measured mean delay (s), None before there is enough data or
        without ``measured_lookahead``."""
        return None if self.delay is None else self.delay.estimate_s

    def _measure_delay(self, t_s: float, out: float, face_c: float, saturated: bool,
                       pv: PreviewSample) -> None:
        """Feed the face loop's delay estimate with this sample and set the far look-ahead.
        A sample is used on a quiet part of the trace (the schedule at its far look-ahead),
        in either branch, with the face loop neither saturated nor at a limit, nor within
        ``delay_settle_s`` after either."""
        if self.delay is None:
            return
        ff = self.preview
        p = ff.params
        a = self.air.params
        if self._delay_t is not None and t_s - self._delay_t > 2.0 * p.dt_s:
            # a gap (a lost link): the samples either side are not one window, and the loops
            # restart from it
            self.delay.reset()
            self._settle_until = t_s + p.delay_settle_s
        self._delay_t = t_s
        off_linear = (saturated or not math.isfinite(out) or out <= a.face_min_c
                      or out >= a.face_max_c or pv.face_ff_c <= ff._lo or pv.face_ff_c >= ff._hi)
        if off_linear:
            self._settle_until = t_s + p.delay_settle_s
        usable = not off_linear and t_s >= self._settle_until and ff.schedule_weight == 0.0
        est = self.delay.step(out, face_c, usable)
        ff.far_scale = 1.0 if est is None else min(est / p.cooling_lag_s, 1.0)
        tau = self.delay.tau_s
        ff.far_tau_s = 0.0 if tau is None or not p.amplitude_compensation else tau


def _at(ahead: np.ndarray, i: float, last: int) -> float:
    """ahead at the fractional index i: linear between the samples, held at the end."""
    k = min(int(i), last)
    if k >= last:
        return ahead.item(last)
    w = i - k
    return ahead.item(k) * (1.0 - w) + ahead.item(k + 1) * w


def _padded(reference_ahead, need: int) -> np.ndarray | None:
    """The reference ahead as a float array of at least ``need`` samples (held at its last
    value), or None when it is empty or holds a non-finite value."""
    ahead = np.asarray(reference_ahead, dtype=float).ravel()
    if ahead.size == 0 or not np.all(np.isfinite(ahead)):
        return None
    if ahead.size < need:
        ahead = np.concatenate((ahead, np.full(need - ahead.size, ahead[-1])))
    return ahead


class PreviewFaceLoop:
    """The inner loop with a duty feedforward: a :class:`FaceLoop` run around the nominal face.

    The air loop's feedforward asks for the face f* looked ahead (:class:`PreviewFeedforward`;
    with ``measured_lookahead`` its look-ahead is scheduled, this class's stays
    ``heating_lag_s`` / ``cooling_lag_s``, written L_b below). This class inverts the face
    model of each branch b along the same trajectory (Table 5, G_Db =
    Omega_b e^(-L_b s)/(tau_b s + 1))::

        d_b = clip( (f*(t + L_b) - T_amb + tau_b * fdot_b) / Omega_b,  branch's duty range )

    ``fdot_b`` the mean slope of f* over a centred window of ``duty_smoothing_s`` around
    t + L_b (f* already carries the reference's slope; its own slope carries the curvature, so
    it needs the longer window). The nominal face is the delay-free switched model driven by
    the active branch's d_b (exact ZOH, x[k+1] = a_b x[k] + (1 - a_b) Omega_b d_b[k]), which
    is what the face loop's Smith predictor predicts when the chamber equals the model; the
    face PIDs run relative to it (:meth:`FaceLoop.step` with ``feedforward``), so with an exact
    model their error is the air loop's correction alone, and with model error they correct
    as before. ``preview=None``: the bare face loop, bit for bit.

    The branch follows the duty the trajectory needs (:meth:`switch_target`), not the face
    reference's side of neutral: below ambient a fast warm-up needs heating although its face
    reference is below neutral (the face relaxes to neutral at zero duty with the model's tau,
    heating gets there faster).

    A non-finite value in the reference ahead faults the sample (zero duty) and the nominal
    restarts from the measured face; so do a face-loop fault and a gap of more than 2 samples.
    """

    def __init__(self, face_loop: FaceLoop, preview: PreviewFeedforward | None) -> None:
        self.face = face_loop
        if preview is not None and (preview.params.duty_reference_smoothing_s
                                    != preview.params.smoothing_s):
            # f* of the duty inverse: the reference slope over its own window
            p = preview.params
            own = PreviewFeedforward(replace(p, smoothing_s=p.duty_reference_smoothing_s))
            own.set_ambient(preview._amb)
            preview = own
        self.preview = preview
        self._x = None                  # nominal delay-free face - ambient
        self._t = None
        self._t_start = None            # when the feedforward (re)started: its ramp
        self._fault = ''
        self.last: tuple[float, float, float] | None = None
        if preview is not None:
            p = preview.params
            h = p.dt_s
            self._keep = {True: math.exp(-h / p.heating_model.tau_s),
                          False: math.exp(-h / p.cooling_model.tau_s)}

    @property
    def fault(self) -> str:
        return self._fault or self.face.fault

    @property
    def saturated(self):
        return self.face.saturated

    @property
    def duty(self) -> float:
        return self.face.duty

    def set_ambient(self, ambient_c: float) -> None:
        self.face.set_neutral(ambient_c)
        if self.preview is not None:
            self.preview.set_ambient(ambient_c)

    def slopes(self, ahead: np.ndarray) -> list[tuple[float, float]]:
        """(f*(t + lag_b), its mean slope around there) for the heating, then the cooling
        branch (see the class docstring)."""
        pv = self.preview
        p = pv.params
        w = p.duty_smoothing_s
        out = []
        for lag in (p.heating_lag_s, p.cooling_lag_s):
            a = max(lag - 0.5 * w, 0.0)       # the past is not in the reference ahead
            b = lag + 0.5 * w
            out.append((pv._face(ahead, lag),
                        (pv._face(ahead, b) - pv._face(ahead, a)) / (b - a)))
        return out

    def feedforward(self, ahead: np.ndarray) -> tuple[float, float]:
        """(d_heating, d_cooling) for a padded reference ahead (see the class docstring)."""
        return self._duties(self.slopes(ahead))

    def _duties(self, slopes) -> tuple[float, float]:
        p = self.preview.params
        amb = self.preview._amb
        (fh, sh), (fc, sc) = slopes
        d_h = (fh - amb + p.heating_model.tau_s * sh) / p.heating_model.gain
        d_c = (fc - amb + p.cooling_model.tau_s * sc) / p.cooling_model.gain
        return min(max(d_h, 0.0), p.duty_max), min(max(d_c, -p.duty_max), 0.0)

    def switch_target(self, face_ref_c: float, slopes) -> float:
        """The switching signal's target: the face excess over neutral that the duty this
        trajectory needs would hold in steady state. Heating is needed when the face reference
        plus the heating model's tau times the face slope is above neutral (d_h > 0 for the
        reference the face loop has), cooling when the same with the cooling model's tau is
        below; 0 where neither is (the signal decays into the band: no change)."""
        p = self.preview.params
        excess = face_ref_c - self.preview._amb
        (_, sh), (_, sc) = slopes
        return (max(excess + p.heating_model.tau_s * sh, 0.0)
                + min(excess + p.cooling_model.tau_s * sc, 0.0))

    def step(self, t_s: float, reference_ahead, face_ref_c: float, face_c: float, *,
             face_stamp_s: float | None = None, ref_stamp_s: float | None = None,
             recovered_ahead: np.ndarray | None = None) -> float:
        """Signed duty for this sample (zero with :attr:`fault` on a bad sample).

        ``recovered_ahead``: the air loop's recoverable reference of the same
        ``reference_ahead`` at this sample (:attr:`PreviewAirLoop.recovered`; the
        :class:`CascadeController` passes it so it is computed once, where both loops pad to
        the same horizon). It is what this loop's own would be (the same parameters, ambient,
        padded samples and times), and this loop's own is then not advanced: give it at every
        sample or at none."""
        face = self.face
        if self.preview is None:
            return face.step(t_s, face_ref_c, face_c, face_stamp_s=face_stamp_s,
                             ref_stamp_s=ref_stamp_s)
        p = self.preview.params
        gap = self._t is not None and t_s - self._t > 2.0 * p.dt_s
        self._t = t_s
        ahead = _padded(reference_ahead, p.horizon_samples + 1)
        if ahead is not None:
            if recovered_ahead is not None:
                ahead = recovered_ahead
            else:
                ahead = self.preview.recoverable(ahead, t_s)
        if ahead is None:
            self._fault = 'reference preview is not finite'
            self._x = None
            self.last = None
            return face.step(t_s, math.nan, face_c, face_stamp_s=face_stamp_s,
                             ref_stamp_s=ref_stamp_s)
        self._fault = ''
        amb = self.preview._amb
        if self._x is None or gap or face.fault:
            self._x = face_c - amb if math.isfinite(face_c) else 0.0
            self._t_start = t_s
        slopes = self.slopes(ahead)
        d_heat, d_cool = self._duties(slopes)
        ramp = p.feedforward_ramp_s
        if ramp > 0 and t_s - self._t_start < ramp:
            # restart from the modules' zero duty: the feedforward ramps in (the nominal
            # face follows what is applied)
            w = (t_s - self._t_start) / ramp
            d_heat, d_cool = w * d_heat, w * d_cool
        f_nom = amb + self._x
        self.last = (f_nom, d_heat, d_cool)
        ff = DutyFeedforward(f_nom, d_heat, d_cool, self.switch_target(face_ref_c, slopes))
        duty = face.step(t_s, face_ref_c, face_c, face_stamp_s=face_stamp_s,
                         ref_stamp_s=ref_stamp_s, feedforward=ff)
        if face.fault:
            self._x = None
            return duty
        heating = bool(face.heating)
        model = p.heating_model if heating else p.cooling_model
        keep = self._keep[heating]
        self._x = keep * self._x + (1.0 - keep) * model.gain * (d_heat if heating else d_cool)
        return duty
