"""``step-test --plant hardware`` against the virtual ESP32 (the firmware core on the Table 5
plant of config/models.yaml): the identification experiment through the serial link, in
lockstep (device time advances one sample once the sample's command has arrived, so the result
does not depend on the machine's load), recovers the model the device runs; and a short
real-time smoke test: a link lost mid-test through the CLI keeps what was recorded."""
import subprocess
import sys
import time

import pytest

from peltier_chamber.link.device_plant import DevicePlant
from test.link.virtual_device import FIRMWARE, VirtualDevice

REPO = FIRMWARE.parent


def test_hardware_step_test_in_lockstep_recovers_the_devices_table5_model():
    from peltier_chamber.core.tuning.identification import identify_step_test, step_test_on_plant
    dev = VirtualDevice('--period-ms', '100', lockstep=True)
    steps = []

    def advance(commands_sent):
        # telemetry every 100 ms; the first frame (t = 0.1 s) anchors the 1-s sample grid
        dev.step(100 if not steps else 1000, commands_sent)
        steps.append(dev.t_ms)
    plant = DevicePlant(dev.pty, watchdog_ms=2000, on_wait=advance)
    try:
        # 0 -> +25 %: the face peaks at 20 + 0.25 * 144.93 = 56 degC, inside the 65 degC limit
        t, duty, face, air = step_test_on_plant(plant, duty_from=0.0, duty_to=0.25, settle_s=0,
                                                pre_s=300, record_s=7200)
    finally:
        plant.close()
        dev.close()
    assert t.size == 7500 and steps[:3] == [100, 1100, 2100] and steps[-1] == 7500 * 1000 + 100
    assert plant.chamber_time_s == pytest.approx(7500.1)
    fits = identify_step_test(t, duty, face, air)
    g_d = fits['G_D']['least-squares'].model
    g_t = fits['G_T']['least-squares'].model
    print(f'lockstep step test: G_D {g_d.gain:.3f} / {g_d.tau_s / 60:.3f} min / '
          f'{g_d.dead_time_s / 60:.3f} min; G_T {g_t.gain:.4f} / {g_t.tau_s / 60:.3f} min / '
          f'{g_t.dead_time_s / 60:.3f} min')
    # Table 5 (config/models.yaml): G_Dh 144.93, 8.84 min, 0.83 min; G_T 0.5441, 26.85 min,
    # 1.17 min. Lockstep makes the record the same on every run (measured 144.927 / 8.839 /
    # 0.830, 0.5441 / 26.852 / 1.162): what is left is the device's 100-ms plant step, its
    # 0.01 degC resolution and the fit on 1-s samples.
    assert g_d.gain == pytest.approx(144.93, rel=0.002)
    assert g_d.tau_s / 60 == pytest.approx(8.84, rel=0.005)
    assert abs(g_d.dead_time_s - 0.83 * 60) < 1.5
    assert g_t.gain == pytest.approx(0.5441, rel=0.002)
    assert g_t.tau_s / 60 == pytest.approx(26.85, rel=0.005)
    assert abs(g_t.dead_time_s - 1.17 * 60) < 1.5

def test_a_link_lost_mid_test_is_reported_and_keeps_the_rows_recorded(tmp_path):
    """Real time (5x, the 2-s watchdog is 0.4 s of wall time, commands every 0.1 s): the CLI
    through a device that is unplugged once the first rows are written."""
    link = tmp_path / 'ttyESP32'
    out = tmp_path / 'step.csv'
    dev = VirtualDevice('--speed', '5', '--link', str(link))
    try:
        proc = subprocess.Popen([sys.executable, '-m', 'peltier_chamber', 'step-test', '--plant',
                                 'hardware', '--port', str(link), '--out', str(out),
                                 '--settle-h', '0', '--record-h', '2', '--watchdog-ms', '2000',
                                 '--amplitude', '0.3'],
                                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        deadline = time.monotonic() + 60
        while not (out.exists() and len(out.read_text().splitlines()) >= 2 + 5):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, 'no rows recorded'
            time.sleep(0.05)
        n_rows = len(out.read_text().splitlines())
        t_unplug = time.monotonic()
        dev.send('unplug')
        _, err = proc.communicate(timeout=60)
        elapsed = time.monotonic() - t_unplug
    finally:
        dev.close()
    assert proc.returncode == 2 and 'link lost' in err, err
    assert 'Traceback' not in err
    assert elapsed < 10                                     # the link loss is seen at once
    rows = out.read_text().splitlines()
    assert rows[1] == 'time_s,duty,face_c,air_c'
    assert len(rows) >= n_rows                              # nothing recorded is lost
    assert rows[2].startswith('0.0,-0.3000,')               # the paper's - -> + experiment
