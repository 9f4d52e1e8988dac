"""Temperature profiles: the CSV format of docs/profiles.md, validation, playback.

A file has optional ``#`` comment lines (provenance), then a header ``time_s,temperature_c``
(seconds from start) or ``timestamp,temperature_c`` (ISO 8601), then one sample per line. Bad
input is refused before anything starts, with the file, line number and reason
(:class:`ProfileError`). Between samples the reference is interpolated linearly or held
(zero-order hold, as a logger's step-wise record): an explicit choice of the player.
"""
from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from .errors import ProfileError, require

INTERPOLATIONS = ('linear', 'hold')


@dataclass(frozen=True)
class ProfileLimits:
    """What the chamber accepts: temperature range (degC) and the longest gap between samples."""

    min_c: float = -10.0
    max_c: float = 60.0
    max_gap_s: float = 6 * 3600.0


@dataclass(frozen=True)
class Profile:
    """A validated reference trace: strictly increasing ``t_s`` from 0, temperatures in degC.

    ``start_s`` is the first time of the file's ``time_s`` column (playback starts there: a
    trace cut from a longer record keeps its shape, and ``start_s`` says by how much it was
    shifted; 0 for ISO timestamps, which count from the first one). A negative first time is
    refused (a sign error more often than a wish)."""

    t_s: np.ndarray
    temperature_c: np.ndarray
    source: str = ''
    comments: tuple[str, ...] = ()
    start_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @functools.cached_property
    def sha256(self) -> str:
        """The trace's fingerprint: SHA-256 of its times and temperatures (float64,
        little-endian), so the same samples give the same digest whatever the file's layout
        (a plan made for it says which trace it is for: ``peltier-chamber plan --json``).
        Computed once per profile (a profile is not changed after it is made)."""
        h = hashlib.sha256()
        for a in (self.t_s, self.temperature_c):
            h.update(np.ascontiguousarray(a, dtype='<f8').tobytes())
        return h.hexdigest()

    def at(self, t_s, interpolation: str = 'linear'):
        """Reference at time(s) ``t_s``; held at the last value after the end."""
        if interpolation == 'linear':
            return np.interp(t_s, self.t_s, self.temperature_c)
        if interpolation == 'hold':
            idx = np.searchsorted(self.t_s, t_s, side='right') - 1
            return self.temperature_c[np.clip(idx, 0, len(self.t_s) - 1)]
        raise ValueError(f'interpolation {interpolation!r}: must be one of {INTERPOLATIONS}')


def parse_profile(text: str, source: str = '<string>',
                  limits: ProfileLimits = ProfileLimits()) -> Profile:
    """Parse and validate the CSV text of a profile (see the module docstring)."""
    lines = text.splitlines()
    comments = []
    i = 0
    while i < len(lines) and (lines[i].startswith('#') or not lines[i].strip()):
        if lines[i].startswith('#'):
            comments.append(lines[i][1:].strip())
        i += 1
    if i == len(lines):
        raise ProfileError(f'{source}: no header line (expected time_s,temperature_c or '
                           'timestamp,temperature_c)')
    header = [c.strip() for c in lines[i].split(',')]
    if 'temperature_c' not in header or not ({'time_s', 'timestamp'} & set(header)):
        hint = (' (semicolon-separated, as some spreadsheets export? The format is comma-'
                'separated with "." decimals)' if ';' in lines[i] and ',' not in lines[i] else '')
        raise ProfileError(f'{source}:{i + 1}: header {lines[i]!r} lacks the columns time_s or '
                           f'timestamp, and temperature_c{hint}')
    time_col = 'time_s' if 'time_s' in header else 'timestamp'
    ti, ci = header.index(time_col), header.index('temperature_c')
    times, temps = [], []
    t0 = None
    for n, line in enumerate(lines[i + 1:], start=i + 2):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(',')]
        if len(cells) != len(header):
            what = (f'no {", ".join(header[len(cells):])}' if len(cells) < len(header) else
                    f'{len(cells) - len(header)} more than its columns')
            raise ProfileError(f'{source}:{n}: {len(cells)} cells, the header has '
                               f'{len(header)} ({", ".join(header)}): {what}')
        if time_col == 'time_s':
            try:
                t = float(cells[ti])
            except ValueError:
                raise ProfileError(f'{source}:{n}: time_s {cells[ti]!r} is not a number') from None
        else:
            try:
                stamp = datetime.fromisoformat(cells[ti].replace('Z', '+00:00'))
            except ValueError:
                raise ProfileError(f'{source}:{n}: timestamp {cells[ti]!r} is not ISO 8601') from None
            if t0 is None:
                t0 = stamp
            elif (stamp.utcoffset() is None) != (t0.utcoffset() is None):
                first = 'does' if t0.utcoffset() is not None else 'does not'
                this = 'has no' if stamp.utcoffset() is None else 'has a'
                raise ProfileError(f'{source}:{n}: timestamp {cells[ti]!r} {this} UTC offset, '
                                   f'the first one {first}: use one convention for the whole '
                                   'file')
            t = (stamp - t0).total_seconds()
        try:
            temp = float(cells[ci])
        except ValueError:
            raise ProfileError(f'{source}:{n}: temperature_c {cells[ci]!r} is not a number') from None
        if not math.isfinite(t):
            raise ProfileError(f'{source}:{n}: {time_col} {cells[ti]!r} is not a finite number')
        if not math.isfinite(temp):
            raise ProfileError(f'{source}:{n}: temperature_c {cells[ci]!r} is not a finite '
                               'number (a missing reading? the trace needs a value on every '
                               'line: leave the line out instead)')
        if not times and t < 0:
            raise ProfileError(f'{source}:{n}: the first time_s is {cells[ti]} s: times are '
                               'seconds from the start of the trace, >= 0 (shift the column '
                               'so that it starts at 0)')
        if times and t <= times[-1]:
            hint = ('; local timestamps without a UTC offset go back at a daylight-saving '
                    'change: export them in UTC or with offsets'
                    if time_col == 'timestamp' and t0.utcoffset() is None else '')
            raise ProfileError(f'{source}:{n}: time {t} s does not increase (previous '
                               f'{times[-1]} s, line {last_line}){hint}')
        if times and t - times[-1] > limits.max_gap_s:
            raise ProfileError(f'{source}:{n}: gap of {t - times[-1]:.0f} s since line '
                               f'{last_line} exceeds the limit {limits.max_gap_s:.0f} s (the '
                               'logger stopped? --max-gap-s of check-profile checks another '
                               'limit)')
        if not limits.min_c <= temp <= limits.max_c:
            raise ProfileError(f'{source}:{n}: temperature_c {temp} degC outside the chamber '
                               f'range [{limits.min_c}, {limits.max_c}] degC (the air cannot be '
                               'taken there; check-profile --min-c/--max-c checks another '
                               'range)')
        times.append(t)
        temps.append(temp)
        last_line = n
    if len(times) < 2:
        raise ProfileError(f'{source}: needs at least 2 samples, found {len(times)}')
    t = np.array(times)
    return Profile(t - t[0], np.array(temps), source, tuple(comments), start_s=float(t[0]))


def load_profile(path: str | Path, limits: ProfileLimits = ProfileLimits()) -> Profile:
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8-sig')   # spreadsheet exports start with a BOM
    except UnicodeDecodeError as exc:
        # utf-8-sig decodes after a BOM: count the offset in the file's own bytes
        raw = path.read_bytes()
        at = exc.start + (3 if raw[:3] == b'\xef\xbb\xbf' else 0)
        line = raw[:at].count(b'\n') + 1
        raise ProfileError(f'{path}:{line}: not UTF-8 text (byte {at}, 0x{raw[at]:02x}): '
                           'save the CSV as UTF-8') from exc
    except OSError as exc:
        raise ProfileError(f'{path}: cannot read: {exc.strerror}') from exc
    return parse_profile(text, str(path), limits)


def generate_cold_chain(duration_h: float = 24.0, *, seed: int = 0, interval_min: float = 5.0,
                        hold_c: float = 4.0, ambient_c: float = 20.0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A refrigerated-truck trace as a logger would store it (the figures of docs/profiles.md, "Synthetic traces").

    Chilled hold at ``hold_c`` with unit cycling (+-0.3 degC, ~1.2 h), time-controlled defrost
    every 6 h (30-45 min, +3-6 K), multi-drop door openings (toward 8-14 degC, 5-15 min,
    recovering over ~30 min), a loading excursion toward ambient in the first hour, logger
    resolution 0.1 degC at ``interval_min`` minutes. Returns (t_s, temperature_c, header lines).

    ``duration_h`` from one logger interval up (0.1 h at 5-min logging: two samples); the trace is
    the first ``duration_h`` of the same process (defrosts from 6 h, door openings from 3 h on).
    ``interval_min`` is a whole number of minutes >= 1 (the trace's inner step is 1 min).
    """
    _check_generator(duration_h, interval_min, hold_c, ambient_c)
    rng = np.random.default_rng(seed)
    dt = 60.0
    t = np.arange(0.0, duration_h * 3600.0 + dt, dt)
    temp = hold_c + 0.3 * np.sin(2 * np.pi * t / (1.2 * 3600.0)) + rng.normal(0, 0.05, t.size)
    # loading: starts near ambient, pulled down over ~1.5 h
    load_start = ambient_c - rng.uniform(2.0, 5.0)
    temp += (load_start - hold_c) * np.exp(-t / 1800.0)
    for start in np.arange(6.0, duration_h, 6.0) * 3600.0:  # defrost every 6 h
        length = rng.uniform(30, 45) * 60.0
        rise = rng.uniform(3.0, 6.0)
        x = t - start
        up = (x >= 0) & (x < length)
        temp[up] += rise * (x[up] / length)
        down = x >= length
        temp[down] += rise * np.exp(-(x[down] - length) / 900.0)
    n_doors = int(duration_h / 24.0 * rng.integers(4, 9))
    # no door opening below 3 h (n_doors is 0 there): the window [2 h, end - 1 h] would be empty
    doors = rng.uniform(2.0, duration_h - 1.0, n_doors) if n_doors else np.empty(0)
    for start in doors * 3600.0:
        open_s = rng.uniform(5, 15) * 60.0
        peak = rng.uniform(8.0, 14.0) - hold_c
        x = t - start
        up = (x >= 0) & (x < open_s)
        temp[up] += peak * (1 - np.exp(-x[up] / (open_s / 3)))
        after = x >= open_s
        temp[after] += peak * (1 - np.exp(-3.0)) * np.exp(-(x[after] - open_s) / 1800.0)
    step = int(round(interval_min * 60.0 / dt))
    keep = np.arange(0, t.size, step)
    if keep[-1] != t.size - 1:      # a duration off the logger grid: the logger's last record
        keep = np.append(keep, t.size - 1)
    t_log = t[keep]
    temp_log = np.round(temp[keep], 1)
    header = [f'generated by peltier_chamber.core.profiles.generate_cold_chain(duration_h='
              f'{duration_h}, seed={seed}, interval_min={interval_min}, hold_c={hold_c}, '
              f'ambient_c={ambient_c})',
              'chilled hold with unit cycling, defrost every 6 h (30-45 min), multi-drop door '
              'openings (8-14 degC peaks), loading excursion from near ambient (docs/profiles.md)',
              f'logger: {interval_min:g}-min interval, 0.1 degC resolution; interpolate linearly']
    return t_log, temp_log, header


def _check_generator(duration_h, interval_min, hold_c, ambient_c) -> None:
    owner = 'generate_cold_chain'
    require(math.isfinite(interval_min) and interval_min >= 1
            and float(interval_min).is_integer(), owner, 'interval_min', interval_min,
            'a whole number of minutes >= 1')
    require(math.isfinite(duration_h) and duration_h * 60.0 >= interval_min, owner,
            'duration_h', duration_h, f'at least one logger interval ({interval_min:g} min = '
            f'{interval_min / 60:.3g} h) and finite')
    for name, value in (('hold_c', hold_c), ('ambient_c', ambient_c)):
        require(math.isfinite(value), owner, name, value, 'finite')


def write_profile(path: str | Path, t_s, temperature_c, comments=()) -> None:
    lines = [f'# {c}' for c in comments] + ['time_s,temperature_c']
    lines += [f'{t:.0f},{v:.1f}' for t, v in zip(t_s, temperature_c)]
    Path(path).write_text('\n'.join(lines) + '\n')
