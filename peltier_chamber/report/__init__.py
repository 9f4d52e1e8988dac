"""``peltier-chamber report BAG --out DIR``: metrics and the paper's figures from a trial bag.

The bag is read part by part and message by message with ``rosbags`` (:mod:`.load`), its samples
aligned by sample time as ``peltier-chamber run`` does and accumulated in constant memory
(:mod:`.summary`), parts in parallel processes with ``jobs`` > 1; the figures come from a
decimated record (:mod:`.figures`) and the page from :mod:`.page`. Written into ``out``:

* ``metrics.json``: eqs (27)-(33) and (23)-(26) over the trial, the two regressions of the
  figures, cumulative |duty| (the energy proxy) and, in simulation, the modules' electrical
  energy; the trial's completeness (``partial``, ``partial_reasons``, ``missing_samples``);
* ``series.csv``: every aligned sample (°C; duty as a signed fraction);
* PNG figures in the manner of the paper's Figures 10-19, and ``index.html``.

``docs/recording.md`` describes the bag, the keys and how partial trials are told.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from ..core.arrays import jsonable
from ..core.errors import ConfigError, DataError
from .gaps import cut_times, gap_line, trial_gaps
from .load import COLUMNS, NEEDED, OPTIONAL, BagScan, load_series, read_events, scan_bag
from .summary import Plan, csv_pieces, summarise_bag, zoom_windows

__all__ = ['write_report', 'load_series', 'scan_bag', 'trial_completeness', 'NEEDED',
           'OPTIONAL']

CSV_HEADER = 'time_s,reference_c,air_c,face_c,face_reference_c,duty\n'


def prepare_out(out) -> Path:
    """The output directory, created; a :class:`ConfigError` naming ``--out`` if it cannot be."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / '.write-test'
        probe.write_bytes(b'\0')
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f'--out {out}: cannot write there ({exc.strerror or exc}); choose a '
                          'directory you can write') from exc
    return out


def trial_completeness(scan: BagScan, flags: dict, rows: int, first_ns, last_ns,
                       sample_time_s: float, gaps=(), profile_start_s=None) -> dict:
    """Whether the recorded trial is whole, and if not why: the parts that were never closed,
    a trial that did not reach its end, a recorder that stopped on an error, a gap of a resume
    (:mod:`.gaps`: one line each, start, end, length); and the samples each topic is missing
    against the sample grid from the first to the last sample, the gaps' samples counted
    apart (``gap_missing_samples``). ``profile_start_s``: a pre-conditioned trial's profile
    start (the planned duration is the profile part's)."""
    reasons = [gap_line(g) for g in gaps]
    # a part a resume found unclosed and continued after is not missing from the trial (its
    # samples were simulated again; on hardware they are the resume's gap, told above)
    from ..nodes.resume import known_unclosed
    resumed_after = known_unclosed(scan.info)
    lost = [p for p in scan.unclosed if p.name not in resumed_after]
    if lost:
        names = ', '.join(p.name for p in lost)
        reasons.append(f'killed: {len(lost)} part(s) never closed ({names}: no '
                       'metadata.yaml), skipped')
    rec = scan.info.get('recording', {})
    if rec.get('failed'):
        reasons.append(f'the recorder stopped on an error: {rec["failed"]}')
    planned_s = scan.info.get('duration_s')
    span_s = (last_ns - first_ns) / 1e9 if rows else 0.0
    ended = flags.get('trial_complete') or flags.get('profile_complete')
    if not ended:
        if planned_s:
            done_s = (last_ns / 1e9 - profile_start_s if profile_start_s is not None and rows
                      else span_s)
            reasons.append(f'interrupted: {done_s / 3600:.2f} h of the planned '
                           f'{planned_s / 3600:.2f} h recorded, the trial never reported '
                           'its end (trial_complete / profile_complete)')
        else:
            reasons.append('interrupted: the trial never reported its end '
                           '(trial_complete / profile_complete)')
    in_gaps = sum(int(g['missing_samples']) for g in gaps)
    expected = int(round(span_s / sample_time_s)) + 1 if rows and sample_time_s > 0 else rows
    expected = max(expected - in_gaps, 0)
    missing = {name: max(0, expected - scan.count(name)) for name in COLUMNS + ('duty',)
               if scan.count(name) or name in NEEDED}
    # every resume of the trial (trial.json's starts): where it continued, and when
    # (a resume stopped before its graph ran left an entry the next one repeats: by first part,
    # the last)
    by_part = {}
    for e in scan.info.get('starts') or []:
        if isinstance(e, dict) and e.get('kind') == 'resume':
            by_part[e.get('first_part')] = {'first_sample': e.get('first_sample'),
                                            'wall_time_utc': e.get('wall_time_utc')}
    resumes = list(by_part.values())
    return {'partial': bool(reasons), 'partial_reasons': reasons, 'resumes': resumes,
            'expected_samples': expected, 'missing_samples': missing,
            'gaps': [dict(g) for g in gaps], 'gap_missing_samples': in_gaps,
            'parts': len(scan.parts), 'unclosed_parts': [p.name for p in scan.unclosed]}


def profile_start_s(scan: BagScan) -> float | None:
    """A pre-conditioned trial (``trial.json`` ``precondition``): the chamber time its profile
    started, from the reference player's latched ``profile_start`` in the bag (the first one:
    a resume publishes the same again); None for a trial without pre-conditioning, and for one
    whose profile never started."""
    if not scan.info.get('precondition'):
        return None
    for part in scan.parts:
        events = read_events(scan, part, names=('profile_start',))
        try:
            for _t_ns, _name, value in events:
                if math.isfinite(value):
                    return float(value)
        finally:
            events.close()
    return None


def compute(scan: BagScan, *, jobs: int = 1, csv_dir=None):
    """The trial's accumulator and the ``metrics.json`` dictionary."""
    # the record's bins start at the first air sample (not at the parts' first message: a bag
    # recorded before the one-time-axis fix may hold wall-clock times); each part's record
    # widens its bins as it needs and the records merge at the widest
    events = read_events(scan, scan.parts[0], names=('air_temperature',))
    first = next(events, None)
    events.close()
    gaps = trial_gaps(scan)
    start_s = profile_start_s(scan)
    if scan.info.get('precondition') and start_s is None:
        raise DataError(f'bag {scan.root}: the trial was pre-conditioning and its profile '
                        'never started (no profile_start): no profile samples to score')
    plan = Plan(first[0] / 1e9 if first else scan.start_ns / 1e9, 1.0, cuts=cut_times(gaps),
                profile_start_s=-math.inf if start_s is None else start_s)
    acc, power, n_power, flags, incomplete = summarise_bag(scan, plan, jobs=jobs,
                                                           csv_dir=csv_dir)
    if acc.rows < 2:
        raise DataError(f'bag {scan.root}: fewer than 2 samples with both reference and air')
    if acc.track.samples < 2:
        raise DataError(f'bag {scan.root}: fewer than 2 samples of the profile part (after '
                        'the pre-conditioning)')
    m = acc.track.result()
    idx = acc.index.indices()
    m.update(idx)
    h = acc.sample_time_s()
    m['sample_time_s'] = h
    m['cumulative_abs_duty_h'] = acc.abs_duty.value * h / 3600.0
    m['duration_h'] = (acc.last_ns - acc.first_ns) / 3.6e12
    if start_s is not None:             # the profile part's; the pre-conditioning apart
        m['duration_h'] = (acc.last_ns / 1e9 - start_s) / 3600.0
        m['precondition'] = {'duration_s': start_s - acc.first_ns / 1e9,
                             'samples': acc.pre_rows,
                             'profile_start_s': start_s}   # chamber time (a device's uptime)
    if n_power:                                   # simulation: the plant's electrical power
        m['electrical_energy_wh'] = power.value * h / 3600.0
    m['regression_air_on_reference'] = acc.track.regression()
    m['regression_face_on_air'] = acc.face_fit.result()
    m['medae_resolution_c'] = acc.track.hist.bin_c / 2
    m.update(trial_completeness(scan, flags, acc.rows, acc.first_ns, acc.last_ns, h, gaps,
                                profile_start_s=start_s))
    m['incomplete_sample_times'] = incomplete
    return acc, plan, m


def _write_csv(out: Path, csv_dir: Path, n_parts: int) -> None:
    with open(out / 'series.csv', 'w') as dst:
        dst.write(CSV_HEADER)
        for piece in csv_pieces(csv_dir, n_parts):
            if piece.exists():
                with open(piece) as src:
                    shutil.copyfileobj(src, dst, 1 << 20)


def write_report(bag: str | os.PathLike, out: str | os.PathLike, title: str = '', *,
                 namespace: str | None = None, jobs: int = 1, csv: bool = True) -> dict:
    """The whole report of ``bag`` into ``out`` (see the module docstring); returns the metrics.

    ``jobs``: processes reading parts at once (parts are independent; 2 on a 2-core host
    halves the time of a 36-day bag). ``csv=False`` skips ``series.csv``.
    """
    from .figures import draw_all
    from .page import write_page
    scan = scan_bag(bag, namespace)
    created = not Path(out).exists()
    out = prepare_out(out)
    csv_dir = out / '.rows' if csv else None
    if not csv:
        (out / 'series.csv').unlink(missing_ok=True)     # not a stale one from another bag
    if csv_dir is not None:
        shutil.rmtree(csv_dir, ignore_errors=True)
        csv_dir.mkdir()
    try:
        acc, plan, m = compute(scan, jobs=jobs, csv_dir=csv_dir)
        if csv_dir is not None:
            _write_csv(out, csv_dir, len(scan.parts))
    except BaseException:
        if csv_dir is not None:
            shutil.rmtree(csv_dir, ignore_errors=True)
        if created and not any(out.iterdir()):
            out.rmdir()             # a refused bag leaves no empty directory behind
        raise
    finally:
        if csv_dir is not None:
            shutil.rmtree(csv_dir, ignore_errors=True)
    info = scan.info
    title = title or (f'{Path(info.get("profile", str(bag))).name}: controller '
                      f'{info.get("controller_set", "?")}, plant {info.get("plant", "?")}, '
                      f'ambient {info.get("ambient_c", "?")} °C')
    rec = acc.record.series()
    transients = acc.transients.centres(3)
    zooms = zoom_windows(scan, [c[1] for c in transients], plan.zoom_half_s)
    figs, notes = draw_all(out, rec, zooms, transients, m, title, acc.record.bin_s,
                           acc.track.hist.counts, acc.track.hist.bin_c)
    _alarms(out, scan, m, rec, figs, notes)
    (out / 'metrics.json').write_text(json.dumps(jsonable(m), indent=2, allow_nan=False) + '\n')
    write_page(out, bag, scan, m, title, figs, notes, csv=csv)
    return m


def _alarms(out: Path, scan: BagScan, m: dict, rec: dict, figs: list, notes: list) -> None:
    """The trial's alarms (``alarms.jsonl`` in the trial folder) on a timeline figure, and
    their count in the metrics; a sentence when the trial raised none or kept no file."""
    from ..core.alarms import alarm_intervals, plot_alarm_timeline, read_alarms
    path = Path(scan.root) / 'alarms.jsonl'
    events = read_alarms(path)
    end_s = float(rec['t_s'][-1]) if len(rec['t_s']) else None
    intervals = alarm_intervals(events, end_s)
    m['alarms'] = {'raised': sum(1 for e in events if e.action == 'raise'),
                   'open_at_end': sum(1 for iv in intervals if not iv.cleared)}
    if not events:
        notes.append('No alarm was raised during the trial.' if path.exists() else
                     'No alarms.jsonl in the trial folder: the trial ran without the alarm node.')
        return
    from .figures import _plt
    plt = _plt()
    rows = max(len({iv.alarm_id for iv in intervals}), 1)
    fig, ax = plt.subplots(figsize=(11, 0.6 + 0.45 * rows))
    plot_alarm_timeline(ax, events, end_s=end_s)
    if len(rec['t_s']):          # the whole trial, as tracking.png (not the alarms' span)
        ax.set_xlim(float(rec['t_s'][0]) / 3600.0, end_s / 3600.0)
        pc = m.get('precondition') or {}
        if pc.get('duration_s', 0) > 0:     # the pre-conditioning, grey as in tracking.png
            ax.axvspan(float(rec['t_s'][0]) / 3600.0, pc['profile_start_s'] / 3600.0,
                       color='0.85', lw=0, zorder=0)
            ax.axvline(pc['profile_start_s'] / 3600.0, color='k', ls=':', lw=0.8)
    ax.set(title='Alarms of the trial (raise to clear; hatched: still active at the end'
           + ('; grey: pre-conditioning)' if (m.get('precondition') or {}).get('duration_s', 0)
              > 0 else ')'))
    fig.tight_layout()
    fig.savefig(out / 'alarms.png', dpi=110)
    plt.close(fig)
    figs.append(('alarms.png', f'{m["alarms"]["raised"]} alarm(s) raised, on the chamber\'s '
                 'clock'))
