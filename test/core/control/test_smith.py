"""Filtered Smith predictor, eq. (22)."""
import math

import numpy as np
import pytest

from peltier_chamber.core.control.pid import PidParams, TwoDofPid
from peltier_chamber.core.control.smith import SmithPredictor
from peltier_chamber.core.fopdt import FopdtModel


def test_closed_loop_equals_delay_free_loop_delayed_by_theta():
    h, d = 1.0, 12
    model = FopdtModel(gain=2.0, tau_s=60.0, dead_time_s=d * h)
    a = math.exp(-h / model.tau_s)
    b = model.gain * (1 - a)
    params = PidParams(kp=1.5, ti_s=40.0, td_s=5.0, lam=0.8, mu=0.2, eta=0.1, kb_per_s=0.05,
                       u_min=-2.0, u_max=2.0)
    pred, pid = SmithPredictor(model, nu=0.5, dt_s=h), TwoDofPid(params)
    ref_pid = TwoDofPid(params)
    y, w = 0.0, 0.0
    u_hist = [0.0] * d
    ys, ws, us, urefs = [], [], [], []
    for k in range(600):
        r = 1.0 if k >= 5 else 0.0
        r = -0.5 if k >= 300 else r
        u = pid.update(r, pred.predict(y), h)
        pred.advance(u)
        u_hist.append(u)
        y = a * y + b * u_hist.pop(0)          # plant equal to the model, integer delay d
        u_ref = ref_pid.update(r, w, h)        # delay-free loop
        w = a * w + b * u_ref
        ys.append(y), ws.append(w), us.append(u), urefs.append(u_ref)
    assert np.max(np.abs(np.array(us) - urefs)) < 1e-9
    assert np.max(np.abs(np.array(ys[d:]) - ws[:-d])) < 1e-9
    assert max(us) == 2.0  # the limits were active: saturation is covered too


def test_fractional_delay_branch_is_exact_for_a_step():
    h = 1.0
    model = FopdtModel(gain=3.0, tau_s=25.0, dead_time_s=7.4)
    pred = SmithPredictor(model, nu=0.5, dt_s=h)
    xd = []
    for _ in range(60):
        pred.advance(1.0)
        xd.append(pred.model_outputs[1])
    t = np.arange(1, 61) * h
    exact = model.step_response(t)
    assert np.max(np.abs(np.array(xd) - exact)) < 1e-12


def test_reset_gives_the_measurement_as_prediction():
    pred = SmithPredictor(FopdtModel(0.5, 1600.0, 70.0), nu=0.55, dt_s=1.0)
    pred.reset(30.0, 21.0)
    assert pred.predict(21.0) == pytest.approx(21.0, abs=1e-12)


def test_model_switch_keeps_input_history():
    h = 1.0
    heat = FopdtModel(144.93, 530.4, 49.8)
    cool = FopdtModel(34.67, 1090.2, 60.0)
    pred = SmithPredictor(heat, nu=0.5, dt_s=h, max_dead_time_s=60.0)
    for _ in range(100):
        pred.advance(0.0)
    for _ in range(20):
        pred.advance(-0.5)  # inputs in flight, not yet in the delayed branch
    x_before, xd = pred.model_outputs
    pred.set_model(cool)
    x_after, xd_after = pred.model_outputs
    assert xd_after == xd
    # the rebuilt delay-free branch is the cooling model's response to the 20 inputs in flight
    a = math.exp(-h / cool.tau_s)
    assert x_after == pytest.approx(-0.5 * cool.gain * (1 - a ** 20), rel=1e-9)
    assert x_after != x_before
