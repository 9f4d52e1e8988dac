"""The main job, ``peltier-chamber run``: bring up the graph, play the profile to its end, stop
every node, return what went over the graph (tracking metrics, a decimated record, and the
aligned samples when asked).

Memory is constant in the trial length (``docs/unattended.md``): the monitor keeps streaming
metrics and a min / max / mean record per time bin; ``keep_series=True`` also keeps every
aligned sample (what the graph-versus-engine tests compare to 1e-9).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.metrics import trial_metrics
from .bringup import ChamberSpec, InProcessChamber, ProcessChamber
from .common import make_executor, shut_down


@dataclass
class GraphTrial:
    """One chamber's trial: ``metrics`` are the array metrics of ``series`` when the series were
    kept (exact MedAE), else ``stream_metrics`` (MedAE to half a 0.001 °C bin); ``record`` is the
    decimated record (``t_s`` and ``<topic>_min/_max/_mean``); ``first_sample`` is the sample the
    run started at (0, or where a resumed trial continued)."""

    spec: ChamberSpec
    series: dict[str, np.ndarray] | None
    metrics: dict
    wall_s: float
    samples: int
    stream_metrics: dict | None = None
    record: dict | None = None
    first_sample: int = 0
    incomplete_samples: int = 0
    late_values: int = 0
    accumulator: object = None           # the StreamingMetrics of this run's samples

    @property
    def steps_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s > 0 else float('inf')


def format_duration(s: float) -> str:
    """``1 d 02:03:04`` / ``02:03:04`` (for progress lines)."""
    if not math.isfinite(s):
        return '--:--:--'
    s = int(round(s))
    d, s = divmod(s, 86400)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    return (f'{d} d ' if d else '') + f'{h:02d}:{m:02d}:{s:02d}'


def _trial_mae_c(monitor, plan) -> float:
    """The progress line's MAE: the whole trial's, on a resume too (not the resumed part's)."""
    al = monitor.aligner
    return al.mae_c if plan is None else plan.whole_trial_mae_c(al.metrics)


class Progress:
    """The progress of ``run``: on a terminal (``mode='tty'``) one line rewritten at least once
    a second; otherwise (``mode='lines'``) one line per 10 % of the trial. Each line: percent,
    simulated time, steps/s, ETA, running MAE."""

    def __init__(self, mode: str, total: int, dt_s: float, first: int = 0,
                 stream=None, clock=time.perf_counter, period_s: float = 0.5) -> None:
        if mode not in ('tty', 'lines'):
            raise ValueError(f'Progress mode {mode!r}: tty or lines')
        self.mode, self.total, self.dt_s, self.first = mode, max(total, 1), dt_s, first
        self.stream = stream or sys.stderr
        self.clock = clock
        self.period_s = period_s
        self.start = clock()
        self._created = self.start
        self._last = -math.inf
        self._decile = int(10 * first / self.total)
        self._pre_next_s = 0.0          # the next pre-conditioning line (lines mode), chamber s
        self.lines = 0

    def line(self, done: int, mae_c: float, now: float) -> str:
        wall = now - self.start
        run = max(done - self.first, 0)
        rate = run / wall if wall > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else math.inf
        mae = f'{mae_c:.4f} °C' if math.isfinite(mae_c) else '-'
        # t: the chamber time of the newest sample (sample 0 is at t = 0)
        t = format_duration(max(done - 1, 0) * self.dt_s)
        return (f'run: {100.0 * done / self.total:5.1f} %  t = {t}'
                f'  {rate:,.0f} steps/s  ETA {format_duration(eta)}  MAE {mae}')

    def restart_at(self, first: int) -> None:
        """Count the rate, the ETA and the 10-% lines from ``first`` samples done, now (a
        pre-conditioned trial: from its profile's first sample in this run)."""
        self.first = first
        self.start = self.clock()
        self._decile = int(10 * first / self.total)

    def update(self, done: int, mae_c: float, preconditioning: bool = False,
               chamber_samples: int = 0) -> None:
        """``preconditioning``: a chamber has not started its profile (the tty line says so
        with the chamber time, ``chamber_samples`` of ``dt_s``; the lines mode writes that line
        once an hour of chamber time; the 10-% lines count the profile only)."""
        now = self.clock()
        if preconditioning:
            t_s = max(chamber_samples - 1, 0) * self.dt_s
            text = (f'run: pre-conditioning, t = {format_duration(t_s)} of chamber time '
                    '(the first reference held until the air has settled, then for the '
                    f'announced lead), {format_duration(now - self._created)} of wall time')
            if self.mode == 'tty' and now - self._last >= self.period_s:
                self._last = now
                self.stream.write('\r' + text + '\x1b[K')
                self.stream.flush()
                self.lines += 1
            elif self.mode == 'lines' and t_s >= self._pre_next_s:
                self._pre_next_s = (t_s // 3600.0 + 1.0) * 3600.0
                self.stream.write(text + '\n')
                self.stream.flush()
                self.lines += 1
            return
        if self.mode == 'tty':
            if now - self._last >= self.period_s:
                self._last = now
                self.stream.write('\r' + self.line(done, mae_c, now) + '\x1b[K')
                self.stream.flush()
                self.lines += 1
            return
        decile = int(10 * done / self.total)
        if decile > self._decile:
            self._decile = decile
            self.stream.write(self.line(done, mae_c, now) + '\n')
            self.stream.flush()
            self.lines += 1

    def close(self, done: int, mae_c: float) -> None:
        now = self.clock()
        if self.mode == 'tty':
            self.stream.write('\r' + self.line(done, mae_c, now) + '\x1b[K\n')
        elif int(10 * done / self.total) > self._decile:
            self.stream.write(self.line(done, mae_c, now) + '\n')
        self.stream.flush()


def _spin(ex, context, timeout_s: float = 0.05, monitor=None) -> None:
    """One turn of the supervisor's loop: at most ``timeout_s`` (about: the monitor's heartbeat
    ends the turn within 20 ms of steady time; without it a busy EventsExecutor ignores the
    timeout)."""
    from rclpy.executors import ExternalShutdownException
    from .common import spin_once
    try:
        # Ctrl-C is taken between callbacks by spin_once (never raised inside one)
        spin_once(ex, timeout_s, context.ok,
                  future=monitor.wake_future() if monitor is not None else None)
    except ExternalShutdownException:  # SIGINT / SIGTERM: rclpy shut the context down
        raise KeyboardInterrupt from None


def _pre_samples(monitor, spec) -> int | None:
    """The chamber's samples before its profile: 0 without pre-conditioning, None while it
    pre-conditions (the player has not said where the profile starts)."""
    if not spec.precondition:
        return 0
    start = monitor.aligner.profile_start_ns
    return None if start is None else int(round(start / 1e9 / spec.dt_s))


def _samples(monitor, spec, n: int) -> int:
    """Samples the chamber runs: ``n``, plus the pre-conditioning once the player has said
    where the profile starts."""
    return n + (_pre_samples(monitor, spec) or 0)


def _profile_done(monitor, spec, k0: int) -> int | None:
    """Samples of the profile done (the progress, the interrupted line): the chamber's
    samples less the pre-conditioning; None while a chamber pre-conditions."""
    pre = _pre_samples(monitor, spec)
    return None if pre is None else max(k0 + monitor.count() - pre, 0)


def _progress_of(monitors, specs, firsts) -> tuple[int, bool]:
    """(profile samples done over every chamber, whether one is still pre-conditioning)."""
    done = [_profile_done(m, s, k0) for m, s, k0 in zip(monitors, specs, firsts)]
    return sum(d or 0 for d in done), any(d is None for d in done)


def _check(chambers) -> None:
    bad = [f for c in chambers for f in c.failed()]
    if bad:
        raise RuntimeError('; '.join(bad))


def _progress_mode(progress) -> str | None:
    if progress is True:
        return 'tty'
    if progress in (None, False):
        return None
    return progress


def run_graph(specs: list[ChamberSpec], *, processes: bool = False, progress=False,
              timeout_s: float | None = None, discovery_timeout_s: float = 30.0,
              bags: list | None = None, storage: str = 'mcap', flush_interval_s: float = 60.0,
              keep_series: bool = True, resume: list | None = None,
              on_started=None) -> list[GraphTrial]:
    """Run every chamber to its end; Ctrl-C stops all nodes cleanly and re-raises.

    ``progress``: False, ``'tty'`` (True) or ``'lines'`` (:class:`Progress`, on stderr), or an
    object with ``update(done_samples, mae_c)`` and ``close(done_samples, mae_c)``.
    ``keep_series``: also return every aligned sample (memory grows with the trial; False for
    long trials). ``resume``: per chamber None or a
    :class:`~peltier_chamber.nodes.resume.ResumePlan` (one process or one process per node):
    the plant, profile clock and bag continue where the interrupted trial left off. ``on_started(chambers)``
    is called once the trial has started (tests inject faults from there)."""
    import rclpy
    from rclpy.parameter import Parameter
    from .monitor import TrialMonitor
    specs = [s.resolved() for s in specs]
    plans = list(resume) if resume else [None] * len(specs)
    firsts = [p.first_sample if p else 0 for p in plans]
    totals = [s.samples for s in specs]
    expected = [n - k0 for n, k0 in zip(totals, firsts)]
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--log-level', specs[0].log_level])
    chambers, monitors, recorders, alarms = [], [], [], []
    try:
        ex = make_executor(context)
        for i, s in enumerate(specs):
            cli = ['--ros-args', *s.remaps()]
            tap = None
            if bags:
                from .recorder import Recorder
                overrides = [Parameter('bag', value=str(bags[i])),
                             Parameter('storage', value=storage),
                             Parameter('flush_interval_s', value=float(flush_interval_s)),
                             Parameter('clock_wait_s', value=0.0),   # plant_sim's /clock
                             Parameter('trial_duration_s', value=float(s.duration_s))]
                if plans[i]:           # a resume: new parts after the folder's last one
                    overrides.append(Parameter('append', value=True))
                rec = Recorder(namespace=s.namespace, context=context, cli_args=cli,
                               parameter_overrides=overrides)
                if plans[i]:
                    plans[i].check_recorder(rec)
                recorders.append(rec)
                ex.add_node(rec)
                tap = rec.tap          # the monitor reads the recorder's batches
                from .alarm_node import AlarmNode       # alarms.jsonl next to the parts
                alarm = AlarmNode(namespace=s.namespace, context=context, cli_args=cli, tap=tap,
                                  parameter_overrides=[
                                      Parameter('use_sim_time', value=True),
                                      Parameter('precondition', value=bool(s.precondition)),
                                      Parameter('alarms_file',
                                                value=str(Path(bags[i]) / 'alarms.jsonl'))]
                                  # a resume continues a trial that had its start: no
                                  # blocking (unless it pre-conditions again)
                                  + ([Parameter('start_block_s', value=0.0)]
                                     if plans[i] and not plans[i].preconditioning else []))
                alarms.append(alarm)
                ex.add_node(alarm)
            # stamps carry the sample time: no /clock subscription (one callback less a sample)
            mon = TrialMonitor(namespace=s.namespace, context=context, cli_args=cli, tap=tap,
                               keep_series=keep_series, precondition=s.precondition)
            monitors.append(mon)
            ex.add_node(mon)
        specs = [replace(s, extra={**s.extra, 'plant_sim': {
            **s.extra.get('plant_sim', {}), 'autostart': False}}) for s in specs]
        for s, plan in zip(specs, plans):
            # a resume: the same start state (node parameters) in both modes
            c = ProcessChamber(s, resume=plan) if processes else InProcessChamber(
                s, context, resume=plan)
            chambers.append(c)
            if plan and not processes:
                plan.check_nodes(c.nodes)
            for n in getattr(c, 'nodes', []):
                ex.add_node(n)
        # discovery: every node of every chamber is matched with this supervisor's monitor
        t0 = time.perf_counter()
        while not all(m.matched() for m in monitors):
            _spin(ex, context)
            if time.perf_counter() - t0 > discovery_timeout_s:
                raise TimeoutError(f'the chamber nodes were not discovered within '
                                   f'{discovery_timeout_s} s')
            if processes:
                _check(chambers)
        for m in monitors:
            m.start_trial()
        start = time.perf_counter()
        if hasattr(progress, 'update'):        # a caller's own tracker (bench_soak)
            prog = progress
        else:
            mode = _progress_mode(progress)
            prog = Progress(mode, sum(totals), specs[0].dt_s, sum(firsts)) if mode else None
            started = False             # the profile's first sample of this run is known
            precond = any(sp.precondition for sp in specs)
        if on_started is not None:
            on_started(chambers)
        while True:
            _spin(ex, context, monitor=monitors[0])
            now = time.perf_counter()
            if all(m.complete and m.count() >= _samples(m, s, n)
                   for m, s, n in zip(monitors, specs, expected)):
                # the last sample's face reference and duty may still be in flight: wait for
                # them by count (the 30 s bound only guards against a peer that died)
                settle = now + 30.0
                while (now < settle and not all(
                        m.count('duty') >= _samples(m, s, n)
                        and m.count('cell_reference') >= _samples(m, s, n)
                        for m, s, n in zip(monitors, specs, expected))):
                    _spin(ex, context, 0.01)
                    now = time.perf_counter()
                break
            if processes:
                _check(chambers)
            if timeout_s is not None and now - start > timeout_s:
                raise TimeoutError(f'trial did not finish within {timeout_s} s of wall time '
                                   f'({[m.count() for m in monitors]} of {expected} samples)')
            if prog is not None:
                done, pre = _progress_of(monitors, specs, firsts)
                if not isinstance(prog, Progress):
                    prog.update(done, _trial_mae_c(monitors[0], plans[0]))
                    continue
                if precond and (pre or not started):
                    # the profile's first sample of this run: the rate counts from there
                    prog.restart_at(done)
                    started = not pre
                prog.update(done, _trial_mae_c(monitors[0], plans[0]), preconditioning=pre,
                            chamber_samples=monitors[0].count())
        wall = time.perf_counter() - start
        if recorders:                # let the recorder take the messages still queued
            quiet_until = time.perf_counter() + 0.3
            while time.perf_counter() < quiet_until:
                _spin(ex, context, 0.01)
        for r in recorders:
            if r.failed:
                raise RuntimeError(f'recorder {r.get_namespace()}: {r.failed}')
        for m in monitors:
            m.finish()
        if prog is not None:
            prog.close(_progress_of(monitors, specs, firsts)[0],
                       _trial_mae_c(monitors[0], plans[0]))
        for m in monitors:
            if m.tap.lost:
                raise RuntimeError(f'{m.get_namespace()}: messages lost on the graph: '
                                   f'{m.tap.lost}')
        out = []
        for s, m, k0, plan in zip(specs, monitors, firsts, plans):
            al = m.aligner
            acc = al.metrics
            if plan is not None:
                acc = plan.whole_trial_metrics(acc)
            streamed = acc.result()
            series = al.arrays() if keep_series else None
            if series is None or plan is not None:
                metrics = streamed
            else:                   # exactly the array form, over the profile part
                part = (series['t_s'] >= al.profile_start_ns / 1e9 if al.profile_start_ns
                        is not None else slice(None))
                metrics = trial_metrics(series['air_temperature'][part],
                                        series['reference'][part])
            if al.profile_start_ns is not None and s.precondition:
                # a resume: the pre-conditioning was in the trial's earlier parts
                metrics['precondition'] = {'duration_s': al.profile_start_ns / 1e9,
                                           'samples': al.precondition_samples + (
                                               plan.precondition_samples if plan else 0)}
            out.append(GraphTrial(s, series, metrics, wall, al.aligned, streamed,
                                  al.decimated(), k0, al.incomplete, al.late, acc))
        return out
    except KeyboardInterrupt as exc:
        # where the (first) trial stood, for run's "interrupted" line: (samples done, of, dt)
        if monitors:
            # (None: still pre-conditioning)
            exc.trial_position = (_profile_done(monitors[0], specs[0], firsts[0]),
                                  totals[0], specs[0].dt_s)
        raise
    finally:
        # every node is released even when Ctrl-C lands in one of the destroys (a recorder
        # closing its bag re-raises a KeyboardInterrupt that waited for its writer)
        interrupted = None
        for release in ([(c.stop if processes else c.destroy) for c in chambers]
                        + [a.destroy_node for a in alarms]
                        + [m.destroy_node for m in monitors]
                        + [r.destroy_node for r in recorders]):  # closes the bag: complete
            try:
                release()
            except KeyboardInterrupt as exc:
                interrupted = exc
        shut_down(context)
        if interrupted is not None and sys.exc_info()[1] is not None:
            interrupted.trial_position = getattr(sys.exc_info()[1], 'trial_position', None)
        if interrupted is not None:
            raise interrupted
