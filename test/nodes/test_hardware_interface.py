"""hardware_interface against the virtual ESP32 (the firmware core on a pty): telemetry becomes
the sensor topics, duty reaches the device, the device's faults and watchdog take effect."""
import math
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from test.link.virtual_device import VirtualDevice
from test.nodes.graph_helpers import isolated_env

rclpy = pytest.importorskip('rclpy')
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Temperature  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from peltier_chamber.nodes.common import DATA_QOS  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402

OK = TransitionCallbackReturn.SUCCESS
from peltier_chamber.nodes.hardware_interface import HardwareInterface  # noqa: E402



@pytest.fixture
def device():
    """The virtual ESP32 in real time."""
    dev = VirtualDevice()
    yield dev.proc, dev.pty
    dev.close()


@pytest.fixture
def fast_device():
    """The virtual ESP32 with device time 20x faster than wall time."""
    dev = VirtualDevice('--speed', '20', '--period-ms', '1')
    yield dev.proc, dev.pty
    dev.close()


@pytest.fixture
def graph(monkeypatch):
    for k, v in isolated_env(offset=83).items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    yield ctx, ex
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        ex.spin_once(timeout_sec=0.02)


def test_telemetry_duty_faults_and_watchdog_through_the_virtual_device(fast_device, graph):
    proc, pty = fast_device
    ctx, ex = graph
    # 20x: watchdog 5 s of device time = 0.25 s of wall time, heartbeat every 0.02 s of wall
    hw = HardwareInterface(context=ctx, namespace='/chamber', parameter_overrides=[
        Parameter('port', value=pty), Parameter('watchdog_ms', value=5000),
        Parameter('command_period_s', value=0.02)])
    tool = rclpy.create_node('tool', context=ctx)
    ex.add_node(hw)
    ex.add_node(tool)
    cells, airs = [], []
    tool.create_subscription(Temperature, '/chamber/cell_temperature',
                             lambda m: cells.append(m.temperature), DATA_QOS)
    tool.create_subscription(Temperature, '/chamber/air_temperature',
                             lambda m: airs.append(m.temperature), DATA_QOS)
    duty = tool.create_publisher(Float64, '/chamber/duty', DATA_QOS)
    try:
        assert hw.trigger_configure() == OK
        assert hw.device.type == 0x02                          # HELLO_ACK: version matched
        t_end = time.monotonic() + 0.4
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
        assert cells == []                                     # inactive: nothing published
        assert hw.trigger_activate() == OK
        spin_until(ex, lambda: len(cells) > 5, 5, 'telemetry as topics')
        assert abs(cells[-1] - 20.0) < 0.5 and abs(airs[-1] - 20.0) < 0.5
        # +50 % duty: after the 50 s dead time the virtual face (Table 5 heating model) rises
        # towards 20 + 144.93 * 0.5 degC with its 8.84 min time constant
        spin_until(ex, lambda: duty.get_subscription_count() > 0, 5, 'duty matched')
        duty.publish(Float64(data=0.5))
        spin_until(ex, lambda: cells[-1] > 22.0, 10, 'the face heating')
        t = hw.last_telemetry
        assert t.duty_applied == 0.5 and t.faults == 0
        # a dead NTC: the device zeroes the PWM and flags it; the host publishes NaN
        proc.stdin.write('nan\n')
        proc.stdin.flush()
        spin_until(ex, lambda: math.isnan(cells[-1]), 5, 'the NaN face reading')
        spin_until(ex, lambda: hw.last_telemetry.duty_applied == 0.0, 5, 'zero duty')
        assert hw.last_telemetry.faults & (1 << 4)             # sensor fault
        proc.stdin.write('model\n')
        proc.stdin.flush()
        # deactivate: zero duty, disabled; then silence: the device's watchdog holds zero
        assert hw.trigger_deactivate() == OK
        n = len(cells)
        t_end = time.monotonic() + 0.4
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.02)
        assert len(cells) == n                                 # nothing published inactive
        assert hw.trigger_cleanup() == OK
    finally:
        hw.destroy_node()
        tool.destroy_node()
    # telemetry slower than the controllers' sample time is refused at configure, by name
    slow = HardwareInterface(context=ctx, namespace='/chamber', parameter_overrides=[
        Parameter('port', value=pty), Parameter('telemetry_period_ms', value=2000)])
    try:
        assert slow.trigger_configure() != OK
        assert 'telemetry_period_ms 2000' in slow.diag.message and slow.link is None
    finally:
        slow.destroy_node()


def test_bringup_runs_the_cascade_on_the_virtual_device(device, tmp_path, monkeypatch):
    """chamber_bringup --plant hardware --bag: the loops close over the serial link on the
    device's clock, and the trial is recorded with its trial.json."""
    import json
    import signal
    from peltier_chamber.recording.bag import read_messages
    from test.nodes.graph_helpers import start, write_profile
    proc, pty = device
    env = isolated_env(offset=84)
    prof = write_profile(tmp_path / 'p.csv', [(0, 30.0), (3600, 30.0)])
    bag = tmp_path / 'bag'
    bringup = start(['-m', 'peltier_chamber.nodes.bringup_main', '--plant', 'hardware',
                     '--port', pty, '--profile', prof, '--bag', str(bag)], env)
    for k, v in env.items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    tool = rclpy.create_node('tool', context=ctx)
    ex.add_node(tool)
    duties = []
    tool.create_subscription(Float64, '/chamber/duty', lambda m: duties.append(m.data), DATA_QOS)
    try:
        spin_until(ex, lambda: len(duties) > 5, 30, 'duty from face_loop over the hardware link')
        assert all(math.isfinite(d) and -1 <= d <= 1 for d in duties)
        spin_until(ex, lambda: max(duties) > 0.05, 20, 'heating towards 30 degC')
    finally:
        tool.destroy_node()
        rclpy.try_shutdown(context=ctx)
        bringup.send_signal(signal.SIGINT)
        out, err = bringup.communicate(timeout=20)
    assert bringup.returncode == 0, err[-2000:]
    info = json.loads((bag / 'trial.json').read_text())
    assert info['plant'] == 'hardware' and info['port'] == pty
    got = {}
    for topic, t_ns, msg in read_messages(bag):
        got.setdefault(topic, []).append(t_ns)
    # every sample of the device's clock is in the bag: /clock, air, face, reference, duty
    n = len(got['/clock'])
    assert n >= 6
    for topic in ('/chamber/air_temperature', '/chamber/cell_temperature', '/chamber/reference'):
        assert abs(len(got[topic]) - n) <= 1, (topic, len(got[topic]), n)
    assert len(got['/chamber/duty']) >= n - 2
    assert np.all(np.diff(got['/clock']) > 0)


SPEED = 30          # device time / wall time: a 10 ms stall of either process on a loaded
                    # machine is 0.3 s of device time, inside the sampler's +-0.25 s and jitter
HOLD_C = 14.0       # ambient 20 degC: cooling, steady duty -0.32


def test_end_to_end_hold_lose_the_link_and_resume_without_a_duty_step(tmp_path, monkeypatch):
    """hardware_interface + reference player + both loops against the virtual ESP32 running 30x
    faster than real time (Table 5 plant, starting at its steady state for HOLD_C): hold it
    for 11 device-minutes; unplug: ERROR within 2 s, the device zeroes the duty (watchdog);
    plug back: samples and commands resume within 5 s, the duty restarts from the zero the
    device applied (no step), and the hold is regained."""
    from diagnostic_msgs.msg import DiagnosticArray
    from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber, make_executor
    from peltier_chamber.nodes.common import from_stamp
    from test.nodes.graph_helpers import write_profile
    for k, v in isolated_env(offset=85).items():
        if k.startswith('ROS_'):
            monkeypatch.setenv(k, v)
    link = tmp_path / 'ttyESP32'
    dev = VirtualDevice('--speed', str(SPEED), '--period-ms', '1', '--link', str(link),
                        '--air0', str(HOLD_C))
    prof = write_profile(tmp_path / 'p.csv', [(0, HOLD_C), (21600, HOLD_C)])
    # device time runs 30x: watchdog 6 s of device time = 0.2 s of wall time, and the wall-time
    # heartbeat every 0.01 s (0.3 s of device time)
    spec = ChamberSpec(profile=prof, plant='hardware', port=str(link), extra={
        'hardware_interface': {'watchdog_ms': 6000, 'command_period_s': 0.01,
                               'telemetry_period_ms': 500}}).resolved()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = make_executor(ctx)
    chamber = tool = None
    air, duty, diag = [], [], []       # (chamber time, value); duty at the last air sample time
    try:
        chamber = InProcessChamber(spec, ctx)
        for n in chamber.nodes:
            ex.add_node(n)
        hw = next(n for n in chamber.nodes if n.get_name() == 'hardware_interface')
        face_loop = next(n for n in chamber.nodes if n.get_name() == 'face_loop')
        tool = rclpy.create_node('tool', context=ctx)
        ex.add_node(tool)
        tool.create_subscription(Temperature, '/chamber/air_temperature', lambda m: air.append(
            (from_stamp(m.header.stamp), m.temperature)), DATA_QOS)
        tool.create_subscription(Float64, '/chamber/duty', lambda m: duty.append(
            (air[-1][0] if air else math.nan, m.data)), DATA_QOS)
        tool.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diag.extend(
            (time.monotonic(), s.level, s.message) for s in m.status
            if s.name == '/chamber/hardware_interface'), 10)

        def spin_until(pred, timeout_s, what):
            deadline = time.monotonic() + timeout_s
            while not pred():
                assert time.monotonic() < deadline, f'timed out waiting for {what}'
                ex.spin_once(timeout_sec=0.01)

        spin_until(lambda: len(air) > 0, 30, 'the first sample')
        t0 = air[0][0]
        spin_until(lambda: air[-1][0] >= t0 + 660, 120, '11 minutes of device time')
        # --- the hold: a sample every second of device time (a few ms of scheduling delay of
        # the device process are hundreds of ms of device time at 30x), the air within
        # 0.2 degC of the setpoint. The controllers start from zero duty in a steady state that
        # needs -0.32: the offline cascade on the Table 5 plant from the same start deviates
        # by 0.155 degC in its first 11 minutes, and so does this one.
        hold = [(t, v) for t, v in air if t <= t0 + 660]
        dt = np.diff([t for t, _ in hold])[1:]       # the first sample starts the grid
        assert len(hold) >= 650 and abs(np.median(dt) - 1.0) < 0.02
        # the sampler takes the frame nearest each grid point (+-0.25 s at 2 Hz telemetry):
        # a late frame shifts one sample, not the grid
        assert dt.min() > 0.5 and dt.max() < 1.5
        assert all(abs(v - HOLD_C) < 0.2 for _, v in hold)
        d_before = duty[-1][1]
        assert -0.75 < d_before < -0.3                     # cooling
        # --- unplug: ERROR on /diagnostics within 2 s, the device holds zero duty
        n_air = len(air)
        dev.send('unplug')
        t_unplug = time.monotonic()
        spin_until(lambda: any(lvl == b'\x02' and t >= t_unplug for t, lvl, _ in diag), 5,
                   'an ERROR diagnostic')
        t_error = next(t for t, lvl, _ in diag if lvl == b'\x02' and t >= t_unplug)
        assert t_error - t_unplug < 2.0
        spin_until(lambda: time.monotonic() > t_unplug + 1.5, 5, 'the outage')
        st = dev.status()
        assert st['duty'] == 0.0 and st['faults'] & 1       # zero duty by the watchdog
        assert len(air) <= n_air + 2                       # nothing published without a link
        # --- plug back: samples and commands within 5 s
        n_air, n_duty = len(air), len(duty)
        dev.send('plug')
        t_plug = time.monotonic()
        spin_until(lambda: len(air) > n_air + 2 and len(duty) > n_duty + 2, 5,
                   'samples and duty after the link returned')
        t_resume = time.monotonic()
        assert t_resume - t_plug < 5.0
        t_back = air[n_air][0]
        assert t_back - air[n_air - 1][0] > 30              # the gap shows in chamber time
        spin_until(lambda: air[-1][0] >= t_back + 600, 60, '10 more minutes of device time')
        after = [d for t, d in duty[n_duty:]]
        # no duty step: the command restarts at the zero the device applied and moves by the
        # law's own small increments, not back to the old command
        assert abs(after[0]) < 0.02
        assert max(abs(b - a) for a, b in zip(after[:60], after[1:61])) < 0.02
        print(f'e2e: hold max |err| {max(abs(v - HOLD_C) for _, v in hold):.3f} degC over '
              f'{hold[-1][0] - hold[0][0]:.0f} s; ERROR after {t_error - t_unplug:.3f} s; '
              f'resumed {t_resume - t_plug:.3f} s after plug; gap {t_back - air[n_air - 1][0]:.0f}'
              f' s; duty before {d_before:.3f}, first after {after[0]:.4f}, largest step '
              f'{max(abs(b - a) for a, b in zip(after[:60], after[1:61])):.4f}')
        assert face_loop.loop.resumes == 1
        # the hold is kept through the outage and regained
        assert all(abs(v - HOLD_C) < 0.5 for t, v in air if t >= t_back)
        assert abs(air[-1][1] - HOLD_C) < 0.3
        assert dev.status()['faults'] & 1 == 0              # the watchdog is fed again
        assert hw.chamber_clock.reboots == 0
    finally:
        if tool is not None:
            tool.destroy_node()
        if chamber is not None:
            chamber.destroy()
        rclpy.try_shutdown(context=ctx)
        dev.close()
