"""Chamber time from the device's 32-bit millisecond counter, and the controllers' sampling."""
import pytest

from peltier_chamber.link.device_clock import WRAP_MS, DeviceClock, Sampler


def test_chamber_time_follows_the_device_count_across_the_49_day_wrap():
    c = DeviceClock()
    assert c.observe(WRAP_MS - 1500, 0.0) == (WRAP_MS - 1500) / 1000
    assert c.observe(WRAP_MS - 500, 1.0) == (WRAP_MS - 500) / 1000
    assert c.observe(500, 2.0) == pytest.approx((WRAP_MS + 500) / 1000, abs=1e-6)   # wrapped
    assert c.reboots == 0


def test_a_lost_link_shows_as_the_device_time_that_passed_and_a_reboot_as_wall_time():
    c = DeviceClock()
    c.observe(10_000, 100.0)
    c.observe(11_000, 101.0)
    # the link was down for 90 s of device time (the device kept counting)
    assert c.observe(101_000, 103.0) == pytest.approx(101.0)
    # the device rebooted: its count restarted; chamber time goes on by the host's 4 s
    assert c.observe(200, 107.0) == pytest.approx(105.0)
    assert c.reboots == 1
    assert c.observe(1200, 108.0) == pytest.approx(106.0)


def test_one_sample_per_period_whatever_the_telemetry_rate_and_phase():
    s = Sampler(1.0)
    times = [k * 0.1 for k in range(0, 51)]           # 10 Hz telemetry, 5 s
    assert [round(t, 1) for t in times if s.due(t)] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    # 2 Hz telemetry whose phase sits on the round seconds, with 60 ms of jitter: the grid is
    # anchored at the first sample and takes the frame nearest each point (tolerance 0.25 s),
    # so the spacing stays 1 s (a round-second rule would alternate 0.5 and 1.5 s)
    s = Sampler(1.0, 0.25)
    jitter = [0.0, 0.05, 0.0, 0.06, 0.01, 0.0, 0.04, 0.0, 0.06, 0.02]
    times = [0.98 + 0.5 * k + j for k, j in enumerate(jitter)]
    due = [t for t in times if s.due(t)]
    assert len(due) == 5
    assert all(0.9 < b - a < 1.1 for a, b in zip(due, due[1:]))
    s = Sampler(1.0, 0.25)
    late = [0.3, 0.8, 1.25, 1.7, 2.05, 3.4, 3.9, 4.0]  # jittered telemetry, one period lost
    assert [t for t in late if s.due(t)] == [0.3, 1.25, 2.05, 3.4]
    with pytest.raises(ValueError, match='must be > 0'):
        Sampler(0.0)
    with pytest.raises(ValueError, match='tolerance'):
        Sampler(1.0, 0.6)
