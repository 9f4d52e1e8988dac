"""The plan (LP over a trace on the Table 5 model): hand-checked bounds, exact discretisation,
windowing, refusals.

Table 5 (config/models.yaml): G_T 0.5441 / 26.85 min / 1.17 min, G_Dh 144.93 / 8.84 / 0.83,
G_Dc 34.67 / 18.17 / 1.00. At 20 degC ambient the lowest holdable air is the cooling floor
20 - 0.5441 * 34.67 = 1.136053 degC (full cooling duty), the highest 20 + 0.5441 * 144.93.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from peltier_chamber.core.config import load_models
from peltier_chamber.core.errors import ConfigError, PeltierChamberError
from peltier_chamber.core.planning import (InfeasibleAhead, InfeasibleSegment, PlanError,
                                           PlanParams, plan_profile, plan_reference)
from peltier_chamber.core.planning.discretise import air_chain, face_chain
from peltier_chamber.core.profiles import load_profile
from peltier_chamber.core.config import config_dir

MODELS = load_models()
FLOOR_C = 20.0 - 0.5441 * 34.67          # 1.136053 degC, by hand from Table 5 (0.5441 * 34.67 = 18.863947)


def grid(hours, step_s=60.0):
    return np.arange(int(round(hours * 3600 / step_s)) + 1) * step_s


def simulate_chain(ch, u, k_end):
    """Run the discretised chain x[k+1] = phi x + g0 u[k-n] + g1 u[k-n-1] from rest."""
    x = np.zeros(ch.order)
    out = [ch.c @ x]
    get = lambda j: u[j] if j >= 0 else 0.0   # noqa: E731
    for k in range(k_end):
        x = ch.phi @ x + ch.g0 * get(k - ch.n) + ch.g1 * get(k - ch.n - 1)
        out.append(ch.c @ x)
    return np.array(out)


def test_face_chain_is_the_exact_fopdt_step_response_with_a_fractional_delay():
    # heating: Omega 144.93, tau 530.4 s, L 49.8 s (0.83 s of a 60-s step: N = 0, f = 49.8)
    g = MODELS['G_Dh']
    ch = face_chain(g, 1.0, 60.0)
    assert ch.n == 0 and ch.dc_gain == pytest.approx(144.93)
    y = simulate_chain(ch, np.full(40, 0.5), 40)
    t = np.arange(41) * 60.0
    exact = np.where(t > 49.8, 0.5 * 144.93 * (1 - np.exp(-(t - 49.8) / 530.4)), 0.0)
    np.testing.assert_allclose(y, exact, atol=1e-9)


def test_air_chain_is_the_exact_cascade_step_response():
    # cooling face (34.67, 1090.2 s, 60 s) then G_T (0.5441, 1611 s, 70.2 s): total delay
    # 130.2 s; step response of two lags: 1 - (T1 e^(-t/T1) - T2 e^(-t/T2)) / (T1 - T2)
    ch = air_chain(MODELS['G_Dc'], MODELS['G_T'], -1.0, 60.0)
    assert ch.n == 2
    assert ch.dc_gain == pytest.approx(-0.5441 * 34.67)
    y = simulate_chain(ch, np.ones(300), 300)
    t = np.arange(301) * 60.0 - 130.2
    t1, t2 = 18.17 * 60, 26.85 * 60
    tp = np.maximum(t, 0)
    shape = 1 - (t1 * np.exp(-tp / t1) - t2 * np.exp(-tp / t2)) / (t1 - t2)
    np.testing.assert_allclose(y, np.where(t > 0, -0.5441 * 34.67 * shape, 0.0), atol=1e-9)


def test_constant_reference_inside_the_range_has_a_zero_bound():
    t = grid(4)
    plan = plan_reference(t, np.full(t.size, 10.0), MODELS, PlanParams())
    assert plan.bound_max_c < 1e-6 and plan.infeasible == ()
    # the held duty by hand: air 10 = 20 - 0.5441 * 34.67 * d_c  ->  d_c = 0.53011 (in the
    # last ~20 min the duties reach few or no tracked samples: the optimum is not unique there)
    body = t < t[-1] - 1800
    np.testing.assert_allclose(plan.duty_cool[body], 10.0 / (0.5441 * 34.67), atol=1e-4)
    np.testing.assert_allclose(plan.face_c[body], 20 - 10.0 / 0.5441, atol=1e-3)
    assert plan.duty_heat.max() < 1e-9


def test_constant_reference_from_rest_is_zero_after_the_initial_transient():
    # from rest (face at ambient, air at 10 degC) the air first drifts toward ambient: the
    # transient lasts until the cooling face has pulled it back; then the error is ~0
    t = grid(4)
    plan = plan_reference(t, np.full(t.size, 10.0), MODELS, PlanParams(start='rest'))
    err = np.abs(plan.error_c)
    assert err[:10].max() > 0.01                  # the transient exists (dead time 130 s)
    assert err[t >= 3600].max() < 1e-6            # and is over after an hour
    assert len(plan.infeasible) <= 1


def test_reference_below_the_cooling_floor_gives_the_floor_shortfall():
    t = grid(3)
    plan = plan_reference(t, np.full(t.size, -2.0), MODELS, PlanParams())
    # settled at full cooling: the air sits on the floor, 3.136053 degC too warm everywhere
    np.testing.assert_allclose(plan.air_c, FLOOR_C, atol=1e-6)
    assert plan.bound_mae_c == pytest.approx(FLOOR_C + 2.0, abs=1e-6)
    assert plan.bound_max_c == pytest.approx(3.136053, abs=1e-5)
    np.testing.assert_allclose(plan.duty_cool[t < t[-1] - 1800], 1.0, atol=1e-9)
    (seg,) = plan.infeasible
    assert (seg.start_s, seg.end_s) == (0.0, t[-1])
    assert seg.worst_error_c == pytest.approx(3.136053, abs=1e-5)
    assert seg.shortfall == 'cannot cool enough'


def test_dip_below_the_floor_is_one_segment_and_the_duty_saturates():
    # 6 degC, a 30-min dip to -1 degC in the middle, 6 degC: the dip cannot be followed
    t = grid(5)
    ref = np.where((t >= 2 * 3600) & (t < 2.5 * 3600), -1.0, 6.0)
    plan = plan_reference(t, ref, MODELS, PlanParams())
    (seg,) = plan.infeasible
    # the optimum knows the dip is coming: it pre-cools (the air leaves 6 degC before 2 h,
    # trading error before the dip for less during it) and recovers within 30 min after
    assert 1.5 * 3600 <= seg.start_s < 2 * 3600 and 2.5 * 3600 <= seg.end_s < 3 * 3600
    assert plan.air_c[t == 2 * 3600][0] < 6.0 - 0.2
    assert seg.worst_error_c > FLOOR_C + 1.0 - 1e-6     # never below the floor
    assert plan.air_c.min() >= FLOOR_C - 1e-6
    assert plan.duty_cool.max() == pytest.approx(1.0, abs=1e-9)


def _error_near(plan, seg):
    """The sum of |error| (K per grid point) of a plan within 10 min of a segment."""
    near = (plan.t_s >= seg.start_s - 600) & (plan.t_s <= seg.end_s + 600)
    return float(np.abs(plan.error_c[near]).sum())


def test_a_step_up_in_the_chilled_band_is_a_cooling_shortfall_on_the_rise():
    # 1-K steps (held, not ramped) 4 -> 5 degC at 1 h and back at 2.5 h. The optimum makes the
    # step up with one short heating pulse (heating is 4x stronger than cooling and twice as
    # fast) and then cools at full to stop the warm-up; the air is 0.46 K below the new level
    # after the step, and what limits it is cooling: with the cooling chain's gain 1.5x the
    # error around the step falls by a third (1.671 -> 1.076 K per grid point summed), with
    # the heating chain's by 2 % (1.637; face limits lifted for both).
    # No fall follows, so it is held below on the rise, not ahead of a fall; the step down
    # is held below ahead of the fall.
    t = grid(4)
    ref = np.where((t >= 3600) & (t < 2.5 * 3600), 5.0, 4.0)
    plan = plan_reference(t, ref, MODELS, PlanParams())
    up, down = plan.infeasible
    assert up.start_s < 3600 < up.end_s and down.start_s < 2.5 * 3600 < down.end_s
    assert (round(up.worst_error_c, 2), up.limit, up.held) == (-0.46, 'cooling', 'on')
    assert up.shortfall == ('cannot cool enough (held below the reference on a rise: braking '
                            'the warm-up needs cooling)')
    assert (down.limit, down.held) == ('cooling', 'ahead')
    assert down.shortfall == 'cannot cool enough (held below the reference ahead of a fall)'
    k = int(np.flatnonzero(t == 3600)[0])
    assert np.mean(plan.duty[k - 10:k + 1]) < 0 < plan.duty_heat[k - 10:k + 1].max()
    wide = PlanParams(face_min_c=-1e4, face_max_c=1e4)
    stronger = {b: {**MODELS, b: replace(MODELS[b], gain=1.5 * MODELS[b].gain)}
                for b in ('G_Dh', 'G_Dc')}
    base = _error_near(plan, up)
    heat = _error_near(plan_reference(t, ref, stronger['G_Dh'], wide), up)
    cool = _error_near(plan_reference(t, ref, stronger['G_Dc'], wide), up)
    assert base - cool > 0.3 and base - cool > 10 * (base - heat) > 0, (base, heat, cool)
    # the segment reads back from its dict
    assert InfeasibleSegment.from_dict(up.to_dict()) == up


def test_the_bundled_trace_names_its_jumps_and_spikes():
    # cold_chain_24h: at 3.25 h the trace jumps 4.1 -> 10.9 degC in 5 min and eases to 9.2
    # (too warm before the jump, 1.89 K below after it, held on the rise: cooling limits
    # both); at 11.4 h a 15-min spike 6.1 -> 12.6 -> 10.1 degC, held 2.41 K below its top
    # ahead of the fall
    prof = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    t = grid(24)
    plan = plan_reference(t, prof.at(t), MODELS, PlanParams())

    def at(hour):
        (seg,) = [s for s in plan.infeasible if s.start_s <= hour * 3600 <= s.end_s]
        return round(seg.worst_error_c, 2), seg.limit, seg.held
    assert at(3.15) == (1.66, 'cooling', '')
    assert at(3.3) == (-1.89, 'cooling', 'on')
    assert at(11.4) == (-2.41, 'cooling', 'ahead')


def test_a_warm_event_held_below_is_a_cooling_shortfall():
    # 4 degC, a +8 K door event (10-min linear rise, 10-min fall) at 2 h: the optimum keeps
    # cooling through it (the fall could not be followed from the top), so the air is below
    # the reference at the top, yet what the chamber lacks there is cooling, not heating
    t = grid(4)
    ref = np.interp(t, [0, 7200, 7800, 8400, 14400], [4.0, 4.0, 12.0, 4.0, 4.0])
    plan = plan_reference(t, ref, MODELS, PlanParams())
    below = [s for s in plan.infeasible if s.worst_error_c < 0]
    assert below and all(s.limit == 'cooling' for s in below)
    assert below[0].shortfall == 'cannot cool enough (held below the reference ahead of a fall)'
    top = below[0]
    k = int(np.argmin(plan.error_c))
    assert plan.error_c[k] == top.worst_error_c and top.start_s <= t[k] <= top.end_s
    assert np.mean(plan.duty[max(k - 10, 0):k + 1]) < 0          # the rule: cooling there
    # the segment's dict names the limit, and reads back as the same segment
    assert InfeasibleSegment.from_dict(top.to_dict()) == top
    # the sign alone (no duty: a segment built by hand) says heating for a negative error
    assert InfeasibleSegment(0.0, 60.0, -1.0).shortfall == 'cannot heat enough'
    assert InfeasibleSegment(0.0, 60.0, 1.0, 'heating').shortfall == (
        'cannot heat enough (held above the reference ahead of a rise)')


def test_infeasible_ahead_by_hand():
    # two segments, [100, 200] and [500, 600] s, looked at 60 s ahead: true from 40 s before
    # a segment to its end (inclusive), false between and after
    ahead = InfeasibleAhead([InfeasibleSegment(100.0, 200.0, 2.0),
                             InfeasibleSegment(500.0, 600.0, -1.0)], 60.0)
    want = {0.0: False, 39.9: False, 40.0: True, 150.0: True, 200.0: True, 200.1: False,
            439.9: False, 440.0: True, 600.0: True, 600.1: False, 1e6: False}
    assert {t: ahead(t) for t in want} == want
    assert not InfeasibleAhead((), 1800.0)(0.0)
    # zero look-ahead: only inside a segment
    inside = InfeasibleAhead(ahead.segments, 0.0)
    assert [inside(t) for t in (99.9, 100.0, 200.0, 200.1)] == [False, True, True, False]
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match='InfeasibleAhead.ahead_s'):
            InfeasibleAhead((), bad)


def test_infeasible_ahead_of_a_planned_dip():
    # the dip of the test above, 30 min ahead: true from 30 min before the plan's segment
    # (which itself starts before the dip: the pre-cooling) to its end
    t = grid(5)
    ref = np.where((t >= 2 * 3600) & (t < 2.5 * 3600), -1.0, 6.0)
    (seg,) = plan_reference(t, ref, MODELS, PlanParams()).infeasible
    ahead = InfeasibleAhead((seg,), 1800.0)
    flags = np.array([ahead(x) for x in t])
    on = t[flags]
    assert on[0] == pytest.approx(seg.start_s - 1800.0, abs=60.0) and on[-1] == seg.end_s
    assert flags[(t >= on[0]) & (t <= on[-1])].all()


def test_one_h_bridge_and_duty_limits():
    t = grid(8)
    p = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    ref = p.at(t + 3 * 3600)
    shared = plan_reference(t, ref, MODELS, PlanParams())
    for plan in (shared, plan_reference(t, ref, MODELS, PlanParams(polarity='exclusive'))):
        assert plan.duty_heat.min() >= 0 and plan.duty_cool.min() >= 0
        assert (plan.duty_heat + plan.duty_cool).max() <= 1 + 1e-9
        assert plan.face_c.min() >= -15 - 1e-6 and plan.face_c.max() <= 165 + 1e-6
    excl = plan
    assert np.minimum(excl.duty_heat, excl.duty_cool).max() < 1e-9   # one polarity per step
    # exclusive polarity is a restriction of the shared LP: never a lower bound
    assert excl.bound_mae_c >= shared.bound_mae_c - 1e-9


def test_windowed_bound_is_within_tolerance_of_the_whole_trace_bound():
    # 8 h of the bundled trace (from 3 h: door openings and a defrost); measured: whole
    # 0.047539, 2-h windows with 1-h overlap 0.047539, 1-h windows with 30 min 0.047994
    t = grid(8)
    p = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    ref = p.at(t + 3 * 3600)
    whole = plan_reference(t, ref, MODELS, PlanParams(window_s=math.inf))
    assert whole.windows == 1
    windowed = plan_reference(t, ref, MODELS, PlanParams(window_s=2 * 3600.0,
                                                         overlap_s=3600.0))
    assert windowed.windows == 7
    assert whole.bound_mae_c <= windowed.bound_mae_c + 1e-9   # the whole LP is optimal
    assert windowed.bound_mae_c - whole.bound_mae_c < 0.001
    short = plan_reference(t, ref, MODELS, PlanParams(window_s=1800.0, overlap_s=900.0))
    assert short.bound_mae_c - whole.bound_mae_c > 0.003      # too little look-ahead shows
    # the committed state is handed over: the windowed plan is continuous at the seams
    assert np.abs(np.diff(windowed.air_c)).max() < np.abs(np.diff(ref)).max() + 0.5


def test_bundled_24h_trace_against_the_issue_figure():
    # issue 14 quotes MAE 0.138 degC for the whole-trace LP; settled at the first reference,
    # linear playback, shared H-bridge: 0.13622 here (docs/tracking.md explains the 0.002)
    p = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    plan = plan_profile(p, MODELS, PlanParams())
    assert plan.bound_mae_c == pytest.approx(0.1362, abs=0.001)
    assert plan.t_s[-1] >= p.duration_s and plan.windows == 5
    assert all(s.end_s >= s.start_s for s in plan.infeasible)
    d = plan.to_dict()
    assert {'bound_mae', 'bound_max', 'infeasible', 'trajectories'} <= set(d)


def test_a_start_announced_ahead_lets_the_plan_move_before_the_trace():
    """A 2-K/h ramp from the first sample (1/30 K per 60-s step). With no warning the air
    cannot move for the dead times of air and heating face, 1.17 + 0.83 = 2.0 min: it is still
    at 8 degC at 60 and 120 s (errors 1/30 and 2/30 K). Warned 300 s ahead (more than the 2 min)
    the plan heats before the trace starts and is on the ramp at every grid point; the lead's
    own samples are neither scored nor returned."""
    t = grid(2)
    ref = 8.0 + 2.0 * t / 3600.0
    cold = plan_reference(t, ref, MODELS, PlanParams())
    np.testing.assert_allclose(cold.air_c[:3], [8.0, 8.0, 8.0], atol=1e-9)
    assert cold.bound_max_c == pytest.approx(2 / 30, abs=1e-9)
    assert cold.bound_mae_c > (1 / 30 + 2 / 30) / t.size
    warned = plan_reference(t, ref, MODELS, PlanParams(lead_s=300.0))
    assert warned.t_s.size == warned.air_c.size == warned.duty.size == t.size
    np.testing.assert_array_equal(warned.reference_c, ref)
    assert warned.bound_max_c < 1e-6
    assert warned.to_dict()['lead_s'] == 300.0
    # a lead is rounded up to whole steps: never less warning than asked, so still a bound
    assert PlanParams(lead_s=30.0).lead_steps == 1 and PlanParams(lead_s=120.0).lead_steps == 2
    assert plan_reference(t, ref, MODELS, PlanParams(lead_s=30.0)).to_dict()['lead_s'] == 60.0
    with pytest.raises(ConfigError, match='PlanParams.lead_s'):
        PlanParams(lead_s=-1.0)


def test_refusals_name_the_cause():
    t = grid(1)
    ref = np.full(t.size, 5.0)
    with pytest.raises(PlanError, match='infeasible limits.*exclude the face at rest'):
        plan_reference(t, ref, MODELS, PlanParams(face_min_c=25.0, face_max_c=165.0))
    with pytest.raises(PlanError, match='trace too long for one LP: 60 steps'):
        plan_reference(t, ref, MODELS, PlanParams(window_s=math.inf, max_lp_steps=50))
    bad = ref.copy()
    bad[3] = math.nan
    with pytest.raises(PlanError, match='not finite at t = 180.0 s'):
        plan_reference(t, bad, MODELS)
    with pytest.raises(ConfigError, match='PlanParams.overlap_s'):
        PlanParams(window_s=3600.0, overlap_s=3600.0)
    with pytest.raises(ConfigError, match='PlanParams.start'):
        PlanParams(start='warm')
    assert issubclass(PlanError, PeltierChamberError) and issubclass(PlanError, ValueError)


def test_solver_failure_is_a_plan_error(monkeypatch):
    import peltier_chamber.core.planning.planner as planner

    class Failed:
        status, x, message = 4, None, 'HiGHS Status 0: Not Set'
    monkeypatch.setattr(planner, 'linprog', lambda *a, **k: Failed())
    t = grid(1)
    with pytest.raises(PlanError, match=r'window 1 \(0.00-1.00 h\): HiGHS failed: numerical'):
        plan_reference(t, np.full(t.size, 5.0), MODELS)
