"""The chamber's authority: what the physical plant can hold and how fast it can move the air.

* :func:`chamber_authority` - at one ambient: the lowest and highest holdable air temperature
  and, on a grid of air temperatures between them, the fastest warming and cooling the plant
  achieves from a hold there. The ceiling is the equilibrium at duty +1. The floor is the
  lowest equilibrium over the cooling duties (``scipy.optimize.minimize_scalar``), which is not
  at duty -1: past about -0.8 the modules' extra Joule heat warms the outer heatsink more than
  the extra current pumps (the optimum current of a TEC on a finite heatsink), so full cooling
  holds a warmer air than the optimum duty. A rate starts from the equilibrium that holds the air
  at T (the duty on the branch where more cooling duty cools more, found by
  ``scipy.optimize.brentq``), applies full heating, or the better of full cooling and the
  optimum cooling duty, and is the air's change over ``window_s`` (30 min by default) divided
  by the window; the window includes the dead time and the face's lag, as a profile step that
  starts from a hold has to.
  With ``face_max_c`` (the hardware's face reference limit, :data:`HARDWARE_FACE_MAX_C`: the
  device trips at a 65 degC face) the ceiling is the equilibrium with the face at that limit,
  not at duty +1 (a 41 degC air at 20 degC ambient, not 94 degC: the simulated plant's face goes
  to 157 degC), and the warming rates hold the face there (full heating while the face is
  below the limit, the ceiling's duty above it, as the inner loop would).
* :func:`profile_beyond_authority` - the parts of a reference profile outside it: below the floor,
  above the ceiling, or changing over a window faster than the plant can from a hold at the
  reference, each as a time span with its worst excess.

Pure (no rclpy); one ambient per call. ``docs/models.md`` gives the figures at 5-25 degC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..errors import require
from ..trial_spec import HARDWARE_FACE_MAX_C  # noqa: F401 (re-exported)
from .physical_plant import PhysicalPlant, PhysicalPlantParams, steady_state


@dataclass(frozen=True)
class Authority:
    """What the plant can do at ``ambient_c`` (degC; rates in degC/h, cooling rates negative)."""

    ambient_c: float
    lowest_c: float                 # the cooling floor: lowest equilibrium air
    floor_duty: float               # the cooling duty that holds it (about -0.8, not -1)
    highest_c: float                # the heating ceiling: air at full heating (duty +1), or
                                    # with the face at face_max_c
    air_c: np.ndarray               # grid of hold temperatures, lowest .. highest
    hold_duty: np.ndarray           # duty that holds each grid temperature
    warming_c_per_h: np.ndarray     # fastest mean warming over window_s from a hold there
    cooling_c_per_h: np.ndarray     # fastest mean cooling (negative) over window_s
    window_s: float
    ceiling_duty: float = 1.0       # the duty that holds the ceiling
    face_max_c: float = math.inf    # the face limit the ceiling and warming rates keep

    def rate_at(self, air_c, warming: bool):
        """Achievable rate (degC/h) from a hold at ``air_c`` (interpolated; 0 past the ends)."""
        y = self.warming_c_per_h if warming else self.cooling_c_per_h
        return np.interp(air_c, self.air_c, y, left=0.0 if not warming else y[0],
                         right=0.0 if warming else y[-1])


def cooling_floor(params: PhysicalPlantParams, ambient_c: float) -> tuple[float, float]:
    """(duty, air degC) of the coldest equilibrium: the minimum over the cooling duties."""
    res = minimize_scalar(lambda d: steady_state(params, d, ambient_c).air_c, bounds=(-1.0, 0.0),
                          method='bounded', options={'xatol': 1e-4})
    d = float(res.x)
    full = steady_state(params, -1.0, ambient_c).air_c
    return (d, float(res.fun)) if res.fun < full else (-1.0, full)


def hold_duty(params: PhysicalPlantParams, air_c: float, ambient_c: float,
              floor_duty: float | None = None) -> float:
    """The constant duty whose equilibrium air temperature is ``air_c``, on the branch between
    the floor's duty and +1 (``air_c`` must lie between the floor and the ceiling)."""
    d0 = cooling_floor(params, ambient_c)[0] if floor_duty is None else floor_duty
    return brentq(lambda d: steady_state(params, d, ambient_c).air_c - air_c, d0, 1.0,
                  xtol=1e-6)


def chamber_authority(params: PhysicalPlantParams, ambient_c: float = 20.0, *,
                      points: int = 25, window_s: float = 1800.0,
                      face_max_c: float = math.inf) -> Authority:
    """The authority at one ambient (module docstring); ``points`` hold temperatures from the
    floor to the ceiling, quadratically spaced (dense near the floor, where cold-chain traces
    live and the cooling rate falls to 0); the ends have no rate towards the outside.
    ``face_max_c``: the face limit of the ceiling and the warming (inf: none, duty +1)."""
    require(math.isfinite(ambient_c) and -30.0 <= ambient_c <= 50.0, 'chamber_authority',
            'ambient_c', ambient_c, 'a finite temperature in [-30, 50] degC')
    require(isinstance(points, int) and points >= 3, 'chamber_authority', 'points', points,
            'an integer >= 3')
    require(math.isfinite(window_s) and window_s >= 60.0, 'chamber_authority', 'window_s',
            window_s, '>= 60 s')
    require(not math.isnan(face_max_c) and face_max_c > ambient_c, 'chamber_authority',
            'face_max_c', face_max_c, f'a face limit above the ambient ({ambient_c:g} degC)')
    dry = replace(params, condensation_m3_per_s=0.0, initial_rh=0.0)
    d_floor, floor_c = cooling_floor(dry, ambient_c)
    d_top = 1.0
    if steady_state(dry, 1.0, ambient_c).cell_c > face_max_c:
        d_top = brentq(lambda d: steady_state(dry, d, ambient_c).cell_c - face_max_c, 0.0, 1.0,
                       xtol=1e-6)
    hi = steady_state(dry, d_top, ambient_c)
    grid = floor_c + (hi.air_c - floor_c) * np.linspace(0.0, 1.0, points) ** 2
    duties = np.empty(points)
    up = np.zeros(points)
    down = np.zeros(points)
    n = int(round(window_s / dry.dt_s))
    plant = PhysicalPlant(dry, ambient_c)
    for j, t in enumerate(grid):
        d = (d_floor if j == 0 else d_top if j == points - 1
             else hold_duty(dry, float(t), ambient_c, d_floor))
        duties[j] = d
        ss = steady_state(dry, d, ambient_c)

        def change(full, limited=False):
            plant.reset(ambient_c, face_c=ss.cell_c, air_c=ss.air_c, sink_c=ss.sink_c)
            for _ in range(n):
                plant.step(d_top if limited and plant.cell_c >= face_max_c else full)
            return (plant.chamber_air_c - ss.air_c) / window_s * 3600.0
        if j < points - 1:                    # nothing beyond the ceiling / below the floor
            up[j] = change(1.0, limited=d_top < 1.0)
        if j > 0:
            down[j] = min(change(-1.0), change(d_floor), 0.0)
    return Authority(ambient_c, floor_c, d_floor, hi.air_c, grid, duties, up, down, window_s,
                     d_top, face_max_c)


@dataclass(frozen=True)
class Excursion:
    """A span of the profile beyond the authority: ``kind`` is 'below floor', 'above ceiling',
    'cooling too fast' or 'warming too fast'; ``worst_c`` is the largest excess (degC below the
    floor / above the ceiling, or degC per window beyond the achievable change) at ``worst_s``."""

    kind: str
    start_s: float
    end_s: float
    worst_s: float
    worst_c: float


def _spans(t, excess, kind, step_s, end_s=math.inf):
    """The runs of ``excess > 0`` on the grid ``t``, each to the next grid time (at most
    ``end_s``, the profile's end)."""
    out = []
    bad = excess > 0
    if not bad.any():
        return out
    edges = np.flatnonzero(np.diff(np.r_[False, bad, False].astype(np.int8)))
    for a, b in zip(edges[::2], edges[1::2]):
        k = a + int(np.argmax(excess[a:b]))
        out.append(Excursion(kind, float(t[a]), float(min(t[b - 1] + step_s, end_s)),
                             float(t[k]), float(excess[k])))
    return out


def profile_beyond_authority(profile, authority: Authority, *, step_s: float = 60.0,
                             tolerance_c: float = 0.1,
                             interpolation: str = 'linear') -> list[Excursion]:
    """Every span of ``profile`` (a :class:`~peltier_chamber.core.profiles.Profile`) beyond
    ``authority`` by more than ``tolerance_c``, in time order, on a ``step_s`` grid. A rate
    excursion at t compares the reference's change over [t, t + window] with what the plant
    achieves over the window from a hold at the reference at t (the controllers do not preview
    the reference, so a ramp starts from the hold)."""
    require(math.isfinite(step_s) and step_s > 0, 'profile_beyond_authority', 'step_s', step_s,
            '> 0')
    # the grid ends on the profile's end (a step past it would start a span after the end)
    t = np.append(np.arange(0.0, profile.duration_s - step_s / 2, step_s), profile.duration_s)
    ref = np.asarray(profile.at(t, interpolation), dtype=float)
    require(math.isfinite(tolerance_c) and tolerance_c >= 0, 'profile_beyond_authority',
            'tolerance_c', tolerance_c, '>= 0')

    def spans(excess, kind, times):
        return [e for e in _spans(times, excess, kind, step_s, profile.duration_s)
                if e.worst_c > tolerance_c]
    found = spans(authority.lowest_c - ref, 'below floor', t)
    found += spans(ref - authority.highest_c, 'above ceiling', t)
    w = authority.window_s
    tw = t[t + w <= profile.duration_s + 1e-9]
    if tw.size:
        r0 = ref[:tw.size]
        change = np.asarray(profile.at(tw + w, interpolation), dtype=float) - r0
        per_w = w / 3600.0
        can_up = authority.rate_at(r0, True) * per_w
        can_down = authority.rate_at(r0, False) * per_w
        found += spans(np.where(change > 0, change - can_up, 0.0), 'warming too fast', tw)
        found += spans(np.where(change < 0, can_down - change, 0.0), 'cooling too fast', tw)
    return sorted(found, key=lambda e: e.start_s)
