"""The node graph with real rclpy in isolated domains: determinism against the offline engine,
closed-loop behaviour, namespaces, faults. Every test ends every node it started."""
import math

import numpy as np
import pytest

from peltier_chamber.core.trial_spec import TrialSpec
from peltier_chamber.core.engine import TrialConfig, simulate
from peltier_chamber.core.profiles import load_profile
from peltier_chamber.nodes.bringup import ChamberSpec
from peltier_chamber.nodes.trial import run_graph
from test.nodes.graph_helpers import write_profile

SERIES = {'air_temperature': 'air_measured_c', 'reference': 'reference_c',
          'cell_temperature': 'face_measured_c', 'cell_reference': 'face_reference_c',
          'duty': 'duty'}


pytestmark = pytest.mark.usefixtures('ros_env')       # each test in its own ROS domain


def assert_equal_to_engine(trial, profile_path, **cfg):
    cfg.setdefault('preview', TrialSpec().preview)      # the trial's default, as ChamberSpec's
    cfg.setdefault('precondition', TrialSpec().precondition)
    eng = simulate(TrialConfig(load_profile(profile_path), **cfg))
    assert trial.samples == eng.t_s.size
    np.testing.assert_array_equal(trial.series['t_s'], eng.t_s)
    for topic, field in SERIES.items():
        got, want = trial.series[topic], getattr(eng, field)
        assert got.shape == want.shape, topic
        assert np.nanmax(np.abs(got - want)) <= 1e-9, topic
    measured = {k: v for k, v in eng.metrics.items() if k != 'true_air'}   # the graph's run
    got = dict(trial.metrics)
    pc, pc_eng = got.pop('precondition', None), measured.pop('precondition', None)
    assert trial.metrics == pytest.approx(measured, abs=1e-12, nan_ok=True) if pc is None \
        else got == pytest.approx(measured, abs=1e-12, nan_ok=True)       # has the measured
    if pc_eng is not None:          # the pre-conditioning apart, in both
        assert pc == {k: pc_eng[k] for k in ('duration_s', 'samples')}
    return eng


def test_two_runs_are_identical_and_equal_the_offline_engine(tmp_path):
    # a 25-min trial with a heating step and a cooling step: both branches and a switch
    prof = write_profile(tmp_path / 'p.csv', [(0, 20), (300, 20), (301, 28), (900, 28),
                                              (901, 14), (1500, 14)])
    first = run_graph([ChamberSpec(profile=prof)], timeout_s=120)[0]
    second = run_graph([ChamberSpec(profile=prof)], timeout_s=120)[0]
    for topic in SERIES:
        np.testing.assert_array_equal(first.series[topic], second.series[topic])
    eng = assert_equal_to_engine(first, prof)
    assert np.any(eng.duty > 0.05) and np.any(eng.duty < -0.05)   # both branches were used


def test_one_process_per_node_equals_the_offline_engine(tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 12), (240, 12)])
    trial = run_graph([ChamberSpec(profile=prof)], processes=True, timeout_s=120)[0]
    assert_equal_to_engine(trial, prof)


def test_closed_loop_reaches_and_holds_a_setpoint(tmp_path):
    # 20 degC -> 8 degC at t = 60 s, then a 3-h hold (inside the cooling authority of Table 5)
    prof = write_profile(tmp_path / 'p.csv', [(0, 20), (60, 20), (61, 8), (3 * 3600, 8)])
    trial = run_graph([ChamberSpec(profile=prof)], timeout_s=240)[0]
    s = trial.series
    last = s['t_s'] >= s['t_s'][-1] - 1800            # the last 30 min
    err = s['air_temperature'][last] - s['reference'][last]
    assert abs(np.mean(err)) < 0.05
    assert np.max(np.abs(err)) < 0.5                   # 0.1 degC sensor noise included
    assert np.all(np.abs(s['duty']) <= 1.0) and np.all(np.isfinite(s['duty']))


def test_two_namespaced_chambers_do_not_see_each_other(tmp_path):
    pa = write_profile(tmp_path / 'a.csv', [(0, 6), (600, 6)])
    pb = write_profile(tmp_path / 'b.csv', [(0, 15), (300, 15), (301, 25), (600, 25)])
    specs = [ChamberSpec(namespace='/chamber_a', profile=pa),
             ChamberSpec(namespace='/chamber_b', profile=pb, seed=3)]
    from peltier_chamber.nodes.bringup import with_clock_topics
    a, b = run_graph(with_clock_topics(specs), timeout_s=120)
    assert a.spec.clock_topic == '/chamber_a/clock' and b.spec.clock_topic == '/chamber_b/clock'
    assert np.all(a.series['reference'] == 6.0)
    assert set(np.unique(b.series['reference'])) >= {15.0, 25.0}
    assert_equal_to_engine(a, pa)
    assert_equal_to_engine(b, pb, seed=3)


def test_a_dead_air_sensor_gives_zero_duty_and_faults(tmp_path):
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (120, 10)])
    # no pre-conditioning: a dead sensor would hold the first reference for its 12 h
    spec = ChamberSpec(profile=prof, precondition=False,
                       extra={'plant_sim': {'fault_air': 'nan'}})
    trial = run_graph([spec], timeout_s=60)[0]
    assert trial.samples == 121
    assert np.all(np.isnan(trial.series['air_temperature']))
    assert np.all(np.isnan(trial.series['cell_reference']))   # the outer loop refuses to act
    assert np.all(trial.series['duty'] == 0.0)                   # and the modules get zero
    assert math.isnan(trial.metrics['mae'])


def test_preconditioning_over_the_graph_equals_the_offline_engine(tmp_path):
    """The player holds the first reference until the air has settled (judging the air of the
    previous sample, as the engine does), publishes profile_start, and plant_sim ends the trial
    the profile's duration later: the same samples as the engine's pre-conditioned trial."""
    prof = write_profile(tmp_path / 'p.csv', [(0, 8), (600, 8), (601, 12), (1200, 12)])
    pc = {'precondition': True, 'precondition_hold_s': 300.0}
    spec = ChamberSpec(profile=prof, plant='fopdt', initial_air_c=11.0, precondition=True,
                       preview=True,
                       extra={'reference_player': pc,
                              'plant_sim': {'duration_from_profile_start': True}})
    trial = run_graph([spec], timeout_s=240)[0]
    from peltier_chamber.core.playback import PreconditionParams
    eng = simulate(TrialConfig(load_profile(prof), plant='fopdt', initial_air_c=11.0,
                               precondition=PreconditionParams(True, hold_s=300.0),
                               preview=True))         # both on, as the trial's defaults
    # settled after 300 s at the least, the start announced 1200 s ahead (its preview shown
    # from then on, so the graph and the engine also agree through the announced lead)
    assert 300.0 + 1200.0 < eng.profile_start_s < 3600.0 + 1200.0
    assert trial.samples == eng.t_s.size
    for topic, field in SERIES.items():
        got, want = trial.series[topic], getattr(eng, field)
        assert got.shape == want.shape, topic
        assert np.nanmax(np.abs(got - want)) <= 1e-9, topic
    # the metrics cover the profile part, the pre-conditioning reported apart
    assert trial.metrics['samples'] == eng.metrics['samples'] == 1201
    assert trial.metrics['mae'] == pytest.approx(eng.metrics['mae'], abs=1e-12)
    assert trial.metrics['precondition']['duration_s'] == eng.profile_start_s


def test_preview_over_the_graph_equals_the_offline_engine(tmp_path):
    """The player's reference_preview (10-s spacing) resampled by the air loop gives the
    engine's preview trial sample for sample; the preview leads a ramp that the pure cascade
    follows late."""
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (3000, 10), (4200, 16), (4800, 16)])
    spec = ChamberSpec(profile=prof, plant='fopdt', preview=True, precondition=False)
    trial = run_graph([spec], timeout_s=240)[0]
    eng = simulate(TrialConfig(load_profile(prof), plant='fopdt', preview=True))
    assert trial.samples == eng.t_s.size
    for topic, field in SERIES.items():
        got, want = trial.series[topic], getattr(eng, field)
        assert np.nanmax(np.abs(got - want)) <= 1e-9, topic
    plain = simulate(TrialConfig(load_profile(prof), plant='fopdt', preview=False))
    ramp = (eng.t_s >= 3300) & (eng.t_s <= 4200)     # settled by then: the ramp alone
    lag_preview = np.mean(np.abs(eng.air_true_c - eng.reference_c)[ramp])
    lag_plain = np.mean(np.abs(plain.air_true_c - plain.reference_c)[ramp])
    assert lag_preview < 0.5 * lag_plain


def test_duty_feedforward_over_the_graph_equals_the_offline_engine(tmp_path):
    """Both loops with the preview (the face loop's duty feedforward from the same
    reference_preview) give the engine's samples."""
    from peltier_chamber.core.config import cascade_params
    from peltier_chamber.core.control.preview import PreviewParams
    prof = write_profile(tmp_path / 'p.csv', [(0, 10), (3000, 10), (4200, 16), (4800, 16)])
    spec = ChamberSpec(profile=prof, plant='fopdt', preview=True, precondition=False, extra={
        'face_loop': {'preview': True}})
    trial = run_graph([spec], timeout_s=240)[0]
    pp = PreviewParams.from_cascade(cascade_params(), duty_feedforward=True)
    eng = simulate(TrialConfig(load_profile(prof), plant='fopdt', preview=pp))
    assert trial.samples == eng.t_s.size
    for topic, field in SERIES.items():
        got, want = trial.series[topic], getattr(eng, field)
        assert np.nanmax(np.abs(got - want)) <= 1e-9, topic


def test_a_door_opening_lowered_to_the_recoverable_reference_over_the_graph(tmp_path):
    """A +4-K door opening of 10 min at 3 degC, which full cooling could not bring back in
    time: both loop nodes lower the reference ahead they receive to the recoverable one (each
    from the player's reference_preview), and the graph gives the engine's samples; the air
    stays below 4 degC (with the reference as it is it peaks near 6 degC, test_preview)."""
    t = np.arange(0.0, 2 * 3600 + 1, 60.0)
    door = (t >= 3600) & (t < 4200)
    v = np.round(3.0 + np.where(door, 4 * np.sin(np.pi * (t - 3600) / 600), 0), 1)
    prof = write_profile(tmp_path / 'p.csv', list(zip(t, v)))
    trial = run_graph([ChamberSpec(profile=prof, plant='physical')], timeout_s=400)[0]
    eng = assert_equal_to_engine(trial, prof, plant='physical')
    part = eng.t_s >= eng.profile_start_s
    assert eng.reference_c[part].max() > 6.9 and eng.air_measured_c[part].max() < 4.0


def test_the_measured_look_ahead_over_the_graph_equals_the_offline_engine(tmp_path):
    """The default preview measures the face loop's delay as it runs and, once it has an hour
    of evidence, reads the feedforward that far ahead on quiet parts of the trace: a 4.5-h
    chilled ripple around 6 degC on the physical chamber, where the estimate engages (the
    samples differ from the model's look-ahead after it, measured: 3.5 h in), gives the
    engine's samples over the graph."""
    t = np.arange(0.0, 4.5 * 3600 + 1, 60.0)
    v = np.round(6 + 0.4 * np.sin(2 * np.pi * t / 1620), 1)
    prof = write_profile(tmp_path / 'p.csv', list(zip(t, v)))
    trial = run_graph([ChamberSpec(profile=prof, plant='physical', preview=True,
                                   precondition=False)],
                      timeout_s=400)[0]
    eng = simulate(TrialConfig(load_profile(prof), plant='physical', preview=True))
    assert trial.samples == eng.t_s.size
    for topic, field in SERIES.items():
        got, want = trial.series[topic], getattr(eng, field)
        assert np.nanmax(np.abs(got - want)) <= 1e-9, topic
    from dataclasses import replace
    from peltier_chamber.core.config import cascade_params
    from peltier_chamber.core.control.preview import PreviewParams
    model = replace(PreviewParams.default_trial(cascade_params()), measured_lookahead=False)
    plain = simulate(TrialConfig(load_profile(prof), plant='physical', preview=model))
    differ = np.flatnonzero(plain.face_reference_c != eng.face_reference_c)
    assert differ.size and differ[0] > 3600, differ[:1]
