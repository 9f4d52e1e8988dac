"""The chamber's ESP32 as a plant for open-loop experiments (pure Python, no rclpy).

``DevicePlant`` has the interface of the simulated plants that
:func:`~peltier_chamber.core.tuning.identification.step_test_on_plant` drives (``params.dt_s``,
``face_c``, ``air_c``, ``step(duty)``), so ``peltier-chamber step-test --plant hardware`` runs
the paper's identification experiment on the real chamber through the same code as on the
simulated one. ``step(duty)`` commands the duty and returns at the next sample of chamber time
(:mod:`~peltier_chamber.link.device_clock`), repeating the command every ``heartbeat_s`` of wall
time so the device's watchdog stays fed. A fault the firmware reports once the experiment drives
the bridge (an interlock, a failed sensor) stops it with :class:`DeviceFault` naming the flags;
the device then holds zero duty.

A lockstep simulator of the device (the virtual ESP32's ``--lockstep``) advances device time
only when told: ``on_wait(commands_sent)`` is called each time the plant starts waiting for a
sample (once at start, then once the command of each step is written), with the link's count of
COMMAND frames, so it can let the device advance to the next sample once that command arrived.
"""
from __future__ import annotations

import math
import queue
import time
from types import SimpleNamespace

from collections.abc import Callable

from ..core.control.duty import check_duty
from ..core.errors import PeltierChamberError
from . import protocol as p
from .device_clock import DeviceTimeline
from .protocol import fault_names
from .transport import LinkError, SerialLink

# flags that stop an experiment (dead time is a normal pause at a reversal): watchdog, the
# interlocks, a failed sensor, a failed board, a lost handshake
STOP_FLAGS = 0b1_1001_1111


class DeviceFault(PeltierChamberError, RuntimeError):
    """The firmware stopped the experiment (interlock, sensor): zero duty."""


class DevicePlant:
    def __init__(self, port: str, *, dt_s: float = 1.0, baud: int = 115200,
                 watchdog_ms: int = 500, telemetry_period_ms: int = 100,
                 face_limits_c: tuple = (-18.0, 65.0), air_limits_c: tuple = (-10.0, 60.0),
                 dead_time_ms: int = 200, heartbeat_s: float = 0.1,
                 timeout_s: float = 5.0,
                 on_wait: Callable[[int], None] | None = None) -> None:
        self.params = SimpleNamespace(dt_s=dt_s)
        self.port = port
        self._heartbeat_s = heartbeat_s
        self._timeout_s = timeout_s
        self._timeline = DeviceTimeline(dt_s, telemetry_period_ms)
        self._driving = False
        self._on_wait = on_wait
        self.face_c = math.nan
        self.air_c = math.nan
        self.chamber_time_s = math.nan
        self.telemetry: p.Telemetry | None = None
        self.link = SerialLink(port, baud)
        try:
            self.link.start(watchdog_ms=watchdog_ms, face_min_c=face_limits_c[0],
                            face_max_c=face_limits_c[1], air_min_c=air_limits_c[0],
                            air_max_c=air_limits_c[1], dead_time_ms=dead_time_ms,
                            telemetry_period_ms=telemetry_period_ms)
            if on_wait is not None:
                on_wait(self.link.commands_sent)
            self._await_sample(None)
        except BaseException:
            self.link.close()
            raise

    def _await_sample(self, duty: float | None) -> None:
        """Read telemetry until the next sample; keep commanding ``duty`` meanwhile."""
        last_sent = -math.inf
        deadline = time.monotonic() + self._timeout_s
        while True:
            now = time.monotonic()
            try:
                if duty is not None and now - last_sent >= self._heartbeat_s:
                    self.link.send(p.COMMAND, p.pack_command(duty, True))
                    if last_sent == -math.inf and self._on_wait is not None:
                        self._on_wait(self.link.commands_sent)
                    last_sent = now
                if not self.link.alive:
                    raise LinkError(self.link.error)
            except LinkError as exc:
                raise LinkError(f'link lost at {self.chamber_time_s:.0f} s of chamber time '
                                f'({exc}); the device zeroes the duty (watchdog)') from None
            if now > deadline:
                raise LinkError(f'{self.port}: no telemetry within {self._timeout_s} s')
            try:
                f = self.link.frames.get(timeout=min(self._heartbeat_s, 0.05))
            except queue.Empty:
                continue
            if f.type != p.TELEMETRY:
                continue
            t = p.Telemetry.unpack(f.data)
            t_s = self._timeline.sample_time(t.device_time_ms, now)
            self.telemetry = t
            if self._driving and t.faults & STOP_FLAGS:
                raise DeviceFault(f'{self.port}: the device reports {fault_names(t.faults)} '
                                  f'(flags 0x{t.faults:04x}); it holds zero duty')
            if duty is not None and t.duty_applied == duty and not t.faults & STOP_FLAGS:
                self._driving = True     # faults count from the first clean applied command
            if t_s is not None:
                self.chamber_time_s = t_s
                self.face_c = t.face_c[0] if t.face_c else math.nan
                self.air_c = t.air_c[0] if t.air_c else math.nan
                return

    def step(self, duty: float) -> None:
        """Apply ``duty`` until the next sample (``params.dt_s`` of chamber time)."""
        _, why = check_duty(duty)
        if why:        # an experiment's duty is programmed: a bad one is a bug, not a fault
            raise ValueError(f'DevicePlant.step: {why}; an experiment needs a finite duty in '
                             '[-1, 1]')
        self._await_sample(round(duty, 4))

    def close(self) -> None:
        """Zero duty, disabled, then close the port."""
        try:
            if self.link.alive:
                self.link.send(p.COMMAND, p.pack_command(0.0, False))
        finally:
            self.link.close()
