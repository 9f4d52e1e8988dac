"""The firmware's fail-safes through the serial link, on the virtual ESP32 in lockstep (device
time advances only when the test says so, so nothing here depends on the machine's load), and
the virtual ESP32's plant read from config/models.yaml."""
import math
import re

import pytest
import yaml

from peltier_chamber.link import protocol as p
from peltier_chamber.link.transport import LinkError, SerialLink
from test.link.virtual_device import FIRMWARE, VirtualDevice

MODELS = FIRMWARE.parent / 'config' / 'models.yaml'


def wait_for(pred, what, timeout_s=10.0):
    """Wait for a reply already sent (the link's reader thread); the timeout only catches a
    broken test."""
    import time
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.001)


SAFE = dict(watchdog_ms=500, face_min_c=-18.0, face_max_c=65.0, air_min_c=-10.0, air_max_c=60.0,
            dead_time_ms=200, telemetry_period_ms=100)


def test_the_virtual_plant_is_config_models_yaml():
    """build/plant_model.h is generated from config/models.yaml by the firmware build: each
    constant equals the YAML value in SI units (minutes * 60)."""
    import subprocess
    subprocess.run(['make', '-s', '-C', str(FIRMWARE), 'virtual'], check=True)
    text = (FIRMWARE / 'build' / 'plant_model.h').read_text()
    got = {name: eval(expr) for name, expr in  # noqa: S307 - numbers written by our generator
           re.findall(r'#define (PLANT_\w+) \(([-0-9.e]+ \* [0-9.]+)\)', text)}
    m = yaml.safe_load(MODELS.read_text())['/**']['ros__parameters']['models']
    want = {}
    for key, model in (('HEAT', 'G_Dh'), ('COOL', 'G_Dc')):
        want[f'PLANT_OMEGA_{key}'] = m[model]['gain']
        want[f'PLANT_TAU_{key}_S'] = m[model]['tau_min'] * 60
        want[f'PLANT_L_{key}_S'] = m[model]['dead_time_min'] * 60
    want['PLANT_GAMMA'] = m['G_T']['gain']
    want['PLANT_TAU_AIR_S'] = m['G_T']['tau_min'] * 60
    want['PLANT_L_AIR_S'] = m['G_T']['dead_time_min'] * 60
    assert got == pytest.approx(want, rel=1e-15)
    assert got['PLANT_OMEGA_HEAT'] == 144.93 and got['PLANT_TAU_AIR_S'] == pytest.approx(1611.0)


def test_the_generator_refuses_a_bad_models_file(tmp_path):
    import subprocess
    import sys
    bad = tmp_path / 'models.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    models:\n      G_T: {gain: 0.5, tau_min: -1, '
                   'dead_time_min: 1}\n')
    r = subprocess.run([sys.executable, str(FIRMWARE / 'tools' / 'gen_plant_model.py'), str(bad),
                        str(tmp_path / 'h.h')], capture_output=True, text=True)
    assert r.returncode != 0 and 'models.G_Dh.gain: a number is required' in r.stderr
    assert not (tmp_path / 'h.h').exists()


@pytest.fixture
def lockstep():
    dev = VirtualDevice('--period-ms', '100', lockstep=True)
    link = SerialLink(dev.pty)
    yield dev, link
    link.close()
    dev.close()


def test_a_refused_configuration_is_reported_by_name(lockstep):
    dev, link = lockstep
    for field, value, reason in (('watchdog_ms', 30000, 'watchdog_ms outside 100-2000 ms'),
                                 ('watchdog_ms', 50, 'watchdog_ms outside 100-2000 ms'),
                                 ('dead_time_ms', 0, 'dead_time_ms outside 100-10000 ms'),
                                 ('face_max_c', 165.0, 'face limits empty or outside what the '
                                  'face sensors can read'),
                                 ('air_min_c', -60.0, 'air limits empty or outside'),
                                 ('telemetry_period_ms', 5000, 'telemetry_period_ms outside')):
        with pytest.raises(LinkError, match=f'refused the configuration: {reason}'):
            link.start(**{**SAFE, field: value})
    assert link.start(**SAFE).type == p.HELLO_ACK


def test_only_commands_feed_the_watchdog_and_a_new_hello_stops_the_pwm(lockstep):
    dev, link = lockstep
    link.start(**SAFE)
    link.send(p.COMMAND, p.pack_command(0.5, True))
    dev.step(100, link.commands_sent)
    assert dev.status() == {'t_s': 0.1, 'duty': 0.5, 'faults': 0, 'air_c': 20.0, 'commands': 1}
    # heartbeats every 100 ms of device time, no command: zero after the 500 ms watchdog, at
    # the first 100 ms control tick past it (the command was stamped at t = 0)
    duty = []
    for _ in range(7):
        link.send(p.HEARTBEAT, p.pack_heartbeat(0))
        dev.step(100)
        duty.append(dev.status()['duty'])
    assert duty == [0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
    assert dev.status()['faults'] & 1                     # watchdog
    link.send(p.COMMAND, p.pack_command(-0.3, True))
    dev.step(300, link.commands_sent)                     # through the 200 ms dead time
    assert dev.status()['duty'] == -0.3
    # a HELLO of another version mid-session: zero at the next tick, 'no handshake'
    link.send(p.HELLO, p.pack_hello(2))
    dev.step(100)
    st = dev.status()
    assert st['duty'] == 0.0 and p.fault_names(st['faults'])[-1] == 'no handshake'
    link.send(p.COMMAND, p.pack_command(-0.3, True))
    dev.step(100, link.commands_sent)
    wait_for(lambda: link.nacks > 0, 'the NACK')
    assert dev.status()['duty'] == 0.0 and link.last_nack == 'protocol version mismatch'


def test_a_failed_or_unreadable_sensor_zeroes_the_duty(lockstep):
    dev, link = lockstep
    link.start(**{**SAFE, 'watchdog_ms': 2000})
    link.send(p.COMMAND, p.pack_command(0.4, True))
    dev.step(100, link.commands_sent)
    assert dev.status()['duty'] == 0.4
    dev.send('airnan')                                   # the air sensor stops answering
    dev.step(100)
    st = dev.status()
    assert st['duty'] == 0.0 and 'sensor failed' in p.fault_names(st['faults'])
    dev.send('model')
    dev.step(100)
    assert dev.status()['duty'] == 0.4
    # a face at 80 degC is past what the NTC divider can read (about 69.8 degC): no reading
    dev.send('face 80')
    dev.step(100)
    st = dev.status()
    assert st['duty'] == 0.0 and p.fault_names(st['faults']) == ['sensor failed']
    last = []

    def telemetry_now():
        while not link.frames.empty():
            f = link.frames.get()
            if f.type == p.TELEMETRY:
                last.append(p.Telemetry.unpack(f.data))
        return last and last[-1].device_time_ms == dev.t_ms
    wait_for(telemetry_now, 'the telemetry of this tick')
    assert math.isnan(last[-1].face_c[0]) and last[-1].duty_applied == 0.0
    dev.send('face 66')                                  # readable, past the 65 degC limit
    dev.step(100)
    assert p.fault_names(dev.status()['faults']) == ['face over-temperature']
