"""The face loop's measured delay (core/control/face_delay.py): the online fit of a
first-order lag with a dead time from the face reference sent and the face read."""
import math

import numpy as np
import pytest

from peltier_chamber.core.control.face_delay import FaceDelayEstimator, FaceDelayParams
from peltier_chamber.core.errors import ConfigError


def fopdt_response(u, tau_s, delay_s, y0=0.0):
    """The exact ZOH response at 1 s of e^(-L s)/(tau s + 1) to u (u held before its start)."""
    a = math.exp(-1.0 / tau_s)
    y = np.empty_like(u)
    x = y0
    for k in range(u.size):
        y[k] = x
        x = a * x + (1.0 - a) * u[max(k - int(delay_s), 0)]
    return y


def ripple(n, seed=0):
    """A face reference with content at several periods: a 27-min sine, a 9-min one and
    random 5-min steps, around -8 degC."""
    t = np.arange(n, dtype=float)
    steps = np.repeat(np.random.default_rng(seed).normal(0.0, 0.8, n // 300 + 1), 300)[:n]
    return -8.0 + 2.0 * np.sin(2 * np.pi * t / 1620) + 0.7 * np.sin(2 * np.pi * t / 540) + steps


def feed(est, u, y, usable=True):
    out = None
    for k in range(u.size):
        out = est.step(float(u[k]), float(y[k]), usable)
    return out


def test_it_finds_the_candidate_of_the_loop_it_watches():
    """A loop that is exactly one candidate (tau 60 s, L 20 s) is found: its prediction error
    is 0, every other candidate's is not, so the estimate is 60 + 20 = 80 s from its first
    value on (the smoothing filters a constant)."""
    u = ripple(4 * 3600)
    y = fopdt_response(u, 60.0, 20.0, y0=u[0])
    est = FaceDelayEstimator()
    assert feed(est, u, y) == 80.0
    assert est.tau_s == 60.0                    # the fit's time constant, smoothed alike


def test_sensor_noise_does_not_pull_it_to_a_short_lag():
    """With 0.05 degC of white noise on the face (twice the face sensor's), the H-step
    predictor still picks the loop's neighbourhood: within one grid step of 245 s (tau 200,
    L 45) and of 80 s; a one-step fit would prefer the shortest lag."""
    rng = np.random.default_rng(1)
    for tau, delay, lo, hi in ((200.0, 45.0, 200.0, 290.0), (60.0, 20.0, 60.0, 100.0)):
        u = ripple(6 * 3600, seed=2)
        y = fopdt_response(u, tau, delay, y0=u[0]) + rng.normal(0.0, 0.05, u.size)
        est = FaceDelayEstimator()
        got = feed(est, u, y)
        assert lo <= got <= hi, (tau, delay, got)


def test_no_estimate_before_an_hour_of_usable_samples():
    """The first prediction needs a window (H 120 s + the longest dead time 100 s + 1 sample)
    of usable samples; then 3600 scored samples reach the evidence of an hour
    ((1 - e^(-3600/10800)) / (1 - e^(-1/10800)) in weight). Unusable samples do not count.
    (Every sample is scored with min_spread_c 0.)"""
    p = FaceDelayParams(min_spread_c=0.0)
    window = 120 + 100 + 1
    u = ripple(window + 3700)
    y = fopdt_response(u, 60.0, 20.0, y0=u[0])
    est = FaceDelayEstimator(p)
    feed(est, u[:500], y[:500], usable=False)
    assert est.estimate_s is None and est.evidence_s == 0.0
    est = FaceDelayEstimator(p)
    f = math.exp(-1 / 10800)
    assert feed(est, u[:window + 3599], y[:window + 3599]) is None     # 3599 scored
    assert est.evidence_s == pytest.approx((1 - f ** 3599) / (1 - f), rel=1e-9)
    assert feed(est, u[window + 3599:window + 3601], y[window + 3599:window + 3601]) == 80.0


def test_with_the_models_lag_a_clear_disagreement_is_estimated_after_twenty_minutes():
    """With a prior (the model's lag, 242.35 s for Table 8's cooling loop) the estimate comes
    after 1200 scored samples instead of 3600 when the data clearly disagree with it: a loop
    that is one candidate (tau 60 s, L 20 s) predicts its face exactly, so its score is 0 and
    every candidate within 15 % of the prior scores more than 1.5 times it."""
    p = FaceDelayParams(min_spread_c=0.0)
    assert (p.early_evidence_s, p.early_contrast) == (1200.0, 1.5)
    window = 120 + 100 + 1
    u = ripple(window + 1300)
    y = fopdt_response(u, 60.0, 20.0, y0=u[0])
    est = FaceDelayEstimator(p, prior_s=242.35)
    assert feed(est, u[:window + 1199], y[:window + 1199]) is None     # 1199 scored
    assert feed(est, u[window + 1199:window + 1201], y[window + 1199:window + 1201]) == 80.0
    # without a prior the same data give no estimate before an hour of scored samples
    plain = FaceDelayEstimator(p)
    assert feed(plain, u, y) is None


def test_the_early_estimate_needs_the_contrast():
    """With sensor noise the scores are finite and their ratio is what decides: a loop of
    180 s (tau 160 s, L 20 s; 0.05 degC of noise on the face) against the prior 242.35 s,
    after 1200 scored samples, scores its best candidate 2.4 times below the prior's
    neighbourhood (measured). early_contrast 1.5 gives the estimate then; 3.0 does not, and
    the estimate waits for the hour."""
    window = 120 + 100 + 1
    u = ripple(window + 3700, seed=5)
    y = fopdt_response(u, 160.0, 20.0, y0=u[0]) + np.random.default_rng(7).normal(
        0.0, 0.05, u.size)
    got = {}
    for contrast in (1.5, 3.0):
        est = FaceDelayEstimator(FaceDelayParams(min_spread_c=0.0, early_contrast=contrast),
                                 prior_s=242.35)
        early = feed(est, u[:window + 1201], y[:window + 1201])
        ratio = float(est._cost[est._near_prior].min() / est._cost.min())
        got[contrast] = (early, ratio, feed(est, u[window + 1201:], y[window + 1201:]))
    early, ratio, _ = got[1.5]
    assert 1.5 < ratio < 3.0
    assert early is not None and 160.0 <= early <= 200.0
    early, _, late = got[3.0]
    assert early is None and late is not None and 160.0 <= late <= 200.0


def test_no_early_estimate_where_the_data_agree_with_the_model_or_say_slower():
    """The early estimate needs the best candidate shorter than the prior *and* outside its
    15 % neighbourhood's score by 1.5: a loop of 220 s (tau 160 s, L 60 s) against a prior of
    242.35 s is within it (the neighbourhood holds the exact candidate), and a loop of 245 s
    against a prior of 100 s is slower (the look-ahead is never lengthened early: the first
    fits after a start are the noisiest). Both get their estimate at the hour, as without a
    prior."""
    p = FaceDelayParams(min_spread_c=0.0)
    window = 120 + 100 + 1
    u = ripple(window + 3700, seed=4)
    for tau, delay, prior in ((160.0, 60.0, 242.35), (200.0, 45.0, 100.0)):
        y = fopdt_response(u, tau, delay, y0=u[0])
        est = FaceDelayEstimator(p, prior_s=prior)
        assert feed(est, u[:window + 3599], y[:window + 3599]) is None, (tau, delay)
        assert feed(est, u[window + 3599:window + 3601],
                    y[window + 3599:window + 3601]) == tau + delay


def test_it_freezes_while_samples_are_unusable_and_restarts_its_data_on_nan():
    u = ripple(3 * 3600)
    y = fopdt_response(u, 60.0, 20.0, y0=u[0])
    est = FaceDelayEstimator()
    assert feed(est, u, y) == 80.0
    weight = est.evidence_s
    # another loop, but every sample unusable (saturated): nothing changes
    y2 = fopdt_response(u, 320.0, 80.0, y0=u[0])
    assert feed(est, u, y2, usable=False) == 80.0
    assert est.evidence_s == weight
    # a NaN restarts the data: the next window of samples is not scored
    est.step(math.nan, -8.0, True)
    feed(est, u[:221], y[:221])
    assert est.evidence_s == weight
    est.step(float(u[221]), float(y[221]), True)
    assert est.evidence_s > weight


def test_it_follows_a_loop_that_changes():
    """After 3 h of a fast loop (80 s), 6 h of a slow one (tau 200 s, L 45 s): the estimate
    rises without overshoot as the score's 3-h memory forgets the first loop, and ends within
    one step of the grid's mean delays below 245 s (230 s, tau 200 + L 30)."""
    u = ripple(9 * 3600, seed=3)
    fast = fopdt_response(u[:3 * 3600], 60.0, 20.0, y0=u[0])
    est = FaceDelayEstimator()
    assert feed(est, u[:3 * 3600], fast) == 80.0
    slow = fopdt_response(u, 200.0, 45.0, y0=u[0])[3 * 3600:]
    got = [est.step(float(a), float(b), True) for a, b in zip(u[3 * 3600:], slow)]
    assert np.all(np.diff(got) >= 0.0) and max(got) <= 245.0
    assert 228.0 <= got[-1] <= 245.0


def test_bad_parameters_are_refused_by_name():
    with pytest.raises(ConfigError, match='horizon_s'):
        FaceDelayParams(horizon_s=0.0)
    with pytest.raises(ConfigError, match='min_evidence_s'):
        FaceDelayParams(min_evidence_s=20000.0)
    with pytest.raises(ConfigError, match='early_evidence_s'):
        FaceDelayParams(early_evidence_s=4000.0)
    with pytest.raises(ConfigError, match='early_contrast'):
        FaceDelayParams(early_contrast=0.9)
    with pytest.raises(ConfigError, match='prior_s'):
        FaceDelayEstimator(prior_s=math.nan)
    with pytest.raises(ConfigError, match='taus_s'):
        FaceDelayParams(taus_s=(10.0, -1.0))


def test_a_hold_is_not_evidence():
    """A face reference that does not move (a hold) with sensor noise on the face: every
    candidate predicts the same face, no sample is scored, and there is no estimate after
    6 h (the noise alone would pick a candidate at random)."""
    u = np.full(6 * 3600, -8.0)
    y = u + np.random.default_rng(4).normal(0.0, 0.05, u.size)
    est = FaceDelayEstimator()
    assert feed(est, u, y) is None and est.evidence_s == 0.0


def test_a_longer_sample_time_rounds_the_dead_times_and_says_so():
    """At 15-s samples the dead times are whole samples (20 s -> 15 s with round-half-even
    of 1.33); a loop of tau 60 s and one sample of dead time is that candidate, and the
    estimate is its 60 + 15 s, not the nominal 80 s."""
    p = FaceDelayParams(dt_s=15.0, horizon_s=120.0, min_evidence_s=3600.0, min_spread_c=0.0)
    est = FaceDelayEstimator(p)
    n = 6 * 240                                  # 6 h of 15-s samples
    t = np.arange(n) * 15.0
    u = -8.0 + 2.0 * np.sin(2 * np.pi * t / 1620) + 0.7 * np.sin(2 * np.pi * t / 540)
    a = math.exp(-15.0 / 60.0)
    y = np.empty(n)
    x = u[0]
    for k in range(n):
        y[k] = x
        x = a * x + (1 - a) * u[max(k - 1, 0)]
    got = feed(est, u, y)
    assert got == pytest.approx(75.0, abs=1e-9)
