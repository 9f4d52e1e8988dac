"""Parameter files: Table 8 / Table 6 sets load in seconds; bad files are refused by key."""
import pytest

from peltier_chamber.core.config import cascade_params, load_controller_sets, load_models
from peltier_chamber.core.errors import ConfigError


def test_table8_converted_from_minutes():
    p = cascade_params('optimized')
    assert p.air.tuning.ti_s == pytest.approx(8.02 * 60)
    assert p.air.tuning.kb_per_s == pytest.approx(0.60 / 60)
    assert p.face.cooling.td_s == pytest.approx(0.53 * 60)
    assert (p.air.face_min_c, p.air.face_max_c) == (-15.0, 165.0)
    assert p.face.heating_model.dead_time_s == pytest.approx(0.83 * 60)


def test_all_seven_sets_are_shipped():
    assert sorted(load_controller_sets()) == sorted(
        ['optimized', 'baseline-zn', 'baseline-cc', 'baseline-chr', 'baseline-amigo',
         'baseline-simc', 'baseline-mdpm'])


def write(tmp_path, text):
    f = tmp_path / 'c.yaml'
    f.write_text(text)
    return f


def test_missing_key_is_named(tmp_path):
    f = write(tmp_path, '/**:\n  ros__parameters:\n    models:\n      G_T: {gain: 1, tau_min: 2}\n')
    with pytest.raises(ConfigError, match=r'c.yaml: missing key models.G_T.dead_time_min'):
        load_models(f)


def test_bad_value_is_named(tmp_path):
    f = write(tmp_path, '/**:\n  ros__parameters:\n    models:\n'
                        '      G_T: {gain: 1, tau_min: -2, dead_time_min: 1}\n'
                        '      G_Dh: {gain: 1, tau_min: 2, dead_time_min: 1}\n'
                        '      G_Dc: {gain: 1, tau_min: 2, dead_time_min: 1}\n')
    with pytest.raises(ConfigError, match=r'models.G_T: FopdtModel.tau_s = -120.0'):
        load_models(f)


def test_unknown_set_lists_the_available_ones():
    with pytest.raises(ConfigError, match=r"unknown controller set 'fast'.*optimized"):
        cascade_params('fast')


def test_wrong_type_and_unknown_key(tmp_path):
    f = write(tmp_path, '/**:\n  ros__parameters:\n    models:\n'
                        '      G_T: {gain: "big", tau_min: 2, dead_time_min: 1}\n')
    with pytest.raises(ConfigError, match=r"models.G_T.gain = 'big': must be a finite number"):
        load_models(f)
    f = write(tmp_path, '/**:\n  ros__parameters:\n    models:\n'
                        '      G_T: {gain: 1, tau_s: 2, dead_time_min: 1}\n')
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['tau_s'\]"):
        load_models(f)
