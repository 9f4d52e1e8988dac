"""The ``peltier-chamber`` command: JSON keys fixed by docs/cli.md, errors with exit status 2."""
import json
import subprocess
import sys
import numpy as np
import pytest

from peltier_chamber.cli import main

TRACKING = ['mae', 'medae', 'mse', 'rmse', 'bias', 'sd', 'r2']


def test_tune_json_shape(capsys):
    assert main(['tune', '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert sorted(data) == ['C_Dc', 'C_Dh', 'C_T']
    assert sorted(data['C_T']) == sorted(['ZN', 'CC', 'CHR', 'AMIGO', 'SIMC', 'MDPM'])
    assert list(data['C_Dh']['MDPM']) == ['kp', 'ti', 'td', 'lambda', 'mu', 'eta', 'kb', 'nu']
    assert abs(data['C_T']['SIMC']['kp'] - 21.55) < 0.01


def test_simulate_json_metrics(tmp_path, capsys):
    prof = tmp_path / 'p.csv'
    prof.write_text('time_s,temperature_c\n0,20\n1800,25\n3600,25\n')
    assert main(['simulate', '--profile', str(prof), '--json', '--no-precondition',
                 '--metrics-json', str(tmp_path / 'm.json')]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == TRACKING + ['samples', 'invalid_samples', 'true_air']
    assert list(out['true_air']) == TRACKING + ['samples', 'invalid_samples']
    assert out['samples'] == 3601 and out['invalid_samples'] == 0
    assert json.loads((tmp_path / 'm.json').read_text()) == out
    assert 0.0 < out['mae'] < 1.0   # a 30-min ramp: the lag of a type-1 loop (~3 min)
    # pre-conditioned: the measured and the true air over the profile part alone (both),
    # the pre-conditioning apart, and the same samples as the record says
    from peltier_chamber.core.engine import TrialConfig, simulate
    from peltier_chamber.core.metrics import trial_metrics
    from peltier_chamber.core.profiles import load_profile
    assert main(['simulate', '--profile', str(prof), '--json', '--precondition']) == 0
    pre = json.loads(capsys.readouterr().out)
    assert list(pre) == TRACKING + ['samples', 'invalid_samples', 'true_air', 'precondition']
    n_pre = pre['precondition']['samples']
    assert n_pre > 0 and pre['samples'] == pre['true_air']['samples'] == 3601
    r = simulate(TrialConfig(load_profile(prof), precondition=True))
    part = r.t_s >= r.profile_start_s
    assert int((~part).sum()) == n_pre
    assert pre['true_air']['mae'] == trial_metrics(r.air_true_c[part], r.reference_c[part])['mae']


def test_json_is_strict_a_metric_without_a_value_is_null(tmp_path, capsys):
    """A flat reference has no R² (its variance is 0): the JSON says null, not NaN, which a
    strict parser refuses."""
    prof = tmp_path / 'flat.csv'
    prof.write_text('time_s,temperature_c\n0,6\n600,6\n')
    assert main(['simulate', '--profile', str(prof), '--json', '--no-precondition']) == 0
    text = capsys.readouterr().out

    def refuse(name):
        raise ValueError(name)
    out = json.loads(text, parse_constant=refuse)
    assert out['r2'] is None and out['true_air']['r2'] is None
    assert out['samples'] == 601 and out['mae'] >= 0.0


def test_bad_profile_is_refused_with_line_and_exit_2(tmp_path):
    prof = tmp_path / 'bad.csv'
    prof.write_text('time_s,temperature_c\n0,4\n60,x\n')
    out = subprocess.run([sys.executable, '-m', 'peltier_chamber', 'simulate', '--profile',
                          str(prof)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert f'{prof}:3: temperature_c' in out.stderr and 'Traceback' not in out.stderr


def test_step_test_then_identify_recovers_table5(tmp_path, capsys):
    csv = tmp_path / 'heat.csv'
    assert main(['step-test', '--out', str(csv), '--direction', 'heating', '--settle-h', '4',
                 '--record-h', '2', '--plant', 'fopdt', '--face-sensor', 'generic']) == 0
    capsys.readouterr()
    assert main(['identify', str(csv), '--ambient', '20', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    ls = out['G_D']['least-squares']
    assert abs(ls['omega_from_d0'] - 144.93) < 0.02 * 144.93
    assert abs(ls['tau_min'] - 8.84) < 0.02 * 8.84
    assert abs(ls['dead_time_min'] - 0.83) < 0.05
    assert abs(out['G_T']['least-squares']['gain'] - 0.5441) < 0.01


def test_identify_refuses_missing_columns(tmp_path, capsys):
    csv = tmp_path / 'x.csv'
    csv.write_text('time_s,duty\n0,1\n')
    assert main(['identify', str(csv)]) == 2
    assert "missing column(s) ['face_c', 'air_c']" in capsys.readouterr().err


def test_step_test_bag_identifies_like_its_csv(tmp_path, capsys):
    csv, bag = tmp_path / 'heat.csv', tmp_path / 'heat_bag'
    assert main(['step-test', '--out', str(csv), '--bag', str(bag), '--plant', 'fopdt',
                 '--face-sensor', 'generic',
                 '--settle-h', '3', '--record-h', '2']) == 0
    capsys.readouterr()
    assert main(['identify', str(csv), '--json']) == 0
    from_csv = json.loads(capsys.readouterr().out)
    assert main(['identify', str(bag), '--json']) == 0
    from_bag = json.loads(capsys.readouterr().out)
    for model in ('G_D', 'G_T'):
        for method, row in from_csv[model].items():
            for key in ('gain', 'tau_min', 'dead_time_min'):   # the CSV rounds to 1e-4 degC
                assert abs(from_bag[model][method][key] - row[key]) <= 0.01 * abs(row[key]) + 0.02


def test_step_test_warns_when_the_face_leaves_the_ntc_window(tmp_path, capsys):
    assert main(['step-test', '--out', str(tmp_path / 's.csv'), '--plant', 'fopdt',
                 '--settle-h', '2', '--record-h', '1']) == 0
    assert 'NTC/ADC window' in capsys.readouterr().err


def test_peltier_curves_writes_figure2(tmp_path, capsys):
    assert main(['peltier-curves', '--out', str(tmp_path)]) == 0
    assert (tmp_path / 'figure2.png').read_bytes()[:4] == b'\x89PNG'
    rows = np.loadtxt(tmp_path / 'figure2.csv', delimiter=',', skiprows=1)
    at = rows[(rows[:, 0] == 10.0)]
    # eq. (4) - (3) is the electrical power: Q_h - Q_c = S dT I + R I^2 at every point
    from peltier_chamber.core.plant.peltier import TEC1_12708, TecModule
    m = TecModule.from_datasheet(**TEC1_12708)
    i = at[:, 1]
    np.testing.assert_allclose(at[:, 3] - at[:, 2], m.s_v_per_k * 10 * i + m.r_ohm * i * i,
                               rtol=1e-4, atol=1e-3)   # the CSV keeps 6 digits


def test_simulate_batch_gives_each_scenarios_own_metrics(capsys):
    """--batch / --ambients: every combination in one vectorised run; each row equals the
    single simulate of that scenario."""
    assert main(['simulate', '--plant', 'fopdt', '--duration-h', '0.5', '--batch', '2',
                 '--seed', '4', '--ambients', '18,22', '--json']) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r['ambient_c'], r['seed']) for r in rows] == [(18.0, 4), (18.0, 5), (22.0, 4),
                                                            (22.0, 5)]
    assert main(['simulate', '--plant', 'fopdt', '--duration-h', '0.5', '--seed', '5',
                 '--ambient', '22', '--json', '--no-preview', '--no-precondition']) == 0
    single = json.loads(capsys.readouterr().out)
    del single['true_air']                     # a batch records the measured air only
    # a batch starts from rest and runs the pure cascade (said when asked otherwise)
    assert main(['simulate', '--plant', 'fopdt', '--duration-h', '0.5', '--batch', '2',
                 '--precondition', '--json']) == 0
    assert 'a batch starts every scenario from rest' in capsys.readouterr().err
    assert rows[3]['metrics'] == pytest.approx(single, abs=1e-12)
    assert main(['simulate', '--batch', '2', '--ambients', '18;22']) == 2
    assert "--ambients '18;22'" in capsys.readouterr().err
