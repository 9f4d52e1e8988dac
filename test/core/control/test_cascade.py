"""AirLoop / FaceLoop / CascadeController on the switched FOPDT plant of Table 5."""
import math

import numpy as np
import pytest

from peltier_chamber.core.config import cascade_params, load_models
from peltier_chamber.core.control import Branch, CascadeController
from peltier_chamber.core.plant.fopdt_plant import FopdtPlant, FopdtPlantParams


def closed_loop(reference, n, *, set_name='optimized', face_noise=0.0, air_noise=0.0, seed=0,
                on_sample=None, ambient=20.0):
    ctrl = CascadeController(cascade_params(set_name))
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), ambient)
    rng = np.random.default_rng(seed)
    air = np.empty(n)
    duty = np.empty(n)
    for k in range(n):
        y_air = plant.air_c + (air_noise * rng.standard_normal() if air_noise else 0.0)
        y_face = plant.face_c + (face_noise * rng.standard_normal() if face_noise else 0.0)
        if on_sample:
            on_sample(k, ctrl)
        d = ctrl.step(float(k), reference(k), y_air, y_face)
        plant.step(d)
        air[k], duty[k] = plant.air_c, d
    return ctrl, air, duty


@pytest.mark.parametrize('step_c', [40.0, -10.0])
def test_table8_air_steps_settle_without_sustained_oscillation(step_c):
    target = 20.0 + step_c
    ctrl, air, duty = closed_loop(lambda k: target if k >= 60 else 20.0, 4 * 3600)
    last_hour = air[-3600:]
    assert abs(last_hour.mean() - target) < 0.05
    assert last_hour.std() < 0.02               # no sustained oscillation
    assert np.abs(np.diff(duty[-3600:])).max() < 0.01
    overshoot = (air.max() - target) if step_c > 0 else (target - air.min())
    assert overshoot < 0.05 * abs(step_c)


def test_branch_switch_is_bumpless():
    # 25 -> 15 -> 25 degC: the face reference crosses ambient twice.
    def ref(k):
        return 15.0 if 3600 <= k < 3 * 3600 else 25.0
    checks = []
    prev = {}

    def before(k, ctrl):
        prev['branch'] = ctrl.face.branch
        prev['duty'] = ctrl.face.duty
        prev['terms'] = {b: ctrl.face.pid(b).terms for b in Branch}

    ctrl = CascadeController(cascade_params('optimized'))
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    for k in range(5 * 3600):
        before(k, ctrl)
        d = ctrl.step(float(k), ref(k), plant.air_c, plant.face_c)
        if ctrl.face.branch is not prev['branch']:
            new = ctrl.face.pid(ctrl.face.branch).terms
            old = prev['terms'][ctrl.face.branch]     # the tracking state before the switch
            law_step = abs(new.p - old.p + new.d)      # the active law's own increment
            checks.append((abs(d - prev['duty']), law_step))
        plant.step(d)
    assert len(checks) >= 2
    for jump, law_step in checks:
        assert jump <= law_step + 1e-9


def test_noise_at_the_switching_point_changes_branch_at_most_once_a_dwell():
    """A hold at the neutral face with sensor noise: the branch changes no sooner than
    min_dwell_s (5 min) after the last change, and the hysteresis on the filtered signal, not
    the dwell, keeps the rate to at most 6 an hour (72 in this day with either dwell, 5 or
    10 min: the reversals the modules see do not depend on it)."""
    switches = []
    last = {'branch': None}

    def watch(k, ctrl):   # called before sample k: from k = 1 on, the branch chosen at start
        if k == 0:
            return
        if last['branch'] is not None and ctrl.face.branch is not last['branch']:
            switches.append(k)
        last['branch'] = ctrl.face.branch

    closed_loop(lambda k: 20.0, 24 * 3600, face_noise=0.25, air_noise=0.1, on_sample=watch)
    dwell = cascade_params('optimized').face.min_dwell_s
    assert dwell == 300.0
    assert 2 <= len(switches) <= 24 * 6
    assert np.diff(switches).min() >= dwell


def test_retuning_any_gain_mid_hold_is_bumpless():
    """At a hold, retuning changes the duty of that sample by < 1e-9 against an untouched twin."""
    import copy
    from dataclasses import replace
    sets = cascade_params('optimized')
    ctrl = CascadeController(sets)
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    k_retune = 8 * 3600
    for k in range(k_retune):
        plant.step(ctrl.step(float(k), 30.0, plant.air_c, plant.face_c))

    def next_duty(c):
        return c.step(float(k_retune), 30.0, plant.air_c, plant.face_c)
    twin = next_duty(copy.deepcopy(ctrl))
    tunings = {'C_T': sets.air.tuning, 'C_Dh': sets.face.heating}
    for loop in ('C_T', 'C_Dh'):
        for field, value in (('kp', 2.0), ('ti_s', 100.0), ('td_s', 2.0), ('lam', 1.0),
                             ('mu', 0.5), ('eta', 0.2), ('kb_per_s', 0.05), ('nu', 0.9)):
            old = tunings[loop]
            new = replace(old, **{field: old.kp * value if field == 'kp' else value})
            c = copy.deepcopy(ctrl)
            if loop == 'C_T':
                c.air.retune(new)
            else:
                c.face.retune(heating=new)
            assert abs(next_duty(c) - twin) < 1e-9, (loop, field)
    # without the compensation a lambda change would have moved the face reference by
    # Kp (lam_new - lam_old) r = 21.97 x 0.62 x 30 degC
    assert sets.air.tuning.kp * (1.0 - sets.air.tuning.lam) * 30.0 > 100.0


def test_non_finite_measurement_gives_zero_duty_fault_and_bumpless_resume():
    ctrl = CascadeController(cascade_params('optimized'))
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    duties = []
    for k in range(7200):
        air = plant.air_c
        if 3600 <= k < 3610:
            air = math.nan
        d = ctrl.step(float(k), 30.0, air, plant.face_c)
        if 3600 <= k < 3610:
            assert d == 0.0 and 'air temperature is not finite' in ctrl.fault
            # the outer loop hands on no face reference, so the inner loop faults too
            assert math.isnan(ctrl.face_reference_c) and 'face reference' in ctrl.face.fault
        duties.append(d)
        plant.step(d)
    assert ctrl.fault == ''
    # resume from zero duty with the law's own increments: no jump to the old duty
    assert abs(duties[3610] - duties[3609]) < 0.05
    assert abs(plant.air_c - 30.0) < 0.05


def test_a_gap_in_the_samples_resumes_from_the_zero_duty_the_device_held():
    """The link was lost for 90 s: the device's watchdog held duty 0, no sample reached the
    cascade. The next sample re-initialises both loops: duty restarts from 0, not from the old
    command, and the hold is recovered."""
    ctrl = CascadeController(cascade_params('optimized'))
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    duties, times = [], []
    t = 0.0
    while t < 7200.0:
        if 3600.0 <= t < 3690.0:          # link lost: nothing reaches the cascade
            plant.step(0.0)
            t += 1.0
            continue
        d = ctrl.step(t, 10.0, plant.air_c, plant.face_c)
        duties.append(d)
        times.append(t)
        plant.step(d)
        t += 1.0
    k = times.index(3690.0)
    assert duties[k - 1] < -0.3                       # cooling hard before the loss
    assert abs(duties[k]) < 0.02                      # the applied 0, not the old command
    assert max(abs(np.diff(duties[k:k + 60]))) < 0.02   # then the law's own increments
    assert ctrl.air.resumes == 1 and ctrl.face.resumes == 1 and ctrl.fault == ''
    assert abs(plant.air_c - 10.0) < 0.1


def test_stale_measurement_is_a_fault():
    ctrl = CascadeController(cascade_params('optimized'))
    ctrl.step(0.0, 20.0, 20.0, 20.0)
    d = ctrl.step(10.0, 25.0, 20.0, 20.0, face_stamp_s=0.0)
    assert d == 0.0 and 'stale' in ctrl.fault


def test_time_must_increase():
    ctrl = CascadeController(cascade_params('optimized'))
    ctrl.step(5.0, 20.0, 20.0, 20.0)
    with pytest.raises(ValueError, match='does not increase'):
        ctrl.step(5.0, 20.0, 20.0, 20.0)


def test_duty_is_never_nan_and_state_is_inspectable():
    ctrl, air, duty = closed_loop(lambda k: 2.0, 2 * 3600, face_noise=0.25, air_noise=0.1)
    assert np.all(np.isfinite(duty)) and duty.min() >= -1.0 and duty.max() <= 1.0
    s = ctrl.face.state
    assert s.loop in ('C_Dh', 'C_Dc') and s.branch in ('heating', 'cooling')
    assert ctrl.air.state.loop == 'C_T'
    assert s.output == duty[-1]


# --- the face loop with a duty feedforward (FaceLoop.step(feedforward=...)) -----------------

def test_face_loop_feedforward_adds_to_the_law_and_clips_the_sum():
    from peltier_chamber.core.control import FaceLoop
    p = cascade_params().face
    loop = FaceLoop(p)
    loop.set_neutral(20.0)
    # cooling start (reference below neutral) on the nominal: reference = face = nominal, so
    # the law's correction starts at 0 and the duty is the cooling feedforward alone
    assert loop.step(0.0, 5.0, 5.0, feedforward=(5.0, 0.0, -0.4, -15.0)) == -0.4
    assert loop.branch is Branch.COOLING and not loop.saturated
    # 1 degC above the nominal face: P = Kp (lam * 0 - 1) on top of the feedforward; the
    # Smith prediction equals the measurement at rest plus the model's response to the duty
    # applied so far, so compare with the law's own terms
    d = loop.step(1.0, 5.0, 6.0, feedforward=(5.0, 0.0, -0.4, -15.0))
    t = loop.pid(Branch.COOLING).terms
    assert d == pytest.approx(-0.4 + t.unclipped, abs=1e-12)
    assert t.p == pytest.approx(p.cooling.kp * (t.reference * p.cooling.lam - t.measurement))
    # a feedforward at the limit: the sum is clipped to [-1, 0] and the face loop saturates;
    # the back-calculation sees the clipped sum (applied - feedforward)
    d = loop.step(2.0, 5.0, 9.0, feedforward=(5.0, 0.0, -0.99, -15.0))
    assert d == -1.0 and loop.saturated
    assert loop.pid(Branch.COOLING).applied == pytest.approx(-1.0 + 0.99, abs=1e-12)
    # a bad feedforward is a fault: zero duty
    assert loop.step(3.0, 5.0, 5.0, feedforward=(math.nan, 0.0, -0.4, -15.0)) == 0.0
    assert 'face feedforward is not finite' in loop.fault


def test_cascade_without_preview_is_the_pure_cascade_bit_for_bit():
    # CascadeController(params) and CascadeController(params, None) run the paper's loops;
    # reference_ahead is ignored without a preview
    from peltier_chamber.core.control import AirLoop, FaceLoop
    params = cascade_params()
    ctrl = CascadeController(params, None)
    assert ctrl.outer is None and ctrl.inner is None
    air, face = AirLoop(params.air), FaceLoop(params.face)
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    for k in range(1200):
        r = 8.0 if k > 30 else 20.0
        d = ctrl.step(float(k), r, plant.air_c, plant.face_c, reference_ahead=[r] * 5)
        f = air.step(float(k), r, plant.air_c, face_c=plant.face_c,
                     inner_saturated=face.saturated)
        assert face.step(float(k), f, plant.face_c) == d
        plant.step(d)


def test_cascade_with_the_duty_feedforward_runs_the_preview_face_loop():
    from peltier_chamber.core.control.preview import PreviewParams
    params = cascade_params()
    ctrl = CascadeController(params, PreviewParams.from_cascade(params, duty_feedforward=True))
    assert ctrl.inner is not None and ctrl.inner.face is ctrl.face
    plant = FopdtPlant(FopdtPlantParams.from_models(load_models()), 20.0)
    ahead = np.full(400, 10.0)
    for k in range(5):
        d = ctrl.step(float(k), 10.0, plant.air_c, plant.face_c, reference_ahead=ahead)
        plant.step(d)
    assert ctrl.fault == '' and -1.0 <= d <= 1.0
    bad = ahead.copy()
    bad[7] = math.nan
    assert ctrl.step(5.0, 10.0, plant.air_c, plant.face_c, reference_ahead=bad) == 0.0
    assert ctrl.fault == 'reference preview is not finite'
