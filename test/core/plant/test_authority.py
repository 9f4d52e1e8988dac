"""The chamber's authority: floor and ceiling from the plant's equilibria, achievable rates from a
hold, and the parts of a profile beyond them (synthetic profiles with hand-computed excesses)."""
import json

import numpy as np
import pytest

from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.plant.authority import (chamber_authority, hold_duty,
                                                  profile_beyond_authority)
from peltier_chamber.core.plant.physical_plant import load_plant_params, steady_state
from peltier_chamber.core.profiles import Profile

P = load_plant_params()
A20 = chamber_authority(P, 20.0, points=9)


def test_floor_is_the_coldest_equilibrium_and_the_ceiling_full_heating():
    # 20 degC ambient: full cooling holds 1.43 degC (Table 5's FOPDT model: 20 - 0.5441 * 34.67
    # = 1.14), but -0.8 holds 0.64: past it the Joule heat on the 0.0555 K/W heatsink costs more
    # than the current pumps (the sink runs at 41 degC at -0.8, 53 at -1)
    full = steady_state(P, -1.0).air_c
    assert full == pytest.approx(1.43, abs=0.01)
    assert A20.lowest_c == pytest.approx(0.63, abs=0.02)
    assert -0.9 < A20.floor_duty < -0.75
    for d in (A20.floor_duty - 0.05, A20.floor_duty + 0.05, -1.0):
        assert steady_state(P, d).air_c > A20.lowest_c
    assert A20.highest_c == pytest.approx(94.04, abs=0.01)
    # the floor moves less than the ambient: floor = T_amb - Gamma Omega_cool, and Omega_cool
    # rises with the ambient (34.27 at 20 degC, 30.36 at 5 degC, identified on this plant)
    a5 = chamber_authority(P, 5.0, points=3)
    full5 = steady_state(P, -1.0, 5.0).air_c
    assert full5 == pytest.approx(-11.45, abs=0.01)
    assert full - full5 == pytest.approx(15.0 - 0.5414 * (34.27 - 30.36), abs=0.05)
    assert a5.lowest_c < full5


def test_a_face_limit_caps_the_ceiling_and_the_warming():
    # the hardware's face reference limit (60 degC, under the device's 65 degC interlock): the
    # ceiling is the equilibrium with the face at 60 degC, not duty +1 (face 156.7 degC)
    from peltier_chamber.core.plant.authority import HARDWARE_FACE_MAX_C
    a = chamber_authority(P, 20.0, points=9, face_max_c=HARDWARE_FACE_MAX_C)
    top = steady_state(P, a.ceiling_duty, 20.0)
    assert top.cell_c == pytest.approx(60.0, abs=1e-3) and a.highest_c == top.air_c
    assert a.highest_c == pytest.approx(41.66, abs=0.01) and 0.3 < a.ceiling_duty < 0.45
    assert steady_state(P, 1.0, 20.0).cell_c == pytest.approx(156.75, abs=0.01)
    # the floor and the cooling are unchanged (the rates interpolated on another grid); the
    # warming is slower from every hold (the face held at its limit), e.g. +49.1 against
    # +86.5 degC/h over 30 min from 3.6 degC
    assert (a.lowest_c, a.floor_duty) == (A20.lowest_c, A20.floor_duty)
    assert a.rate_at(3.6, False) == pytest.approx(A20.rate_at(3.6, False), abs=0.1)
    assert a.rate_at(3.6, True) == pytest.approx(49.1, abs=0.3)
    assert A20.rate_at(3.6, True) == pytest.approx(86.5, abs=0.5)
    assert np.all(a.warming_c_per_h[:-1] * a.window_s / 3600 <= a.highest_c - a.air_c[:-1])
    with pytest.raises(ConfigError, match='face_max_c'):
        chamber_authority(P, 20.0, face_max_c=15.0)


def test_hold_duty_holds_the_temperature():
    for t in (2.0, 5.0, 8.0, 40.0):
        d = hold_duty(P, t, 20.0)
        assert steady_state(P, d, 20.0).air_c == pytest.approx(t, abs=1e-4)
    assert hold_duty(P, 5.0, 20.0) == pytest.approx(-0.425, abs=0.005)
    # the air barely moves over the last 40 % of the cooling duty: 2 degC needs -0.60
    assert hold_duty(P, 2.0, 20.0) == pytest.approx(-0.597, abs=0.005)


def test_rates_are_bounded_by_the_equilibria_and_vanish_at_the_ends():
    a = A20
    w_h = a.window_s / 3600.0
    # the air cannot pass the equilibrium of the full duty within the window
    assert np.all(-a.cooling_c_per_h * w_h <= a.air_c - a.lowest_c + 1e-9)
    assert np.all(a.cooling_c_per_h <= 0) and np.all(a.warming_c_per_h >= 0)
    assert np.all(a.warming_c_per_h * w_h <= a.highest_c - a.air_c + 1e-9)
    assert a.cooling_c_per_h[0] == 0.0 and a.warming_c_per_h[-1] == 0.0
    # cooling gets harder towards the floor, heating is ~10x stronger near cold-chain holds
    assert np.all(np.diff(a.cooling_c_per_h) < 0)
    assert a.rate_at(5.0, True) > 10 * -a.rate_at(5.0, False)
    assert -a.rate_at(5.0, False) == pytest.approx(4.9, abs=0.3)


def test_a_profile_beyond_the_floor_and_the_cooling_rate_is_flagged_with_times():
    # 0-2 h hold at 10, a drop to 4 degC in 10 min, 4 h hold, then 0 degC (below the floor) for
    # 2 h, then a slow ramp to 6 degC in 6 h (within authority)
    t = np.array([0, 2, 2 + 1 / 6, 6, 6.01, 8, 14]) * 3600.0
    v = np.array([10, 10, 4, 4, 0.0, 0.0, 6.0])
    ex = profile_beyond_authority(Profile(t, v), A20, step_s=60.0)
    kinds = [e.kind for e in ex]
    assert kinds.count('below floor') == 1 and kinds.count('cooling too fast') >= 1
    below = next(e for e in ex if e.kind == 'below floor')
    assert below.worst_c == pytest.approx(A20.lowest_c - 0.0, abs=1e-6)
    # below from ~6.01 h (4 -> 0 in 0.01 h) to 8 h + floor / (1 degC/h) on the 6-h ramp
    assert 6.0 * 3600 <= below.start_s <= 6.02 * 3600
    assert below.end_s == pytest.approx((8.0 + A20.lowest_c) * 3600, abs=61)
    drop = next(e for e in ex if e.kind == 'cooling too fast' and e.start_s < 3 * 3600)
    # worst at the drop's start: the reference falls 6 degC in the window, the plant from a hold
    # at 10 degC manages rate(10) * 0.5 h
    can = -A20.rate_at(10.0, False) * 0.5
    assert drop.worst_c == pytest.approx(6.0 - can, abs=0.15)
    assert 1.4 * 3600 < drop.start_s <= 2 * 3600 and drop.end_s <= 2.2 * 3600
    # the 6-h ramp up is within authority: nothing flagged after 8.5 h
    assert all(e.start_s < 8.5 * 3600 for e in ex)


def test_a_span_ends_with_the_profile_at_the_latest():
    # 0 degC (below the 0.62-degC floor) for the whole hour: one span, 0 .. 3600 s, not to
    # the next grid time after the last sample (3660 s)
    ex = profile_beyond_authority(Profile(np.array([0.0, 3600.0]), np.array([0.0, 0.0])), A20)
    assert [(e.kind, e.start_s, e.end_s) for e in ex] == [('below floor', 0.0, 3600.0)]
    # a profile whose end is off the 60-s grid (3650 s), below the floor only at its end:
    # the grid's last point is the end, so the span is 3650 .. 3650, not 3660 .. 3650
    ex = profile_beyond_authority(Profile(np.array([0.0, 3600.0, 3650.0]),
                                          np.array([5.0, 5.0, 0.0])), A20)
    below = [e for e in ex if e.kind == 'below floor']
    assert [(e.start_s, e.end_s, e.worst_s) for e in below] == [(3650.0, 3650.0, 3650.0)]


def test_a_profile_within_authority_has_no_excursion():
    t = np.array([0.0, 6 * 3600, 12 * 3600])
    assert profile_beyond_authority(Profile(t, np.array([5.0, 3.0, 8.0])), A20) == []


def test_bad_arguments_are_refused_with_the_field():
    with pytest.raises(ConfigError, match='ambient_c'):
        chamber_authority(P, float('nan'))
    with pytest.raises(ConfigError, match='window_s'):
        chamber_authority(P, 20.0, window_s=0.0)


def test_check_profile_command_reports_the_authority_and_the_excursions(tmp_path, capsys):
    from peltier_chamber.cli import main
    f = tmp_path / 'p.csv'
    f.write_text('time_s,temperature_c\n0,5.0\n7200,5.0\n7260,0.0\n14400,0.0\n21600,5.0\n')
    assert main(['check-profile', str(f)]) == 0
    out = capsys.readouterr().out
    assert 'holdable air 0.6' in out and '41.66 °C' in out and 'its 60 °C limit' in out
    assert "the bound is the identified FOPDT model's" in out
    assert 'with no warning of the start; MAE' in out and 'announced 20 min ahead' in out
    assert out.startswith(f'{f}: a valid profile, 5 samples over 6.00 h')
    assert ('verdict at 20 °C ambient: the chamber cannot follow 2 part(s) of this profile (the '
            'plan finds 1 segment(s)') in out and out.rstrip().endswith('--strict makes that exit 1')
    assert 'below floor' in out and '2.0' in out           # from ~2.0 h (5 -> 0 in 60 s)
    assert main(['check-profile', str(f), '--strict']) == 1
    capsys.readouterr()
    assert main(['check-profile', str(f), '--ambient', '5']) == 0   # floor -11.5: holdable
    out5 = capsys.readouterr().out
    assert 'below floor' not in out5
    assert ('verdict at 5 °C ambient: the chamber can hold and follow the whole profile'
            in out5) or ("verdict at 5 °C ambient: within the chamber's authority, but not to "
                         'the letter (the plan finds ') in out5
    # the bundled trace at 5 degC: nothing beyond the physical plant's authority, but the
    # plan finds segments on the identified model: the verdict says both, in that order
    from peltier_chamber.core.config import config_dir
    assert main(['check-profile', str(config_dir() / 'profiles' / 'cold_chain_24h.csv'),
                 '--ambient', '5']) == 0
    last = capsys.readouterr().out.rstrip().splitlines()[-1]
    assert last.startswith("verdict at 5 °C ambient: within the chamber's authority, but not "
                           'to the letter (the plan finds ') and 'segment(s) no controller' in last
    assert main(['check-profile', str(f), '--face-max-c', 'inf', '--no-bound']) == 0
    assert '94.04 °C' in capsys.readouterr().out                  # the simulated plant's
    # 30 degC ambient: the floor is 9.5 degC, so 0 and 3 degC (the mean) are no holds to give rates from
    assert main(['check-profile', str(f), '--ambient', '30', '--no-bound', '--json']) == 0
    rates = json.loads(capsys.readouterr().out)['authority']['rates']
    assert [(r['air_c'], r['holdable'], r['cooling_c_per_h']) for r in rates[:2]] == [
        (0.0, False, None), (3.0, False, None)]
    assert main(['check-profile', str(f), '--ambient', '30', '--no-bound']) == 0
    assert '     0.0 °C is below the floor: the chamber cannot hold it at 30 °C ambient' \
        in capsys.readouterr().out
