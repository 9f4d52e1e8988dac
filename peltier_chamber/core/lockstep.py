"""The simulated chamber in lockstep: the core of the ``plant_sim`` node and of the engine's loop.

:class:`LockstepPlant` wraps a :class:`~peltier_chamber.core.chamber_sim.ChamberSim` with what a
sample cycle needs beyond the physics (``docs/node_graph.md``, "Simulated time"):

* the cycle: sample k is read (:meth:`LockstepPlant.readings`), then the duty of sample k is
  applied for one sample (:meth:`LockstepPlant.apply`), which advances to sample k + 1;
* the duty policy (:func:`~peltier_chamber.core.control.duty.check_duty`): a non-finite duty
  counts as 0, the rest is clipped, and each change is counted;
* injected sensor faults (``Fault``): a sensor reading NaN, stuck at its last value, dropping out
  (no reading), or spiking (``spike_c`` added to one reading);
* the node's wall-clock policies, with the wall time passed in (no clock is read here): the duty
  timeout (a duty that does not arrive within ``duty_timeout_s`` is replaced by 0) and pacing
  (with a real-time factor F > 0, sample k is not due before k dt / F of wall time from the
  start).

>>> from peltier_chamber.core.chamber_sim import ChamberSim
>>> lp = LockstepPlant(ChamberSim('fopdt', ambient_c=20.0, initial_air_c=20.0), samples=2)
>>> r = lp.begin(now_s=0.0)
>>> r.sample.k, lp.phase.value
(0, 'running')
>>> out = lp.receive_duty(float('nan'), now_s=0.01)
>>> out.applied_duty, lp.bad_duties, out.readings.sample.k
(0.0, 1, 1)
>>> lp.receive_duty(0.5, now_s=0.02).completed, lp.phase.value
(True, 'complete')
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from .chamber_sim import ChamberSim, Sample
from .control.duty import check_duty, safe_duty
from .errors import ConfigError


class Phase(Enum):
    WAITING = 'waiting'
    RUNNING = 'running'
    COMPLETE = 'complete'


class Fault(Enum):
    NONE = 'none'
    NAN = 'nan'
    STUCK = 'stuck'
    DROPOUT = 'dropout'
    SPIKE = 'spike'

    @classmethod
    def parse(cls, name: str, what: str) -> 'Fault':
        try:
            return cls(name)
        except ValueError:
            raise ConfigError(f'{what} = {name!r}: must be one of '
                              f'{tuple(f.value for f in cls)}') from None


FAULTS = tuple(f.value for f in Fault)


@dataclass(frozen=True)
class Readings:
    """What the sensors report for one sample: ``air_c`` / ``face_c`` are None for a sensor that
    dropped out; ``sample`` holds the true values."""

    sample: Sample
    air_c: float | None
    face_c: float | None


@dataclass(frozen=True)
class Outcome:
    """What a call of the cycle did: the duty applied (None: nothing applied), the next
    readings to publish (None: not yet due, or the trial is complete), whether the trial has
    just completed, and whether the duty timed out."""

    applied_duty: float | None = None
    readings: Readings | None = None
    completed: bool = False
    timed_out: bool = False
    duty_note: str = ''


class LockstepPlant:
    """Lockstep cycle, duty policy, fault injection, timeout and pacing around a ChamberSim."""

    def __init__(self, sim: ChamberSim, *, samples: int | None = None,
                 real_time_factor: float = 0.0, duty_timeout_s: float = 2.0,
                 spike_c: float = 10.0) -> None:
        if samples is not None and samples < 1:
            raise ConfigError(f'LockstepPlant.samples = {samples!r}: must be >= 1 (or None)')
        self.sim = sim
        self.samples = samples
        self.set_real_time_factor(real_time_factor)
        self.duty_timeout_s = duty_timeout_s
        self.spike_c = spike_c
        self.faults = {'air': Fault.NONE, 'face': Fault.NONE}
        self._last = {'air': math.nan, 'face': math.nan}
        self.phase = Phase.WAITING
        self.awaiting = False
        self.duty_timeouts = 0
        self.bad_duties = 0
        self._sent_s = 0.0
        self._due_s: float | None = None
        self._start_s: float | None = None

    # --- settings ---------------------------------------------------------------------------
    def set_fault(self, sensor: str, fault: str | Fault) -> None:
        if sensor not in self.faults:
            raise ConfigError(f'fault sensor {sensor!r}: one of {tuple(self.faults)}')
        self.faults[sensor] = fault if isinstance(fault, Fault) else Fault.parse(
            fault, f'fault_{sensor}')

    def set_real_time_factor(self, factor: float) -> None:
        if not (math.isfinite(factor) and factor >= 0):
            raise ConfigError(f'real_time_factor = {factor!r}: 0 (as fast as possible) or a '
                              'finite factor > 0')
        self.real_time_factor = factor
        self._start_s = None          # pace from the next sample on

    # --- the sample ---------------------------------------------------------------------------
    def readings(self) -> Readings:
        """Sample k as the sensors report it (call once per sample: the sensors draw noise)."""
        s = self.sim.sample()
        return Readings(s, self._reading('air', s.air_c), self._reading('face', s.face_c))

    def _reading(self, which: str, value: float) -> float | None:
        fault = self.faults[which]
        if fault is Fault.NONE:
            pass
        elif fault is Fault.NAN:
            value = math.nan
        elif fault is Fault.STUCK:
            if math.isfinite(self._last[which]):
                value = self._last[which]
        elif fault is Fault.DROPOUT:
            return None
        elif fault is Fault.SPIKE:
            value = value + self.spike_c
            self.faults[which] = Fault.NONE          # one reading
        self._last[which] = value
        return value

    def apply(self, duty: float) -> tuple[float, str]:
        """Hold ``duty`` (through the duty policy) for one sample; returns what was applied and
        why it differs from the command ('' when it does not)."""
        if self.sim.batch:                      # one duty per scenario
            self.sim.apply(safe_duty(duty))
            return duty, ''
        applied, note = check_duty(duty)
        if note:
            self.bad_duties += 1
        self.sim.apply(applied)
        return applied, note

    # --- the cycle (wall time passed in) ------------------------------------------------------
    def begin(self, now_s: float) -> Readings:
        """Start the trial: the readings of sample 0."""
        self.phase = Phase.RUNNING
        if self.real_time_factor > 0:          # sample k is due k dt / F after sample 0
            self._start_s = now_s - self.sim.t_s / self.real_time_factor
        return self._emit(now_s)

    def receive_duty(self, duty: float, now_s: float) -> Outcome:
        """The duty of the current sample arrived (ignored unless one is awaited)."""
        if self.phase is not Phase.RUNNING or not self.awaiting:
            return Outcome()
        return self._advance(duty, now_s, timed_out=False)

    def tick(self, now_s: float) -> Outcome:
        """Called often: applies 0 when the duty is overdue, publishes a paced sample when due."""
        if self.phase is not Phase.RUNNING:
            return Outcome()
        if self.awaiting and now_s - self._sent_s > self.duty_timeout_s:
            self.duty_timeouts += 1
            return self._advance(0.0, now_s, timed_out=True)
        if self._due_s is not None and now_s >= self._due_s:
            self._due_s = None
            return Outcome(readings=self._emit(now_s))
        return Outcome()

    def _advance(self, duty: float, now_s: float, timed_out: bool) -> Outcome:
        self.awaiting = False
        applied, note = self.apply(duty)
        if self.samples is not None and self.sim.k >= self.samples:
            self.phase = Phase.COMPLETE
            return Outcome(applied, None, True, timed_out, note)
        if self.real_time_factor > 0:
            t = self.sim.t_s
            if self._start_s is None:
                self._start_s = now_s - t / self.real_time_factor
            due = self._start_s + t / self.real_time_factor
            if now_s < due:
                self._due_s = due
                return Outcome(applied, None, False, timed_out, note)
        return Outcome(applied, self._emit(now_s), False, timed_out, note)

    def _emit(self, now_s: float) -> Readings:
        r = self.readings()
        self.awaiting = True
        self._sent_s = now_s
        return r
