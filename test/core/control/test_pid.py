"""TwoDofPid: hand-computed sequences (module docstring of pid.py gives the equations)."""
import math

import numpy as np
import pytest

from peltier_chamber.core.control.pid import PidParams, TwoDofPid
from peltier_chamber.core.errors import ConfigError

INF = math.inf


def run(pid, pairs, dt=1.0):
    return [pid.update(r, y, dt) for r, y in pairs]


def test_proportional_uses_setpoint_weight_lambda():
    pid = TwoDofPid(PidParams(kp=2.0, ti_s=INF, td_s=0.0, lam=0.5))
    # P = Kp (lam r - y) = 2 (0.5 - 0.2) = 0.6
    assert run(pid, [(1.0, 0.2)]) == [pytest.approx(0.6, abs=1e-12)]


def test_integral_forward_euler_on_r_minus_y():
    pid = TwoDofPid(PidParams(kp=2.0, ti_s=10.0, td_s=0.0, lam=0.0))
    # P = -2 y = 0; I_{k+1} = I_k + h Kp/Ti e_k = I_k + 0.2 for e = 1
    out = run(pid, [(1.0, 0.0)] * 4)
    assert out == pytest.approx([0.0, 0.2, 0.4, 0.6], abs=1e-12)


def test_derivative_backward_euler_filter_sequence():
    # Kp 1, Td 4 s, eta 0.25 -> Tf 1 s; h 1 s: keep Tf/(Tf+h) = 0.5, gain Kp Td/(Tf+h) = 2.
    pid = TwoDofPid(PidParams(kp=1.0, ti_s=INF, td_s=4.0, eta=0.25, lam=1.0, mu=0.0))
    out = run(pid, [(0.0, 0.0), (0.0, 1.0), (0.0, 1.0), (0.0, 1.0)])
    # ed = -y: 0, -1, -1, -1.  D: 0, -2, -1, -0.5.  P = -y: 0, -1, -1, -1.
    assert out == pytest.approx([0.0, -3.0, -2.0, -1.5], abs=1e-12)
    assert pid.terms.d == pytest.approx(-0.5, abs=1e-12)


def test_back_calculation_anti_windup_sequence():
    pid = TwoDofPid(PidParams(kp=1.0, ti_s=1.0, td_s=0.0, kb_per_s=0.5, u_min=-1.0, u_max=1.0))
    out = run(pid, [(2.0, 0.0)] * 4)
    assert out == [1.0] * 4
    # I_1 = 0 + (2 + 0.5 (1 - 2)) = 1.5; I_2 = 1.5 + (2 + 0.5 (1 - 3.5)) = 2.25; I_3 = 2.625
    assert pid.terms.i == pytest.approx(2.625, abs=1e-12)
    assert pid.terms.unclipped == pytest.approx(4.625, abs=1e-12)
    assert pid.terms.saturated


def test_back_calculation_uses_the_applied_output_reported_by_the_caller():
    pid = TwoDofPid(PidParams(kp=1.0, ti_s=1.0, td_s=0.0, kb_per_s=0.5, u_min=-1.0, u_max=1.0))
    pid.update(2.0, 0.0, 1.0)
    pid.set_applied(0.5)  # downstream applied only half
    pid.update(2.0, 0.0, 1.0)
    # I_1 = 0 + (2 + 0.5 (0.5 - 2)) = 1.25
    assert pid.terms.i == pytest.approx(1.25, abs=1e-12)


def test_no_derivative_kick_on_setpoint_step_with_mu_zero():
    params = PidParams(kp=1.0, ti_s=INF, td_s=30.0, eta=0.1, lam=1.0, mu=0.0)
    pid = TwoDofPid(params)
    run(pid, [(0.0, 0.0)] * 3)
    run(pid, [(5.0, 0.0)] * 3)
    assert pid.terms.d == 0.0
    kicked = TwoDofPid(params.with_changes(mu=1.0))
    run(kicked, [(0.0, 0.0)] * 3 + [(5.0, 0.0)])
    assert kicked.terms.d == pytest.approx(1.0 * 30.0 / (3.0 + 1.0) * 5.0, abs=1e-12)


@pytest.mark.parametrize('eta', [0.05, 0.1, 0.3, 1.0])
def test_filtered_derivative_noise_variance_matches_analytic_gain(eta):
    # D = g (1 - z^-1)/(1 - c z^-1) n  ->  var(D) = 2 g^2 sigma^2 / (1 + c)
    kp, td, h, sigma = 1.0, 20.0, 1.0, 0.25
    tf = eta * td
    c, g = tf / (tf + h), kp * td / (tf + h)
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, sigma, 200_000)
    pid = TwoDofPid(PidParams(kp=kp, ti_s=INF, td_s=td, eta=eta, lam=0.0, mu=0.0))
    d = np.empty(noise.size)
    for k, y in enumerate(noise):
        pid.update(0.0, float(y), h)
        d[k] = pid.terms.d
    assert np.var(d[100:]) == pytest.approx(2 * g * g * sigma ** 2 / (1 + c), rel=0.03)


@pytest.mark.parametrize('eta', [0.05, 0.1, 0.3])
def test_derivative_noise_variance_matches_the_filter_and_falls_with_eta(eta):
    """White measurement noise of variance s2 through the backward-Euler derivative
    D_k = a D_(k-1) - g (y_k - y_(k-1)), a = Tf/(Tf + h), g = Kp Td/(Tf + h), Tf = eta Td:
    an AR(1) filter driven by the MA(1) difference, whose variance is g^2 s2 2/(1 + a)."""
    kp, td, h, sigma = 1.0, 20.0, 1.0, 0.1
    pid = TwoDofPid(PidParams(kp=kp, ti_s=math.inf, td_s=td, lam=0.0, mu=0.0, eta=eta,
                              kb_per_s=0.0, u_min=-1e9, u_max=1e9))
    noise = np.random.default_rng(7).normal(0.0, sigma, 40000)
    d = []
    for y in noise:
        pid.update(0.0, float(y), h)
        d.append(pid.terms.d)
    tf = eta * td
    a, g = tf / (tf + h), kp * td / (tf + h)
    expected = g * g * sigma ** 2 * 2.0 / (1.0 + a)
    assert np.var(d[100:]) == pytest.approx(expected, rel=0.04)


def test_reset_is_bumpless_and_retune_changes_nothing_at_the_last_inputs():
    base = PidParams(kp=0.8, ti_s=50.0, td_s=10.0, lam=0.6, mu=0.3, eta=0.1, kb_per_s=0.02,
                     u_min=-5, u_max=5)
    pid = TwoDofPid(base)
    pid.reset(1.7, 3.0, 2.5)
    assert pid.update(3.0, 2.5, 1.0) == pytest.approx(1.7, abs=1e-12)
    run(pid, [(3.0, 2.4), (3.0, 2.6), (3.1, 2.55)])
    last = pid.terms.output
    for change in ({'kp': 2.0}, {'ti_s': 7.0}, {'td_s': 1.0}, {'lam': 0.0}, {'mu': 1.0},
                   {'eta': 0.9}, {'kb_per_s': 0.3}):
        pid.retune(pid.params.with_changes(**change))
        t = pid.terms
        assert abs(t.p + t.i + t.d - last) < 1e-12, change


def test_invalid_params_name_the_field():
    with pytest.raises(ConfigError, match=r'PidParams.kp = -1.0'):
        PidParams(kp=-1.0, ti_s=1.0, td_s=0.0)
    with pytest.raises(ConfigError, match=r'PidParams.eta'):
        PidParams(kp=1.0, ti_s=1.0, td_s=1.0, eta=0.0)
    with pytest.raises(ConfigError, match=r'PidParams.lam = 1.5'):
        PidParams(kp=1.0, ti_s=1.0, td_s=0.0, lam=1.5)
    with pytest.raises(ConfigError, match='u_min'):
        PidParams(kp=1.0, ti_s=1.0, td_s=0.0, u_min=1.0, u_max=0.0)


@pytest.mark.parametrize('dt', [0.0, -1.0, math.nan])
def test_non_positive_sample_time_is_refused(dt):
    pid = TwoDofPid(PidParams(kp=1.0, ti_s=1.0, td_s=0.0))
    with pytest.raises(ValueError, match='dt_s'):
        pid.update(1.0, 0.0, dt)


def _fopdt_loop(kb_per_s):
    """PI on a FOPDT plant (gain 1, tau 300 s, dead time 30 s) with an input disturbance that
    makes the reference unreachable for 30 min, then disappears; returns the overshoot."""
    h, n_delay = 1.0, 30
    a = math.exp(-h / 300.0)
    pid = TwoDofPid(PidParams(kp=2.0, ti_s=200.0, td_s=0.0, kb_per_s=kb_per_s,
                              u_min=0.0, u_max=1.0))
    u_hist = [0.0] * n_delay
    y, r = 0.0, 0.8
    peak = -math.inf
    for k in range(3 * 3600):
        u = pid.update(r, y, h)
        disturbance = -0.5 if k < 1800 else 0.0   # 30 min of saturation
        u_hist.append(u + disturbance)
        y = a * y + (1 - a) * u_hist.pop(0)
        if k >= 1800:
            peak = max(peak, y)
    return peak - r


def test_anti_windup_cuts_recovery_overshoot_by_three():
    without = _fopdt_loop(0.0)
    with_kb = _fopdt_loop(1.0 / math.sqrt(200.0 * 20.0))
    assert without > 0.1
    assert with_kb <= without / 3
