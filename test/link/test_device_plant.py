"""``step-test --plant hardware`` against the virtual ESP32 (the firmware core on the Table 5
plant, 200-300x faster than real time): the identification experiment through the serial link
recovers the model the device runs, and a link lost mid-test keeps what was recorded."""
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from test.link.virtual_device import VirtualDevice

REPO = VirtualDevice.__init__.__globals__['FIRMWARE'].parent


def step_test(port, out, *extra):
    return subprocess.run([sys.executable, '-m', 'peltier_chamber', 'step-test', '--plant',
                           'hardware', '--port', port, '--out', str(out), '--settle-h', '0',
                           '--watchdog-ms', '30000', '--heartbeat-s', '0.02', *extra],
                          cwd=REPO, capture_output=True, text=True, timeout=120)


def test_hardware_step_test_recovers_the_devices_table5_model(tmp_path):
    """At 200x a millisecond of scheduling delay of either process is 0.2 s of device time, so
    the sampling instants jitter by a few tenths of a second: the bounds allow for that."""
    link = tmp_path / 'ttyESP32'
    dev = VirtualDevice('--speed', '200', '--period-ms', '1', '--link', str(link))
    try:
        r = step_test(str(link), tmp_path / 'step.csv', '--duty-from', '0', '--duty-to', '0.5',
                      '--record-h', '2')
    finally:
        dev.close()
    assert r.returncode == 0, r.stderr
    data = np.loadtxt(tmp_path / 'step.csv', delimiter=',', skiprows=2)
    assert data.shape == (7500, 4)
    from peltier_chamber.core.tuning.identification import identify_step_test
    fits = identify_step_test(*data.T)
    g_d = fits['G_D']['least-squares'].model
    g_t = fits['G_T']['least-squares'].model
    print(f'hardware step test: G_D {g_d.gain:.2f} / {g_d.tau_s / 60:.2f} min / '
          f'{g_d.dead_time_s / 60:.2f} min; G_T {g_t.gain:.4f} / {g_t.tau_s / 60:.2f} min / '
          f'{g_t.dead_time_s / 60:.2f} min')
    # Table 5: G_Dh 144.93, 8.84 min, 0.83 min; G_T 0.5441, 26.85 min, 1.17 min
    assert g_d.gain == pytest.approx(144.93, rel=0.01)
    assert g_d.tau_s / 60 == pytest.approx(8.84, rel=0.03)
    assert abs(g_d.dead_time_s / 60 - 0.83) < 0.15
    assert g_t.gain == pytest.approx(0.5441, rel=0.01)
    assert g_t.tau_s / 60 == pytest.approx(26.85, rel=0.03)
    assert abs(g_t.dead_time_s / 60 - 1.17) < 0.15


def test_a_link_lost_mid_test_is_reported_and_keeps_the_rows_recorded(tmp_path):
    link = tmp_path / 'ttyESP32'
    dev = VirtualDevice('--speed', '300', '--period-ms', '1', '--link', str(link))
    threading.Timer(4.0, dev.send, args=('unplug',)).start()
    try:
        t0 = time.monotonic()
        r = step_test(str(link), tmp_path / 'step.csv', '--record-h', '2')
        elapsed = time.monotonic() - t0
    finally:
        dev.close()
    assert r.returncode == 2 and 'link lost' in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr
    assert elapsed < 15
    rows = (tmp_path / 'step.csv').read_text().splitlines()
    assert rows[1] == 'time_s,duty,face_c,air_c'
    assert len(rows) > 500                                  # about 4 s at 300x
    assert rows[2].startswith('0.0,-1.0000,')               # the paper's -1 -> +1 experiment
