"""The report's numbers from a stream of aligned rows, in constant memory.

:class:`TrialAccumulator` takes chunks of rows (:class:`~peltier_chamber.report.load.Aligner`)
and keeps the streaming metrics of eqs (23)-(33) (:class:`~peltier_chamber.core.metrics.
StreamingMetrics`), the two regressions of the paper's figures, a :class:`~peltier_chamber.core.
metrics.Decimator` record for the whole-trial figures, the largest reference transients (for the
zooms), duty and power sums and the sample spacing. Accumulators of consecutive stretches of the
trial merge, so parts can be summarised in separate processes (:func:`summarise`) and joined in
time order (:func:`stitch`).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..core.metrics import Decimator, StreamingMetrics, StreamingRegression, _Neumaier
from .load import EDGE_S, FLAGS, Aligner, BagScan, PartInfo, read_events

CHANNELS = ('reference', 'air', 'face', 'face_reference', 'duty', 'error')


@dataclass(frozen=True)
class Plan:
    """What every accumulator of one report shares: the record's start and first bin width
    (each part's record doubles it as it needs; records merge at the widest)."""

    t0_s: float
    bin_s: float
    max_bins: int = 4000
    zoom_half_s: float = 3600.0
    cuts: tuple = ()            # (end_s, removed_s) of each gap (:func:`.gaps.cut_times`)
    # a pre-conditioned trial: the metrics cover rows from this time on (the profile part);
    # the record, the transients and the CSV keep every row
    profile_start_s: float = -math.inf

    def index_time(self, t_s: np.ndarray) -> np.ndarray:
        """The time axis of the time-integral indices: each gap's length (less one sample
        spacing) taken out after it, so a gap adds nothing to ISE, IAE, ITAE."""
        if not self.cuts:
            return t_s
        ends = np.array([c[0] for c in self.cuts])
        removed = np.cumsum([c[1] for c in self.cuts])
        i = np.searchsorted(ends, t_s, side='right')
        return t_s - np.concatenate(([0.0], removed))[i]



class TransientFinder:
    """The ``keep`` largest per-sample reference changes, at least two zoom windows apart
    (greedy, largest first), and the row before and after each."""

    def __init__(self, half_window_s: float, keep: int = 12) -> None:
        self.half_s = half_window_s
        self.keep = keep
        self.best: list[tuple[float, float, float, float]] = []   # (|step|, t_s, before, after)
        self.first = None             # (t_s, ref) of the first row
        self.last = None              # (t_s, ref) of the last row

    def add(self, t_s, ref) -> None:
        if t_s.size == 0:
            return
        if self.first is None:
            self.first = (float(t_s[0]), float(ref[0]))
            prev = ref[0]
        else:
            prev = self.last[1]
        step = np.abs(np.diff(ref, prepend=prev))
        step[~np.isfinite(step)] = 0.0
        k = min(self.keep * 4, step.size)
        idx = np.argpartition(step, step.size - k)[step.size - k:]
        before = np.concatenate(([prev], ref[:-1]))
        self._offer([(float(step[i]), float(t_s[i]), float(before[i]), float(ref[i]))
                     for i in idx if step[i] > 0])
        self.last = (float(t_s[-1]), float(ref[-1]))

    def _offer(self, cands) -> None:
        chosen = []
        for c in sorted(self.best + cands, key=lambda c: (-c[0], c[1])):
            if all(abs(c[1] - d[1]) > 2 * self.half_s for d in chosen):
                chosen.append(c)
                if len(chosen) == self.keep:
                    break
        self.best = chosen

    def merge(self, other: 'TransientFinder') -> None:
        if other.first is None:
            return
        cands = list(other.best)
        if self.last is not None:
            step = abs(other.first[1] - self.last[1])
            if step > 0 and math.isfinite(step):
                cands.append((step, other.first[0], self.last[1], other.first[1]))
        else:
            self.first = other.first
        self._offer(cands)
        self.last = other.last

    def centres(self, n: int = 3) -> list[tuple[float, float, float, float]]:
        return sorted(self.best[:n], key=lambda c: c[1])


class TrialAccumulator:
    """Everything the report computes from the rows of a stretch of the trial (see the module
    docstring). ``csv`` (an open text file or None) gets every row as it comes."""

    def __init__(self, plan: Plan, csv=None) -> None:
        self.plan = plan
        self.track = StreamingMetrics()                 # eqs (27)-(33), untimed
        self.index = StreamingMetrics()                 # eqs (23)-(26), rows with a duty
        self.face_fit = StreamingRegression()           # face on air (the paper: 1.57-1.84)
        self.record = Decimator(CHANNELS, max_bins=plan.max_bins, bin_s=plan.bin_s,
                                t0_s=plan.t0_s)
        self.transients = TransientFinder(plan.zoom_half_s)
        self.abs_duty = _Neumaier()
        self.present = np.zeros(5, dtype=np.int64)      # finite values per column and duty
        self.spacing: Counter = Counter()               # ns between consecutive rows
        self.first_ns = None
        self.last_ns = None
        self.csv = csv
        self.n_rows = 0                                 # every row (the metrics: the profile's)
        self.pre_rows = 0                               # rows before the profile's start

    def add(self, t_ns: np.ndarray, v: np.ndarray) -> None:
        """A chunk of rows: times (ns) and the ``(n, 5)`` values of :class:`Aligner`."""
        if t_ns.size == 0:
            return
        t_s = t_ns / 1e9
        ref, air, face, fref, duty = v.T
        self.record.add(t_s, {'reference': ref, 'air': air, 'face': face,
                              'face_reference': fref, 'duty': duty, 'error': air - ref})
        self.transients.add(t_s, ref)
        self.n_rows += t_s.size
        if t_s[0] < self.plan.profile_start_s:          # pre-conditioning: not in the metrics
            keep = t_s >= self.plan.profile_start_s
            self.pre_rows += int(t_s.size - keep.sum())
            t_s, ref, air, face, duty = t_s[keep], ref[keep], air[keep], face[keep], duty[keep]
        self.track.add(ref, air)
        self.index.add(ref, air, self.plan.index_time(t_s), 100.0 * duty)   # TV in % duty
        self.face_fit.add(air, face)
        self.abs_duty.add(np.nansum(np.abs(duty)))
        self.present += np.isfinite(v).sum(axis=0)
        gaps = np.diff(t_ns, prepend=self.last_ns if self.last_ns is not None else t_ns[0])
        self._count_spacing(gaps[1:] if self.last_ns is None else gaps)
        if self.first_ns is None:
            self.first_ns = int(t_ns[0])
        self.last_ns = int(t_ns[-1])
        if self.csv is not None:
            np.savetxt(self.csv, np.column_stack([t_ns / 1e9, v]), delimiter=',', fmt='%.9g')

    def _count_spacing(self, gaps) -> None:
        vals, counts = np.unique(gaps, return_counts=True)
        for g, c in zip(vals.tolist(), counts.tolist()):
            self.spacing[g] += c
        if len(self.spacing) > 256:                     # keep the common spacings only
            self.spacing = Counter(dict(self.spacing.most_common(128)))

    def merge(self, other: 'TrialAccumulator') -> None:
        """Add ``other``, a stretch that follows this one in time."""
        if other.first_ns is None:
            return
        self.track.merge(other.track)
        self.index.merge(other.index)
        self.face_fit.merge(other.face_fit)
        self.record.merge(other.record)
        self.transients.merge(other.transients)
        self.abs_duty.merge(other.abs_duty)
        self.n_rows += other.n_rows
        self.pre_rows += other.pre_rows
        self.present += other.present
        self.spacing.update(other.spacing)
        if self.last_ns is not None:
            self.spacing[other.first_ns - self.last_ns] += 1
        else:
            self.first_ns = other.first_ns
        self.last_ns = other.last_ns

    @property
    def rows(self) -> int:
        """Every row, the pre-conditioning's included (the metrics count the profile's)."""
        return self.n_rows

    def sample_time_s(self) -> float:
        """The median spacing of consecutive rows (the trial's sample time)."""
        if not self.spacing:
            return math.nan
        total = sum(self.spacing.values())
        acc = 0
        for g in sorted(self.spacing):
            acc += self.spacing[g]
            if 2 * acc >= total:
                return g / 1e9
        return math.nan


@dataclass
class PartResult:
    acc: TrialAccumulator
    head: list                  # events of times an earlier part may share (:func:`edges`)
    tail: list                  # ... a later part may share
    duty_end: float             # duty in force at the end of the middle
    power: _Neumaier
    power_count: int
    flags: dict
    incomplete: int
    middle_duty: bool = False   # the middle had a duty event (else the edge's duty holds on)
    carry: bool = False         # every event may be shared with both neighbours: all in head


def edges(part: PartInfo, prev_end_ns: int | None, next_start_ns: int | None
          ) -> tuple[int, int]:
    """``(head_until, tail_from)`` of ``part``: its events at or before ``head_until`` may
    share their sample time with an earlier part, those at or after ``tail_from`` with a later
    one. A part's span runs from its first to past its last message, so a time two parts share
    lies within both spans: ``prev_end_ns`` is the latest end of the earlier parts,
    ``next_start_ns`` the earliest start of the later ones (None: there is none). Each window
    is at most ``EDGE_S`` long, which bounds the memory whatever the neighbours' spans."""
    edge = int(EDGE_S * 1e9)
    head_until = part.start_ns - 1 if prev_end_ns is None else \
        min(prev_end_ns, part.start_ns + edge)
    tail_from = part.end_ns + 1 if next_start_ns is None else \
        max(next_start_ns, part.end_ns - edge)
    return head_until, tail_from


def summarise(scan: BagScan, part: PartInfo, plan: Plan, csv_path=None,
              prev_end_ns: int | None = None, next_start_ns: int | None = None) -> PartResult:
    """One part: its middle accumulated here, its edges (:func:`edges`) returned as events for
    :func:`stitch`. When the two edges meet, the whole part is head and ``carry`` is set: its
    events join the boundary after it together with the one before it. The head runs on to the
    part's first duty event (within ``EDGE_S``), so that the middle's rows hold the duty in
    force; rows of a part's middle before any duty of that part (none in its first
    ``EDGE_S``) have none (NaN)."""
    head_until, tail_from = edges(part, prev_end_ns, next_start_ns)
    carry = head_until >= tail_from
    # the head also runs to the part's first duty time (at most EDGE_S): the middle's rows then
    # start with the duty in force, which only the boundary knows before the part's first duty
    edge = int(EDGE_S * 1e9)
    first_duty_ns = math.inf
    csv = open(csv_path, 'w') if csv_path is not None and not carry else None
    middle_duty = False
    try:
        acc = TrialAccumulator(plan, csv)
        al = Aligner(acc.add)
        head, tail = [], []
        power, n_power = _Neumaier(), 0
        flags = dict.fromkeys(FLAGS, False)
        event = al.event
        for ev in read_events(scan, part):
            t_ns, name, v = ev
            if name == 'electrical_power':
                power.add(v)
                n_power += 1
            elif name in flags:
                flags[name] = flags[name] or bool(v)
            elif carry or t_ns <= head_until or (
                    t_ns < tail_from and t_ns <= first_duty_ns and t_ns - part.start_ns <= edge):
                head.append(ev)
                if name == 'duty':
                    al.duty = v
                    first_duty_ns = min(first_duty_ns, t_ns)
            elif t_ns >= tail_from:
                tail.append(ev)
            else:
                middle_duty = middle_duty or name == 'duty'
                event(t_ns, name, v)
        al.flush()
    finally:
        if csv is not None:
            csv.close()
    acc.csv = None
    return PartResult(acc, head, tail, al.duty, power, n_power, flags, al.incomplete,
                      middle_duty, carry)


def _summarise_job(args):
    return summarise(*args)


def stitch(results, plan: Plan, csv_paths=None):
    """Join the parts' results (an iterable, in time order, consumed one at a time) into the
    trial's: each boundary's rows from the tail of one part and the head of the next, between
    the two middles. Returns the trial's accumulator, its power sum and count, the flags and
    the count of incomplete sample times; ``csv_paths`` (one per boundary, parts + 1) get the
    boundary rows (none for the boundary before a carried part: its rows are in the next)."""
    total = TrialAccumulator(plan)
    power, n_power = _Neumaier(), 0
    flags = dict.fromkeys(FLAGS, False)
    incomplete = 0
    prev_tail, prev_duty = [], math.nan

    def edge(k, events, duty):
        """The boundary's rows; returns its incomplete sample times and the duty after it."""
        csv = open(csv_paths[k], 'w') if csv_paths else None
        try:
            acc = TrialAccumulator(plan, csv)
            al = Aligner(acc.add, duty=duty)
            for t_ns, name, v in sorted(events, key=lambda e: e[0]):
                al.event(t_ns, name, v)
            al.flush()
        finally:
            if csv is not None:
                csv.close()
        acc.csv = None
        total.merge(acc)
        return al.incomplete, al.duty

    k = 0                                     # boundaries done
    for res in results:
        power.merge(res.power)
        n_power += res.power_count
        flags = {f: flags[f] or res.flags[f] for f in FLAGS}
        if res.carry:
            # every event of the part may share its time with either neighbour: they join
            # the next boundary's (the duty before them stays); this boundary writes no rows
            prev_tail = prev_tail + res.head
            k += 1
            continue
        n_bad, duty = edge(k, prev_tail + res.head, prev_duty)
        incomplete += n_bad + res.incomplete
        total.merge(res.acc)
        prev_tail = res.tail
        prev_duty = res.duty_end if res.middle_duty else duty
        k += 1
    incomplete += edge(k, prev_tail, prev_duty)[0]
    return total, power, n_power, flags, incomplete


def summarise_bag(scan: BagScan, plan: Plan, *, jobs: int = 1, csv_dir=None):
    """Every part summarised (``jobs`` processes when > 1) and stitched (:func:`stitch`).
    With ``csv_dir``, the rows are written in pieces there and joined in order by the caller
    (:func:`csv_pieces` gives their order)."""
    n = len(scan.parts)
    mids = [None] * n if csv_dir is None else [csv_dir / f'.rows_{k:04d}_b.csv' for k in range(n)]
    # each part's neighbours: the latest end before it, the earliest start after it (edges)
    prev_end = [None] + list(np.maximum.accumulate([p.end_ns for p in scan.parts]))[:-1]
    next_start = list(np.minimum.accumulate([p.start_ns for p in scan.parts][::-1]))[::-1][1:]
    next_start.append(None)
    args = [(scan, p, plan, m, None if a is None else int(a), None if b is None else int(b))
            for p, m, a, b in zip(scan.parts, mids, prev_end, next_start)]
    if jobs > 1 and n > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
    edges = None if csv_dir is None else [csv_dir / f'.rows_{k:04d}_a.csv' for k in range(n + 1)]
    if jobs > 1 and n > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=min(jobs, n),
                                 mp_context=multiprocessing.get_context('fork')) as pool:
            # in part order, each merged as it comes and dropped
            return stitch(pool.map(_summarise_job, args), plan, edges)
    return stitch((summarise(*a) for a in args), plan, edges)


def csv_pieces(csv_dir, n_parts: int) -> list:
    """The row files of :func:`summarise_bag`, in time order."""
    out = []
    for k in range(n_parts + 1):
        out.append(csv_dir / f'.rows_{k:04d}_a.csv')
        if k < n_parts:
            out.append(csv_dir / f'.rows_{k:04d}_b.csv')
    return out


def zoom_windows(scan: BagScan, centres_s, half_s: float) -> list[dict[str, np.ndarray]]:
    """Full-rate rows of ``t ± half_s`` around each centre (second, windowed read)."""
    out = []
    for c in centres_s:
        lo, hi = int((c - half_s) * 1e9), int((c + half_s) * 1e9) + 1
        times, rows = [], []
        al = Aligner(lambda t, v: (times.append(t), rows.append(v)))
        for part in scan.parts:
            if part.end_ns < lo or part.start_ns > hi:
                continue
            for t_ns, name, v in read_events(scan, part, names=('reference', 'air_temperature',
                                                                  'duty'),
                                             start_ns=lo, stop_ns=hi):
                al.event(t_ns, name, v)
        al.flush()
        if rows:
            v = np.concatenate(rows)
            out.append({'t_s': np.concatenate(times) / 1e9, 'reference': v[:, 0],
                        'air': v[:, 1]})
        else:
            out.append({'t_s': np.empty(0), 'reference': np.empty(0), 'air': np.empty(0)})
    return out
