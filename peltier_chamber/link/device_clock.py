"""Chamber time from the device's clock (pure Python, no rclpy).

The ESP32 stamps telemetry with a 32-bit millisecond counter (``device_time_ms``, PROTOCOL.md).
The host turns it into *chamber time*, a float of seconds that never goes back, on which the
whole graph runs (``hardware_interface`` publishes it as ``/clock``): the samples, the reference
and the recorded bag are then on the clock of the chamber itself, also when the device runs
faster than real time (the virtual ESP32) and across a lost link.

* The counter wraps every 49.7 days: deltas are taken modulo 2**32.
* Across a lost link the device kept counting, so chamber time continues on the device's count:
  the time the link was down shows as a gap (the loops re-initialise on it).
* A counter that went back (the device rebooted) cannot be told from a wrap by its value alone;
  a backward step of more than half the range is read as a reboot, and chamber time continues
  from its last value plus the host's wall time since the last telemetry.
"""
from __future__ import annotations

WRAP_MS = 1 << 32


class DeviceClock:
    def __init__(self) -> None:
        self.t_s: float | None = None           # chamber time of the last telemetry
        self._last_ms: int | None = None
        self._last_wall_s = 0.0
        self.reboots = 0

    def observe(self, device_ms: int, wall_s: float) -> float:
        """Chamber time, s, of a telemetry frame stamped ``device_ms``, received at ``wall_s``
        (any monotonic host clock)."""
        if self._last_ms is None:
            self.t_s = device_ms / 1000.0
        else:
            delta = (device_ms - self._last_ms) % WRAP_MS
            if delta < WRAP_MS // 2:
                self.t_s += delta / 1000.0
            else:                                  # the counter went back: a reboot
                self.reboots += 1
                self.t_s += max(wall_s - self._last_wall_s, 0.001)
        self._last_ms = device_ms
        self._last_wall_s = wall_s
        return self.t_s


class Sampler:
    """One sample per ``period_s`` (the controllers' sample time) on a grid anchored at the
    first sample: a telemetry frame is taken when it is within ``tolerance_s`` of the next grid
    point (half the telemetry period: the frame nearest to it), and the grid then moves on by
    whole periods, so the sample spacing stays the period, whatever the phase of the telemetry
    against round seconds; telemetry in between (the device sends it faster) is not
    published as samples, and a period without telemetry is skipped, not caught up."""

    def __init__(self, period_s: float, tolerance_s: float = 0.0) -> None:
        if not period_s > 0:
            raise ValueError(f'sample period {period_s!r} s: must be > 0')
        if not 0 <= tolerance_s < period_s / 2:
            raise ValueError(f'sample tolerance {tolerance_s!r} s: must be in [0, period/2)')
        self.period_s = period_s
        self.tolerance_s = tolerance_s
        self._next_s: float | None = None

    def due(self, t_s: float) -> bool:
        if self._next_s is None:
            self._next_s = t_s + self.period_s
            return True
        if t_s < self._next_s - self.tolerance_s - 1e-9:
            return False
        passed = int((t_s + self.tolerance_s - self._next_s) / self.period_s + 1e-9) + 1
        self._next_s += passed * self.period_s
        return True


class DeviceTimeline:
    """Chamber time and sampling of a device's telemetry in one: ``sample_time`` of each frame
    is its chamber time when the frame is a sample, else None. The sampler takes the frame
    nearest each grid point: half a telemetry period either side."""

    def __init__(self, period_s: float, telemetry_period_ms: float) -> None:
        self.clock = DeviceClock()
        self.sampler = Sampler(period_s, min(telemetry_period_ms / 2000.0, 0.49 * period_s))

    def sample_time(self, device_ms: int, wall_s: float) -> float | None:
        t_s = self.clock.observe(device_ms, wall_s)
        return t_s if self.sampler.due(t_s) else None
