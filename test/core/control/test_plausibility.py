"""Plausibility of a loop's measurement (core/control/plausibility.py): the stuck and rate checks
by hand; through AirLoop / FaceLoop a refused reading is a fault sample exactly like a NaN one
(the law never sees it); the defaults against what the simulated chamber and its sensors do."""
import math
from dataclasses import replace

import numpy as np
import pytest

from peltier_chamber.core.chamber_sim import ChamberSim
from peltier_chamber.core.config import cascade_params, config_dir
from peltier_chamber.core.control import AirLoop, FaceLoop
from peltier_chamber.core.control.cascade import AIR_PLAUSIBILITY, FACE_PLAUSIBILITY
from peltier_chamber.core.control.plausibility import PlausibilityCheck, PlausibilityParams
from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.plant.sensors import FACE_NTC, SensorParams, make_sensor
from peltier_chamber.core.profiles import load_profile
from peltier_chamber.core.tuning.compare import step_test

PARAMS = cascade_params()
EXACT = SensorParams()          # a noise-free, unquantised sensor


def longest_run_s(readings) -> int:
    """Seconds (1-s samples) that the longest run of exactly equal readings lasts."""
    x = np.asarray(readings)
    change = np.flatnonzero(x[1:] != x[:-1]) + 1
    edges = np.concatenate(([0], change, [x.size]))
    return int(np.diff(edges).max()) - 1


def test_the_thresholds_are_validated_with_their_names():
    for field in ('stuck_after_s', 'max_rate_c_per_s'):
        for bad in (-1.0, math.nan, math.inf, True, '1'):
            with pytest.raises(ConfigError, match=f'PlausibilityParams.{field} = '):
                PlausibilityParams(**{field: bad})
    PlausibilityParams(0.0, 0.0)                                  # both checks off
    with pytest.raises(ConfigError, match='AirLoopParams.plausibility'):
        replace(PARAMS.air, plausibility=(300.0, 2.0))
    with pytest.raises(ConfigError, match='FaceLoopParams.plausibility'):
        replace(PARAMS.face, plausibility=None)
    assert PARAMS.air.plausibility == AIR_PLAUSIBILITY == PlausibilityParams(300.0, 2.0)
    assert PARAMS.face.plausibility == FACE_PLAUSIBILITY == PlausibilityParams(0.0, 5.0)


def test_a_reading_held_longer_than_stuck_after_s_is_a_fault_until_it_changes():
    c = PlausibilityCheck(PlausibilityParams(stuck_after_s=120.0, max_rate_c_per_s=0.0),
                          'air temperature')
    # 5.00 / 5.01 alternating up to t = 9 s, then 5.02 every second from t = 10 s
    got = {t: c.check(float(t), 5.0 + 0.01 * (t % 2) if t < 10 else 5.02) for t in range(200)}
    bad = [t for t, reason in got.items() if reason]
    # the run starts at 10 s; at 130 s it has lasted 120 s (not more), at 131 s 121 s
    assert bad == list(range(131, 200))
    assert got[131] == ('air temperature stuck: the same reading 5.02 for 121 s '
                        '(> stuck_after_s = 120 s)')
    assert c.stuck_samples == 69
    assert c.check(200.0, 5.03) == ''           # the first different reading is good
    assert c.check(320.0, 5.03) == ''           # a new run: 120 s, not more
    assert c.check(321.0, 5.03) != ''


def test_the_stuck_time_is_time_not_samples():
    c = PlausibilityCheck(PlausibilityParams(stuck_after_s=120.0, max_rate_c_per_s=0.0), 'x')
    assert [bool(c.check(t, 3.0)) for t in (0.0, 60.0, 120.0, 120.5, 180.0)] == \
        [False, False, False, True, True]


def test_a_jump_faster_than_max_rate_is_one_refused_sample_and_a_true_step_gets_through():
    c = PlausibilityCheck(PlausibilityParams(stuck_after_s=0.0, max_rate_c_per_s=2.0),
                          'air temperature')
    assert c.check(0.0, 5.0) == ''              # the first reading: nothing to compare with
    assert c.check(1.0, 6.9) == ''              # 1.9 degC in 1 s
    assert c.check(2.0, 16.9) == (              # a spike of +10 degC
        'air temperature implausible: 16.9 is +10 degC from the last valid reading 6.9 1 s '
        'before (> max_rate_c_per_s = 2 degC/s): sample rejected')
    assert c.check(3.0, 7.0) == ''              # against 6.9 of 2 s before: 0.1 degC
    assert c.check(4.0, 1.0) != ''              # -6 degC: downwards too
    assert c.check(5.0, 3.0) == ''              # exactly 2 degC/s (4 degC in 2 s): valid
    # a true step of 7 degC: the allowance from the last valid reading (3.0 at 5 s) grows by
    # 2 degC per second, 2, 4, 6, 8: the 4th reading is accepted, and so is everything after
    assert [bool(c.check(5.0 + k, 10.0)) for k in range(1, 7)] == \
        [True, True, True, False, False, False]
    assert c.rate_samples == 5


def test_zero_disables_and_a_batch_is_not_checked():
    off = PlausibilityCheck(PlausibilityParams(0.0, 0.0), 'x')
    assert not any(off.check(float(t), 100.0 * (t % 2)) for t in range(1000))
    on = PlausibilityCheck(AIR_PLAUSIBILITY, 'x')
    # arrays are one value per scenario of a batch: never checked (no per-scenario fault path)
    assert not any(on.check(float(t), np.array([4.0, 40.0 * (t % 2)])) for t in range(1000))
    assert on.stuck_samples == on.rate_samples == 0
    loop = AirLoop(PARAMS.air)
    for t in range(400):
        out = loop.step(float(t), np.full(3, 8.0), np.full(3, 4.0), face_c=np.full(3, 4.0))
    assert loop.fault == '' and np.all(np.isfinite(out))


def noisy(n, level, sd, seed, step=0.01):
    rng = np.random.default_rng(seed)
    return np.round((level + sd * rng.standard_normal(n)) / step) * step


def test_an_air_spike_is_exactly_one_nan_sample_to_the_air_loop():
    """The loop that saw a spike and one that saw NaN there give the same face references,
    bit for bit, from then on: the law never saw the spike."""
    air = noisy(400, 8.0, 0.033, 1)
    face = noisy(400, 5.0, 0.05, 2)
    spiked, nan = air.copy(), air.copy()
    spiked[200] += 10.0
    nan[200] = math.nan
    a, b = AirLoop(PARAMS.air), AirLoop(PARAMS.air)
    out_a, out_b = [], []
    for k in range(400):
        out_a.append(a.step(float(k), 8.0, float(spiked[k]), face_c=float(face[k])))
        out_b.append(b.step(float(k), 8.0, float(nan[k]), face_c=float(face[k])))
        if k == 200:
            assert a.fault.startswith('air temperature implausible: ')
            assert b.fault == 'air temperature is not finite (nan)'
        else:
            assert a.fault == b.fault == ''
    np.testing.assert_array_equal(out_a, out_b)
    assert math.isnan(out_a[200]) and a.plausibility.rate_samples == 1


def test_a_stuck_face_reading_is_exactly_nan_to_the_face_loop_and_resumes_when_it_changes():
    params = replace(PARAMS.face, plausibility=PlausibilityParams(stuck_after_s=60.0,
                                                                  max_rate_c_per_s=5.0))
    face = noisy(500, 24.0, 0.05, 3)          # heating: 25 degC asked, neutral at 20 degC
    face[100:300] = face[100]                # stuck from 100 s to 299 s
    assert face[99] != face[100]
    stuck, nan = face.copy(), face.copy()
    nan[161:300] = math.nan                  # what a NaN reading would have been from 161 s
    a, b = FaceLoop(params), FaceLoop(params)
    duty_a, duty_b, faults = [], [], {}
    for k in range(500):
        duty_a.append(a.step(float(k), 25.0, float(stuck[k])))
        duty_b.append(b.step(float(k), 25.0, float(nan[k])))
        if a.fault:
            faults[k] = a.state.fault_reason
    # held 61 s > 60 s at 161 s: a fault every sample until the reading changes
    assert list(faults) == list(range(161, 300))
    assert faults[161] == ('face temperature stuck: the same reading 23.98 for 61 s '
                           '(> stuck_after_s = 60 s)')
    np.testing.assert_array_equal(duty_a, duty_b)
    assert min(duty_a[1:161]) > 0 and all(d == 0.0 for d in duty_a[161:300])
    assert duty_a[300] == 0.0 < duty_a[301] < 0.05 and a.fault == ''   # from zero, bumpless


def test_a_noise_free_reading_at_rest_longer_than_stuck_after_s_is_flagged_and_stays():
    """The price of bit-identity: a noise-free source at an exact rest looks like a stuck
    sensor. The fault holds zero output, so a noise-free plant stays at rest and the fault
    stays until something else moves the reading (docs/unattended.md)."""
    loop = AirLoop(PARAMS.air)
    faults = [k for k in range(400) if math.isnan(loop.step(float(k), 20.0, 20.0, face_c=20.0))]
    assert faults == list(range(301, 400))
    assert 'air temperature stuck' in loop.fault


def spy(monkeypatch):
    refused = []
    check = PlausibilityCheck.check

    def record(self, t_s, value):
        reason = check(self, t_s, value)
        if reason:
            refused.append((self.name, t_s, reason))
        return reason
    monkeypatch.setattr(PlausibilityCheck, 'check', record)
    return refused


def test_the_defaults_never_fire_on_the_simulated_chamber(monkeypatch):
    refused = spy(monkeypatch)
    # Table 7's noise-free step tests: the sensors hold their first reading from rest for the
    # dead time (118-138 s), under the 300-s default
    runs = {}
    for plant in ('fopdt', 'physical'):
        for step_c in (40.0, -10.0):
            r = step_test(PARAMS, plant, step_c)
            runs[plant, step_c] = longest_run_s(r.air_measured_c)
    assert runs == {('fopdt', 40.0): 122, ('fopdt', -10.0): 137, ('physical', 40.0): 117,
                    ('physical', -10.0): 122}
    # the bundled 24-h trace with the SHTC3 and the NTC on both plants, and noise-free: the
    # longest exact repeats, the largest sample-to-sample changes
    prof = load_profile(config_dir() / 'profiles' / 'cold_chain_24h.csv')
    for plant in ('fopdt', 'physical'):
        r = simulate(TrialConfig(prof, plant=plant))
        assert longest_run_s(r.air_measured_c) <= 5 and longest_run_s(r.face_measured_c) <= 3
        assert np.abs(np.diff(r.air_measured_c)).max() < 0.25       # 2 degC/s: 8x
        assert np.abs(np.diff(r.face_measured_c)).max() < 0.6       # 5 degC/s: 8x
        ideal = simulate(TrialConfig(prof, plant=plant, air_sensor=EXACT, face_sensor=EXACT))
        assert longest_run_s(ideal.air_measured_c) < 120
    assert refused == []


def test_the_air_rate_bound_is_far_above_a_door_opening_and_the_face_one_above_full_duty():
    # the door open for 15 min with the room 40 K warmer than the chamber air (physical plant)
    sim = ChamberSim('physical', ambient_c=40.0, initial_air_c=0.0, air_sensor=EXACT,
                     face_sensor=EXACT, doors=((0.0, 900.0),))
    air = []
    for _ in range(900):
        air.append(sim.sample().air_c)
        sim.apply(0.0)
    door = np.abs(np.diff(air)).max()
    assert 0.1 < door < 0.13 and AIR_PLAUSIBILITY.max_rate_c_per_s > 15 * door
    # full cooling to full heating on both plants: the fastest the module face moves
    for plant in ('fopdt', 'physical'):
        sim = ChamberSim(plant, ambient_c=20.0, air_sensor=EXACT, face_sensor=EXACT)
        face = []
        for k in range(4 * 3600):
            face.append(sim.sample().face_c)
            sim.apply(-1.0 if k < 3 * 3600 else 1.0)
        fastest = np.abs(np.diff(face)).max()
        assert 0.3 < fastest < 0.37 and FACE_PLAUSIBILITY.max_rate_c_per_s > 13 * fastest


def test_the_face_stuck_check_is_off_because_the_ntc_reads_its_window_edge_bit_for_bit():
    ntc = make_sensor(FACE_NTC, seed=2)
    hot = {ntc.measure(t) for t in np.linspace(75.0, 120.0, 50)}    # above the ADC window
    assert len(hot) == 1 and 69.0 < hot.pop() < 71.0
    assert FACE_PLAUSIBILITY.stuck_after_s == 0.0


def test_with_preview_the_checks_judge_the_raw_air_reading():
    """The preview air loop hands AirLoop air minus the nominal air; the stuck check must
    still see the sensor's own repeated value (the nominal moves on a ramp)."""
    import numpy as np
    from peltier_chamber.core.config import cascade_params
    from peltier_chamber.core.control.cascade import AirLoop
    from peltier_chamber.core.control.preview import (PreviewAirLoop, PreviewFeedforward,
                                                      PreviewParams)
    cp = cascade_params()
    pp = PreviewParams.from_cascade(cp)
    loop = PreviewAirLoop(AirLoop(cp.air), PreviewFeedforward(pp, 20.0))
    stuck_after = cp.air.plausibility.stuck_after_s
    n = pp.horizon_samples + 1
    first = None
    for k in range(int(stuck_after) + 5):
        ramp = 10.0 - 0.001 * (k + np.arange(n))              # the reference keeps moving
        loop.step(float(k), ramp, 9.5, face_c=0.0)            # the sensor repeats 9.5
        if loop.fault and first is None:
            first = k
    # bit-identical for longer than stuck_after_s: the first sample whose run exceeds it
    assert first == int(stuck_after) + 1, first
    assert 'stuck' in loop.fault
