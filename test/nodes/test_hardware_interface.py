"""hardware_interface against the virtual ESP32 (the firmware core on a pty): telemetry becomes
the sensor topics, duty reaches the device, the device's faults and watchdog take effect."""
import math
import subprocess
import time
from pathlib import Path

import pytest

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

FIRMWARE = Path(__file__).resolve().parents[2] / 'firmware'


@pytest.fixture
def device():
    subprocess.run(['make', '-s', '-C', str(FIRMWARE), 'virtual'], check=True)
    proc = subprocess.Popen([str(FIRMWARE / 'build' / 'virtual_esp32')], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().split()
    assert line[0] == 'PTY'
    yield proc, line[1]
    proc.stdin.close()
    proc.terminate()
    proc.wait(5)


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


def test_telemetry_duty_faults_and_watchdog_through_the_virtual_device(device, graph):
    proc, pty = device
    ctx, ex = graph
    hw = HardwareInterface(context=ctx, namespace='/chamber',
                           parameter_overrides=[Parameter('port', value=pty)])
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
        # +50 % duty: the virtual face settles towards 20 + 60 * 0.5 = 50 degC (tau 20 s)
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


def test_bringup_runs_the_cascade_on_the_virtual_device(device, tmp_path, monkeypatch):
    """chamber_bringup --plant hardware: the loops close over the serial link in wall time."""
    import signal
    from test.nodes.graph_helpers import start, write_profile
    proc, pty = device
    env = isolated_env(offset=84)
    prof = write_profile(tmp_path / 'p.csv', [(0, 30.0), (3600, 30.0)])
    bringup = start(['-m', 'peltier_chamber.nodes.bringup_main', '--plant', 'hardware',
                     '--port', pty, '--profile', prof], env)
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
