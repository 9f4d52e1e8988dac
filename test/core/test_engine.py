"""Offline engine: deterministic, same classes as the nodes, metrics of the recorded series."""
import pytest
import numpy as np

from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.metrics import tracking_metrics
from peltier_chamber.core.profiles import parse_profile

PROFILE = parse_profile('time_s,temperature_c\n0,20\n3600,20\n3601,8\n14400,8\n')


def test_same_seed_bit_identical_other_seed_differs():
    a = simulate(TrialConfig(PROFILE, seed=5, duration_s=7200))
    b = simulate(TrialConfig(PROFILE, seed=5, duration_s=7200))
    c = simulate(TrialConfig(PROFILE, seed=6, duration_s=7200))
    assert np.array_equal(a.duty, b.duty) and np.array_equal(a.air_measured_c, b.air_measured_c)
    assert not np.array_equal(a.duty, c.duty)


def test_trial_tracks_a_chilled_hold_and_reports_its_metrics():
    r = simulate(TrialConfig(PROFILE))
    hold = r.t_s > 3 * 3600
    assert abs(np.mean(r.air_true_c[hold]) - 8.0) < 0.1
    assert np.all(np.isfinite(r.duty)) and np.abs(r.duty).max() <= 1.0
    assert r.metrics == {**tracking_metrics(r.air_measured_c, r.reference_c),
                         'samples': r.t_s.size, 'invalid_samples': 0,
                         'true_air': {**tracking_metrics(r.air_true_c, r.reference_c),
                                      'samples': r.t_s.size, 'invalid_samples': 0}}


def test_door_openings_and_a_product_load_disturb_the_physical_chamber():
    import numpy as np
    from peltier_chamber.core.profiles import Profile
    prof = Profile(np.array([0.0, 4 * 3600.0]), np.array([4.0, 4.0]), 'hold')
    base = dict(plant='physical', initial_air_c=4.0)
    closed = simulate(TrialConfig(prof, **base))
    door = simulate(TrialConfig(prof, doors=((2 * 3600.0, 300.0),), **base))
    k = int(2 * 3600 + 300)
    assert np.array_equal(closed.air_true_c[:7200], door.air_true_c[:7200])   # same until then
    assert door.air_true_c[k] > closed.air_true_c[k] + 1.0                    # 5 min open: warm
    assert abs(door.air_true_c[-1] - 4.0) < 0.3                               # and recovered
    loaded = simulate(TrialConfig(prof, doors=((2 * 3600.0, 300.0),),
                                  plant_overrides={'load_mass_kg': 4.0}, **base))
    rise = lambda r: r.air_true_c[k] - r.air_true_c[7200]  # noqa: E731
    assert rise(loaded) < rise(door)             # 4 kg of produce buffers the air
    with pytest.raises(ValueError, match='no door model'):
        simulate(TrialConfig(prof, plant='fopdt', doors=((0.0, 10.0),)))


WARM = parse_profile('time_s,temperature_c\n0,6\n1800,6\n1801,14\n5400,14\n')


@pytest.mark.parametrize('plant', ['fopdt', 'physical'])
def test_a_batch_is_exactly_its_scenarios_run_one_by_one(plant):
    """Scenarios differing in profile, seed, ambient and start run as one vectorised batch of
    the same classes; each column equals its own single run, noise included, to rounding
    (numpy's vectorised exp / log in the NTC model may differ from math's in the last bit)."""
    from peltier_chamber.core.engine import simulate_batch
    # a batch runs the paper's pure cascade (no per-scenario preview)
    cfgs = [TrialConfig(PROFILE, plant=plant, seed=3, duration_s=5400, preview=False),
            TrialConfig(WARM, plant=plant, seed=4, ambient_c=25.0, duration_s=5400,
                        preview=False),
            TrialConfig(PROFILE, plant=plant, seed=5, ambient_c=15.0, initial_air_c=12.0,
                        duration_s=5400, preview=False)]
    b = simulate_batch(cfgs)
    assert b.duty.shape == (5401, 3) and b.scenarios == 3
    heating = cooling = False
    for i, c in enumerate(cfgs):
        r = simulate(c)
        np.testing.assert_allclose(b.duty[:, i], r.duty, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.air_measured_c[:, i], r.air_measured_c, rtol=0, atol=1e-12)
        assert np.array_equal(r.reference_c, b.reference_c[:, i])
        measured = {k: v for k, v in r.metrics.items() if k != 'true_air'}   # a batch: the
        assert b.metrics[i] == pytest.approx(measured, abs=1e-12)             # measured air
        heating |= bool(np.any(r.duty > 0.05))
        cooling |= bool(np.any(r.duty < -0.05))
    assert heating and cooling                  # both branches (and switches) were exercised
    again = simulate_batch(cfgs)
    assert np.array_equal(again.duty, b.duty)   # deterministic


def test_a_batch_refuses_what_its_scenarios_cannot_share_and_sensor_faults():
    from peltier_chamber.core.engine import simulate_batch
    with pytest.raises(ValueError, match="scenario 1 differs from scenario 0 in plant"):
        simulate_batch([TrialConfig(PROFILE, plant='fopdt'), TrialConfig(PROFILE)])
    with pytest.raises(ValueError, match='no scenarios'):
        simulate_batch([])
    with pytest.raises(ValueError, match=r'not finite in scenario\(s\) \[1\] at t = 0.0 s'):
        simulate_batch([TrialConfig(PROFILE, plant='fopdt', seed=s, duration_s=60,
                                    initial_air_c=a, preview=False)
                        for s, a in ((0, 20.0), (1, float('nan')))])
    with pytest.raises(ValueError, match='a batch runs the pure cascade'):
        simulate_batch([TrialConfig(PROFILE, plant='fopdt')])     # the default has a preview
