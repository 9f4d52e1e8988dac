"""hardware_interface against the virtual ESP32 (the firmware core on a pty): telemetry becomes
the sensor topics, duty reaches the device, the device's faults and watchdog take effect. The
device runs in lockstep (device time advances only when the test says so, so the results do
not depend on the machine's load), except one short real-time smoke test (chamber_bringup)."""
import math
import time

import numpy as np
import pytest

from test.link.virtual_device import VirtualDevice
from test.nodes.graph_helpers import spin_until

rclpy = pytest.importorskip('rclpy')
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Temperature  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402

from peltier_chamber.nodes.hardware_interface import HardwareInterface  # noqa: E402
from peltier_chamber.nodes.topics import DATA_QOS, from_stamp  # noqa: E402

OK = TransitionCallbackReturn.SUCCESS


@pytest.fixture
def device():
    """The virtual ESP32 in real time (the smoke test)."""
    dev = VirtualDevice()
    yield dev.proc, dev.pty
    dev.close()


@pytest.fixture
def lockstep_device():
    """The virtual ESP32 in lockstep: device time advances only by the test's steps."""
    dev = VirtualDevice('--period-ms', '100', lockstep=True)
    yield dev
    dev.close()


@pytest.fixture
def graph(ros_env):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    yield ctx, ex
    rclpy.try_shutdown(context=ctx)


def advance(ex, dev, hw, ms):
    """Lockstep: once every command the node has written has reached the device, advance
    device time by ``ms`` and wait until the node has taken in the telemetry of that time."""
    commands = hw.link.commands_sent if hw.link is not None else 0
    t = dev.step(ms, commands, spin=lambda: ex.spin_once(timeout_sec=0))
    if hw.link is not None:
        spin_until(ex, lambda: hw.last_telemetry is not None
                   and hw.last_telemetry.device_time_ms == t, 10, f'the telemetry of {t} ms')
    return t


def face_fopdt(t_s, duty, t_on_s, ambient=20.0):
    """Table 5's heating face model (config/models.yaml: 144.93 degC per unit duty, 8.84 min,
    0.83 min dead time) after a duty step at t_on_s from the ambient steady state."""
    lag = t_s - t_on_s - 0.83 * 60
    return ambient if lag <= 0 else ambient + 144.93 * duty * (1 - math.exp(-lag / (8.84 * 60)))


def test_telemetry_duty_faults_freshness_and_cleanup_in_lockstep(lockstep_device, graph):
    dev = lockstep_device
    ctx, ex = graph
    hw = HardwareInterface(context=ctx, namespace='/chamber', parameter_overrides=[
        Parameter('port', value=dev.pty), Parameter('watchdog_ms', value=2000)])
    tool = rclpy.create_node('tool', context=ctx)
    ex.add_node(hw)
    ex.add_node(tool)
    cells, airs = [], []
    tool.create_subscription(Temperature, '/chamber/cell_temperature', lambda m: cells.append(
        (from_stamp(m.header.stamp), m.temperature)), DATA_QOS)
    tool.create_subscription(Temperature, '/chamber/air_temperature',
                             lambda m: airs.append(m.temperature), DATA_QOS)
    duty = tool.create_publisher(Float64, '/chamber/duty', DATA_QOS)
    base = (len(list(hw.publishers)), len(list(hw.subscriptions)), len(list(hw.timers)))
    try:
        assert hw.trigger_configure() == OK
        assert hw.device.type == 0x02                          # HELLO_ACK: version matched
        made = (len(list(hw.publishers)), len(list(hw.subscriptions)), len(list(hw.timers)))
        advance(ex, dev, hw, 100)
        assert cells == []                                     # inactive: nothing published
        assert hw.trigger_activate() == OK
        spin_until(ex, lambda: duty.get_subscription_count() > 0, 5, 'duty matched')
        # the first frame taken (0.2 s) anchors the 1-s sample grid: each later step of 1000 ms
        # ends on a sample
        advance(ex, dev, hw, 100)
        spin_until(ex, lambda: len(cells) == 1 and len(airs) == 1, 5, 'the first sample')
        assert cells[0] == (0.2, 20.0) and airs == [20.0]      # the Table 5 plant at ambient
        # +50 % duty, published each sample as a controller does: the virtual face follows
        # Table 5's heating model (dead time 49.8 s, 8.84 min) to 0.05 degC
        t_on = None
        for k in range(90):
            n = hw.duties_forwarded
            duty.publish(Float64(data=0.5))
            spin_until(ex, lambda: hw.duties_forwarded == n + 1, 5, 'the duty forwarded')
            t_on = dev.t_ms / 1000 if t_on is None else t_on
            advance(ex, dev, hw, 1000)
        spin_until(ex, lambda: len(cells) == 91, 5, 'the samples')
        t = hw.last_telemetry
        assert t.duty_applied == 0.5 and t.faults == 0
        t_last, face_last = cells[-1]
        want = face_fopdt(t_last, 0.5, t_on)
        print(f'lockstep face at {t_last:.1f} s: {face_last:.2f} degC, Table 5 model '
              f'{want:.2f} degC')
        assert want > 23.0 and abs(face_last - want) < 0.05
        assert all(abs(b[0] - a[0] - 1.0) < 1e-9 for a, b in zip(cells, cells[1:]))
        # a dead NTC: the device zeroes the PWM and flags it; the host publishes NaN
        n = hw.duties_forwarded
        duty.publish(Float64(data=0.5))
        spin_until(ex, lambda: hw.duties_forwarded == n + 1, 5, 'the duty forwarded')
        dev.send('nan')
        advance(ex, dev, hw, 1000)
        spin_until(ex, lambda: math.isnan(cells[-1][1]), 5, 'the NaN face reading')
        assert hw.last_telemetry.duty_applied == 0.0 and hw.last_telemetry.faults & (1 << 4)
        dev.send('model')
        # a NaN duty from a broken controller reaches the device as 0 (the one duty policy)
        n = hw.duties_forwarded
        duty.publish(Float64(data=math.nan))
        spin_until(ex, lambda: hw.duties_forwarded == n + 1, 5, 'the duty forwarded')
        advance(ex, dev, hw, 1000)
        assert hw.last_telemetry.duty_applied == 0.0 and hw.last_telemetry.faults == 0
        # the controller goes silent: the node repeats the last duty for two sample periods of
        # chamber time, then commands zero (disabled) once and reports ERROR
        n = hw.duties_forwarded
        duty.publish(Float64(data=0.5))
        spin_until(ex, lambda: hw.duties_forwarded == n + 1, 5, 'the duty forwarded')
        advance(ex, dev, hw, 1000)
        advance(ex, dev, hw, 1000)
        assert hw.last_telemetry.duty_applied == 0.5 and not hw._stale_sent
        advance(ex, dev, hw, 1000)
        spin_until(ex, lambda: hw._stale_sent, 5, 'the stale duty stopped')
        assert 'no duty from the controller' in hw.diag.message
        advance(ex, dev, hw, 100)
        st = dev.status()
        assert st['duty'] == 0.0 and st['faults'] & (1 << 6)    # zero, disabled by the host
        # deactivate: nothing published; cleanup releases what configure made
        assert hw.trigger_deactivate() == OK
        n = len(cells)
        advance(ex, dev, hw, 1000)
        assert len(cells) == n
        assert hw.trigger_cleanup() == OK
        assert (len(list(hw.publishers)), len(list(hw.subscriptions)),
                len(list(hw.timers))) == base
        # a second configure makes the same entities once, not twice
        assert hw.trigger_configure() == OK
        assert (len(list(hw.publishers)), len(list(hw.subscriptions)),
                len(list(hw.timers))) == made
        assert hw.count_publishers('/chamber/cell_temperature') == 1
        assert hw.count_subscribers('/chamber/duty') == 1
        assert hw.trigger_cleanup() == OK
    finally:
        hw.destroy_node()
        tool.destroy_node()
    # telemetry slower than the controllers' sample time is refused at configure, by name
    slow = HardwareInterface(context=ctx, namespace='/chamber', parameter_overrides=[
        Parameter('port', value=dev.pty), Parameter('sample_period_s', value=0.05)])
    try:
        assert slow.trigger_configure() != OK
        assert 'telemetry_period_ms 100' in slow.diag.message and slow.link is None
    finally:
        slow.destroy_node()
    # a face limit the NTCs cannot read: the device refuses it and the node says why
    hot = HardwareInterface(context=ctx, namespace='/chamber', parameter_overrides=[
        Parameter('port', value=dev.pty), Parameter('face_max_c', value=165.0)])
    try:
        assert hot.trigger_configure() != OK
        assert ('refused the configuration: face limits empty or outside what the face '
                'sensors can read') in hot.diag.message and hot.link is None
    finally:
        hot.destroy_node()


def test_bringup_runs_the_cascade_on_the_virtual_device(device, tmp_path, ros_env):
    """chamber_bringup --plant hardware --bag: the loops close over the serial link on the
    device's clock, and the trial is recorded with its trial.json."""
    import json
    import signal
    from peltier_chamber.recording.bag import read_messages
    from test.nodes.graph_helpers import start, stop, write_profile
    proc, pty = device
    env = ros_env
    prof = write_profile(tmp_path / 'p.csv', [(0, 30.0), (3600, 30.0)])
    bag = tmp_path / 'bag'
    bringup = start(['-m', 'peltier_chamber.nodes.bringup_main', '--plant', 'hardware',
                     '--port', pty, '--profile', prof, '--bag', str(bag)], env)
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
        out, err = stop(bringup, signal.SIGINT)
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


HOLD_C = 14.0       # ambient 20 degC: cooling, steady duty -0.32


def test_end_to_end_hold_lose_the_link_and_resume_without_a_duty_step(tmp_path, ros_env):
    """hardware_interface + reference player + both loops against the virtual ESP32 in
    lockstep (Table 5 plant, starting at its steady state for HOLD_C; device time advances one
    sample once the duty of the last sample has reached the device): hold it for 11
    device-minutes; unplug: ERROR within 2 s of wall time, 60 s of device time pass and the
    device's watchdog zeroes the duty; plug back: samples and commands resume, the duty
    restarts from the zero the device applied (no step), and the hold is regained."""
    from diagnostic_msgs.msg import DiagnosticArray
    from peltier_chamber.nodes.bringup import ChamberSpec, InProcessChamber
    from peltier_chamber.nodes.common import make_executor
    from test.nodes.graph_helpers import write_profile
    link = tmp_path / 'ttyESP32'
    dev = VirtualDevice('--period-ms', '100', '--link', str(link), '--air0', str(HOLD_C),
                        lockstep=True)
    prof = write_profile(tmp_path / 'p.csv', [(0, HOLD_C), (21600, HOLD_C)])
    # lockstep: one command per sample reaches the device, so the watchdog must outlast a
    # sample (1 s); 2 s is the longest the firmware accepts
    spec = ChamberSpec(profile=prof, plant='hardware', port=str(link), extra={
        'hardware_interface': {'watchdog_ms': 2000}}).resolved()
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

        def sample(ms=1000):
            """Advance one sample; return when the duty of that sample has been forwarded."""
            n = hw.duties_forwarded
            advance(ex, dev, hw, ms)
            spin_until(ex, lambda: hw.duties_forwarded > n and len(duty) >= hw.duties_forwarded,
                       30, f'the duty of the sample at {dev.t_ms} ms')

        spin_until(ex, lambda: hw._active and hw.link is not None, 30, 'the chamber active')
        sample(100)                       # the first frame (0.1 s) anchors the sample grid
        while air[-1][0] < air[0][0] + 660:
            sample()
        t0 = air[0][0]
        # --- the hold: a sample every second of device time exactly (lockstep), the air within
        # 0.2 degC of the setpoint. The controllers start from zero duty in a steady state that
        # needs -0.32: the offline cascade on the Table 5 plant from the same start deviates
        # by 0.155 degC in its first 11 minutes, and so does this one.
        hold = [(t, v) for t, v in air if t <= t0 + 660]
        dt = np.diff([t for t, _ in hold])
        assert len(hold) == 661 and np.all(np.abs(dt - 1.0) < 1e-9)
        assert len(duty) == len(air)                          # one duty per sample
        assert all(abs(v - HOLD_C) < 0.2 for _, v in hold)
        d_before = duty[-1][1]
        assert -0.75 < d_before < -0.3                     # cooling
        # --- unplug: ERROR on /diagnostics within 2 s, nothing published; 59.9 s of device
        # time pass and the device's watchdog holds zero duty
        n_air = len(air)
        dev.step(0, hw.link.commands_sent)     # the last sample's duty has reached the device
        dev.send('unplug')
        t_unplug = time.monotonic()
        spin_until(ex, lambda: any(lvl == b'\x02' and t >= t_unplug for t, lvl, _ in diag), 5,
                   'an ERROR diagnostic')
        t_error = next(t for t, lvl, _ in diag if lvl == b'\x02' and t >= t_unplug)
        assert t_error - t_unplug < 2.0
        dev.step(59_900)
        st = dev.status()
        assert st['duty'] == 0.0 and st['faults'] & 1       # zero duty by the watchdog
        assert len(air) == n_air                           # nothing published without a link
        # --- plug back: the node reconnects (backoff of at most 2 s of wall time)
        n_duty = len(duty)
        dev.send('plug')
        t_plug = time.monotonic()
        spin_until(ex, lambda: hw.link is not None, 10, 'the reconnection')
        t_resume = time.monotonic()
        sample(100)                       # 60 s after the last sample: back on the grid
        while len(air) < n_air + 600:
            sample()
        t_back = air[n_air][0]
        assert t_back - air[n_air - 1][0] == pytest.approx(60.0)   # the gap in chamber time
        after = [d for t, d in duty[n_duty:]]
        # no duty step: the command restarts at the zero the device applied and moves by the
        # law's own small increments, not back to the old command
        assert abs(after[0]) < 0.02
        step = max(abs(b - a) for a, b in zip(after[:60], after[1:61]))
        assert step < 0.02
        print(f'e2e lockstep: hold max |err| {max(abs(v - HOLD_C) for _, v in hold):.3f} degC '
              f'over {hold[-1][0] - hold[0][0]:.0f} s; ERROR after {t_error - t_unplug:.3f} s; '
              f'reconnected {t_resume - t_plug:.3f} s after plug; gap '
              f'{t_back - air[n_air - 1][0]:.0f} s; duty before {d_before:.3f}, first after '
              f'{after[0]:.4f}, largest step {step:.4f}; after: max |err| '
              f'{max(abs(v - HOLD_C) for t, v in air if t >= t_back):.3f} degC')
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
