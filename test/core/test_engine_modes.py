"""The engine's streamed record and pre-conditioning (the playback path of reference_player)."""
import numpy as np
import pytest

from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.metrics import trial_metrics
from peltier_chamber.core.playback import PreconditionParams
from peltier_chamber.core.profiles import Profile

STEPS = Profile(np.array([0.0, 3600.0, 3601.0, 7200.0, 7201.0, 10800.0]),
                np.array([5.0, 5.0, 12.0, 12.0, 8.0, 8.0]), 'steps')


@pytest.mark.parametrize('plant', ['fopdt', 'physical'])
def test_streamed_metrics_equal_the_full_record(plant):
    cfg = TrialConfig(STEPS, plant=plant, seed=2)
    full = simulate(cfg)
    streamed = simulate(cfg, record='stream')
    assert streamed.samples == full.t_s.size == 10801
    for key in ('mae', 'mse', 'rmse', 'bias', 'sd', 'r2'):
        assert streamed.metrics[key] == pytest.approx(full.metrics[key], rel=1e-9, abs=1e-12)
    assert abs(streamed.metrics['medae'] - full.metrics['medae']) <= 0.0005 + 1e-12  # half a bin
    true = trial_metrics(full.air_true_c, full.reference_c)
    assert streamed.metrics['true_air']['mae'] == pytest.approx(true['mae'], rel=1e-9)
    # the decimated record keeps every excursion: its min / max bound the full record
    d = streamed.decimated
    assert d['air_min'].min() == pytest.approx(full.air_measured_c.min())
    assert d['air_max'].max() == pytest.approx(full.air_measured_c.max())
    assert d['t_s'].size <= 4000


def test_precondition_holds_the_first_reference_then_plays_the_whole_profile():
    pc = PreconditionParams(enabled=True, tolerance_c=0.2, hold_s=600.0)
    cfg = TrialConfig(STEPS, plant='fopdt', initial_air_c=20.0, precondition=pc)
    r = simulate(cfg)
    start = r.profile_start_s
    pre = r.t_s < start
    # held at the first reference until settled: the air came from 20 °C to within 0.2 °C of 5
    assert np.all(r.reference_c[pre] == 5.0)
    # (judged on the 60-s filtered measurement; the true air shows it)
    assert np.all(np.abs(r.air_true_c[pre][-600:] - 5.0) <= 0.2)
    assert np.max(np.abs(r.air_true_c[pre][:-600] - 5.0)) > 0.2
    assert 600.0 < start < 6 * 3600.0
    # then the profile from its start, every sample of it
    prof = r.t_s >= start
    assert prof.sum() == 10801
    assert r.reference_c[prof][3601] == 12.0 and r.reference_c[prof][-1] == 8.0
    assert r.metrics['samples'] == 10801
    assert r.metrics['precondition'] == {'duration_s': start, 'samples': int(pre.sum()),
                                         'timed_out': False}
    # and the profile part starts settled: its error is that of a trial started in steady state
    plain = simulate(TrialConfig(STEPS, plant='fopdt', initial_air_c=20.0))
    assert r.metrics['mae'] < 0.5 * plain.metrics['mae']


def test_precondition_is_the_same_streamed():
    cfg = TrialConfig(STEPS, plant='fopdt', initial_air_c=12.0, precondition=True)
    full, streamed = simulate(cfg), simulate(cfg, record='stream')
    assert streamed.profile_start_s == full.profile_start_s
    assert streamed.metrics['mae'] == pytest.approx(full.metrics['mae'], rel=1e-9)
    assert streamed.metrics['precondition'] == full.metrics['precondition']
