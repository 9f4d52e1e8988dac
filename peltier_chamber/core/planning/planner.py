"""The plan: the best tracking the identified chamber can do on a known trace (a linear program).

Formulation (``docs/tracking.md`` gives it in full)
----------------------------------------------------
On a grid of step h (60 s by default), over the whole trace or overlapping windows, with the
switched FOPDT chamber of Table 5 written as the superposition of a heating and a cooling
contribution (:mod:`.discretise`, exact ZOH with the fractional dead times)::

    minimise   sum_k e_k  +  eps * sum_j (d_h[j] + d_c[j])
    subject to x[k+1] = Phi x[k] + G0 u[k-N] + G1 u[k-N-1]     (the four chains, exact ZOH)
               -e_k <= air_k - r_k <= e_k                     (slack = |air - reference|)
               face_min <= face_k <= face_max                 (face limits, section 2.5)
               0 <= d_h, d_c <= duty_max,  d_h + d_c <= duty_max    (one H-bridge)

``eps`` (``duty_penalty``) is tiny: it picks the least-duty optimum among the equally good ones
(on a feasible hold every duty that tracks exactly would otherwise be optimal) and keeps the
two polarities from running at once; it changes the MAE by less than eps per unit duty.

No causal controller on this model can track better than the optimum: its MAE and max error
are the *bound*. Where even the optimum leaves |air - reference| above ``threshold_c``, the
trace is infeasible for the chamber: :attr:`Plan.infeasible` lists those segments.

Windows
-------
A long trace is planned in windows of ``window_s`` that overlap by ``overlap_s``: window j
is solved from the state committed by window j-1 (the chains' states and the duty history
still inside the dead times), and only its first ``window_s - overlap_s`` are committed. The
overlap is the look-ahead a window has past its committed part; with 2 h against a chamber time
constant of 27 min + 2 min of dead time the windowed bound is within a few thousandths of a
degree of the whole-trace one (``docs/tracking.md`` gives the measured figures).
"""
from __future__ import annotations

import math
import time
from bisect import bisect_left
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from ..errors import PeltierChamberError, is_finite_number, require
from ..fopdt import FopdtModel
from .discretise import DelayedChain, air_chain, face_chain

STARTS = ('settled', 'rest')
POLARITIES = ('exclusive', 'shared')


class PlanError(PeltierChamberError, ValueError):
    """A plan cannot be made: infeasible limits, a solver failure, a trace too long."""


@dataclass(frozen=True)
class PlanParams:
    """Settings of the plan. Temperatures in degC, times in s, duty as a fraction.

    ``start``: ``'settled'`` begins from the steady state that holds the first reference
    (clipped to the chamber's authority: what a pre-conditioned trial starts from); ``'rest'`` from zero duty, the face at
    ambient and the air at ``initial_air_c`` (default: the first reference), as the offline
    engine starts a trial.

    ``lead_s``: the chamber knows the start this long before it (a pre-conditioned trial
    announces its start ``PreconditionParams.lead_s`` ahead, 1200 s): the plan begins that much
    earlier, from the same start, with the first reference held and its error not counted, so
    the optimum may move the air before the trace's first moves (a pull-down at the start, a
    rise in the first minutes), rounded up to whole steps (:attr:`lead_planned_s`). The plan
    and its bound cover the trace from its time 0. 0 (the default): the bound of a trace from a
    settled chamber with no warning, the figure quoted since the plan was built.
    """

    step_s: float = 60.0
    ambient_c: float = 20.0
    face_min_c: float = -15.0
    face_max_c: float = 165.0
    duty_max: float = 1.0
    duty_penalty: float = 1e-4
    threshold_c: float = 0.2
    window_s: float = 6 * 3600.0        # math.inf: one LP over the whole trace
    overlap_s: float = 3600.0
    start: str = 'settled'
    polarity: str = 'shared'
    initial_air_c: float | None = None
    lead_s: float = 0.0
    max_lp_steps: int = 20_000          # one LP larger than this is refused (memory, time)
    time_limit_s: float = 600.0         # per LP, passed to HiGHS

    @property
    def lead_steps(self) -> int:
        """``lead_s`` in grid steps, rounded up (a longer warning can only lower the optimum,
        so the figure stays a bound for the lead asked)."""
        return int(math.ceil(self.lead_s / self.step_s - 1e-9))

    @property
    def lead_planned_s(self) -> float:
        """The warning the plan had: :attr:`lead_steps` grid steps (s)."""
        return self.lead_steps * self.step_s

    def __post_init__(self) -> None:
        o = 'PlanParams'

        def pos(name):
            v = getattr(self, name)
            require(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                    and not math.isnan(v), o, name, v, 'a number > 0')
        for name in ('step_s', 'window_s', 'time_limit_s'):
            pos(name)
        require(math.isfinite(self.step_s), o, 'step_s', self.step_s, 'finite')
        for name in ('ambient_c', 'face_min_c', 'face_max_c'):
            v = getattr(self, name)
            require(math.isfinite(v), o, name, v, 'a finite temperature (degC)')
        require(self.face_min_c < self.face_max_c, o, 'face_min_c',
                (self.face_min_c, self.face_max_c), 'below face_max_c')
        require(math.isfinite(self.duty_max) and 0 < self.duty_max <= 1, o, 'duty_max',
                self.duty_max, 'in (0, 1]')
        require(math.isfinite(self.duty_penalty) and 0 <= self.duty_penalty < 0.01, o,
                'duty_penalty', self.duty_penalty, 'in [0, 0.01) degC per unit duty and step')
        require(math.isfinite(self.threshold_c) and self.threshold_c > 0, o, 'threshold_c',
                self.threshold_c, 'a finite number > 0 degC')
        require(math.isfinite(self.overlap_s) and self.overlap_s >= 0, o, 'overlap_s',
                self.overlap_s, 'a finite number >= 0 s')
        if math.isfinite(self.window_s):
            require(self.window_s - self.overlap_s >= self.step_s, o, 'overlap_s',
                    self.overlap_s, f'at least one step ({self.step_s} s) below window_s '
                    f'({self.window_s} s)')
        require(self.start in STARTS, o, 'start', self.start, f'one of {STARTS}')
        require(self.polarity in POLARITIES, o, 'polarity', self.polarity,
                f'one of {POLARITIES}')
        require(self.initial_air_c is None or math.isfinite(self.initial_air_c), o,
                'initial_air_c', self.initial_air_c, 'None or a finite temperature')
        require(isinstance(self.lead_s, (int, float)) and math.isfinite(self.lead_s)
                and 0 <= self.lead_s <= 86400.0, o, 'lead_s', self.lead_s,
                'in [0, 86400] s (a pre-conditioned trial announces its start at most a day '
                'ahead, reference_player precondition_lead_s)')
        require(isinstance(self.max_lp_steps, int) and self.max_lp_steps >= 10, o,
                'max_lp_steps', self.max_lp_steps, 'an integer >= 10')


@dataclass(frozen=True)
class InfeasibleSegment:
    """Where even the optimum leaves |air - reference| > threshold: [start_s, end_s]."""

    start_s: float
    end_s: float
    worst_error_c: float       # air - reference at the worst grid point (+: too warm)
    # the way the optimum pushes the chamber there: 'cooling' or 'heating' (the sign of its mean
    # duty over the SEGMENT_LIMIT_S up to the worst point); '' (no duty known): read from the
    # error's sign
    limit: str = ''
    # where the error is against the limit (below the reference while cooling is short, above
    # while heating is): 'ahead' where the reference passes the air within SEGMENT_LIMIT_S
    # after the worst point (held back ahead of a move full duty could not follow), 'on' where
    # it does not (held back on a move it could not brake: a step up in the chilled band is
    # made with one short heating pulse, and what limits it is the cooling that stops the
    # warm-up); '' (not known): 'ahead'
    held: str = ''

    def __post_init__(self) -> None:
        if not self.limit:
            object.__setattr__(self, 'limit',
                               'cooling' if self.worst_error_c > 0 else 'heating')

    @property
    def shortfall(self) -> str:
        """What the chamber lacks here: cooling when the optimum cools (too warm; held below
        the reference ahead of a fall full cooling cannot follow later, or on a rise whose
        warm-up it must brake), heating when it heats (too cold; held above ahead of a rise,
        or on a fall whose pull-down it must brake)."""
        if self.limit == 'cooling':
            if self.worst_error_c > 0:
                return 'cannot cool enough'
            return ('cannot cool enough (held below the reference on a rise: braking the '
                    'warm-up needs cooling)' if self.held == 'on' else
                    'cannot cool enough (held below the reference ahead of a fall)')
        if self.worst_error_c <= 0:
            return 'cannot heat enough'
        return ('cannot heat enough (held above the reference on a fall: braking the '
                'pull-down needs heating)' if self.held == 'on' else
                'cannot heat enough (held above the reference ahead of a rise)')

    def to_dict(self) -> dict:
        return {'start_s': self.start_s, 'end_s': self.end_s,
                'worst_error_c': self.worst_error_c, 'limit': self.limit, 'held': self.held,
                'shortfall': self.shortfall}

    @classmethod
    def from_dict(cls, d: dict) -> 'InfeasibleSegment':
        """The segment of :meth:`to_dict` (a file without ``limit``: the error's sign)."""
        return cls(float(d['start_s']), float(d['end_s']), float(d['worst_error_c']),
                   str(d.get('limit', '')), str(d.get('held', '')))


class InfeasibleAhead:
    """Whether a segment the plan cannot follow overlaps the next ``ahead_s`` of profile time:
    ``InfeasibleAhead(plan.infeasible, 1800.0)(profile_time_s)`` (the reference player's
    ``infeasible_ahead``). The segments are disjoint and in time order (:attr:`Plan.infeasible`),
    so one bisection on their ends answers: the first segment not yet over, and whether it
    starts within the look-ahead."""

    def __init__(self, segments, ahead_s: float) -> None:
        require(is_finite_number(ahead_s) and ahead_s >= 0, 'InfeasibleAhead', 'ahead_s',
                ahead_s, 'a finite number >= 0 s')
        self.segments = tuple(segments)
        self.ahead_s = float(ahead_s)
        self._ends = [s.end_s for s in self.segments]
        self._starts = [s.start_s for s in self.segments]

    def __call__(self, profile_time_s: float) -> bool:
        i = bisect_left(self._ends, profile_time_s)
        return i < len(self._ends) and self._starts[i] <= profile_time_s + self.ahead_s


@dataclass(frozen=True)
class Plan:
    """The optimum on the grid ``t_s``; errors are planned air minus reference."""

    t_s: np.ndarray
    reference_c: np.ndarray
    air_c: np.ndarray
    face_c: np.ndarray
    duty_heat: np.ndarray       # d_h per grid step (held over [t_k, t_k + h)); last = previous
    duty_cool: np.ndarray
    params: PlanParams
    windows: int
    solve_s: float
    infeasible: tuple[InfeasibleSegment, ...] = field(default=())
    profile_sha256: str = ''    # plan_profile: the trace planned (Profile.sha256), and how it
    interpolation: str = ''     # was interpolated; '' for plan_reference on a bare array

    @property
    def error_c(self) -> np.ndarray:
        return self.air_c - self.reference_c

    @property
    def bound_mae_c(self) -> float:
        return float(np.mean(np.abs(self.error_c)))

    @property
    def bound_max_c(self) -> float:
        return float(np.max(np.abs(self.error_c)))

    @property
    def duty(self) -> np.ndarray:
        """Signed duty (+ heats) per grid step."""
        return self.duty_heat - self.duty_cool

    def face_at(self, t_s):
        """Planned face temperature at time(s) ``t_s`` (linear between grid points)."""
        return np.interp(t_s, self.t_s, self.face_c)

    def air_at(self, t_s):
        return np.interp(t_s, self.t_s, self.air_c)

    def to_dict(self, trajectories: bool = True) -> dict:
        d = {'bound_mae': self.bound_mae_c, 'bound_max': self.bound_max_c,
             'infeasible': [s.to_dict() for s in self.infeasible],
             'step_s': self.params.step_s, 'ambient_c': self.params.ambient_c,
             'start': self.params.start, 'lead_s': self.params.lead_planned_s,
             'windows': self.windows, 'solve_s': self.solve_s,
             'threshold_c': self.params.threshold_c, 'profile_sha256': self.profile_sha256,
             'interpolation': self.interpolation}
        if trajectories:
            d['trajectories'] = {k: getattr(self, k).tolist() for k in (
                't_s', 'reference_c', 'air_c', 'face_c', 'duty_heat', 'duty_cool')}
        return d


class _Model:
    """The four chains on the grid and the column/row layout of one window's LP."""

    def __init__(self, models: Mapping[str, FopdtModel], step_s: float,
                 face_in_lp: bool = True) -> None:
        g_t, g_h, g_c = models['G_T'], models['G_Dh'], models['G_Dc']
        # chain order: air heat, air cool [, face heat, face cool]; input 0 = d_h, 1 = d_c
        self.face_chains = [face_chain(g_h, 1.0, step_s), face_chain(g_c, -1.0, step_s)]
        self.chains: list[DelayedChain] = [air_chain(g_h, g_t, 1.0, step_s),
                                           air_chain(g_c, g_t, -1.0, step_s)]
        self.inputs = (0, 1, 0, 1)
        if face_in_lp:
            self.chains += self.face_chains
        self.offsets = np.cumsum([0] + [c.order for c in self.chains])[:-1]
        self.m = int(sum(c.order for c in self.chains))
        self.past = max(c.n for c in self.chains + self.face_chains) + 1   # duty history read
        self.face_row = np.zeros(self.m)
        self.air_row = np.zeros(self.m)
        for i, (ch, o) in enumerate(zip(self.chains, self.offsets)):
            row = self.air_row if i < 2 else self.face_row
            row[o:o + ch.order] = ch.c
        self._cache: dict = {}

    def steady_state(self, d_h: float, d_c: float) -> np.ndarray:
        """Chain states held at constant duties."""
        x = np.zeros(self.m)
        for ch, o, inp in zip(self.chains, self.offsets, self.inputs):
            u = (d_h, d_c)[inp]
            x[o:o + ch.order] = np.linalg.solve(np.eye(ch.order) - ch.phi, (ch.g0 + ch.g1) * u)
        return x

    def holding_duty(self, air_offset_c: float, duty_max: float) -> tuple[float, float]:
        """(d_h, d_c) that hold the air ``air_offset_c`` above ambient (eq. 19 and Table 5
        static gains), clipped to ``duty_max`` when the chamber cannot hold it."""
        gain_h = self.chains[0].dc_gain        # Gamma * Omega_h
        gain_c = -self.chains[1].dc_gain       # Gamma * Omega_c
        if air_offset_c >= 0:
            return min(air_offset_c / gain_h, duty_max), 0.0
        return 0.0, min(-air_offset_c / gain_c, duty_max)

    def matrices(self, n: int):
        if n not in self._cache:
            self._cache[n] = self._build(n)
        return self._cache[n]

    def _build(self, n: int):
        m, past = self.m, self.past
        n_x = (n + 1) * m
        n_u = 2 * (n + past)
        n_e = n + 1
        ux = lambda j, inp: n_x + 2 * (j + past) + inp   # noqa: E731  duty column, j >= -past
        ks = np.arange(n)
        rows, cols, vals = [], [], []
        r0 = 0
        # dynamics: x[k+1] - Phi x[k] - G0 u[k-N] - G1 u[k-N-1] = 0
        for ch, o, inp in zip(self.chains, self.offsets, self.inputs):
            q = ch.order
            for i in range(q):
                row = r0 + ks * q + i
                rows.append(row), cols.append((ks + 1) * m + o + i), vals.append(np.ones(n))
                for jj in range(q):
                    if ch.phi[i, jj] != 0:
                        rows.append(row), cols.append(ks * m + o + jj)
                        vals.append(np.full(n, -ch.phi[i, jj]))
                for g, lag in ((ch.g0, ch.n), (ch.g1, ch.n + 1)):
                    if g[i] != 0:
                        rows.append(row), cols.append(ux(ks - lag, inp))
                        vals.append(np.full(n, -g[i]))
            r0 += n * q
        n_eq = r0
        a_eq = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(n_eq, n_x + n_u + n_e))
        # inequalities: +-(air_k) - e_k <= +-(r_k - amb); +-face_k <= limits; d_h + d_c <= max
        rows, cols, vals = [], [], []
        kk = np.arange(n + 1)
        r0 = 0
        for sign in (1.0, -1.0):
            for j in np.flatnonzero(self.air_row):
                rows.append(r0 + kk), cols.append(kk * m + j)
                vals.append(np.full(n + 1, sign * self.air_row[j]))
            rows.append(r0 + kk), cols.append(n_x + n_u + kk), vals.append(-np.ones(n + 1))
            r0 += n + 1
        for sign in (1.0, -1.0):
            for j in np.flatnonzero(self.face_row):
                rows.append(r0 + kk), cols.append(kk * m + j)
                vals.append(np.full(n + 1, sign * self.face_row[j]))
            r0 += n + 1
        jj = np.arange(-past, n)
        for inp in (0, 1):
            rows.append(r0 + jj + past), cols.append(ux(jj, inp)), vals.append(np.ones(jj.size))
        r0 += jj.size
        a_ub = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(r0, n_x + n_u + n_e))
        return a_eq, a_ub, (n_x, n_u, n_e)


# HiGHS's dual simplex first; on numerical difficulties (status 4: met on a few windows of the
# 36-day trace) its interior-point method, which solves them
_METHODS = ('highs-ds', 'highs-ipm')


def _solve(cost, a_ub, b_ub, a_eq, lb, ub, time_limit_s):
    bounds = np.column_stack((lb, ub))
    b_eq = np.zeros(a_eq.shape[0])
    for method in _METHODS:
        res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds,
                      method=method, options={'time_limit': time_limit_s})
        if res.status != 4:
            break
    return res


def _run_chain(ch: DelayedChain, u: np.ndarray, u_before: float, x0: float) -> np.ndarray:
    """Output of a first-order chain at grid points 0 .. len(u), from state ``x0`` with the
    duty ``u_before`` held before step 0."""
    from scipy.signal import lfilter
    full = np.concatenate((np.full(ch.n + 1, u_before), u))
    drive = ch.g0[0] * full[1:][:u.size] + ch.g1[0] * full[:-1][:u.size]
    phi = ch.phi[0, 0]
    x = lfilter([1.0], [1.0, -phi], drive, zi=[phi * x0])[0]
    return np.concatenate(([x0], x))


def _checked(res, where: str):
    if res.status != 0 or res.x is None:
        cause = {1: 'iteration or time limit reached', 2: 'the constraints are infeasible',
                 3: 'the problem is unbounded', 4: 'numerical difficulties'}.get(
                     res.status, 'solver failure')
        raise PlanError(f'plan: {where}: HiGHS failed: {cause} ({res.message})')
    return res


def default_models() -> dict[str, FopdtModel]:
    from ..config import load_models
    return load_models()


SEGMENT_LIMIT_S = 600.0        # the time up to a segment's worst point that says its limit


def _segments(t_s: np.ndarray, air: np.ndarray, ref: np.ndarray, threshold: float,
              duty: np.ndarray) -> tuple:
    """The runs of |air - ref| > threshold, with the plan's signed duty per grid point: each
    segment's limit is the sign of the mean duty over the SEGMENT_LIMIT_S up to the worst
    point (the optimum cooling hard while below the reference is cooling ahead of a fall;
    checked against re-plans with one chain's gain raised, docs/tracking.md), and where the
    error is against the limit, whether the reference passes the air within SEGMENT_LIMIT_S
    after it (``held``)."""
    err = air - ref
    bad = np.abs(err) > threshold
    if not bad.any():
        return ()
    edges = np.diff(np.concatenate(([0], bad.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    out = []
    steps = max(int(round(SEGMENT_LIMIT_S / (t_s[1] - t_s[0]))), 1) if t_s.size > 1 else 1
    for a, b in zip(starts, ends):
        w = a + int(np.argmax(np.abs(err[a:b + 1])))
        push = float(np.mean(duty[max(w - steps, 0):w + 1]))
        limit = 'cooling' if push < 0 else 'heating' if push > 0 else ''
        after = ref[w:w + steps + 1]
        held = ''
        if limit == 'cooling' and err[w] < 0:
            held = 'ahead' if after.min() < air[w] else 'on'
        elif limit == 'heating' and err[w] > 0:
            held = 'ahead' if after.max() > air[w] else 'on'
        out.append(InfeasibleSegment(float(t_s[a]), float(t_s[b]), float(err[w]), limit, held))
    return tuple(out)


def plan_reference(t_s, reference_c, models: Mapping[str, FopdtModel] | None = None,
                   params: PlanParams = PlanParams()) -> Plan:
    """Plan a reference sampled on the grid ``t_s = k * params.step_s`` (k = 0, 1, ...).

    Raises
    ------
    PlanError
        Limits the chamber cannot satisfy, a single LP longer than ``max_lp_steps``, a
        non-finite reference or a solver failure (the message names the window and the cause).
    """
    t_s = np.asarray(t_s, dtype=float)
    ref = np.asarray(reference_c, dtype=float)
    h = params.step_s
    if ref.ndim != 1 or ref.size < 2 or ref.shape != t_s.shape:
        raise PlanError(f'plan: the reference needs >= 2 samples on the grid (got shapes '
                        f'{t_s.shape}, {ref.shape})')
    if not np.all(np.isfinite(ref)):
        k = int(np.flatnonzero(~np.isfinite(ref))[0])
        raise PlanError(f'plan: the reference is not finite at t = {t_s[k]} s')
    if not np.allclose(t_s, np.arange(t_s.size) * h, rtol=0, atol=1e-6 * h):
        raise PlanError(f'plan: t_s must be the grid k * {h} s from 0')
    amb = params.ambient_c
    if not params.face_min_c <= amb <= params.face_max_c:
        raise PlanError(f'plan: infeasible limits: the face limits [{params.face_min_c}, '
                        f'{params.face_max_c}] degC exclude the face at rest (the ambient, '
                        f'{amb} degC)')
    models = models or default_models()
    # the face is a sum of chains with positive step responses driven by duties in
    # [0, duty_max]: it stays within ambient - Omega_c ... ambient + Omega_h, so where that range
    # is inside the face limits they cannot bind and the face chains leave the LP (a third
    # fewer variables); the face trajectory is then computed from the planned duties
    reach_lo = amb - models['G_Dc'].gain * params.duty_max
    reach_hi = amb + models['G_Dh'].gain * params.duty_max
    face_in_lp = reach_lo < params.face_min_c or reach_hi > params.face_max_c
    model = _Model(models, h, face_in_lp)
    n_lead = params.lead_steps                    # steps before the trace, not scored
    if n_lead:
        ref = np.concatenate((np.full(n_lead, ref[0]), ref))
    n_total = ref.size - 1
    if math.isfinite(params.window_s):
        n_win = max(int(round(params.window_s / h)), 1)
        n_commit = max(int(round((params.window_s - params.overlap_s) / h)), 1)
    else:
        n_win = n_commit = n_total
    if min(n_win, n_total) > params.max_lp_steps:
        raise PlanError(f'plan: trace too long for one LP: {min(n_win, n_total)} steps of {h} s '
                        f'> max_lp_steps = {params.max_lp_steps}; plan it in windows '
                        '(PlanParams.window_s)')

    x_all = np.empty((n_total + 1, model.m))
    u_all = np.zeros((n_total, 2))
    past_u = np.zeros((model.past, 2))        # duties of steps -past .. -1
    if params.start == 'rest':
        x0 = np.zeros(model.m)
        air0 = ref[0] if params.initial_air_c is None else params.initial_air_c
        x0[model.offsets[0] + 1] = air0 - amb    # the air's free response from air0
    else:
        d0 = model.holding_duty(ref[0] - amb, params.duty_max)
        past_u[:] = d0
        x0 = model.steady_state(*d0)
    initial_u = past_u[0].copy()
    start = time.perf_counter()
    k0 = 0
    windows = 0
    while True:
        n = min(n_win, n_total - k0)
        last = k0 + n == n_total
        a_eq, a_ub, (n_x, n_u, n_e) = model.matrices(n)
        r = ref[k0:k0 + n + 1] - amb
        b_ub = np.concatenate((r, -r, np.full(n + 1, params.face_max_c - amb),
                               np.full(n + 1, amb - params.face_min_c),
                               np.full(n + model.past, params.duty_max)))
        lb = np.concatenate((np.full(n_x, -np.inf), np.zeros(n_u), np.zeros(n_e)))
        ub = np.concatenate((np.full(n_x, np.inf), np.full(n_u, params.duty_max),
                             np.full(n_e, np.inf)))
        lb[:model.m] = ub[:model.m] = x0
        lb[n_x:n_x + 2 * model.past] = ub[n_x:n_x + 2 * model.past] = past_u.ravel()
        cost = np.concatenate((np.zeros(n_x), np.full(n_u, params.duty_penalty), np.ones(n_e)))
        if k0 < n_lead:
            cost[n_x + n_u:n_x + n_u + n_lead - k0] = 0.0    # the lead: not scored
        cost[n_x:n_x + 2 * model.past] = 0.0
        where = (f'window {windows + 1} ({(k0 - n_lead) * h / 3600:.2f}-'
                 f'{(k0 + n - n_lead) * h / 3600:.2f} h)')
        res = _checked(_solve(cost, a_ub, b_ub, a_eq, lb, ub, params.time_limit_s), where)
        if params.polarity == 'exclusive':
            # pass 2: each step keeps the polarity pass 1 used more, the other is held at 0
            u = res.x[n_x:n_x + n_u].reshape(n + model.past, 2)[model.past:]
            heat = u[:, 0] >= u[:, 1]
            cols = n_x + 2 * (model.past + np.arange(n))
            ub[cols[~heat]] = 0.0
            ub[cols[heat] + 1] = 0.0
            res = _checked(_solve(cost, a_ub, b_ub, a_eq, lb, ub, params.time_limit_s), where)
        x = res.x[:n_x].reshape(n + 1, model.m)
        u = res.x[n_x:n_x + n_u].reshape(n + model.past, 2)
        keep = n if last else min(n_commit, n)
        x_all[k0:k0 + keep + 1] = x[:keep + 1]
        u_all[k0:k0 + keep] = u[model.past:model.past + keep]
        windows += 1
        if last and keep == n:
            break
        full_u = u[:model.past + keep]            # the history the next window reads
        # the committed history, made exactly admissible (HiGHS returns it to ~1e-9; a fixed
        # duty a hair outside [0, duty_max] or over the bridge limit makes the next LP fail)
        past_u = full_u[-model.past:].clip(0.0, params.duty_max)
        over = past_u.sum(axis=1) > params.duty_max
        past_u[over] *= params.duty_max / past_u[over].sum(axis=1, keepdims=True)
        x0 = x[keep].copy()
        k0 += keep
    solve_s = time.perf_counter() - start

    air = amb + x_all @ model.air_row
    if face_in_lp:
        face = amb + x_all @ model.face_row
    else:
        face = amb + sum(_run_chain(ch, u_all[:, inp], initial_u[inp],
                                    ch.dc_gain * initial_u[inp])   # settled, or 0 at rest
                         for ch, inp in zip(model.face_chains, (0, 1)))
    d_h = np.append(u_all[:, 0], u_all[-1, 0]).clip(0.0, params.duty_max)
    d_c = np.append(u_all[:, 1], u_all[-1, 1]).clip(0.0, params.duty_max)
    ref, air, face, d_h, d_c = (a[n_lead:] for a in (ref, air, face, d_h, d_c))
    return Plan(t_s, ref, air, face, d_h, d_c, params, windows, solve_s,
                _segments(t_s, air, ref, params.threshold_c, d_h - d_c))


def plan_profile(profile, models: Mapping[str, FopdtModel] | None = None,
                 params: PlanParams = PlanParams(), interpolation: str = 'linear') -> Plan:
    """Plan a :class:`~peltier_chamber.core.profiles.Profile` on the grid of ``params.step_s``
    (the reference interpolated as the player plays it; the grid covers the whole profile)."""
    h = params.step_s
    n = int(math.ceil(profile.duration_s / h - 1e-9))
    t = np.arange(n + 1) * h
    plan = plan_reference(t, profile.at(t, interpolation), models, params)
    return replace(plan, profile_sha256=profile.sha256, interpolation=interpolation)


def read_plan(path, profile=None, interpolation: str | None = None,
              ambient_c: float | None = None, text: str | None = None
              ) -> tuple[InfeasibleSegment, ...]:
    """The infeasible segments of a plan written by ``peltier-chamber plan --json FILE``
    (:meth:`Plan.to_dict`), checked against what it is used for: the
    :class:`~peltier_chamber.core.profiles.Profile` (its ``sha256``), the interpolation and the
    ambient, each when given. Refused with the file and the field (:class:`PlanError`): a
    missing or unreadable file, a field missing or of the wrong type, or a plan made for
    another trace, interpolation or ambient. ``text``: the plan's JSON itself (``path`` then
    only names it in the messages)."""
    import json
    try:
        if text is not None:
            d = json.loads(text)
        else:
            with open(path) as f:
                d = json.load(f)
    except OSError as exc:
        raise PlanError(f'plan {path}: cannot be read ({exc.strerror or exc})') from None
    except ValueError as exc:
        raise PlanError(f'plan {path}: not JSON ({exc})') from None
    if not isinstance(d, dict):
        raise PlanError(f'plan {path}: a JSON object expected, found {type(d).__name__}')

    def field_(name, kind):
        if name not in d:
            raise PlanError(f'plan {path}: field {name!r} missing (written by peltier-chamber '
                            'plan PROFILE --json FILE?)')
        v = d[name]
        if not isinstance(v, kind) or isinstance(v, bool):
            raise PlanError(f'plan {path}: field {name!r} = {v!r} is not a '
                            f'{getattr(kind, "__name__", "number")}')
        return v

    segments = []
    keys = ('start_s', 'end_s', 'worst_error_c')
    for i, seg in enumerate(field_('infeasible', list)):
        if not (isinstance(seg, dict) and all(
                k in seg and is_finite_number(seg[k]) for k in keys)):
            raise PlanError(f'plan {path}: infeasible[{i}] = {seg!r} is not a segment '
                            f'({", ".join(keys)}: finite numbers)')
        s = InfeasibleSegment.from_dict(seg)
        if not (s.end_s >= s.start_s and (not segments or s.start_s > segments[-1].end_s)):
            raise PlanError(f'plan {path}: infeasible[{i}] [{s.start_s}, {s.end_s}] s is not a '
                            'finite interval after the previous segment')
        segments.append(s)
    if profile is not None:
        digest = field_('profile_sha256', str)
        if digest != profile.sha256:
            raise PlanError(f'plan {path}: profile_sha256 {digest[:12] or "(none)"}... is not '
                            f'the trace played ({profile.source}: {profile.sha256[:12]}...): '
                            f'a plan of another trace; plan this one with peltier-chamber plan '
                            f'{profile.source} --json {path}')
    if interpolation is not None and field_('interpolation', str) != interpolation:
        raise PlanError(f'plan {path}: interpolation {d["interpolation"]!r}, the player '
                        f'interpolates {interpolation!r}')
    if ambient_c is not None:
        amb = field_('ambient_c', (int, float))
        if amb != ambient_c:
            raise PlanError(f'plan {path}: ambient_c {amb!r} degC, the player assumes '
                            f'{ambient_c!r} degC (plan_ambient_c)')
    return tuple(segments)
