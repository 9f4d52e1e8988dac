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
  timeout (a duty that does not arrive is replaced by 0: at once when this sample's face
  reading dropped out, so that the face loop has nothing to compute; after ``duty_timeout_s``
  when no node publishes it any more; after ``stall_timeout_s`` while its node is there, so that a slow node
  or a loaded machine only slows the trial and never changes it) and pacing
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
import struct
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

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
                 stall_timeout_s: float = 60.0, spike_c: float = 10.0) -> None:
        if samples is not None and samples < 1:
            raise ConfigError(f'LockstepPlant.samples = {samples!r}: must be >= 1 (or None)')
        self.sim = sim
        self.samples = samples
        self.set_real_time_factor(real_time_factor)
        self.duty_timeout_s = duty_timeout_s
        self.stall_timeout_s = stall_timeout_s
        self._no_face = False               # this sample's face reading dropped out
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

    def tick(self, now_s: float, duty_publisher=None) -> Outcome:
        """Called often: applies 0 when the duty is overdue, publishes a paced sample when due.
        ``duty_publisher()`` tells whether a node still publishes the duty (None: none does)."""
        if self.phase is not Phase.RUNNING:
            return Outcome()
        if self.awaiting and self._overdue(now_s - self._sent_s, duty_publisher):
            self.duty_timeouts += 1
            return self._advance(0.0, now_s, timed_out=True)
        if self._due_s is not None and now_s >= self._due_s:
            self._due_s = None
            return Outcome(readings=self._emit(now_s))
        return Outcome()

    def _overdue(self, waited_s: float, duty_publisher) -> bool:
        if self._no_face:           # the face reading dropped out: the face loop, triggered by
            return True             # it, computes no duty for this sample
        if waited_s <= self.duty_timeout_s:
            return False
        if waited_s > self.stall_timeout_s or duty_publisher is None:
            return True
        return not duty_publisher()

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
        self._no_face = r.face_c is None
        self.awaiting = True
        self._sent_s = now_s
        return r


# --- the plant's state: start state of a resume, running state of a restartable plant_sim ------
# (docs/resume.md). A plant's state is every number, flag and delay line of the plant object
# (its parameters are not: the receiving plant is built from the same trial parameters), so a
# plant restored from it steps exactly as the original would (bit for bit).

STATE_VERSION = 1
_RECORD = struct.Struct('<qdd')          # the duty journal: sample, applied duty, UTC time


def plant_state(plant) -> dict:
    """The JSON-able state of ``plant`` (:func:`restore_plant_state` puts it back)."""
    values = {}
    for name, v in vars(plant).items():
        if name == 'params':
            continue
        if isinstance(v, deque):
            values[name] = {'deque': [float(x) for x in v], 'maxlen': v.maxlen}
        elif isinstance(v, (bool, np.bool_)):
            values[name] = bool(v)
        elif isinstance(v, (int, np.integer)):
            values[name] = int(v)
        elif isinstance(v, (float, np.floating)):
            values[name] = float(v)
        else:
            raise ConfigError(f'plant_state: {type(plant).__name__}.{name} is a '
                              f'{type(v).__name__}: not a state this file format holds')
    return {'class': type(plant).__name__, 'values': values}


def restore_plant_state(plant, state: dict) -> None:
    """Put ``state`` (:func:`plant_state`) into ``plant``, a plant of the same class and
    parameters; refused (:class:`ConfigError`) for another class or a missing value."""
    if state.get('class') != type(plant).__name__:
        raise ConfigError(f'plant state of a {state.get("class")!r}: this plant is a '
                          f'{type(plant).__name__!r} (another --plant than the trial\'s?)')
    mine = {k for k in vars(plant) if k != 'params'}
    values = state.get('values', {})
    if set(values) != mine:
        raise ConfigError(f'plant state: {sorted(mine ^ set(values))} differ from the '
                          f'{type(plant).__name__} of this software')
    for name, v in values.items():
        if isinstance(v, dict):
            v = deque((float(x) for x in v['deque']), maxlen=v['maxlen'])
        setattr(plant, name, v)


def restart_gap_samples(dt_s: float, real_time_factor: float, down_s: float) -> int:
    """Samples a restarted ``plant_sim`` skips (at zero duty) after the last sample it
    published: the chamber time that passed while it was down at the trial's pace (``down_s``
    of wall time x ``real_time_factor`` F; F = 0, as fast as possible, has no pace), and at
    least 3: more than the loops' two-sample gap rule, so every loop re-initialises bumplessly.

    >>> restart_gap_samples(1.0, 0.0, 12.0), restart_gap_samples(1.0, 100.0, 12.0)
    (3, 1200)
    """
    paced = math.ceil(max(down_s, 0.0) * real_time_factor / dt_s) if real_time_factor > 0 \
        else 0
    return max(3, int(paced))


@dataclass
class StartState:
    """What a plant state file says (:func:`read_state_file`): the plant's state at sample
    ``sample``; ``kind`` 'start' (a resume's: continue exactly there) or 'running' (written by
    a running ``plant_sim``, whose journal ``duties`` of the samples ``sample``, ``sample`` + 1,
    ... follow; ``wall_time_s``: UTC time of the newest entry)."""

    kind: str
    sample: int
    plant: dict
    duties: list
    wall_time_s: float
    path: str = ''


def _write_json_atomic(path, data: dict) -> None:
    import json
    import os
    tmp = f'{path}.tmp'
    with open(tmp, 'w') as f:
        f.write(json.dumps(data) + '\n')
    os.replace(tmp, path)


def write_start_state(path, sample: int, plant, wall_time_s: float, **extra) -> None:
    """A resume's start state: ``plant_sim`` (parameter ``state_file``) continues at ``sample``
    with this plant's state, no gap."""
    import os
    _write_json_atomic(path, {'state_version': STATE_VERSION, 'kind': 'start',
                              'sample': int(sample), 'wall_time_s': float(wall_time_s),
                              'plant': plant_state(plant), **extra})
    try:
        os.unlink(f'{path}.duties')
    except FileNotFoundError:
        pass


def read_state_file(path) -> StartState:
    """The state file at ``path`` and its duty journal (a record cut by a kill is ignored);
    :class:`ConfigError` naming the file when it is not one."""
    import json
    try:
        data = json.loads(open(path).read())
        version = data['state_version']
        kind, sample, plant = data['kind'], int(data['sample']), data['plant']
        wall = float(data.get('wall_time_s', math.nan))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f'state_file {path}: not a plant state file ({exc})') from None
    if version != STATE_VERSION or kind not in ('start', 'running'):
        raise ConfigError(f'state_file {path}: state_version {version!r}, kind {kind!r}: '
                          f'this software reads version {STATE_VERSION}, start or running')
    duties = []
    if kind == 'running':
        try:
            raw = open(f'{path}.duties', 'rb').read()
        except FileNotFoundError:
            raw = b''
        n = len(raw) // _RECORD.size
        for k, duty, w in _RECORD.iter_unpack(raw[:n * _RECORD.size]):
            if k == sample + len(duties):        # consecutive from the snapshot on
                duties.append(duty)
                wall = w
            elif k >= sample:
                break
    return StartState(kind, sample, plant, duties, wall, str(path))


class StateJournal:
    """The running state of a ``plant_sim`` in its state file: a snapshot of the plant (JSON,
    replaced atomically) every ``every`` samples and, between snapshots, each applied duty
    appended to ``<file>.duties`` (24 bytes, unbuffered: a killed process loses nothing the
    kernel has). :func:`read_state_file` + :func:`resume_sim` rebuild the plant exactly at the
    sample after the last duty applied."""

    def __init__(self, path, every: int = 256) -> None:
        import os
        self.path = str(path)
        self.every = every
        self._fd = os.open(f'{self.path}.duties', os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def snapshot(self, sim: ChamberSim, wall_time_s: float) -> None:
        import os
        _write_json_atomic(self.path, {'state_version': STATE_VERSION, 'kind': 'running',
                                       'sample': int(sim.k), 'wall_time_s': float(wall_time_s),
                                       'plant': plant_state(sim.plant)})
        os.ftruncate(self._fd, 0)       # a kill in between: the reader skips older records

    def applied(self, sim: ChamberSim, duty: float, wall_time_s: float) -> None:
        """Duty ``duty`` was applied for sample ``sim.k - 1`` (the sim is at ``sim.k``)."""
        import os
        if sim.k % self.every == 0:
            self.snapshot(sim, wall_time_s)
        else:
            os.write(self._fd, _RECORD.pack(sim.k - 1, float(duty), wall_time_s))

    def close(self) -> None:
        import os
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def resume_sim(sim: ChamberSim, state: StartState, *, real_time_factor: float = 0.0,
               now_wall_s: float = math.nan) -> tuple[int, int]:
    """Put ``sim`` where ``state`` says the trial continues; returns (the sample it continues
    at, the gap: samples skipped at zero duty). A 'start' state (a resume): at its sample, no
    gap. A 'running' state (a restarted ``plant_sim``): the journal's duties replayed from the
    snapshot (the plant exactly as it was after the last duty applied, at sample k_j), then
    :func:`restart_gap_samples` samples at zero duty: the sensors' noise restarts from the
    seed in both cases."""
    restore_plant_state(sim.plant, state.plant)
    sim.k = state.sample
    gap = 0
    if state.kind == 'running':
        for duty in state.duties:
            sim.apply(duty)
        down = now_wall_s - state.wall_time_s if math.isfinite(now_wall_s) and \
            math.isfinite(state.wall_time_s) else 0.0
        gap = restart_gap_samples(sim.dt_s, real_time_factor, down)
        for _ in range(gap):
            sim.apply(0.0)
    return sim.k, gap
