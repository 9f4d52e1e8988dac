"""``peltier-chamber plan``: text, --json keys (docs/cli.md: bound_mae, bound_max, infeasible), --png,
and bad input as one line with exit status 2."""
import json

import pytest

from peltier_chamber.cli import main

# 8 degC, a dip to -3 degC (below the cooling floor 1.136 degC at 20 degC ambient) for 50 min,
# back to 6 degC: one segment too warm (cannot cool), the rest followed
PROFILE = 'time_s,temperature_c\n0,8\n1800,8\n2400,-3\n4200,-3\n5400,6\n10800,6\n'


@pytest.fixture
def profile(tmp_path):
    p = tmp_path / 'dip.csv'
    p.write_text(PROFILE)
    return p


def test_plan_json_and_png(profile, tmp_path, capsys):
    png = tmp_path / 'plan.png'
    assert main(['plan', str(profile), '--json', '--png', str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {'bound_mae', 'bound_max', 'infeasible', 'trajectories'} <= set(data)
    traj = data['trajectories']
    assert len(traj['t_s']) == 181 and traj['t_s'][-1] == 10800.0     # 3 h on the 60-s grid
    assert set(traj) == {'t_s', 'reference_c', 'air_c', 'face_c', 'duty_heat', 'duty_cool'}
    worst = max(data['infeasible'], key=lambda s: s['worst_error_c'])
    # at -3 degC the air cannot get below the floor: shortfall > 1.136 + 3 - (the descent)
    assert worst['shortfall'] == 'cannot cool enough' and worst['worst_error_c'] > 4.1
    assert worst['start_s'] < 2400 < 4200 < worst['end_s']
    assert min(traj['air_c']) > 20 - 0.5441 * 34.67 - 1e-6
    assert 0.5 < data['bound_mae'] < data['bound_max']
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b'\x89PNG'


def test_plan_json_without_trajectories_keeps_the_segments(profile, tmp_path, capsys):
    # what the reference player's planning child writes: the same bound and segments, no arrays
    assert main(['plan', str(profile), '--json']) == 0
    full = json.loads(capsys.readouterr().out)
    out = tmp_path / 'plan.json'
    assert main(['plan', str(profile), '--json', str(out), '--no-trajectories']) == 0
    short = json.loads(out.read_text())
    assert 'trajectories' not in short
    assert short['infeasible'] == full['infeasible'] and short['bound_mae'] == full['bound_mae']
    from peltier_chamber.core.planning import InfeasibleSegment
    segs = [InfeasibleSegment.from_dict(d) for d in short['infeasible']]
    assert [s.to_dict() for s in segs] == full['infeasible']


def test_plan_text(profile, capsys):
    assert main(['plan', str(profile), '--window-h', '0']) == 0
    out = capsys.readouterr().out
    assert 'bound MAE' in out and '1 window(s)' in out and 'cannot cool enough' in out


def test_plan_refusals_are_one_line(profile, tmp_path, capsys):
    assert main(['plan', str(profile), '--face-min', '30']) == 2
    err = capsys.readouterr().err
    assert 'infeasible limits' in err and err.count('\n') == 1
    bad = tmp_path / 'bad.csv'
    bad.write_text('time_s,temperature_c\n0,4\n60,x\n')
    assert main(['plan', str(bad)]) == 2
    assert 'bad.csv:3' in capsys.readouterr().err
