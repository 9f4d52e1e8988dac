"""TrialSpec: one set of trial defaults, validated with the command-line option's name."""
import argparse

import pytest
import yaml

from peltier_chamber.core.config import config_dir
from peltier_chamber.core.errors import ConfigError
from peltier_chamber.core.trial_spec import DEFAULT, TrialSpec, add_trial_arguments, spec_from_args


@pytest.mark.parametrize('field, value, option', [
    ('ambient_c', 200.0, '--ambient 200.0'), ('load_kg', -3.0, '--load-kg -3.0'),
    ('duration_s', -3600.0, '--duration-h -1.0'), ('real_time_factor', -1.0,
                                                   '--real-time-factor -1.0'),
    ('plant', 'steam', "--plant 'steam'"), ('seed', -1, '--seed -1'),
])
def test_bad_values_name_the_option(field, value, option):
    with pytest.raises(ConfigError) as exc:
        TrialSpec(**{field: value})
    assert str(exc.value).startswith(option)


def test_a_load_needs_the_physical_plant():
    with pytest.raises(ConfigError, match='needs --plant physical'):
        TrialSpec(plant='fopdt', load_kg=4.0)


def test_parsed_defaults_are_the_specs_and_round_trip_through_json():
    ap = argparse.ArgumentParser()
    add_trial_arguments(ap)
    spec = spec_from_args(ap.parse_args([]))
    assert spec == DEFAULT
    s2 = spec_from_args(ap.parse_args(['--ambient', '15', '--preview', '--duration-h', '2']))
    assert (s2.ambient_c, s2.preview, s2.duration_s) == (15.0, True, 7200.0)
    assert not spec_from_args(ap.parse_args(['--preview', '--no-preview'])).preview
    assert TrialSpec.from_json(s2.to_json()) == s2
    with pytest.raises(ConfigError, match=r"unknown trial field\(s\) \['kpp'\]"):
        TrialSpec.from_json({**s2.to_json(), 'kpp': 1})


def test_a_trial_json_from_before_the_preview_field_resumes_the_pure_cascade():
    # the preview is on by default, but a trial recorded before the field existed ran the
    # paper's cascade: a resume must not switch its controller
    assert DEFAULT.preview
    old = {k: v for k, v in DEFAULT.to_json().items() if k != 'preview'}
    assert TrialSpec.from_json(old).preview is False
    assert TrialSpec.from_json({**old, 'preview': True}).preview is True
    assert TrialSpec.from_json(DEFAULT.to_json()) == DEFAULT


def test_a_trial_json_without_the_precondition_field_was_not_pre_conditioned():
    # pre-conditioning is on by default since 24 Dec 2026; a trial.json without the field
    # (every trial recorded before it was a field) started its profile at once
    assert DEFAULT.precondition
    old = {k: v for k, v in DEFAULT.to_json().items() if k != 'precondition'}
    assert TrialSpec.from_json(old).precondition is False
    assert TrialSpec.from_json({**old, 'precondition': True}).precondition is True


def test_the_params_file_states_the_same_defaults():
    """config/chamber.yaml is a ROS params file users start from: its trial values are the
    TrialSpec's."""
    doc = yaml.safe_load((config_dir() / 'chamber.yaml').read_text())
    sim = doc['/**/plant_sim']['ros__parameters']
    assert (sim['plant'], sim['ambient_c'], sim['seed'], sim['real_time_factor']) == (
        DEFAULT.plant, DEFAULT.ambient_c, DEFAULT.seed, DEFAULT.real_time_factor)
    assert doc['/**/air_loop']['ros__parameters']['controller_set'] == DEFAULT.controller_set
    assert doc['/**/reference_player']['ros__parameters']['interpolation'] == \
        DEFAULT.interpolation


def test_a_duration_past_the_profile_is_said_with_the_hours_and_the_held_value(tmp_path, capsys):
    from peltier_chamber.cli import main
    from peltier_chamber.core.profiles import Profile
    import numpy as np
    prof = Profile(np.array([0.0, 3600.0, 7200.0]), np.array([5.0, 6.0, 4.25]))
    assert TrialSpec(duration_s=7200.0).duration_warning(prof) is None    # to the end: no word
    assert TrialSpec(duration_s=3600.0).duration_warning(prof) is None
    assert TrialSpec().duration_warning(prof) is None
    assert TrialSpec(duration_s=5.5 * 3600).duration_warning(prof) == (
        'the trial (5.5 h: --duration-h) runs 3.50 h past the end of the profile (2.00 h): '
        'the reference holds its last value, 4.25 °C, for those hours')
    # the commands say it before they start: simulate here; run and chamber_bringup on their
    # final specs (after the params files: a plant_sim.duration_s of one counts too)
    f = tmp_path / 'p.csv'
    f.write_text('time_s,temperature_c\n0,5.0\n600,5.5\n')
    assert main(['simulate', '--profile', str(f), '--duration-h', '0.5', '--json']) == 0
    assert ('simulate: warning: the trial (0.5 h: --duration-h) runs 0.33 h past the end of '
            'the profile (0.17 h): the reference holds its last value, 5.50 °C'
            ) in capsys.readouterr().err
    from peltier_chamber.nodes import bringup
    args = bringup.build_parser().parse_args(['--profile', str(f), '--duration-h', '1'])
    specs = bringup.specs_from_args(args)
    assert specs[0].duration_s == 3600.0
    bringup.warn_duration(specs + specs, 'peltier-chamber run')     # one line per trial
    assert capsys.readouterr().err.splitlines() == [
        "peltier-chamber run: warning: the trial (1 h: --duration-h, or a params file's "
        'plant_sim.duration_s) runs 0.83 h past the end of the profile (0.17 h): the '
        'reference holds its last value, 5.50 °C, for those hours']
    pf = tmp_path / 'long.yaml'
    pf.write_text('/**/plant_sim:\n  ros__parameters:\n    duration_s: 1800.0\n')
    args = bringup.build_parser().parse_args(['--profile', str(f)])
    spec = bringup.apply_params_files(bringup.specs_from_args(args)[0], [str(pf)], set(), [])
    bringup.warn_duration([spec], 'chamber_bringup')
    assert capsys.readouterr().err.startswith(
        'chamber_bringup: warning: the trial (0.5 h: ')


def test_a_profile_beyond_the_chamber_is_said_before_the_trial():
    import numpy as np
    from peltier_chamber.core.plant.authority import chamber_authority
    from peltier_chamber.core.plant.physical_plant import load_plant_params
    from peltier_chamber.core.profiles import Profile
    t = np.array([0.0, 600.0, 1200.0])
    within = Profile(t, np.array([4.0, 8.0, 4.0]), 'within')
    frozen = Profile(t, np.array([4.0, -5.0, 4.0]), 'frozen')
    hot = Profile(t, np.array([20.0, 120.0, 20.0]), 'hot')
    assert TrialSpec().authority_warning(within) is None
    assert TrialSpec(plant='fopdt').authority_warning(within) is None
    # the physical plant's floor: the lowest air any duty holds (0.62 degC at 20 degC)
    lowest = chamber_authority(load_plant_params(), 20.0).lowest_c
    assert f'({lowest:.2f} °C)' in TrialSpec().authority_warning(frozen) and lowest < 1.0
    # Table 5: 20 + 0.5441 (20 - 34.67 - 20) = 1.136 degC, 20 + 0.5441 * 144.93 = 98.86 degC
    line = TrialSpec(plant='fopdt').authority_warning(frozen)
    assert line.startswith('the profile goes down to -5.00 °C, below the lowest air the '
                           'chamber holds (1.14 °C) at 20 °C ambient (fopdt plant)')
    assert 'above the highest (98.86 °C)' in TrialSpec(plant='fopdt').authority_warning(hot)
    # in a warmer lab the floor rises: 8 degC is beyond it at 35 degC
    assert 'below the lowest air' in TrialSpec(ambient_c=35.0).authority_warning(within)
    # on hardware the air loop keeps the face at 60 degC: a lower ceiling than the model's
    warm = Profile(t, np.array([20.0, 50.0, 20.0]), 'warm')
    ceiling = chamber_authority(load_plant_params(), 20.0, face_max_c=60.0).highest_c
    assert ceiling < 50.0 < chamber_authority(load_plant_params(), 20.0).highest_c
    assert TrialSpec().authority_warning(warm) is None
    assert f'above the highest ({ceiling:.2f} °C)' in TrialSpec(
        plant='hardware').authority_warning(warm)
    # an ambient the authority does not model (it accepts -30..50 degC): no line, no error
    assert TrialSpec(ambient_c=55.0).authority_warning(frozen) is None
