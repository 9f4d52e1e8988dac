"""Preview feedforward: model inverse by hand, bit-identical when off, the ramp lag, the trace
with and without preview on both plants, robustness to +-20 % model error.

The harness chains AirLoop (through PreviewAirLoop) + FaceLoop + a simulated chamber by hand,
as CascadeController.step does (air loop first, told whether the face loop saturated), with
the reference ahead sliced from the trace sampled at 1 s.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from peltier_chamber.core.chamber_sim import ChamberSim
from peltier_chamber.core.config import cascade_params, config_dir, load_models
from peltier_chamber.core.control import AirLoop, Branch, FaceLoop
from peltier_chamber.core.control.preview import (PreviewAirLoop, PreviewFaceLoop,
                                                  PreviewFeedforward, PreviewParams,
                                                  face_loop_lag_s)
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.fopdt import FopdtModel
from peltier_chamber.core.planning import PlanParams, plan_reference
from peltier_chamber.core.plant.fopdt_plant import FopdtPlant, FopdtPlantParams
from peltier_chamber.core.plant.sensors import SensorParams
from peltier_chamber.core.profiles import load_profile

PARAMS = cascade_params()                 # Table 8 gains, Table 5 models, 1-s sample
PREVIEW = PreviewParams.from_cascade(PARAMS)
DUTY_FF = PreviewParams.from_cascade(PARAMS, duty_feedforward=True)
GAMMA, TAU_T, L_T = 0.5441, 26.85 * 60, 1.17 * 60
IDEAL = dict(air_sensor=SensorParams(), face_sensor=SensorParams())


def run(ref, *, preview, plant='fopdt', plant_models=None, ideal=True, seed=0, target=None,
        duty_ff=False, pp=None, loops=None):
    """One trial of the cascade on ``ref`` (1-s samples); returns (true air, duty).
    ``target``: what the preview inverts and the feedback tracks (default ``ref``; the plan's
    air for the recommended wiring). ``pp``: the preview's params (default PREVIEW, or
    DUTY_FF with ``duty_ff``); ``loops``: a dict that receives the outer and inner loop."""
    sim = ChamberSim(plant, dt_s=1.0, ambient_c=20.0, seed=seed, initial_air_c=float(ref[0]),
                     **(IDEAL if ideal else {}))
    if plant_models is not None:        # the identified plant with other constants
        sim.plant = FopdtPlant(FopdtPlantParams.from_models(plant_models, 1.0), 20.0)
        sim.plant.reset(20.0, face_c=20.0, air_c=float(ref[0]))
    face = FaceLoop(PARAMS.face)
    face.set_neutral(20.0)
    pp = pp or (DUTY_FF if duty_ff else PREVIEW)
    outer = PreviewAirLoop(AirLoop(PARAMS.air), PreviewFeedforward(pp) if preview else None)
    inner = PreviewFaceLoop(face, PreviewFeedforward(pp) if duty_ff else None)
    h = pp.horizon_samples + 1
    target = ref if target is None else target
    pad = np.concatenate((target, np.full(h, target[-1])))
    air = np.empty(ref.size)
    duty = np.empty(ref.size)
    for k in range(ref.size):
        s = sim.sample()
        f = outer.step(float(k), pad[k:k + h], s.air_c, face_c=s.face_c,
                       inner_saturated=face.saturated)
        d = inner.step(float(k), pad[k:k + h], f, s.face_c)
        air[k], duty[k] = s.air_true_c, d
        sim.apply(d)
    if loops is not None:
        loops.update(outer=outer, inner=inner)
    return air, duty


def trace(start_h, hours):
    p = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    return p.at(np.arange(int(hours * 3600) + 1.0) + start_h * 3600)


def planned_air(ref):
    """The plan's air (LP on the Table 5 model, 60-s grid) at the 1-s samples of ``ref``."""
    t = np.arange(ref.size, dtype=float)
    grid = np.arange(0.0, t[-1] + 60.0, 60.0)
    plan = plan_reference(grid, np.interp(grid, t, ref), load_models(),
                          PlanParams(polarity='exclusive'))
    return plan.air_at(t)


def test_face_loop_lag_from_table_8():
    # L + T_i (1/(Omega K_p) + 1 - lambda): heating 49.8 + 408.6 (1/7.2465 + 0.27),
    # cooling 60 + 433.2 (1/9.0142 + 0.31)
    assert PREVIEW.heating_lag_s == pytest.approx(49.8 + 408.6 * (1 / 7.2465 + 0.27), abs=1e-3)
    assert PREVIEW.cooling_lag_s == pytest.approx(60 + 433.2 * (1 / 9.0142 + 0.31), abs=1e-3)
    f = PARAMS.face
    assert face_loop_lag_s(f.heating, f.heating_model) == pytest.approx(216.51, abs=0.01)
    # horizon: longest lag + L_T + half the smoothing window
    assert PREVIEW.horizon_samples == math.ceil(242.35 + 70.2 + 60.0)


def test_model_inverse_by_hand():
    ff = PreviewFeedforward(PREVIEW, ambient_c=20.0)
    # a hold at 10 degC: face = 20 + (10 - 20)/0.5441 = 1.6210; nominal air starts at the
    # measured air and the model holds it there
    s = ff.step(0.0, np.full(400, 10.0), air_c=10.0, face_c=1.6210)
    assert s.face_ff_c == pytest.approx(20 - 10 / GAMMA, abs=1e-9)
    assert s.face_nominal_c == pytest.approx(20 - 10 / GAMMA, abs=1e-9)
    for k in range(1, 200):
        s = ff.step(float(k), np.full(400, 10.0))
    assert s.air_nominal_c == pytest.approx(10.0, abs=1e-3)
    # a ramp of -0.1 degC/min: f*(t + lag) = 20 + (r(t + lag + L_T) + tau_T slope - 20)/Gamma
    slope = -0.1 / 60
    ahead = 10.0 + slope * np.arange(400)
    s = PreviewFeedforward(PREVIEW).step(0.0, ahead)
    lag = PREVIEW.cooling_lag_s                 # the face is below ambient: cooling branch
    want = 20 + (10 + slope * (lag + L_T) + TAU_T * slope - 20) / GAMMA
    assert s.face_ff_c == pytest.approx(want, abs=1e-9)
    assert s.face_nominal_c == pytest.approx(20 + (10 + slope * L_T + TAU_T * slope - 20)
                                             / GAMMA, abs=1e-9)
    # anticipation 0: no dynamic part, the static inverse of the reference now
    s0 = PreviewFeedforward(PreviewParams.from_cascade(PARAMS, anticipation=0.0)).step(0.0, ahead)
    assert s0.face_ff_c == pytest.approx(20 + (10 - 20) / GAMMA, abs=1e-9)


def test_feedforward_is_clamped_to_the_reachable_face():
    ff = PreviewFeedforward(PREVIEW, ambient_c=20.0)
    assert ff.step(0.0, np.full(400, -5.0)).face_ff_c == pytest.approx(20 - 34.67)
    assert ff.step(1.0, np.full(400, 100.0)).face_ff_c == pytest.approx(20 + 144.93)  # full heat
    ff.set_ambient(25.0)
    assert ff.step(2.0, np.full(400, -5.0)).face_ff_c == pytest.approx(25 - 34.67)
    # a short array is held at its last value (the profile holds after its end)
    assert ff.step(3.0, [10.0]).face_ff_c == pytest.approx(25 + (10 - 25) / GAMMA)


def test_bad_preview_faults_like_a_bad_reference_and_recovers():
    outer = PreviewAirLoop(AirLoop(PARAMS.air), PreviewFeedforward(PREVIEW))
    ahead = np.full(400, 8.0)
    assert math.isfinite(outer.step(0.0, ahead, 8.0, face_c=5.0))
    bad = ahead.copy()
    bad[200] = math.nan
    assert math.isnan(outer.step(1.0, bad, 8.0, face_c=5.0))
    assert outer.fault == 'reference preview is not finite'
    out = outer.step(2.0, ahead, 8.0, face_c=5.0)
    assert math.isfinite(out) and outer.fault == ''
    assert math.isnan(outer.step(3.0, ahead, math.nan, face_c=5.0))   # bad air: the loop's
    assert 'air temperature is not finite' in outer.fault             # own fault policy
    with pytest.raises(ConfigError, match='PreviewParams.smoothing_s'):
        PreviewParams.from_cascade(PARAMS, smoothing_s=-1.0)


def test_preview_off_is_the_bare_air_loop_bit_for_bit():
    ref = trace(3.0, 1.0)
    sim_a = ChamberSim('physical', dt_s=1.0, ambient_c=20.0, seed=3, initial_air_c=ref[0])
    sim_b = ChamberSim('physical', dt_s=1.0, ambient_c=20.0, seed=3, initial_air_c=ref[0])
    bare, face_a = AirLoop(PARAMS.air), FaceLoop(PARAMS.face)
    wrapped, face_b = PreviewAirLoop(AirLoop(PARAMS.air), None), FaceLoop(PARAMS.face)
    for k in range(ref.size):
        sa, sb = sim_a.sample(), sim_b.sample()
        fa = bare.step(float(k), ref[k], sa.air_c, face_c=sa.face_c,
                       inner_saturated=face_a.saturated)
        fb = wrapped.step(float(k), ref[k:k + 400], sb.air_c, face_c=sb.face_c,
                          inner_saturated=face_b.saturated)
        assert fa == fb
        da, db = face_a.step(float(k), fa, sa.face_c), face_b.step(float(k), fb, sb.face_c)
        assert da == db
        sim_a.apply(da)
        sim_b.apply(db)


def ramp_lag_s(air, ref, start, end, slope):
    """Mean lag (s) of the air behind the reference over samples [start, end)."""
    return float(np.mean(air[start:end] - ref[start:end]) / -slope)


def test_ramp_lag_is_within_one_sample_with_preview():
    # 5 h hold at 10 degC (the start-up transient dies out), then -1 degC/h for 6 h. The
    # model (the fopdt plant is Table 5 itself) predicts zero lag with an exact inverse; the
    # pure cascade lags by its closed loop's mean delay (~6.5 min measured). The corner of the
    # ramp excites the cascade's slow mode (period ~20 min, decaying ~3x per hour): the lag
    # is read 3-5 h into the ramp (measured: 0.10, -0.11, -0.13, -0.08 s per half hour)
    hold, ramp = 5 * 3600, 6 * 3600
    t = np.arange(hold + ramp + 1.0)
    ref = np.interp(t, [0, hold, hold + ramp], [10.0, 10.0, 4.0])
    slope = -6.0 / ramp
    a, b = hold + 3 * 3600, hold + 5 * 3600
    air_off, _ = run(ref, preview=False)
    air_on, _ = run(ref, preview=True)
    lag_off = ramp_lag_s(air_off, ref, a, b, slope)
    lag_on = ramp_lag_s(air_on, ref, a, b, slope)
    assert lag_off > 300.0
    assert abs(lag_on) <= 1.0                      # one sample
    # every half hour of that stretch, not only on average
    for w in range(a, b, 1800):
        assert abs(ramp_lag_s(air_on, ref, w, w + 1800, slope)) <= 1.0
    assert np.abs(air_on - ref)[a:b].max() < 0.01 * lag_off * -slope


def test_trace_mae_with_and_without_preview_on_both_plants():
    # 4 h of the bundled trace (19-23 h: a defrost and door openings), sensors with noise;
    # preview from the raw reference (model inverse) and from the plan's air
    ref = trace(19.0, 4.0)
    plan_air = planned_air(ref)
    out = {}
    for plant in ('fopdt', 'physical'):
        for mode, kw in (('off', dict(preview=False)), ('inverse', dict(preview=True)),
                         ('plan', dict(preview=True, target=plan_air))):
            air, duty = run(ref, plant=plant, ideal=False, **kw)
            out[plant, mode] = np.abs(air - ref).mean()
    print('4-h MAE (true air):', {k: round(v, 4) for k, v in out.items()})
    for plant in ('fopdt', 'physical'):
        assert out[plant, 'inverse'] < 0.75 * out[plant, 'off']
        assert out[plant, 'plan'] < 0.75 * out[plant, 'off']


@pytest.mark.parametrize('what,factor', [('gain', 0.8), ('gain', 1.2), ('tau', 0.8),
                                         ('tau', 1.2), ('dead', 0.8), ('dead', 1.2)])
def test_model_error_of_20_percent_is_never_worse_and_does_not_oscillate(what, factor):
    # the chamber differs from the model the feedforward inverts and the plan was made on:
    # the fopdt plant with one kind of constant scaled for all three FOPDTs; 4 h of the trace
    # then a 1.5-h hold; preview from the plan's air (the recommended wiring)
    base = load_models()
    scale = {'gain': (factor, 1, 1), 'tau': (1, factor, 1), 'dead': (1, 1, factor)}[what]
    models = {k: FopdtModel(v.gain * scale[0], v.tau_s * scale[1], v.dead_time_s * scale[2])
              for k, v in base.items()}
    ref = np.concatenate((trace(19.0, 4.0), np.full(5400, 6.0)))
    air_off, duty_off = run(ref, preview=False, plant_models=models)
    air_on, duty_on = run(ref, preview=True, plant_models=models, target=planned_air(ref))
    mae_off, mae_on = np.abs(air_off - ref).mean(), np.abs(air_on - ref).mean()
    print(f'{what} x{factor}: MAE off {mae_off:.4f} preview {mae_on:.4f}')
    if what == 'gain' and factor < 1:
        # the known exception (docs/tracking.md): all three gains -20 % put that chamber's
        # cooling floor at 20 - 0.435 * 27.7 = 7.9 degC, above the whole slice; both are
        # saturated most of the time and preview can be slightly worse (18-24 h: 3.236 vs
        # 3.192 degC; the whole 24-h trace: 3.596 vs 3.605, better)
        assert mae_on <= 1.03 * mae_off
    else:
        assert mae_on <= mae_off
    # no oscillation: on the final hold the error dies out (last 30 min below the 30 min
    # before) and the duty keeps one polarity
    tail = np.abs(air_on - ref)[-1800:]
    before = np.abs(air_on - ref)[-3600:-1800]
    assert tail.max() <= before.max() + 1e-9
    assert np.all(duty_on[-1800:] <= 0) or np.all(duty_on[-1800:] >= 0)
    # and is small by then (x0.8 gains: the 6 degC hold is below that chamber's floor, both
    # sit on it; gains x1.2: 0.14 degC 1 h into the hold, the pure cascade 0.11)
    if what != 'gain' or factor > 1:
        assert tail.max() < 0.2
    # the duty feedforward of the face loop (from the raw reference, its measured best wiring):
    # not worse than the pure cascade, and no oscillation. The exception is again gains x0.8
    # (measured 4.34 vs 3.57 degC, +22 %): that chamber sits on its cooling floor and the
    # model inverse of the raw reference stops cooling ahead of each warm event the chamber
    # does not need to anticipate (the face-reference feedforward from the raw reference alone
    # gives 4.31; from the plan's air, above, 3.61); docs/tracking.md
    air_d, duty_d = run(ref, preview=True, plant_models=models, duty_ff=True)
    mae_d = np.abs(air_d - ref).mean()
    print(f'{what} x{factor}: duty feedforward {mae_d:.4f}')
    assert mae_d <= (1.25 if what == 'gain' and factor < 1 else 1.0) * mae_off
    tail = np.abs(air_d - ref)[-1800:]
    assert tail.max() <= np.abs(air_d - ref)[-3600:-1800].max() + 1e-9
    assert np.all(duty_d[-1800:] <= 0) or np.all(duty_d[-1800:] >= 0)


# --- the duty feedforward of the face loop (PreviewFaceLoop) --------------------------------

OMEGA_H, TAU_H = 144.93, 8.84 * 60
OMEGA_C, TAU_C = 34.67, 18.17 * 60


def test_duty_feedforward_lags_and_horizon():
    # with both feedforwards the heating branch looks ahead 300 s (1.386 x its face-loop lag
    # of 216.5 s, docs/tracking.md "Tuned windows"), the cooling branch by its lag; the
    # horizon: the reference-slope window of the duty inverse (900 s), centred on
    # t + 300 + 70.2 + 75 s, would start before now, so it is [0, 900 s]
    assert DUTY_FF.heating_lag_s == pytest.approx(300.0, abs=0.02)
    assert DUTY_FF.cooling_lag_s == PREVIEW.cooling_lag_s
    assert (DUTY_FF.smoothing_s, DUTY_FF.duty_reference_smoothing_s,
            DUTY_FF.duty_smoothing_s) == (300.0, 900.0, 150.0)
    assert DUTY_FF.horizon_samples == 900
    # without the duty feedforward: the lag, and half the 120-s window past t + lag + L_T
    assert PREVIEW.horizon_samples == math.ceil(242.35 + 70.2 + 60.0)


def test_duty_feedforward_by_hand():
    inner = PreviewFaceLoop(FaceLoop(PARAMS.face), PreviewFeedforward(DUTY_FF, 20.0))
    # a hold at 10 degC: face f* = 20 + (10 - 20)/Gamma = 1.6210, no slope:
    # d_c = (1.6210 - 20)/Omega_c = -0.53011; the heating inverse is negative, clipped to 0
    n = DUTY_FF.horizon_samples + 1
    lag_h, lag_c = DUTY_FF.heating_lag_s, DUTY_FF.cooling_lag_s
    d_h, d_c = inner.feedforward(np.full(n, 10.0))
    assert d_h == 0.0
    assert d_c == pytest.approx((20 - 10 / GAMMA - 20) / OMEGA_C, abs=1e-9)
    assert d_c == pytest.approx(-0.53011, abs=1e-5)
    # a ramp of -0.1 degC/min: f* is a ramp of slope s/Gamma, read at t + L_c:
    # d_c = (f*(t + lag_c) - 20 + tau_c s/Gamma)/Omega_c
    s = -0.1 / 60
    ahead = 10.0 + s * np.arange(n)
    f0 = 20 + (10 + s * (lag_c + L_T) + TAU_T * s - 20) / GAMMA
    d_h, d_c = inner.feedforward(ahead)
    assert d_c == pytest.approx((f0 - 20 + TAU_C * s / GAMMA) / OMEGA_C, abs=1e-6)
    assert d_h == 0.0
    # above ambient (a hold at 25 degC): the heating branch's inverse, 4.0 % of full heat
    d_h, d_c = inner.feedforward(np.full(n, 25.0))
    assert d_h == pytest.approx((5 / GAMMA) / OMEGA_H, abs=1e-9)
    assert d_c == 0.0
    # a ramp up of +0.1 degC/min at 25 degC
    ahead = 25.0 - s * np.arange(n)
    f0 = 20 + (25 - s * (lag_h + L_T) - TAU_T * s - 20) / GAMMA
    d_h, _ = inner.feedforward(ahead)
    assert d_h == pytest.approx((f0 - 20 - TAU_H * s / GAMMA) / OMEGA_H, abs=1e-6)


def test_switch_target_by_hand():
    inner = PreviewFaceLoop(FaceLoop(PARAMS.face), PreviewFeedforward(DUTY_FF, 20.0))
    n = DUTY_FF.horizon_samples + 1
    # a hold: no slope, the target is the face reference's side of neutral (the paper's)
    assert inner.switch_target(1.621, inner.slopes(np.full(n, 10.0))) == \
        pytest.approx(1.621 - 20.0, abs=1e-12)
    # a warm-up of +0.5 degC/min at 4 degC: f* is a ramp of slope s/Gamma (inside the face
    # limits all the way), so with the face reference at 15 degC (5 K below neutral):
    # heating: 15 - 20 + tau_h s/Gamma = -5 + 8.1235 > 0, the target; (the cooling term,
    # -5 + tau_c s/Gamma = +11.70, is not below 0 and adds nothing)
    s = 0.5 / 60
    slopes = inner.slopes(4.0 + s * np.arange(n))
    for _, slope in slopes:
        assert slope == pytest.approx(s / GAMMA, rel=1e-9)
    want = 15.0 - 20.0 + TAU_H * s / GAMMA
    assert want == pytest.approx(3.1235, abs=1e-4)
    assert inner.switch_target(15.0, slopes) == pytest.approx(want, rel=1e-9)
    # a cool-down of -0.5 degC/min above ambient (face reference 25): cooling is needed,
    # 25 - 20 - tau_c s/Gamma = 5 - 16.70 < 0; heating's term 5 - 8.124 < 0 adds nothing
    slopes = inner.slopes(30.0 - s * np.arange(n))
    assert inner.switch_target(25.0, slopes) == pytest.approx(5.0 - TAU_C * s / GAMMA, rel=1e-9)
    # in between (a slow warm-up just below neutral): neither, 0 (the signal decays, no change)
    slopes = inner.slopes(15.0 + 0.02 / 60 * np.arange(n))     # -0.5 + 0.325, -0.5 + 0.668
    assert inner.switch_target(19.5, slopes) == 0.0


def test_a_warm_up_below_ambient_heats_with_the_duty_feedforward():
    # the face reference 5 K below neutral (15 degC, ambient 20) and the face below it, during
    # a steep warm-up (+0.5 degC/min ahead): the paper's switching keeps the cooling branch
    # (the reference is below neutral), its duty clipped at 0, the face left to drift; with the
    # duty feedforward the branch follows the duty the trajectory needs: heating
    n = DUTY_FF.horizon_samples + 1
    ahead = 4.0 + 0.5 / 60 * np.arange(n + 120)
    bare = FaceLoop(PARAMS.face)
    bare.set_neutral(20.0)
    inner = PreviewFaceLoop(FaceLoop(PARAMS.face), PreviewFeedforward(DUTY_FF, 20.0))
    inner.set_ambient(20.0)
    for k in range(120):
        d_bare = bare.step(float(k), 15.0, 10.0)
        d_ff = inner.step(float(k), ahead[k:k + n], 15.0, 10.0)
        assert d_bare == 0.0 and bare.branch is Branch.COOLING
        # (the first sample restarts from zero duty: the feedforward ramps in over 60 s)
        assert inner.face.branch is Branch.HEATING and (d_ff > 0.0 or k == 0)
    assert inner.face.switch_count == 0 and bare.switch_count == 0


def test_ramp_lag_is_within_one_sample_with_the_duty_feedforward():
    # the same ramp as above: with the inverse of the face model too, the model (exact here)
    # predicts zero lag; measured 3-5 h into the ramp, every half hour
    hold, ramp = 5 * 3600, 6 * 3600
    t = np.arange(hold + ramp + 1.0)
    ref = np.interp(t, [0, hold, hold + ramp], [10.0, 10.0, 4.0])
    slope = -6.0 / ramp
    a, b = hold + 3 * 3600, hold + 5 * 3600
    air_on, _ = run(ref, preview=True, duty_ff=True)
    for w in range(a, b, 1800):
        assert abs(ramp_lag_s(air_on, ref, w, w + 1800, slope)) <= 1.0
    # the corner: the face reference looks ahead by the face loop's mean delay, more than the
    # L_D the duty feedforward needs, so the air leads the corner by up to (lag - L_D) *
    # slope (182 s * 1 degC/h = 0.05 degC) until the air loop's integral removes it
    # (measured 0.046 degC; 0.016 without the duty feedforward)
    corner = slice(hold, hold + 3600)
    assert np.abs(air_on - ref)[corner].max() < (PREVIEW.cooling_lag_s - 60.0) / 3600 * 1.0


def test_duty_feedforward_ramps_in_after_a_restart():
    # a hold at 10 degC: the feedforward is -0.53011; after the first sample (and after a
    # fault) it ramps in from the modules' zero over feedforward_ramp_s = 60 s
    face = FaceLoop(PARAMS.face)
    face.set_neutral(20.0)
    inner = PreviewFaceLoop(face, PreviewFeedforward(DUTY_FF, 20.0))
    ahead = np.full(DUTY_FF.horizon_samples + 1, 10.0)
    f_star = 20 - 10 / GAMMA
    d_ff = (f_star - 20) / OMEGA_C
    duties = [inner.step(float(k), ahead, f_star, f_star) for k in range(61)]
    assert duties[0] == 0.0
    # the feedforward part is k/60 of d_ff (the face loop's law adds its own small
    # correction around the nominal face, which follows the ramped duty)
    assert inner.last[2] == pytest.approx(d_ff, abs=1e-9)             # full after 60 s
    steps = [abs(b - a) for a, b in zip(duties, duties[1:])]
    assert max(steps) < 0.02                                          # no duty step
    assert all(d <= 0.0 for d in duties) and duties[60] < 0.5 * d_ff   # cooling, most of it
    assert inner.step(61.0, ahead, f_star, math.nan) == 0.0           # a fault ...
    assert inner.step(62.0, ahead, f_star, f_star) == 0.0             # ... restarts the ramp
    assert inner.last[2] == 0.0


def test_duty_feedforward_bad_preview_gives_zero_duty_and_recovers():
    face = FaceLoop(PARAMS.face)
    face.set_neutral(20.0)
    at_once = replace(DUTY_FF, feedforward_ramp_s=0.0)       # no ramp: the values by hand
    inner = PreviewFaceLoop(face, PreviewFeedforward(at_once, 20.0))
    ahead = np.full(DUTY_FF.horizon_samples + 1, 10.0)
    f_star = 20 - 10 / GAMMA
    d0 = inner.step(0.0, ahead, f_star, f_star)
    assert d0 == pytest.approx((f_star - 20) / OMEGA_C, abs=1e-9)   # the feedforward alone
    bad = ahead.copy()
    bad[100] = math.nan
    assert inner.step(1.0, bad, f_star, f_star) == 0.0
    assert inner.fault == 'reference preview is not finite'
    assert face.fault != ''
    d2 = inner.step(2.0, ahead, f_star, f_star)
    assert inner.fault == '' and d2 == pytest.approx(d0, abs=1e-9)  # restarts on the nominal
    assert inner.step(3.0, ahead, f_star, math.nan) == 0.0          # bad face: its own policy
    assert 'face temperature is not finite' in inner.fault


def test_face_preview_off_is_the_bare_face_loop_bit_for_bit():
    ref = trace(3.0, 0.5)
    sim_a = ChamberSim('physical', dt_s=1.0, ambient_c=20.0, seed=5, initial_air_c=ref[0])
    sim_b = ChamberSim('physical', dt_s=1.0, ambient_c=20.0, seed=5, initial_air_c=ref[0])
    air_a, face_a = AirLoop(PARAMS.air), FaceLoop(PARAMS.face)
    air_b, face_b = AirLoop(PARAMS.air), PreviewFaceLoop(FaceLoop(PARAMS.face), None)
    for k in range(ref.size):
        sa, sb = sim_a.sample(), sim_b.sample()
        fa = air_a.step(float(k), ref[k], sa.air_c, face_c=sa.face_c,
                        inner_saturated=face_a.saturated)
        fb = air_b.step(float(k), ref[k], sb.air_c, face_c=sb.face_c,
                        inner_saturated=face_b.saturated)
        da = face_a.step(float(k), fa, sa.face_c)
        db = face_b.step(float(k), ref[k:k + 400], fb, sb.face_c)
        assert da == db
        sim_a.apply(da)
        sim_b.apply(db)


# --- the measured look-ahead (PreviewParams.measured_lookahead) --------------------------

DEFAULT_TRIAL = PreviewParams.default_trial(PARAMS)


def test_the_default_trial_measures_the_look_ahead():
    assert DEFAULT_TRIAL.measured_lookahead and DEFAULT_TRIAL.duty_feedforward
    assert not PREVIEW.measured_lookahead and not DUTY_FF.measured_lookahead


def test_measured_lookahead_schedule_by_hand():
    """A swing of the reference ahead above 2 K holds the model's look-ahead (cooling 242.35 s,
    heating 1.386 x 216.6 = 300 s) until 900 s after it, then ramps over 300 s to the far
    look-ahead: the lags times the measured scale, never below the face dead times
    (cooling 60 s, heating 49.8 s)."""
    ff = PreviewFeedforward(DEFAULT_TRIAL)
    lag_h, lag_c = DEFAULT_TRIAL.heating_lag_s, DEFAULT_TRIAL.cooling_lag_s
    assert lag_h == pytest.approx(300.0, abs=0.05) and lag_c == pytest.approx(242.35, abs=0.01)
    n = DEFAULT_TRIAL.horizon_samples + 1
    swing = np.linspace(4.0, 6.5, n)          # 2.5 K ahead
    flat = np.full(n, 4.0)
    ff.far_scale = 0.25
    assert ff.lookahead_s(0.0, swing) == (lag_h, lag_c)
    assert ff.schedule_weight == 1.0
    assert ff.lookahead_s(900.0, flat) == (lag_h, lag_c)
    far_h, far_c = max(0.25 * lag_h, 49.8), max(0.25 * lag_c, 60.0)      # 75 s, 60.6 s
    got = ff.lookahead_s(1050.0, flat)
    assert ff.schedule_weight == pytest.approx(0.5)
    assert got == pytest.approx((0.5 * lag_h + 0.5 * far_h, 0.5 * lag_c + 0.5 * far_c))
    assert ff.lookahead_s(1200.0, flat) == pytest.approx((0.25 * lag_h, 0.25 * lag_c))
    ff.far_scale = 0.1                        # below the dead times: the dead times
    assert ff.lookahead_s(1300.0, flat) == pytest.approx((49.8, 60.0))
    ff.far_scale = 1.0                        # no estimate, or not faster than the model
    assert ff.lookahead_s(1400.0, flat) == (lag_h, lag_c)
    assert ff.lookahead_s(1500.0, swing) == (lag_h, lag_c)
    plain = PreviewFeedforward(DUTY_FF)
    assert plain.lookahead_s(1600.0, flat) == (DUTY_FF.heating_lag_s, DUTY_FF.cooling_lag_s)


def test_the_measured_amplitude_by_hand():
    """On a quiet part of the heating branch, with the measured loop's tau given, the face
    reference's feedforward is f*(t + lag) - (tau^2 / 2) f*''(t + lag). On a parabola r = 25 +
    a (t - 300)^2 (a = 4e-6 K/s^2, 0.36 K over the 900 s ahead: quiet) f* = T_amb + (r +
    tau_T r' - T_amb) / Gamma has f*'' = 2 a / Gamma exactly, so with tau 200 s the face
    reference is lowered by tau^2 a / Gamma = 0.2941 degC (the heating look-ahead 300 s,
    far_scale 1). Without a tau (no estimate yet), near a swing, or in cooling (the same
    parabola at 4 degC) it is the feedforward without it, bit for bit."""
    pp = replace(DEFAULT_TRIAL, curvature_smoothing_s=120.0, curvature_spacing_s=60.0)
    assert DEFAULT_TRIAL.amplitude_compensation
    plain_pp = replace(pp, amplitude_compensation=False)
    n = pp.horizon_samples + 1
    a = 4e-6
    parabola = 25.0 + a * (np.arange(n) - 300.0) ** 2
    comp, plain = PreviewFeedforward(pp), PreviewFeedforward(plain_pp)
    comp.far_tau_s = 200.0
    got, want = comp.step(0.0, parabola), plain.step(0.0, parabola)
    assert comp.schedule_weight == 0.0 and want.face_ff_c > 20.0      # quiet, heating
    shift = 200.0 ** 2 * a / GAMMA
    assert shift == pytest.approx(0.2941, abs=1e-4)
    assert got.face_ff_c == pytest.approx(want.face_ff_c - shift, abs=1e-5)
    assert got.face_nominal_c == want.face_nominal_c        # the nominal face is the model's
    comp.far_tau_s = 0.0
    assert comp.step(1.0, parabola).face_ff_c == plain.step(1.0, parabola).face_ff_c
    swing = parabola + np.linspace(0.0, 2.5, n)              # 2.5 K ahead: the model's lag
    comp.far_tau_s = 200.0
    assert comp.step(2.0, swing).face_ff_c == plain.step(2.0, swing).face_ff_c
    assert comp.schedule_weight == 1.0
    cold = parabola - 21.0                                   # 4 degC: cooling
    comp, plain = PreviewFeedforward(pp), PreviewFeedforward(plain_pp)
    comp.far_tau_s = 200.0
    got, want = comp.step(0.0, cold), plain.step(0.0, cold)
    assert want.face_ff_c < 20.0 and got.face_ff_c == want.face_ff_c


def test_until_there_is_an_estimate_the_default_trial_is_the_model_look_ahead_bit_for_bit():
    """The first 40 min of the trace (the estimate needs an hour of usable samples, or 20 min
    of them that disagree clearly with the model's lag, which this trace's first samples do
    not): the default trial gives the samples of the same preview with measured_lookahead
    off."""
    ref = trace(19.0, 40 / 60)
    loops = {}
    air_m, duty_m = run(ref, preview=True, duty_ff=True, pp=DEFAULT_TRIAL, ideal=False,
                        loops=loops)
    assert loops['outer'].measured_delay_s is None
    air_p, duty_p = run(ref, preview=True, duty_ff=True,
                        pp=replace(DEFAULT_TRIAL, measured_lookahead=False), ideal=False)
    assert np.array_equal(air_m, air_p) and np.array_equal(duty_m, duty_p)


def chilled_ripple(hours):
    """A chilled room's compressor ripple (27 min, +-0.4 degC on a 6-h swing of +-0.3 degC
    around 4 degC), logged at 60 s and 0.1 degC, at 1-s samples."""
    t = np.arange(0.0, hours * 3600 + 60, 60.0)
    v = np.round(4 + 0.4 * np.sin(2 * np.pi * t / 1620) + 0.3 * np.sin(2 * np.pi * t / 21600), 1)
    return np.interp(np.arange(hours * 3600 + 1.0), t, v)


def test_the_measured_look_ahead_follows_the_chamber_not_the_model():
    """On a chilled ripple (8 h from rest, sensors with noise): the physical chamber's face
    loop closes about four times faster than the model says (fitted 54 s against 242 s), and
    the estimate says so (below 150 s), which shortens the look-ahead on the quiet trace and
    cuts the error by more than a quarter (12 h, measured: 0.221 -> 0.102 degC); on the
    model itself (the fopdt plant) the face sits at its limit a third of the time, most
    samples are not scored and there is no estimate in 8 h (or one at the model's lag), so
    the figures stay within 3 % of the model's look-ahead."""
    ref = chilled_ripple(8.0)
    model = replace(DEFAULT_TRIAL, measured_lookahead=False)
    out = {}
    for plant in ('physical', 'fopdt'):
        loops = {}
        air_m, _ = run(ref, preview=True, duty_ff=True, pp=DEFAULT_TRIAL, plant=plant,
                       ideal=False, loops=loops)
        air_p, _ = run(ref, preview=True, duty_ff=True, pp=model, plant=plant, ideal=False)
        part = slice(2 * 3600, None)            # after the pull-down from 20 degC
        out[plant] = (loops['outer'].measured_delay_s,
                      np.abs(air_m - ref)[part].mean(), np.abs(air_p - ref)[part].mean())
    print('measured delay, MAE measured look-ahead, MAE model look-ahead:', out)
    est, mae_m, mae_p = out['physical']
    assert est is not None and est < 150.0
    assert mae_m < 0.75 * mae_p
    est, mae_m, mae_p = out['fopdt']
    assert est is None or est >= 0.95 * DEFAULT_TRIAL.cooling_lag_s
    assert mae_m <= 1.03 * mae_p


def test_a_gap_restarts_the_delay_data_and_settles():
    """A gap of more than two samples (a lost link): the samples either side are not one
    prediction window, so the estimator's data restart and the loops' restart is not scored
    for delay_settle_s (600 s)."""
    outer = PreviewAirLoop(AirLoop(PARAMS.air), PreviewFeedforward(DEFAULT_TRIAL))
    n = DEFAULT_TRIAL.horizon_samples + 1
    ahead = np.full(n, 6.0)
    for k in range(300):
        outer.step(float(k), ahead, 6.0, face_c=-5.0)
    assert outer.delay._k == 300
    outer.step(600.0, ahead, 6.0, face_c=-5.0)      # 301 s later
    assert outer.delay._k <= 1 and outer._settle_until == 600.0 + 600.0


LOWERED = replace(DEFAULT_TRIAL, recoverable_balanced=False)   # the lowered form alone
FLOOR = 20.0 + GAMMA * (20.0 - 34.67 - 20.0)     # A: the air at the coldest reachable face


def test_the_recoverable_reference_by_hand():
    """A 4-K step up for 300 s at 3 degC: backwards from its end, the reference is lowered to
    what full cooling brings back to 3 degC in time, E = A + (3 - A) e^(x / tau_T) at x s
    before the step down, A = 20 + 0.5441 (-14.67 - 20) = 1.136 degC (the air at the coldest
    reachable face); a flat reference and one below A are the very same array. The default
    trial's balanced form gives the same for the step (following it would need heating)."""
    ff = PreviewFeedforward(LOWERED, ambient_c=20.0)
    floor = FLOOR
    assert DEFAULT_TRIAL.recoverable and not DUTY_FF.recoverable
    assert DEFAULT_TRIAL.recoverable_balanced and not LOWERED.recoverable_balanced
    r = np.full(901, 3.0)
    r[300:600] = 7.0
    e = ff.recoverable(r)
    assert np.array_equal(PreviewFeedforward(DEFAULT_TRIAL).recoverable(r), e)
    for x in (1, 100, 300):
        assert e[600 - x] == pytest.approx(floor + (3.0 - floor) * math.exp(x / TAU_T), abs=1e-9)
    assert e[600 - 300] == pytest.approx(3.3815, abs=1e-4)      # instead of 7 degC
    assert np.array_equal(e[:300], r[:300]) and np.array_equal(e[600:], r[600:])
    flat = np.full(901, 3.0)
    assert ff.recoverable(flat) is flat
    cold = np.full(901, 0.5)                  # below what the chamber reaches: left alone
    cold[100:200] = 0.9
    assert ff.recoverable(cold) is cold
    # a sample below A ahead: it is kept, and what comes before it is lowered to A (the air
    # only approaches A, so the best for that sample is full cooling before it)
    dip = np.full(901, 3.0)
    dip[800:] = 0.5
    e = ff.recoverable(dip)
    assert np.array_equal(e[800:], dip[800:])
    assert e[:800] == pytest.approx(np.full(800, floor), abs=1e-9)
    assert PreviewFeedforward(DUTY_FF).recoverable(r) is r


def test_a_door_opening_at_the_cooling_floor_is_not_followed():
    """A +4-K door opening of 10 min at 3 degC (20 degC ambient, pre-conditioned, sensors with
    noise): full cooling needs about 40 min to bring the air back from 7 degC, so following
    the opening costs more than it gains. With the recoverable reference (the default trial)
    the air stays below 4 degC and the MAE over the 3 h is less than half (measured: fopdt
    0.913 -> 0.190, physical 0.419 -> 0.157 degC); before the opening is in the reference
    ahead the samples are the same bit for bit, and the air loop says by how much it lowered
    the reference."""
    from peltier_chamber.core.engine import TrialConfig, simulate
    from peltier_chamber.core.profiles import Profile
    t = np.arange(0.0, 3 * 3600 + 1, 60.0)
    door = (t >= 3600) & (t < 4200)
    prof = Profile(t, np.round(3.0 + np.where(door, 4 * np.sin(np.pi * (t - 3600) / 600), 0), 1),
                   'door at the floor')
    for plant in ('fopdt', 'physical'):
        out = {}
        for rec in (True, False):
            pp = replace(DEFAULT_TRIAL, recoverable=rec)
            r = simulate(TrialConfig(prof, plant=plant, ambient_c=20.0, seed=0, preview=pp,
                                     precondition=True))
            part = r.t_s >= r.profile_start_s
            out[rec] = (r.t_s[part] - r.profile_start_s, r.air_true_c[part],
                        r.reference_c[part], r.duty[part])
        (tt, air, ref, duty), (_, air0, _, duty0) = out[True], out[False]
        mae, mae0 = np.abs(air - ref).mean(), np.abs(air0 - ref).mean()
        print(plant, 'MAE recoverable / as it is:', mae, mae0, 'peak', air.max(), air0.max())
        assert mae < 0.5 * mae0
        assert air.max() < 4.0 and air0.max() > 5.5
        early = tt < 3600 - DEFAULT_TRIAL.horizon_s - 60.0
        assert np.array_equal(duty[early], duty0[early])
    outer = PreviewAirLoop(AirLoop(PARAMS.air), PreviewFeedforward(LOWERED))
    ahead = np.full(DEFAULT_TRIAL.horizon_samples + 1, 3.0)
    ahead[:600] = 7.0                          # at 7 degC now, back at 3 degC in 600 s
    out = outer.step(0.0, ahead, 7.0, face_c=-14.0)
    floor = 20.0 + GAMMA * (-34.67)
    assert outer.lowered_c == pytest.approx(7.0 - floor - (3.0 - floor) * math.exp(600 / TAU_T),
                                            abs=1e-9)
    # the feedback tracks the lowered reference: the same as a loop without the envelope
    # given the lowered reference ahead and the lowered reference
    twin = PreviewAirLoop(AirLoop(PARAMS.air),
                          PreviewFeedforward(replace(LOWERED, recoverable=False)))
    low = outer.preview.recoverable(ahead)
    assert twin.step(0.0, low, 7.0, face_c=-14.0, reference_c=float(low[0])) == out
    assert twin.step(1.0, low, 7.0, face_c=-14.0, reference_c=7.0) != \
        outer.step(1.0, ahead, 7.0, face_c=-14.0)
    outer.step(2.0, np.full(3, math.nan), 7.0, face_c=-14.0)      # a bad preview
    assert outer.lowered_c == 0.0 and outer.fault == 'reference preview is not finite'


def _isotonic_by_min_max(w, v):
    """The weighted least-squares non-decreasing fit of w (weights v) by its min-max formula,
    z_i = max_{s <= i} min_{t >= i} mean_v(w[s..t]): O(n^3), independent of scipy's PAV."""
    n = w.size
    cw, cv = np.concatenate(([0.0], np.cumsum(w * v))), np.concatenate(([0.0], np.cumsum(v)))
    s, t = np.meshgrid(np.arange(n), np.arange(n), indexing='ij')
    with np.errstate(divide='ignore', invalid='ignore'):
        m = np.where(t >= s, (cw[t + 1] - cw[s]) / (cv[t + 1] - cv[s]), np.inf)
    c = np.minimum.accumulate(m[:, ::-1], axis=1)[:, ::-1]     # min over t >= i, per s
    return np.where(s <= t, c, -np.inf).max(axis=0)             # max over s <= i


def test_the_balanced_recoverable_reference_by_hand():
    """A plain fall: 4.5 degC for 40 s, then 3 degC. Full cooling cannot fall 1.5 K in a
    sample, so the balanced form is the
    least-squares reference the pull-down allows: in z = (r - A) e^(t / (1.1 tau_T)), the
    isotonic regression with weights e^(-2 t / (1.1 tau_T)), checked against its min-max
    formula; it lowers the level before the fall less than the lowered form does and lags
    the fall (above 3 degC after it), its squared error is the smaller, and the pull-down
    can follow it (z non-decreasing)."""
    ff = PreviewFeedforward(DEFAULT_TRIAL, ambient_c=20.0)
    assert ff.air_range_c[0] == pytest.approx(FLOOR, abs=1e-9)
    r = np.full(80, 3.0)
    r[:40] = 4.5
    e = ff.recoverable(r)
    low = PreviewFeedforward(LOWERED, ambient_c=20.0).recoverable(r)
    g = np.exp(np.arange(r.size) / (1.1 * TAU_T))
    z = _isotonic_by_min_max((r - FLOOR) * g, g ** -2.0)
    pooled = np.abs(z - (r - FLOOR) * g) > 1e-12
    assert pooled[39] and pooled[40]
    assert e == pytest.approx(np.where(pooled, FLOOR + z / g, r), abs=1e-9)
    assert np.all(np.diff((e - FLOOR) * g) >= -1e-12)           # the pull-down follows it
    assert e[39] > low[39] and e[40] > 3.0 and low[40] == 3.0
    assert np.sum((e - r) ** 2) < np.sum((low - r) ** 2)
    print('before / after the fall:', e[39], e[40], 'lowered', low[39])
    # a trace below the floor ahead: never asked below A where the trace is above it
    dip = np.full(80, 3.0)
    dip[40:] = 0.5
    e = ff.recoverable(dip)
    assert np.all(e[:40] >= FLOOR) and np.array_equal(e[40:], dip[40:]) and e[39] < 3.0


def test_the_balanced_form_keeps_the_lowered_one_where_the_rise_needs_heating():
    """A door at 3 degC: +4 K in 2 min, 5 min open, back at once. Following that rise needs the
    face far above neutral (r + tau_T rdot = 5 + 1611 * 4 / 120 = 59 degC of air-equivalent
    face against the 20 degC ambient), after which the chamber cannot pull down as fast as the
    model says: the default trial gives the lowered form exactly, also when the rise is
    already behind (the loops give the time, and the feedforward keeps 1200 s of the
    reference); without that past, or after a gap, the same window gives the balanced form.
    A slow rise (+1 K over 10 min, in cooling) then a fall gets the balanced form."""
    t = np.arange(0.0, 3600.0)
    door = 3.0 + 4.0 * np.clip((t - 600) / 120, 0, 1) * (t < 1020)
    n = DEFAULT_TRIAL.horizon_samples + 1
    ff = PreviewFeedforward(DEFAULT_TRIAL, ambient_c=20.0)
    ref = PreviewFeedforward(LOWERED, ambient_c=20.0)
    for k in range(0, 1001):                   # at 1000 s the rise is 280-400 s behind
        win = door[k:k + n]
        e = ff.recoverable(win, float(k))
        # (the same to rounding: the past shifts where e^(t / tau_T) starts)
        assert np.max(np.abs(e - ref.recoverable(win))) < 1e-12, k
    alone = PreviewFeedforward(DEFAULT_TRIAL).recoverable(win)
    assert np.max(np.abs(alone - ref.recoverable(win))) > 0.4      # 3.456 against 3.023
    gap = PreviewFeedforward(DEFAULT_TRIAL, ambient_c=20.0)
    for k in (0, 1, 2, 10):                     # a gap at 10 s: the past is forgotten
        gap.recoverable(door[990 + k:990 + k + n], float(k))
    fresh = PreviewFeedforward(DEFAULT_TRIAL, ambient_c=20.0)
    fresh.recoverable(door[1000:1000 + n], 10.0)
    assert np.array_equal(gap.recoverable(win, 11.0), fresh.recoverable(win, 11.0))
    slow = np.full(n, 4.0)
    slow[:600] = 4.0 + np.arange(600) / 600.0     # 1 K over 10 min ahead, then back at once
    e = PreviewFeedforward(DEFAULT_TRIAL).recoverable(slow)
    low = ref.recoverable(slow)
    assert e[599] > low[599] + 0.2 and e[600] > 4.0 and low[600] == 4.0


def test_a_long_door_keeps_the_lowered_form_without_a_step():
    """A door held 20 min (+4 K in 2 min at 3 degC): its rise leaves the 1200 s of past kept
    before the fall has passed, but an event once given the lowered form keeps it until it
    ends, so the reference the loops track is the lowered one at every sample (no step of
    the set-point when the evidence leaves the past: 3.37 K on the first version). And where
    a door and a slow sawtooth fall share the reference ahead, the two forms meet without a
    step: no jump larger than the trace's own or the lowered form's."""
    n = DEFAULT_TRIAL.horizon_samples + 1
    t = np.arange(0.0, 6000.0)
    door = 3.0 + 4.0 * np.clip((t - 600) / 120, 0, 1) * (t < 1920)
    ff = PreviewFeedforward(DEFAULT_TRIAL, ambient_c=20.0)
    ref = PreviewFeedforward(LOWERED, ambient_c=20.0)
    now = np.array([ff.recoverable(door[k:k + n], float(k))[0] for k in range(4000)])
    low = np.array([ref.recoverable(door[k:k + n])[0] for k in range(4000)])
    assert np.max(np.abs(now - low)) < 1e-12
    mixed = np.full(n, 3.0)
    mixed[100:200] = 3.0 + 0.5 * np.arange(100) / 100    # a slow rise (in cooling), a fall
    mixed[650:700] = 3.0 + 3.0 * np.arange(50) / 50      # then a door, its rise needing heat
    mixed[700:800] = 6.0
    e = PreviewFeedforward(DEFAULT_TRIAL).recoverable(mixed)
    lo = ref.recoverable(mixed)
    assert np.max(np.abs(e[:640] - lo[:640])) > 0.1 and np.array_equal(e[640:], lo[640:])
    assert np.max(np.abs(np.diff(e))) <= max(np.max(np.abs(np.diff(mixed))),
                                             np.max(np.abs(np.diff(lo)))) + 1e-12


def test_the_feedback_tracks_the_raised_reference():
    """After a fall the balanced form lags it: the air loop's reference is raised by as much
    (lowered_c < 0), and its output is the output of a loop without the envelope given the
    balanced reference ahead and the balanced reference now."""
    n = DEFAULT_TRIAL.horizon_samples + 1
    r = np.full(2000 + n, 3.0)
    r[:1000] = 4.5                              # a 1.5-K fall at 1000 s, no rise before it
    outer = PreviewAirLoop(AirLoop(PARAMS.air), PreviewFeedforward(DEFAULT_TRIAL))
    shadow = PreviewFeedforward(DEFAULT_TRIAL)   # the same envelope, fed the same windows
    twin = PreviewAirLoop(AirLoop(PARAMS.air),
                          PreviewFeedforward(replace(DEFAULT_TRIAL, recoverable=False)))
    raised = []
    for k in range(1200):
        win = r[k:k + n]
        bal = shadow.recoverable(win, float(k))
        air = 4.0 + 0.01 * math.sin(0.1 * k)       # (a constant reading would be 'stuck')
        out = outer.step(float(k), win, air, face_c=-8.0 + air)
        assert math.isfinite(out)
        assert twin.step(float(k), bal, air, face_c=-8.0 + air,
                         reference_c=float(bal[0])) == out
        assert outer.lowered_c == pytest.approx(float(win[0] - bal[0]), abs=0.0)
        raised.append(outer.lowered_c)
    assert min(raised[1000:]) < -0.1 and max(raised[:1000]) > 0.1


@pytest.mark.parametrize('pp', [DEFAULT_TRIAL, replace(DEFAULT_TRIAL, smoothing_s=1200.0)],
                         ids=['default', 'longer-air-horizon'])
def test_the_cascade_computes_the_recoverable_reference_once_with_the_same_duties(pp, monkeypatch):
    """The cascade hands the air loop's recoverable reference to the face loop; the face loop's
    own, fed the same samples, gives the same duties bit for bit. Doors at the cooling floor
    and a fast sawtooth (the balanced form and the lowered one both at work), one window one
    sample short, one of a single sample, a non-finite one and a gap; with a longer air-loop
    horizon than the face loop's (smoothing_s over the duty inverse's window) nothing is
    shared (its windows are then short of its horizon, as the face loop's is long: padded,
    they differ)."""
    from peltier_chamber.core.control import CascadeController
    t = np.arange(0.0, 7200.0)
    saw = 4.0 + np.where((t % 1620) < 1200, (t % 1620) / 600 - 1.0, 1.0 - ((t % 1620) - 1200) / 210)
    door = 4.0 * np.clip((t - 3000) / 120, 0, 1) * (t < 3600)
    n = DEFAULT_TRIAL.horizon_samples + 1
    ref = np.concatenate((saw + door, np.full(n, 4.0)))

    def duties(share):
        ctrl = CascadeController(PARAMS, pp)
        ctrl.set_ambient(20.0)
        assert ctrl._share_recovered == (pp is DEFAULT_TRIAL)
        if not share:
            inner_step = ctrl.inner.step
            monkeypatch.setattr(ctrl.inner, 'step', lambda *a, recovered_ahead=None, **k:
                                inner_step(*a, **k))
        sim = ChamberSim('physical', dt_s=1.0, ambient_c=20.0, initial_air_c=4.0, **IDEAL)
        out, tk = [], 0.0
        for k in range(5000):
            tk += 30.0 if k == 4000 else 1.0                 # a gap
            win = ref[k:k + n]
            if k == 1500:
                win = win[:-1]
            elif k == 2500:
                win = win[:1]
            elif k == 3500:
                win = np.where(np.arange(n) == 7, math.nan, win)
            s = sim.sample()
            d = ctrl.step(tk, float(win[0]), s.air_c, s.face_c, reference_ahead=win)
            out.append((d, ctrl.face_reference_c, ctrl.outer.lowered_c))
            sim.apply(d)
        return np.array(out)
    shared, own = duties(True), duties(False)
    assert np.array_equal(shared, own, equal_nan=True)
    assert np.abs(shared[:, 2]).max() > 0.5 and shared[:, 2].min() < -0.1   # both forms


def test_the_measured_look_ahead_measures_the_heating_loop_too():
    """A ripple in heating (+-0.5 K every 30 min at 25 degC in a 20 degC lab, 8 h,
    pre-conditioned, sensors with noise), last 4 h: on the model (the fopdt plant) the face
    loop with the duty feedforward closes faster than the model's heating lag (300 s with the
    tuned factor), and the estimate, scored in either branch, says so (MAE 0.062 degC against
    0.317 with the model's look-ahead; 0.058 with the measured amplitude); the physical
    chamber's heating loop is as slow as the lag (the measured look-ahead alone changes
    nothing there) but short of amplitude, and the measured amplitude (the default) brings
    its error down by more than half (0.310 -> 0.132, measured)."""
    from peltier_chamber.core.engine import TrialConfig, simulate
    from peltier_chamber.core.profiles import Profile
    t = np.arange(0.0, 8 * 3600 + 1, 60.0)
    prof = Profile(t, np.round(25 + 0.5 * np.sin(2 * np.pi * t / 1800), 1), 'warm ripple')
    variants = {'model': replace(DEFAULT_TRIAL, measured_lookahead=False),
                'delay': replace(DEFAULT_TRIAL, amplitude_compensation=False),
                'default': DEFAULT_TRIAL}
    out = {}
    for plant in ('fopdt', 'physical'):
        for name, pp in variants.items():
            r = simulate(TrialConfig(prof, plant=plant, ambient_c=20.0, seed=0, preview=pp,
                                     precondition=True))
            part = r.t_s >= r.profile_start_s
            late = r.t_s[part] - r.profile_start_s >= 4 * 3600
            out[plant, name] = np.abs(r.air_true_c[part] - r.reference_c[part])[late].mean()
    print(out)
    assert out['fopdt', 'delay'] < 0.25 * out['fopdt', 'model']
    assert out['fopdt', 'default'] < 0.25 * out['fopdt', 'model']
    assert out['physical', 'delay'] <= 1.02 * out['physical', 'model']
    assert out['physical', 'default'] < 0.5 * out['physical', 'delay']
