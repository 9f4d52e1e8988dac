"""Profile playback: the reference the chamber follows, on a clock that can stand still.

:class:`Playback` is the core of the ``reference_player`` node and of the offline engine (one
playback path). It is advanced once per sample with the sample's time and returns that
sample's reference. Its modes:

* ``PRECONDITION``: before the profile starts, the first reference is held until the measured
  air has stayed within ``tolerance_c`` of it for ``hold_s`` (``docs/node_graph.md``,
  "Pre-conditioning"); the start is then announced ``lead_s`` ahead (:meth:`Playback.preview`
  shows the profile from that time on, so the loops' preview sees its first moves come in from
  the far end of their window, as during the profile) and the profile clock starts at 0 then.
* ``PROFILE``: the profile at the profile clock (time since the profile started, minus holds).
* ``MANUAL``: a value set by an operator (``setpoint``), held; the profile clock stands still.
* ``PAUSED``: the current value held; the profile clock stands still, so ``resume`` continues
  where the trace was left and the whole trace is still played.
* ``COMPLETE``: past the profile's end, the last value is held.

>>> import numpy as np
>>> from peltier_chamber.core.profiles import Profile
>>> pb = Playback(Profile(np.array([0.0, 10.0]), np.array([4.0, 6.0]), 'example'))
>>> pb.advance(0.0), pb.advance(5.0)
(4.0, 5.0)
>>> pb.pause(); pb.advance(9.0), pb.profile_time_s
(5.0, 5.0)
>>> pb.resume(); pb.advance(10.0)
5.2
>>> pb.advance(16.0), pb.mode.value
(6.0, 'complete')
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .errors import PeltierChamberError, is_finite_number, require
from .profiles import INTERPOLATIONS, Profile


# The preview the player hands on (topic reference_preview) has this spacing; the air loop
# resamples it to its sample time (:func:`resample`), in the graph and in the engine alike.
PREVIEW_STEP_S = 10.0


@functools.lru_cache(maxsize=16)
def _grid(n: int, step_s: float) -> np.ndarray:
    """0, step_s, ..., (n - 1) step_s (cached: the preview asks for the same grids each sample)."""
    g = np.arange(n) * step_s
    g.flags.writeable = False
    return g


def resample(values, step_s: float, dt_s: float, n: int) -> np.ndarray:
    """``values`` spaced ``step_s`` (the first at the current sample) linearly interpolated to
    ``n`` samples spaced ``dt_s``, held after the last value."""
    v = np.asarray(values, dtype=float)
    return np.interp(_grid(n, dt_s), _grid(v.size, step_s), v)


def preview_values(samples: int, dt_s: float) -> int:
    """How many PREVIEW_STEP_S-spaced values cover ``samples`` samples of ``dt_s``."""
    return int(math.ceil((samples - 1) * dt_s / PREVIEW_STEP_S - 1e-9)) + 1


class Mode(Enum):
    PRECONDITION = 'precondition'
    PROFILE = 'profile'
    MANUAL = 'manual'
    PAUSED = 'paused'
    COMPLETE = 'complete'


@dataclass(frozen=True)
class PreconditionParams:
    """Pre-conditioning: hold the first reference until |air - reference| <= ``tolerance_c`` for
    ``hold_s`` of chamber time, at most ``timeout_s`` (then the start is announced anyway and
    the playback says so in :attr:`Playback.precondition_timed_out`), and ``lead_s`` more. The
    air is judged through a first-order filter of ``filter_s``: the sensor's own noise (about
    0.1 °C) would otherwise break a ±0.2 °C hold every few minutes and the chamber would never
    count as settled.

    ``lead_s``: once settled (or timed out), the profile starts this much later, and the
    preview shows it from then on (rounded up to whole sample times, so that the start is a
    sample): the first reference is still held, but a preview loop sees the profile's first
    moves enter its window from the far end, as it sees every later move, instead of the whole
    window changing at once at the start (a jolt of the feedforward: the face reference stepped
    2.5 K and the duty dropped to zero for 16 s on a trace that moves from its first sample).
    It should be at least the horizon the loops read ahead (the reference_player publishes
    1200 s, ``preview_horizon_s``; the default trial's air loop reads about 900 s); 0 starts the
    profile on the settled sample. The hold is not judged again during the lead: the start,
    once announced, is kept."""

    enabled: bool = False
    tolerance_c: float = 0.2
    hold_s: float = 600.0
    timeout_s: float = 12 * 3600.0
    filter_s: float = 60.0
    lead_s: float = 1200.0

    def __post_init__(self) -> None:
        for name in ('tolerance_c', 'hold_s', 'timeout_s', 'filter_s'):
            v = getattr(self, name)
            require(is_finite_number(v) and v > 0,
                    'PreconditionParams', name, v, 'a finite number > 0')
        require(is_finite_number(self.lead_s) and self.lead_s >= 0,
                'PreconditionParams', 'lead_s', self.lead_s, 'a finite number >= 0')


class Playback:
    """A profile played on a pausable clock (see the module docstring for the modes)."""

    def __init__(self, profile: Profile, interpolation: str = 'linear',
                 precondition: PreconditionParams = PreconditionParams()) -> None:
        self._check_interp(interpolation)
        self.profile = profile
        self.interpolation = interpolation
        self.precondition = precondition
        self.mode = Mode.PRECONDITION if precondition.enabled else Mode.PROFILE
        self.hold_c = math.nan
        self.profile_time_s = 0.0
        self.value = math.nan
        self.last_t_s: float | None = None
        self.profile_start_s: float | None = None      # chamber time of profile time 0
        self.precondition_start_s: float | None = None
        self.precondition_timed_out = False
        self._offset_s: float | None = None            # chamber time of profile time 0, moved on by holds
        self._settled_since: float | None = None
        self.start_at_s: float | None = None           # the announced start (chamber time)
        self._start_tol_s = 0.0
        self._air_f = math.nan                          # the filtered air, pre-conditioning
        self.completed_now = False                     # True on the sample the profile ended

    @staticmethod
    def _check_interp(interpolation: str) -> None:
        if interpolation not in INTERPOLATIONS:
            raise PeltierChamberError(f'interpolation {interpolation!r}: must be one of '
                                      f'{INTERPOLATIONS}')

    # --- per sample --------------------------------------------------------------------------
    def advance(self, t_s: float, air_c: float = math.nan) -> float | None:
        """The reference of the sample at chamber time ``t_s`` (``air_c``: the measured air,
        used only while pre-conditioning). The same time twice, or time going back, returns
        None: a sample is played once."""
        self.completed_now = False
        if self.last_t_s is not None and t_s <= self.last_t_s:
            return None
        if self.mode is Mode.PRECONDITION:
            self._precondition(t_s, air_c)
        if self._offset_s is None and self.mode is not Mode.PRECONDITION:
            self._offset_s = t_s - self.profile_time_s
            if self.profile_start_s is None:
                self.profile_start_s = self._offset_s
        elif (self.mode is not Mode.PROFILE and self._offset_s is not None
              and self.last_t_s is not None):
            self._offset_s += t_s - self.last_t_s       # the profile clock stands still
        self.last_t_s = t_s
        if self.mode in (Mode.PROFILE, Mode.COMPLETE):
            self.profile_time_s = t_s - self._offset_s
        if self.mode is Mode.PROFILE and self.profile_time_s >= self.profile.duration_s:
            self.mode = Mode.COMPLETE
            self.completed_now = True
        if self.mode in (Mode.MANUAL, Mode.PAUSED):
            value = self.hold_c
        elif self.mode is Mode.PRECONDITION:
            value = float(self.profile.at(0.0, self.interpolation))
        else:
            value = float(self.profile.at(min(self.profile_time_s, self.profile.duration_s),
                                          self.interpolation))
        self.value = value
        return value

    def _precondition(self, t_s: float, air_c: float) -> None:
        if self.precondition_start_s is None:
            self.precondition_start_s = t_s
        if self.start_at_s is None:
            self._judge(t_s, air_c)
        if self.start_at_s is not None and t_s >= self.start_at_s - self._start_tol_s:
            # the profile starts on this sample, at profile time 0 (a sample time, as the
            # consumers of profile_start count samples); the announced time is on the
            # samples' grid (_judge), so with a steady sample time this is that time
            self.mode = Mode.PROFILE
            self.profile_time_s = 0.0

    def _judge(self, t_s: float, air_c: float) -> None:
        """Settled (or timed out): announce the start, ``lead_s`` from now."""
        p = self.precondition
        first = float(self.profile.at(0.0, self.interpolation))
        if math.isfinite(air_c):
            if math.isfinite(self._air_f) and self.last_t_s is not None:
                a = math.exp(-(t_s - self.last_t_s) / p.filter_s)
                self._air_f = a * self._air_f + (1.0 - a) * air_c
            else:
                self._air_f = air_c
        if math.isfinite(self._air_f) and abs(self._air_f - first) <= p.tolerance_c:
            if self._settled_since is None:
                self._settled_since = t_s
        else:
            self._settled_since = None
        settled = self._settled_since is not None and t_s - self._settled_since >= p.hold_s
        timed_out = t_s - self.precondition_start_s >= p.timeout_s
        if settled or timed_out:
            self.precondition_timed_out = timed_out and not settled
            # lead_s rounded up to whole sample times (the last step's), so that the announced
            # start is a sample and the preview shown is what will be played
            dt = t_s - self.last_t_s if self.last_t_s is not None else 0.0
            lead = math.ceil(p.lead_s / dt - 1e-3) * dt if dt > 0 else p.lead_s
            self.start_at_s = t_s + lead
            self._start_tol_s = 1e-3 * dt         # sample times off the grid by rounding

    @property
    def ahead_clock_s(self) -> float | None:
        """The profile time of this sample on the clock the profile will be played by, for what
        looks ahead on the trace (``infeasible_ahead``): the profile time while playing; during
        an announced pre-conditioning lead the time to the start, negative (the trace is that
        far ahead); None where the trace's future is not on a running clock (before the start
        is announced, a manual hold, a pause, after the end)."""
        if self.mode is Mode.PROFILE:
            return self.profile_time_s
        if self.mode is Mode.PRECONDITION and self.start_at_s is not None:
            return self.last_t_s - self.start_at_s
        return None

    def preview(self, n: int, step_s: float) -> np.ndarray:
        """The references this playback will give at the current sample's time + i ``step_s``,
        i = 0 .. n - 1, if no command intervenes (call after :meth:`advance`): the profile ahead
        (held after its end), or the held value in a manual hold, a pause or pre-conditioning
        (the profile's start is not known before the air has settled; once announced, the
        first value until the start and the profile from it)."""
        clock = self.ahead_clock_s
        if clock is None:
            return np.full(n, self.value)
        pt = np.minimum(clock + _grid(n, step_s), self.profile.duration_s)
        if clock < 0.0:             # the announced lead: the first value until the start
            np.maximum(pt, 0.0, out=pt)
        return np.asarray(self.profile.at(pt, self.interpolation), dtype=float)

    def series(self, t_s: np.ndarray) -> np.ndarray:
        """The references of the samples ``t_s`` when nothing intervenes (no command, no
        pre-conditioning): what :meth:`advance` returns sample by sample, computed at once
        (the offline engine's fast path; the same ``Profile.at``)."""
        if self.mode is not Mode.PROFILE or self.last_t_s is not None:
            raise PeltierChamberError('Playback.series: only for a fresh playback in profile '
                                      'mode (use advance() per sample)')
        t = np.asarray(t_s, dtype=float)
        pt = np.minimum(t - t[0], self.profile.duration_s)
        return np.asarray(self.profile.at(pt, self.interpolation), dtype=float)

    # --- resume ------------------------------------------------------------------------------
    def continue_at(self, profile_time_s: float, chamber_time_s: float) -> None:
        """A resumed trial (``docs/resume.md``): the profile clock reads ``profile_time_s`` at
        chamber time ``chamber_time_s`` and runs with the chamber clock from there (call before
        the first :meth:`advance`). No pre-conditioning: the profile had started; a sample at
        ``chamber_time_s + g`` plays profile time ``profile_time_s + g`` (the trace does not
        pause for a gap).

        >>> import numpy as np
        >>> from peltier_chamber.core.profiles import Profile
        >>> pb = Playback(Profile(np.array([0.0, 100.0]), np.array([0.0, 10.0]), 'example'))
        >>> pb.continue_at(40.0, 1000.0); pb.advance(1060.0), pb.profile_time_s
        (10.0, 100.0)
        """
        require(is_finite_number(profile_time_s) and profile_time_s >= 0,
                'Playback.continue_at', 'profile_time_s', profile_time_s, 'a finite number >= 0')
        require(is_finite_number(chamber_time_s), 'Playback.continue_at', 'chamber_time_s',
                chamber_time_s, 'a finite number')
        if self.last_t_s is not None:
            raise PeltierChamberError('Playback.continue_at: only before the first sample')
        self.mode = Mode.PROFILE
        self.profile_time_s = float(profile_time_s)
        self._offset_s = float(chamber_time_s) - float(profile_time_s)
        self.profile_start_s = self._offset_s

    def snapshot(self) -> dict | None:
        """What a restarted player needs to continue this playback (JSON-able; after an
        :meth:`advance`), or None before the profile has started (pre-conditioning starts
        over): the mode, the profile time at the last sample's chamber time, the held value,
        and which trace (:attr:`Profile.sha256`, its file, the interpolation). The profile clock
        runs with the chamber clock in ``PROFILE`` mode, so a snapshot stays true until the
        next command, the start or the end: taking one then is enough (:meth:`restore`)."""
        if self.last_t_s is None or self.mode is Mode.PRECONDITION:
            return None
        return {'mode': self.mode.value, 'profile_time_s': self.profile_time_s,
                'chamber_time_s': self.last_t_s, 'hold_c': self.hold_c,
                'profile_start_s': self.profile_start_s, 'profile': self.profile.source,
                'profile_sha256': self.profile.sha256, 'interpolation': self.interpolation}

    def restore(self, snap: dict, t_s: float, elapsed_wall_s: float = math.nan) -> float:
        """Continue a :meth:`snapshot` of a playback of this profile at the first sample
        ``t_s`` (call before the first :meth:`advance`); returns the profile time it continues
        at. ``PROFILE`` (and ``COMPLETE``): the profile clock ran on while the player was down,
        so profile time = snapshot's + (``t_s`` - its chamber time); a chamber clock that
        restarted (``t_s`` before the snapshot) places it by ``elapsed_wall_s``, the wall time
        since the snapshot. ``PAUSED``, ``MANUAL``: the same profile time and the same held
        value (the clock stood still)."""
        mode = Mode(snap['mode'])
        pt, c = float(snap['profile_time_s']), float(snap['chamber_time_s'])
        now = pt
        if mode in (Mode.PROFILE, Mode.COMPLETE) and t_s >= c:
            self.continue_at(pt, c)
            now = pt + (t_s - c)
        else:
            if mode in (Mode.PROFILE, Mode.COMPLETE) and is_finite_number(elapsed_wall_s):
                now = pt = pt + max(elapsed_wall_s, 0.0)
            self.continue_at(pt, t_s)
        if mode in (Mode.PAUSED, Mode.MANUAL):
            self.mode, self.hold_c = mode, float(snap['hold_c'])
        if snap.get('profile_start_s') is not None and t_s >= c:
            # where the profile started, as first published (on the same chamber clock; a
            # clock that restarted gets continue_at's start on the new clock)
            self.profile_start_s = float(snap['profile_start_s'])
        return now

    # --- commands ----------------------------------------------------------------------------
    def set_manual(self, value_c: float) -> None:
        """Hold ``value_c`` from the next sample (the caller validates the range)."""
        self.mode = Mode.MANUAL
        self.hold_c = float(value_c)

    def pause(self) -> None:
        """Hold the current value; the profile clock stands still."""
        if self.mode is Mode.PROFILE:
            self.mode = Mode.PAUSED
            self.hold_c = self.value if math.isfinite(self.value) else float(
                self.profile.at(self.profile_time_s, self.interpolation))

    def resume(self) -> None:
        """Back to the profile where it was left (after a pause or a manual hold)."""
        if self.mode in (Mode.MANUAL, Mode.PAUSED):
            self.mode = Mode.PROFILE

    def load(self, profile: Profile, interpolation: str | None = None,
             start_now: bool = True) -> None:
        """Play another profile from its start, now or after ``resume``."""
        interpolation = interpolation or self.interpolation
        self._check_interp(interpolation)
        self.profile = profile
        self.interpolation = interpolation
        self.profile_time_s = 0.0
        self._offset_s = None
        if start_now:
            self.mode = Mode.PROFILE
        else:
            self.mode = Mode.PAUSED
            self.hold_c = self.value if math.isfinite(self.value) else float(
                profile.at(0.0, interpolation))

    # --- introspection -----------------------------------------------------------------------
    def status(self) -> tuple[str, str]:
        """(short message, mode name) for diagnostics."""
        d = self.profile.duration_s
        m = self.mode
        if m is Mode.MANUAL:
            text = f'manual hold at {self.hold_c:.2f} °C'
        elif m is Mode.PAUSED:
            text = f'paused at {self.profile_time_s / 3600:.2f} h'
        elif m is Mode.COMPLETE:
            text = 'profile complete, holding the last value'
        elif m is Mode.PRECONDITION and self.start_at_s is not None:
            text = (f'pre-conditioning: settled, the profile starts at t = '
                    f'{self.start_at_s:.0f} s (the first reference {self.value:.2f} °C held '
                    'until then)')
        elif m is Mode.PRECONDITION:
            text = (f'pre-conditioning: holding the first reference {self.value:.2f} °C until '
                    f'settled (±{self.precondition.tolerance_c} °C for '
                    f'{self.precondition.hold_s / 60:.0f} min)')
        else:
            text = f'playing, {self.profile_time_s / 3600:.2f} of {d / 3600:.2f} h'
        return text, m.value
