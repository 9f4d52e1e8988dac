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
    assert 'bound MAE' in out and '1 window(s)' in out and ' °C: cannot cool enough' in out


def test_plan_refusals_are_one_line(profile, tmp_path, capsys):
    assert main(['plan', str(profile), '--face-min', '30']) == 2
    err = capsys.readouterr().err
    assert 'infeasible limits' in err and err.count('\n') == 1
    bad = tmp_path / 'bad.csv'
    bad.write_text('time_s,temperature_c\n0,4\n60,x\n')
    assert main(['plan', str(bad)]) == 2
    assert 'bad.csv:3' in capsys.readouterr().err
    for value in ('-5', '1e9'):                    # the option named, the range given
        assert main(['plan', str(profile), '--lead-s', value]) == 2
        err = capsys.readouterr().err
        assert '--lead-s: PlanParams.lead_s' in err and 'in [0, 86400] s' in err
        assert err.count('\n') == 1


def test_a_plan_file_is_read_for_its_trace_only(profile, tmp_path, capsys):
    # the reference player's plan_file: the segments of `plan --json FILE`, refused with the
    # file and the field when it is not this trace's, interpolation's or ambient's
    from peltier_chamber.core.planning import PlanError, read_plan
    from peltier_chamber.core.profiles import load_profile
    out = tmp_path / 'plan.json'
    assert main(['plan', str(profile), '--json', str(out), '--no-trajectories']) == 0
    data = json.loads(out.read_text())
    prof = load_profile(profile)
    assert data['profile_sha256'] == prof.sha256 and data['interpolation'] == 'linear'
    segs = read_plan(out, prof, 'linear', 20.0)
    assert [s.to_dict() for s in segs] == data['infeasible'] and len(segs) >= 1
    assert read_plan(out) == segs                       # nothing to check against: read only
    other = tmp_path / 'other.csv'
    other.write_text(PROFILE.replace('1800,8', '1800,7'))
    with pytest.raises(PlanError, match=rf'plan {out}: profile_sha256 {prof.sha256[:12]}\.\.\. '
                       rf'is not the trace played \({other}: '):
        read_plan(out, load_profile(other))
    with pytest.raises(PlanError, match=r"interpolation 'linear', the player interpolates 'hold'"):
        read_plan(out, prof, 'hold')
    with pytest.raises(PlanError, match=r'ambient_c 20.0 degC, the player assumes 25.0 degC'):
        read_plan(out, prof, 'linear', 25.0)

    def refused(d, fragment):
        bad = tmp_path / 'bad.json'
        bad.write_text(d if isinstance(d, str) else json.dumps(d))
        with pytest.raises(PlanError, match=fragment):
            read_plan(bad, prof, 'linear', 20.0)

    refused('{"infeasible": [', rf'plan {tmp_path / "bad.json"}: not JSON')
    refused([1], 'a JSON object expected, found list')
    refused({k: v for k, v in data.items() if k != 'profile_sha256'},
            "field 'profile_sha256' missing")
    refused(dict(data, infeasible={}), "field 'infeasible' = {} is not a list")
    refused(dict(data, ambient_c='20'), "field 'ambient_c' = '20' is not a number")
    refused(dict(data, infeasible=[{'start_s': 0}]), r'infeasible\[0\] = .* is not a segment')
    seg0 = data['infeasible'][0]
    for bad in ('720', True, float('nan')):
        refused(dict(data, infeasible=[dict(seg0, worst_error_c=bad)]),
                r'infeasible\[0\] = .* is not a segment \(start_s, end_s, worst_error_c: '
                r'finite numbers\)')
    seg = data['infeasible'][0]
    refused(dict(data, infeasible=[seg, seg]), r'infeasible\[1\] .* is not a finite interval '
            'after the previous segment')
    refused(dict(data, infeasible=[dict(seg, end_s=seg['start_s'] - 1)]),
            r'infeasible\[0\] .* is not a finite interval')
    with pytest.raises(PlanError, match=rf'plan {tmp_path / "none.json"}: cannot be read'):
        read_plan(tmp_path / 'none.json')
