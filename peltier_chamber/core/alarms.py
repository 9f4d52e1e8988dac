"""Alarms of a running trial: evaluated on the chamber's clock, recorded, and handed to the user.

A cold-chain trial runs unattended for weeks; a chamber that drifts off its trace at night has to
tell someone. :class:`AlarmMonitor` is the pure logic (no ROS, no wall clock): one
:meth:`AlarmMonitor.step` per chamber sample, with the sample's chamber time ``t_s``, returns the
:class:`AlarmEvent` s (``raise`` / ``clear``) of that sample. :class:`AlarmSink` writes every event
as a JSON line to ``alarms.jsonl`` and runs the user's ``--on-alarm`` command in a worker thread.
:func:`plot_alarm_timeline` draws a trial's alarms for the report. The user documentation is
``docs/live_view.md``.

Alarm kinds and their rules (every time in chamber seconds)
------------------------------------------------------------
Start blocking (``start_block_s``)
    A trial starts with the chamber at rest, at the room's temperature, not on its trace: the
    pull-down (full duty, the air several degrees off) is expected, not an alarm. As process
    controllers do ("alarm blocking" at power-up), the ``deviation`` and ``saturation`` alarms
    are armed on the first sample at which ``|air - reference| <= deviation_c -
    deviation_clear_band_c`` (the deviation's clear band), or ``start_block_s`` after the first
    sample if the air never gets there (the chamber cannot reach its trace: then it is an
    alarm, a hold later); 0: armed from the first sample. Before that they are not evaluated
    (their timers start at the arming). A pre-conditioned trial (``preconditioning`` true on
    the samples before its profile starts) blocks them the same way for as long as it
    pre-conditions: bringing the chamber onto the first reference is the pull-down, and the
    arming rule (and ``start_block_s``) begins at the profile's first sample. The other alarms
    are never blocked.
``deviation``
    ``|air - reference| > deviation_c`` on every sample for ``deviation_hold_s``: raised on the
    first sample at which the excursion has lasted ``deviation_hold_s`` (``t - t_start >=
    hold``, ``t_start`` the first sample above the threshold). Cleared on the first sample at
    which ``|air - reference| <= deviation_c - deviation_clear_band_c`` has held for
    ``clear_hold_s``. A sample with a non-finite air or reference is no evidence either way: it
    neither starts, breaks, nor completes an excursion or a recovery (the sensor fault alarm is
    the one that speaks for it).
``saturation``
    ``|duty| >= saturation_duty`` for ``saturation_hold_s`` (the actuator cannot do more: the
    trace asks more than the chamber can give); cleared when ``|duty| <= saturation_duty -
    saturation_clear_band`` has held for ``clear_hold_s``.
``sensor_fault``
    One alarm per source (``fault_flags`` maps a source, e.g. ``air_loop``, to its fault flag):
    raised when the flag has been set for ``fault_hold_s`` (0: on the first faulty sample),
    cleared when it has been clear for ``clear_hold_s``.
``link_loss``
    ``link_ok`` false: raised at once (the chamber's clock stops while the link is down, so a
    hold in chamber time would never elapse), cleared once ``link_ok`` has been true for
    ``clear_hold_s``.
``infeasible_ahead``
    The trace is infeasible ahead (an input flag from the planner, ``None`` when there is no
    plan): raised at once when set, cleared at once when reset (a plan is already a forecast:
    no hold or hysteresis is added to it). A deviation or saturation that began while it was
    set, and is raised while it still is, says so in its message: likely the trace asking more
    than the chamber can do (e.g. the fast pull-down after a loading excursion), not a chamber
    fault. One that began on a part the plan had not flagged gets the plain message.
``recording/<cause>``
    The recorder says the trial is not being recorded whole, or soon will not be; one alarm per
    cause (``recording_problems`` maps a cause to the recorder's own words, ``''`` when that
    cause is fine; None: no recorder), so a second cause is a new alarm: ``write`` (a write
    failed, e.g. the disk is full: the bag is closed, the trial runs on unrecorded), ``loss``
    (messages lost before the bag), ``held`` (messages dropped before the first ``/clock``),
    ``disk`` (the disk fills up before the trial has recorded the rest, within ``disk_warn_h``
    of wall time at the rate it writes, or under 256 MiB free), ``silent`` (the alarm node's
    own: no status from the recorder for ``stale_after_s`` of wall time). Raised at once (the
    chamber's clock is no measure of a disk), cleared at once when the recorder says that cause
    is fine again (``disk`` once space was freed; ``write``, ``loss`` and ``held`` stay: what is
    missing from the bag stays missing).

Examples
--------
>>> p = AlarmParams(deviation_c=1.0, deviation_hold_s=3.0, clear_hold_s=2.0, start_block_s=0)
>>> m = AlarmMonitor(p)
>>> [e.action for t in range(6) for e in m.step(float(t), 5.0, 6.5)]
['raise']
>>> m.active_ids()
['deviation']
"""
from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import threading
import time
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from .errors import ConfigError, require

_OWNER = 'AlarmParams'


class AlarmKind(str, Enum):
    DEVIATION = 'deviation'
    SATURATION = 'saturation'
    SENSOR_FAULT = 'sensor_fault'
    LINK_LOSS = 'link_loss'
    INFEASIBLE_AHEAD = 'infeasible_ahead'
    RECORDING = 'recording'


RAISE = 'raise'
CLEAR = 'clear'


def _finite_ge(v, lo: float) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) \
        and v >= lo


@dataclass(frozen=True)
class AlarmParams:
    """Thresholds and hold times of the alarms (temperatures in degC, times in chamber s).

    The defaults are meant for cold chain: a 1.0 degC deviation for 10 min (a refrigerated
    load's usual tolerance over a logger interval), full duty for 20 min, a sensor fault after
    5 s, a link loss at once; an alarm clears after 2 min back inside its band.

    Parameters
    ----------
    deviation_c : float
        Threshold on ``|air - reference|``, degC, > 0.
    deviation_hold_s : float
        How long the deviation must last before the alarm is raised, s, >= 0.
    deviation_clear_band_c : float
        Hysteresis: the deviation must fall to ``deviation_c - deviation_clear_band_c`` to
        clear, degC, in [0, deviation_c).
    saturation_duty : float
        ``|duty|`` at or above which the actuator counts as saturated, in (0, 1].
    saturation_hold_s : float
        How long saturation must last before the alarm is raised, s, >= 0.
    saturation_clear_band : float
        Hysteresis on ``|duty|`` for the clear, in [0, saturation_duty).
    fault_hold_s : float
        How long a sensor fault flag must stay set before the alarm is raised, s, >= 0.
    clear_hold_s : float
        How long a condition must stay inside its clear band before its alarm clears, s, >= 0.
    start_block_s : float
        Start blocking of the deviation and saturation alarms: at most this long after the
        first sample, s, >= 0 (0: none). Armed earlier, on the first sample inside the
        deviation's clear band. The default, 2 h, covers a pull-down from a 20 degC room to a
        chilled trace (47 min on the default simulated chamber, 60 min on the Table 5 model).
    """

    deviation_c: float = 1.0
    deviation_hold_s: float = 600.0
    deviation_clear_band_c: float = 0.2
    saturation_duty: float = 0.98
    saturation_hold_s: float = 1200.0
    saturation_clear_band: float = 0.05
    fault_hold_s: float = 5.0
    clear_hold_s: float = 120.0
    start_block_s: float = 7200.0

    def __post_init__(self) -> None:
        require(_finite_ge(self.deviation_c, 0.0) and self.deviation_c > 0, _OWNER,
                'deviation_c', self.deviation_c, 'a finite number > 0 (degC)')
        for name in ('deviation_hold_s', 'saturation_hold_s', 'fault_hold_s', 'clear_hold_s',
                     'start_block_s'):
            v = getattr(self, name)
            require(_finite_ge(v, 0.0), _OWNER, name, v, 'a finite number >= 0 (s)')
        require(_finite_ge(self.deviation_clear_band_c, 0.0)
                and self.deviation_clear_band_c < self.deviation_c, _OWNER,
                'deviation_clear_band_c', self.deviation_clear_band_c,
                f'in [0, deviation_c = {self.deviation_c}) (degC)')
        require(_finite_ge(self.saturation_duty, 0.0) and 0 < self.saturation_duty <= 1, _OWNER,
                'saturation_duty', self.saturation_duty, 'in (0, 1]')
        require(_finite_ge(self.saturation_clear_band, 0.0)
                and self.saturation_clear_band < self.saturation_duty, _OWNER,
                'saturation_clear_band', self.saturation_clear_band,
                f'in [0, saturation_duty = {self.saturation_duty})')

    @classmethod
    def from_minutes(cls, **kw) -> 'AlarmParams':
        """Options as a user gives them: ``*_hold_min`` keys in minutes, the rest as they are.

        >>> AlarmParams.from_minutes(deviation_hold_min=5).deviation_hold_s
        300.0
        """
        out = {}
        for k, v in kw.items():
            if k.endswith('_min'):
                if not _finite_ge(v, 0.0):
                    raise ConfigError(f'{_OWNER}.{k} = {v!r}: must be a finite number >= 0 (min)')
                out[k[:-4] + '_s'] = 60.0 * float(v)
            else:
                out[k] = v
        try:
            return cls(**out)
        except TypeError as exc:
            raise ConfigError(f'{_OWNER}: {exc}') from None


@dataclass(frozen=True)
class AlarmEvent:
    """One raise or clear of one alarm (``alarm_id`` = kind, or ``kind/source``).

    ``t_s`` is the chamber time of the sample that raised or cleared it, ``since_s`` the chamber
    time at which the condition began (raise) or the alarm was raised (clear), ``value`` the
    worst figure (deviation in degC, ``|duty|``) since the condition began: up to the raising
    sample at a raise, over the whole alarm at a clear."""

    kind: AlarmKind
    action: str
    t_s: float
    since_s: float
    message: str
    source: str = ''
    value: float | None = None
    namespace: str = ''

    @property
    def alarm_id(self) -> str:
        return f'{self.kind.value}/{self.source}' if self.source else self.kind.value

    def to_dict(self) -> dict:
        d = asdict(self)
        d['kind'] = self.kind.value
        d['alarm_id'] = self.alarm_id
        d['level'] = 'ERROR' if self.action == RAISE else 'OK'
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, allow_nan=False,
                          default=_json_default)

    @classmethod
    def from_dict(cls, d: Mapping) -> 'AlarmEvent':
        return cls(kind=AlarmKind(d['kind']), action=d['action'], t_s=float(d['t_s']),
                   since_s=float(d['since_s']), message=d.get('message', ''),
                   source=d.get('source', ''), value=d.get('value'),
                   namespace=d.get('namespace', ''))

    def env(self) -> dict[str, str]:
        """The event as ``ALARM_*`` environment variables for the ``--on-alarm`` command."""
        return {'ALARM_ID': self.alarm_id, 'ALARM_KIND': self.kind.value,
                'ALARM_ACTION': self.action, 'ALARM_T_S': repr(self.t_s),
                'ALARM_SINCE_S': repr(self.since_s), 'ALARM_MESSAGE': self.message,
                'ALARM_SOURCE': self.source, 'ALARM_NAMESPACE': self.namespace,
                'ALARM_VALUE': '' if self.value is None else repr(self.value),
                'ALARM_JSON': self.to_json()}


def _json_default(v):
    raise TypeError(f'not JSON serialisable: {v!r}')


@dataclass
class _Condition:
    """Debounced boolean: ``bad`` for ``hold_s`` raises, ``good`` for ``clear_s`` clears."""

    hold_s: float
    clear_s: float
    active: bool = False
    bad_since: float | None = None
    good_since: float | None = None
    raised_at: float = 0.0
    worst: float | None = None
    planned_at_start: bool = False      # the plan's infeasible flag when bad_since began

    def update(self, t_s: float, bad: bool | None, good: bool | None,
               value: float | None = None) -> tuple[str, float] | None:
        """``bad`` / ``good`` None: no evidence this sample (timers untouched). Returns
        (action, since_s) when the alarm changes."""
        if bad is None or good is None:
            return None
        if not self.active:
            self.good_since = None
            if not bad:
                self.bad_since = None
                return None
            if self.bad_since is None:
                self.bad_since, self.worst = t_s, None
            if value is not None and (self.worst is None or value > self.worst):
                self.worst = value
            if t_s - self.bad_since >= self.hold_s:
                self.active, self.raised_at = True, t_s
                return RAISE, self.bad_since
            return None
        if value is not None and (self.worst is None or value > self.worst):
            self.worst = value
        if not good:
            self.good_since = None
            return None
        if self.good_since is None:
            self.good_since = t_s
        if t_s - self.good_since >= self.clear_s:
            self.active, self.bad_since, self.good_since = False, None, None
            return CLEAR, self.raised_at
        return None


class AlarmMonitor:
    """The alarms of one chamber, stepped once per sample on the chamber's clock.

    Time must not go back (:class:`ConfigError` otherwise, naming ``t_s``); several calls at
    the same ``t_s`` are allowed (a link report between two samples)."""

    def __init__(self, params: AlarmParams | None = None, *, namespace: str = '') -> None:
        self.params = params or AlarmParams()
        self.namespace = namespace
        p = self.params
        self._deviation = _Condition(p.deviation_hold_s, p.clear_hold_s)
        self._saturation = _Condition(p.saturation_hold_s, p.clear_hold_s)
        self._link = _Condition(0.0, p.clear_hold_s)
        self._infeasible = _Condition(0.0, 0.0)
        self._recording: dict[str, _Condition] = {}
        self._faults: dict[str, _Condition] = {}
        self._active: dict[str, AlarmEvent] = {}
        self._t_s: float | None = None
        self._t_first: float | None = None
        self.armed_at_s: float | None = None    # chamber time the start blocking ended
        self.armed_in_band: bool | None = None  # by the air reaching the band (else the limit)

    @property
    def t_s(self) -> float | None:
        """Chamber time of the last step (None before the first)."""
        return self._t_s

    def active(self) -> list[AlarmEvent]:
        """The raise event of every alarm active now, in the order they were raised."""
        return list(self._active.values())

    def active_ids(self) -> list[str]:
        return list(self._active)

    def blocked(self) -> bool:
        """The deviation and saturation alarms are still in their start blocking."""
        return self.armed_at_s is None

    def arming_note(self) -> str:
        """One line on the start blocking, for a log: what it waits for, or how it ended."""
        p = self.params
        band = p.deviation_c - p.deviation_clear_band_c
        if self.armed_at_s is None:
            return (f'deviation and saturation alarms blocked until the air is first within '
                    f'{band:g} degC of its reference (at most {p.start_block_s / 60:g} min): '
                    f'the pull-down of a start from rest is no alarm')
        if self.armed_in_band:
            return (f'deviation and saturation alarms armed at t = {self.armed_at_s:.0f} s: '
                    f'the air is within {band:g} degC of its reference')
        return (f'deviation and saturation alarms armed at t = {self.armed_at_s:.0f} s: the air '
                f'has not come within {band:g} degC of its reference in '
                f'{p.start_block_s / 60:g} min')

    def _arm(self, t_s: float, dev: float | None) -> None:
        p = self.params
        if self._t_first is None:
            self._t_first = t_s
        if dev is not None and math.isfinite(dev) \
                and dev <= p.deviation_c - p.deviation_clear_band_c:
            self.armed_at_s, self.armed_in_band = t_s, True
        elif t_s - self._t_first >= p.start_block_s:
            self.armed_at_s, self.armed_in_band = t_s, False

    def step(self, t_s: float, reference_c: float | None = None, air_c: float | None = None,
             duty: float | None = None, fault_flags: Mapping[str, bool] | None = None,
             link_ok: bool | None = None, infeasible_ahead: bool | None = None,
             recording_problems: Mapping[str, str] | None = None,
             preconditioning: bool = False) -> list[AlarmEvent]:
        """Evaluate every alarm at chamber time ``t_s``; an input left None is not evaluated
        this call (its timers stand still). ``preconditioning``: this sample is before the
        profile of a pre-conditioned trial started (the deviation and saturation alarms are
        neither armed nor evaluated: see the start blocking). Returns the raise / clear events,
        in a fixed kind order (link, sensor faults by source, deviation, saturation,
        infeasible, recording by cause)."""
        if not (isinstance(t_s, (int, float)) and math.isfinite(t_s)):
            raise ConfigError(f'AlarmMonitor.step: t_s = {t_s!r}: must be a finite number (s)')
        if self._t_s is not None and t_s < self._t_s:
            raise ConfigError(f'AlarmMonitor.step: t_s = {t_s!r}: time went back from '
                              f'{self._t_s!r} s')
        self._t_s = float(t_s)
        p = self.params
        out: list[AlarmEvent] = []
        if link_ok is not None:
            self._apply(out, AlarmKind.LINK_LOSS, '', t_s,
                        self._link.update(t_s, not link_ok, bool(link_ok)), None,
                        'link to the chamber lost', 'link to the chamber restored')
        for source, flag in sorted((fault_flags or {}).items()):
            cond = self._faults.get(source)
            if cond is None:
                cond = self._faults[source] = _Condition(p.fault_hold_s, p.clear_hold_s)
            self._apply(out, AlarmKind.SENSOR_FAULT, source, t_s,
                        cond.update(t_s, bool(flag), not flag), None,
                        f'sensor fault reported by {source}', f'{source}: sensor fault cleared')
        if self.armed_at_s is None and not preconditioning:
            self._arm(float(t_s), None if reference_c is None or air_c is None
                      else abs(air_c - reference_c))
        # the plan's word on this part of the trace (this sample's flag, else the last one):
        # a deviation or saturation that began while it was set, and still is, may be the
        # trace's limit (the flag is set from infeasible_ahead_s before a segment to its end)
        planned = (bool(infeasible_ahead) if infeasible_ahead is not None
                   else self._infeasible.active)

        def why(cond: _Condition) -> str:
            if cond.bad_since == t_s:
                cond.planned_at_start = planned
            return ('; the plan has flagged the trace infeasible since this began (a part no '
                    'controller can follow, under way or due): likely the trace\'s limit'
                    if planned and cond.planned_at_start else '')
        armed = self.armed_at_s is not None and not preconditioning
        if armed and reference_c is not None and air_c is not None:
            dev = abs(air_c - reference_c)
            known = math.isfinite(dev)
            change = self._deviation.update(
                t_s, dev > p.deviation_c if known else None,
                dev <= p.deviation_c - p.deviation_clear_band_c if known else None,
                dev if known else None)
            self._apply(out, AlarmKind.DEVIATION, '', t_s, change, self._deviation.worst,
                        f'|air - reference| > {p.deviation_c:g} degC for '
                        f'{p.deviation_hold_s / 60:g} min (now {dev:.2f} degC)'
                        f'{why(self._deviation)}',
                        f'air back within {p.deviation_c - p.deviation_clear_band_c:g} degC of '
                        f'the reference for {p.clear_hold_s / 60:g} min')
        if armed and duty is not None:
            mag = abs(duty)
            known = math.isfinite(mag)
            change = self._saturation.update(
                t_s, mag >= p.saturation_duty if known else None,
                mag <= p.saturation_duty - p.saturation_clear_band if known else None,
                mag if known else None)
            self._apply(out, AlarmKind.SATURATION, '', t_s, change, self._saturation.worst,
                        f'actuator saturated (|duty| >= {p.saturation_duty:g}) for '
                        f'{p.saturation_hold_s / 60:g} min{why(self._saturation)}',
                        'actuator back inside its range')
        if infeasible_ahead is not None:
            self._apply(out, AlarmKind.INFEASIBLE_AHEAD, '', t_s,
                        self._infeasible.update(t_s, bool(infeasible_ahead),
                                                not infeasible_ahead), None,
                        'the trace is infeasible ahead', 'the trace is feasible again')
        for cause, problem in sorted((recording_problems or {}).items()):
            cond = self._recording.get(cause)
            if cond is None:
                cond = self._recording[cause] = _Condition(0.0, 0.0)
            self._apply(out, AlarmKind.RECORDING, cause, t_s,
                        cond.update(t_s, bool(problem), not problem), None,
                        f'recording: {problem}', f'recording: {cause} is fine again')
        return out

    def _apply(self, out, kind, source, t_s, change, value, raise_msg, clear_msg) -> None:
        if change is None:
            return
        action, since = change
        ev = AlarmEvent(kind=kind, action=action, t_s=float(t_s), since_s=float(since),
                        message=raise_msg if action == RAISE else clear_msg, source=source,
                        value=None if value is None else float(value), namespace=self.namespace)
        if action == RAISE:
            self._active[ev.alarm_id] = ev
        else:
            self._active.pop(ev.alarm_id, None)
        out.append(ev)


# --- the sink: alarms.jsonl and the user's command ------------------------------------------

@dataclass(frozen=True)
class OnAlarmCommand:
    """The user's ``--on-alarm`` command: an argument vector run without a shell.

    Parameters
    ----------
    argv : tuple of str
        Program and arguments (``shlex.split`` of the option); non-empty.
    timeout_s : float
        Time limit of one run, s, > 0: a command still running then is killed.
    min_interval_s : float
        Rate limit: at least this long (wall time) between the starts of two runs, s, >= 0.
        Events that come faster wait in a queue, in order; none is dropped unless more than
        ``max_queued`` are waiting (each is in ``alarms.jsonl`` anyway).
    max_queued : int
        Events that may wait for the command, >= 1.
    """

    argv: tuple[str, ...]
    timeout_s: float = 30.0
    min_interval_s: float = 60.0
    max_queued: int = 100

    def __post_init__(self) -> None:
        o = 'OnAlarmCommand'
        require(isinstance(self.argv, tuple) and len(self.argv) > 0
                and all(isinstance(a, str) for a in self.argv), o, 'argv', self.argv,
                'a non-empty tuple of strings (the program and its arguments)')
        require(_finite_ge(self.timeout_s, 0.0) and self.timeout_s > 0, o, 'timeout_s',
                self.timeout_s, 'a finite number > 0 (s)')
        require(_finite_ge(self.min_interval_s, 0.0), o, 'min_interval_s',
                self.min_interval_s, 'a finite number >= 0 (s)')
        require(isinstance(self.max_queued, int) and self.max_queued >= 1, o, 'max_queued',
                self.max_queued, 'an integer >= 1')


class AlarmSink:
    """Records alarm events and hands them to the user; :meth:`emit` never blocks on the
    command (the control path calls it).

    Each event is appended at once to ``path`` (``alarms.jsonl``: one JSON object a line,
    flushed and fsynced, so a crash keeps every event written so far). With a ``command``, a
    worker thread runs it once per event: the event as JSON on stdin and as ``ALARM_*``
    environment variables (:meth:`AlarmEvent.env`), within its time limit and rate limit. A
    command that cannot start, exits non-zero or times out gives one ``log`` line saying which
    event, what happened and the end of its stderr; it never stops the trial.
    """

    def __init__(self, path: str | os.PathLike | None = None,
                 command: OnAlarmCommand | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.command = command
        self.log = log or (lambda line: None)
        self.runs: list[dict] = []          # one record per command run (for tests/diagnostics)
        self.dropped = 0
        self._queue: queue.Queue = queue.Queue(command.max_queued if command else 1)
        self._stop = threading.Event()
        self._worker = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        if command is not None:
            self._worker = threading.Thread(target=self._run_worker, name='on-alarm',
                                            daemon=True)
            self._worker.start()

    def emit(self, event: AlarmEvent) -> None:
        line = event.to_json()
        if self.path is not None:
            with open(self.path, 'a', encoding='utf-8') as f:
                f.write(line + '\n')
                f.flush()
                os.fsync(f.fileno())
        if self.command is not None:
            try:
                self._queue.put_nowait(event)
            except queue.Full:
                self.dropped += 1
                self.log(f'on-alarm: {self.command.max_queued} events already waiting for '
                         f'the command; {event.alarm_id} {event.action} at t = '
                         f'{event.t_s:.0f} s not sent (it is in alarms.jsonl)')

    def idle(self) -> bool:
        """No event is waiting for or being handled by the command."""
        return self._queue.unfinished_tasks == 0

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the worker: events still queued are not sent (a log line says how many)."""
        self._stop.set()
        if self._worker is not None:
            self._worker.join(timeout_s)
            left = self._queue.qsize()
            if left:
                self.log(f'on-alarm: stopped with {left} events not sent')

    def _run_worker(self) -> None:
        cmd = self.command
        last_start = -math.inf
        while not self._stop.is_set():
            try:
                event = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                # an Event.wait may return a little early: wait until the interval has passed
                while (wait := last_start + cmd.min_interval_s - time.monotonic()) > 0:
                    if self._stop.wait(wait):
                        return
                last_start = time.monotonic()
                self._run_one(event, last_start)
            finally:
                self._queue.task_done()

    def _run_one(self, event: AlarmEvent, start_s: float | None = None) -> None:
        cmd = self.command
        env = dict(os.environ, **event.env())
        what = f'{event.alarm_id} {event.action} at t = {event.t_s:.0f} s'
        rec = {'event': event.to_dict(),
               'start_monotonic': time.monotonic() if start_s is None else start_s}
        try:
            proc = subprocess.run(list(cmd.argv), input=event.to_json() + '\n', env=env,
                                  capture_output=True, text=True, timeout=cmd.timeout_s,
                                  shell=False, check=False)
        except subprocess.TimeoutExpired:
            rec['result'] = 'timeout'
            self.log(f'on-alarm: {cmd.argv[0]} killed after its {cmd.timeout_s:g} s time '
                     f'limit ({what})')
        except OSError as exc:
            rec['result'] = 'not started'
            self.log(f'on-alarm: cannot run {cmd.argv[0]}: {exc.strerror or exc} ({what})')
        else:
            rec['result'] = proc.returncode
            if proc.returncode != 0:
                tail = proc.stderr.strip().splitlines()[-1:] if proc.stderr else []
                self.log(f'on-alarm: {cmd.argv[0]} exited with {proc.returncode} ({what})'
                         + (f': {tail[0][:200]}' if tail else ''))
        self.runs.append(rec)


def read_alarms(path: str | os.PathLike) -> list[AlarmEvent]:
    """The events of an ``alarms.jsonl`` (an empty list if there is none); a torn last line
    (the process was killed while writing it) is skipped, any other bad line is an error."""
    path = Path(path)
    if not path.exists():
        return []
    lines = path.read_text(encoding='utf-8').splitlines()
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(AlarmEvent.from_dict(json.loads(line)))
        except (ValueError, KeyError) as exc:
            if i == len(lines):
                break
            raise ConfigError(f'{path}:{i}: not an alarm event: {exc}') from None
    return out


# --- the report's timeline ------------------------------------------------------------------

KIND_COLOURS = {AlarmKind.DEVIATION: 'tab:red', AlarmKind.SATURATION: 'tab:orange',
                AlarmKind.SENSOR_FAULT: 'tab:purple', AlarmKind.LINK_LOSS: 'tab:gray',
                AlarmKind.INFEASIBLE_AHEAD: 'tab:blue'}


@dataclass(frozen=True)
class AlarmInterval:
    """One alarm from its raise to its clear (``end_s`` the trial's end if never cleared)."""

    alarm_id: str
    kind: AlarmKind
    start_s: float
    end_s: float
    cleared: bool


def open_alarms(events: Iterable[AlarmEvent]) -> list[AlarmEvent]:
    """The raise of each alarm that ``events`` (in file order) leave open, in raise order."""
    open_: dict[str, AlarmEvent] = {}
    for e in events:
        if e.action == RAISE:
            open_[e.alarm_id] = e
        else:
            open_.pop(e.alarm_id, None)
    return list(open_.values())


def alarm_intervals(events: Iterable[AlarmEvent], end_s: float | None = None
                    ) -> list[AlarmInterval]:
    """Pair raises and clears per alarm; an alarm still active ends at ``end_s`` (default:
    the last event's time)."""
    events = sorted(events, key=lambda e: e.t_s)
    if end_s is None:
        end_s = events[-1].t_s if events else 0.0
    open_: dict[str, AlarmEvent] = {}
    out = []
    for e in events:
        if e.action == RAISE:
            open_.setdefault(e.alarm_id, e)
        elif e.alarm_id in open_:
            r = open_.pop(e.alarm_id)
            out.append(AlarmInterval(e.alarm_id, e.kind, r.t_s, e.t_s, True))
    for r in open_.values():
        out.append(AlarmInterval(r.alarm_id, r.kind, r.t_s, max(end_s, r.t_s), False))
    return sorted(out, key=lambda i: (i.start_s, i.alarm_id))


def plot_alarm_timeline(ax, events: Sequence[AlarmEvent], *, end_s: float | None = None,
                        time_unit_s: float = 3600.0):
    """Draw the alarms of a trial on a matplotlib axis: one row per alarm, a bar from each
    raise to its clear (hatched and open-ended when never cleared), x in hours by default.

    Returns the list of :class:`AlarmInterval` drawn (rows in order of first raise)."""
    intervals = alarm_intervals(events, end_s)
    rows: list[str] = []
    for iv in intervals:
        if iv.alarm_id not in rows:
            rows.append(iv.alarm_id)
    for iv in intervals:
        y = rows.index(iv.alarm_id)
        start = iv.start_s / time_unit_s
        width = max((iv.end_s - iv.start_s) / time_unit_s, 0.0)
        ax.broken_barh([(start, width)], (y - 0.35, 0.7),
                       facecolors=KIND_COLOURS[iv.kind], edgecolor='black', linewidth=0.5,
                       hatch=None if iv.cleared else '//', label=iv.alarm_id)
        ax.plot([start], [y], marker='|', color='black', markersize=10)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels(rows)
    ax.set_ylim(-0.6, max(len(rows), 1) - 0.4)
    unit = {3600.0: 'h', 60.0: 'min', 1.0: 's'}.get(time_unit_s, f'x {time_unit_s:g} s')
    ax.set_xlabel(f'chamber time ({unit})')
    ax.set_title('alarms' if intervals else 'alarms: none')
    ax.grid(True, axis='x', alpha=0.3)
    return intervals
