"""step-test --plant hardware refuses what the device would refuse, before opening the port."""
from peltier_chamber.cli import main


def test_a_hardware_step_past_the_device_face_limit_is_refused(tmp_path, capsys):
    out = tmp_path / 's.csv'
    assert main(['step-test', '--plant', 'hardware', '--port', '/dev/null', '--out',
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert 'about 165 °C' in err and '65 °C face limit' in err and not out.exists()
    assert main(['step-test', '--plant', 'hardware', '--port', '/dev/null', '--out', str(out),
                 '--amplitude', '0.3', '--watchdog-ms', '50']) == 2
    assert '--watchdog-ms 50: the device accepts 100-2000 ms' in capsys.readouterr().err
