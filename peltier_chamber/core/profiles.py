"""Temperature profiles: the fixed CSV format of DESIGN.md ("Profiles"), validation, playback.

A file has optional ``#`` comment lines (provenance), then a header ``time_s,temperature_c``
(seconds from start) or ``timestamp,temperature_c`` (ISO 8601), then one sample per line. Bad
input is refused before anything starts, with the file, line number and reason
(:class:`ProfileError`). Between samples the reference is interpolated linearly or held
(zero-order hold, as a logger's step-wise record): an explicit choice of the player.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from .errors import ProfileError

INTERPOLATIONS = ('linear', 'hold')


@dataclass(frozen=True)
class ProfileLimits:
    """What the chamber accepts: temperature range (degC) and the longest gap between samples."""

    min_c: float = -10.0
    max_c: float = 60.0
    max_gap_s: float = 6 * 3600.0


@dataclass(frozen=True)
class Profile:
    """A validated reference trace: strictly increasing ``t_s`` from 0, temperatures in degC."""

    t_s: np.ndarray
    temperature_c: np.ndarray
    source: str = ''
    comments: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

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
            raise ProfileError(f'{source}:{n}: {len(cells)} cells, the header has {len(header)}')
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
        if not math.isfinite(t) or not math.isfinite(temp):
            raise ProfileError(f'{source}:{n}: non-finite value ({cells[ti]}, {cells[ci]})')
        if times and t <= times[-1]:
            hint = ('; local timestamps without a UTC offset go back at a daylight-saving '
                    'change: export them in UTC or with offsets'
                    if time_col == 'timestamp' and t0.utcoffset() is None else '')
            raise ProfileError(f'{source}:{n}: time {t} s does not increase (previous '
                               f'{times[-1]} s){hint}')
        if times and t - times[-1] > limits.max_gap_s:
            raise ProfileError(f'{source}:{n}: gap of {t - times[-1]:.0f} s exceeds the limit '
                               f'{limits.max_gap_s:.0f} s')
        if not limits.min_c <= temp <= limits.max_c:
            raise ProfileError(f'{source}:{n}: temperature {temp} degC outside the chamber range '
                               f'[{limits.min_c}, {limits.max_c}] degC')
        times.append(t)
        temps.append(temp)
    if len(times) < 2:
        raise ProfileError(f'{source}: needs at least 2 samples, found {len(times)}')
    t = np.array(times)
    return Profile(t - t[0], np.array(temps), source, tuple(comments))


def load_profile(path: str | Path, limits: ProfileLimits = ProfileLimits()) -> Profile:
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8-sig')   # spreadsheet exports start with a BOM
    except UnicodeDecodeError as exc:
        raise ProfileError(f'{path}: not UTF-8 text (byte {exc.start}): save the CSV as '
                           'UTF-8') from exc
    except OSError as exc:
        raise ProfileError(f'{path}: cannot read: {exc.strerror}') from exc
    return parse_profile(text, str(path), limits)


def generate_cold_chain(duration_h: float = 24.0, *, seed: int = 0, interval_min: float = 5.0,
                        hold_c: float = 4.0, ambient_c: float = 20.0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A refrigerated-truck trace as a logger would store it (PROFILES.md figures).

    Chilled hold at ``hold_c`` with unit cycling (+-0.3 degC, ~1.2 h), time-controlled defrost
    every 6 h (30-45 min, +3-6 K), multi-drop door openings (toward 8-14 degC, 5-15 min,
    recovering over ~30 min), a loading excursion toward ambient in the first hour, logger
    resolution 0.1 degC at ``interval_min`` minutes. Returns (t_s, temperature_c, header lines).
    """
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
    for start in rng.uniform(2.0, duration_h - 1.0, n_doors) * 3600.0:
        open_s = rng.uniform(5, 15) * 60.0
        peak = rng.uniform(8.0, 14.0) - hold_c
        x = t - start
        up = (x >= 0) & (x < open_s)
        temp[up] += peak * (1 - np.exp(-x[up] / (open_s / 3)))
        after = x >= open_s
        temp[after] += peak * (1 - np.exp(-3.0)) * np.exp(-(x[after] - open_s) / 1800.0)
    step = int(round(interval_min * 60.0 / dt))
    t_log = t[::step]
    temp_log = np.round(temp[::step], 1)
    header = [f'generated by peltier_chamber.core.profiles.generate_cold_chain(duration_h='
              f'{duration_h}, seed={seed}, interval_min={interval_min}, hold_c={hold_c}, '
              f'ambient_c={ambient_c})',
              'chilled hold with unit cycling, defrost every 6 h (30-45 min), multi-drop door '
              'openings (8-14 degC peaks), loading excursion from near ambient (PROFILES.md)',
              f'logger: {interval_min:g}-min interval, 0.1 degC resolution; interpolate linearly']
    return t_log, temp_log, header


def write_profile(path: str | Path, t_s, temperature_c, comments=()) -> None:
    lines = [f'# {c}' for c in comments] + ['time_s,temperature_c']
    lines += [f'{t:.0f},{v:.1f}' for t, v in zip(t_s, temperature_c)]
    Path(path).write_text('\n'.join(lines) + '\n')
